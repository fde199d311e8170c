"""`automata devices` against the mocked car's fakes: every device reported, a missing one named.

The fakes run on the wire harness's own thread and loop; the command runs here as the CLI
would (``automata.cli.main``), with its own ``asyncio.run``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from automata import cli, config
from automata.bench.wire.bench import Wire, WireThread
from automata.bench.wire.kinematic_world import KinematicWorld
from automata.drivers import devices_cli

# Long enough for the IMU's configuration handshake and a few scans; the default (3 s) also
# leaves room for reconnect backoff, which these healthy fakes do not need.
PROBE_SECONDS = "2"  # the IMU handshake (~0.3 s here) and then a full rate window of 1 s
DEVICES = ("imu", "vesc", "lidar", "localization", "joystick", "heartbeat")


@pytest.fixture
def bench(tmp_path: Path) -> Iterator[WireThread]:
    with WireThread(lambda: Wire(KinematicWorld(), tmp_path, joystick=True, heartbeat=True)) as b:
        yield b


def _devices(bench: WireThread, *extra: str) -> list[str]:
    argv = ["devices", "--config", "bench", "--seconds", PROBE_SECONDS]
    for key, value in bench.wire.overrides().items():
        argv += ["--set", f"{key}={value}"]
    return argv + list(extra)


def test_every_device_answers(bench: WireThread, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([*_devices(bench), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["failed"] == []
    for name in DEVICES:
        assert report[name]["ok"], (name, report[name])
        assert report[name]["messages"] > 0, name
    assert report["imu"]["required"]
    assert not report["joystick"]["required"]  # bench.yaml: the bench has no gamepad
    assert report["joystick"]["liveness"] == "none (reports changes only)"
    assert not report["heartbeat"]["required"]  # bench.yaml: the deadman link is the gamepad
    assert report["heartbeat"]["bind"] == f"127.0.0.1:{bench.wire.heartbeat_port}"
    assert report["heartbeat"]["rate_hz"] > 10  # the fake sends at 20 Hz
    assert report["imu"]["model"] == bench.wire.imu.model
    assert report["vesc"]["firmware"] == "6.02"
    # The fake VESC keeps the firmware's defaults: 1000 ms, then 0 A (it coasts). Warned.
    assert report["vesc"]["timeout_ms"] == 1000
    assert report["vesc"]["timeout_brake_current_a"] == 0.0
    assert "1000 ms > 250 ms" in report["vesc"]["timeout_warning"]
    assert report["vesc"]["v_in"] == pytest.approx(12.0)
    assert report["lidar"]["model"] == "UST-10LX"
    assert report["lidar"]["topology"] == "runtime owns it (tcp), not shared"
    assert report["imu"]["rate_hz"] > 100  # 200 Hz configured, judged over the last second


def test_the_table_has_a_line_per_device(
    bench: WireThread, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(_devices(bench)) == 0
    lines = capsys.readouterr().out.splitlines()
    for name in DEVICES:
        (line,) = [x for x in lines if x.split()[0] == name]
        assert " ok " in line, line
    (vesc,) = [x for x in lines if x.startswith("vesc")]
    assert "timeout_ms 1000, timeout_brake_current_a 0.0" in vesc
    # The warning has a line of its own, right under the VESC's.
    warning = lines[lines.index(vesc) + 1]
    assert warning.split()[0] == "WARNING:"
    assert "1000 ms > 250 ms" in warning
    assert "0 A" in warning
    assert "timeout_warning" not in vesc
    assert sum("WARNING:" in x for x in lines) == 1


def test_a_safe_firmware_timeout_is_shown_without_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    def wire() -> Wire:
        world = KinematicWorld()
        return Wire(world, tmp_path, vesc_timeout_s=0.2, vesc_timeout_brake_current=10.0)

    with WireThread(wire) as bench:
        assert cli.main(_devices(bench)) == 0
    lines = capsys.readouterr().out.splitlines()
    (vesc,) = [x for x in lines if x.startswith("vesc")]
    assert "timeout_ms 200, timeout_brake_current_a 10.0" in vesc
    assert not [x for x in lines if "WARNING" in x]


def test_a_missing_device_fails_naming_it(
    bench: WireThread, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gone = tmp_path / "no-vesc-here"
    assert cli.main(_devices(bench, "--set", f"vesc.port={gone}")) == 1
    out = capsys.readouterr()
    assert "FAILED: vesc" in out.err
    (line,) = [x for x in out.out.splitlines() if x.startswith("vesc")]
    assert "FAILED" in line
    assert str(gone) in line  # the last error says where it looked


def test_a_heartbeat_deadman_link_makes_the_heartbeat_required(
    bench: WireThread, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = _devices(bench, "--set", "supervisor.require_deadman=true")
    argv += ["--set", "supervisor.deadman_link=heartbeat", "--json"]
    assert cli.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["heartbeat"]["required"]
    assert report["heartbeat"]["ok"]


@pytest.mark.parametrize(
    ("lidar", "words"),
    [
        ({}, "runtime owns it (tcp), not shared"),
        (
            {"republish": "127.0.0.1:10941"},
            "runtime owns it (tcp), republished to 127.0.0.1:10941 for bridges.udp_scan",
        ),
        ({"transport": "udp"}, "ros owns it (urg_node; bridges.urg_udp -> udp 127.0.0.1:10940)"),
    ],
)
def test_the_lidar_reports_its_topology(lidar: dict[str, object], words: str) -> None:
    assert devices_cli.topology(config.from_dict({"lidar": lidar}).lidar) == words
