"""`automata check-config`: prints the resolved config, or fails naming the key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from automata import cli, config, exit_codes


def test_prints_the_resolved_config_as_yaml(capsys: pytest.CaptureFixture[str]) -> None:
    status = cli.main(["check-config", str(config.shipped("ut_automata"))])
    out = capsys.readouterr().out
    assert status == 0
    printed = yaml.safe_load(out)
    assert printed == config.to_dict(config.load(config.shipped("ut_automata")))
    assert printed["route"]["file"] == str(config.SHIPPED_DIR.parent / "tracks/backyard_8turn.yaml")
    assert out.startswith(f"# resolved from {config.shipped('ut_automata')}")


def test_a_shipped_config_by_name_with_overrides(capsys: pytest.CaptureFixture[str]) -> None:
    status = cli.main(
        ["check-config", "bench", "--set", "imu.port=/dev/pts/5", "--set", "lidar.port=4000"]
    )
    printed = yaml.safe_load(capsys.readouterr().out)
    assert status == 0
    assert printed["imu"]["port"] == "/dev/pts/5"
    assert printed["lidar"]["port"] == 4000
    assert printed["supervisor"]["require_deadman"] is False


def test_bad_config_exits_non_zero_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "car.yaml"
    path.write_text("supervisor:\n  require_deadmen: false\n", encoding="utf-8")
    status = cli.main(["check-config", str(path)])
    captured = capsys.readouterr()
    assert status == exit_codes.USAGE
    assert captured.out == ""
    assert "supervisor.require_deadmen" in captured.err
    assert "did you mean 'require_deadman'?" in captured.err


def test_bad_override_exits_non_zero_naming_the_key(capsys: pytest.CaptureFixture[str]) -> None:
    status = cli.main(["check-config", "bench", "--set", "car.max_speed=-1"])
    assert status == exit_codes.USAGE
    assert "car.max_speed" in capsys.readouterr().err


def test_malformed_set_is_an_argument_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(["check-config", "bench", "--set", "imu.port"])
    assert info.value.code == exit_codes.USAGE  # argparse's own
    assert "KEY=VALUE" in capsys.readouterr().err


def test_the_installed_command_fails_on_a_missing_file(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "automata.cli", "check-config", str(tmp_path / "none.yaml")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == exit_codes.USAGE == 2  # the value scripts and systemd see
    assert "cannot read" in proc.stderr


@pytest.mark.parametrize("command", ["check-config", "run", "collect", "devices"])
def test_every_command_refuses_a_bad_config_with_the_same_status(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # Refused while loading, before any device is opened or the event loop starts.
    where = ["bench"] if command == "check-config" else ["--config", "bench"]
    status = cli.main([command, *where, "--set", "car.max_speed=-1"])
    assert status == exit_codes.USAGE
    assert "car.max_speed" in capsys.readouterr().err


def test_warnings_go_to_stderr_and_the_exit_status_stays_0(
    capsys: pytest.CaptureFixture[str],
) -> None:
    status = cli.main(["check-config", "bench", "--set", "localization.bind_host=0.0.0.0"])
    captured = capsys.readouterr()
    assert status == 0
    *warning, summary = captured.err.splitlines()
    assert " ".join(w.strip() for w in warning) == (
        "automata check-config: warning: localization.bind_host: '0.0.0.0' is not loopback: "
        "localization.allow_sources is empty, so any host on that network can send this input "
        "(list the sender there, or bind 127.0.0.1)"
    )
    assert all(len(w) <= 100 for w in warning)  # wrapped for a terminal, the why indented
    assert all(w.startswith("    ") for w in warning[1:])
    assert summary.endswith("usable, 1 warning(s) above: read each before driving")
    printed = yaml.safe_load(captured.out)
    assert printed["localization"]["bind_host"] == "0.0.0.0"
    assert "# localization.age_from auto: poses aged by arrival" in captured.out


def test_the_real_car_config_warns_only_about_its_gamepad(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli.main(["check-config", str(config.shipped("ut_automata"))]) == 0
    captured = capsys.readouterr()
    first, *_ = captured.err.splitlines()
    assert first.startswith("automata check-config: warning: supervisor.deadman_link: ")
    assert captured.err.count("warning: ") == 1
    assert captured.err.splitlines()[-1].endswith("1 warning(s) above: read each before driving")
    assert "# localization.age_from auto: poses aged by stamp" in captured.out


def test_a_gamepad_deadman_is_said_to_be_unable_to_prove_it_is_alive(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The real car's config: valid (exit 0), but the operator is told what the pad cannot do."""
    status = cli.main(["check-config", "ut_automata"])
    err = " ".join(line.strip() for line in capsys.readouterr().err.splitlines())  # unwrapped
    assert status == 0
    assert "warning: supervisor.deadman_link:" in err
    assert "cannot prove it is alive" in err
    assert "supervisor.deadman_link: heartbeat" in err


def test_a_heartbeat_deadman_has_no_such_warning(capsys: pytest.CaptureFixture[str]) -> None:
    status = cli.main(["check-config", "ut_automata", "--set", "supervisor.deadman_link=heartbeat"])
    assert status == 0
    assert capsys.readouterr().err.splitlines()[-1].endswith(": usable, no warning")


def test_check_config_warns_of_random_drive_without_a_geofence(
    capsys: pytest.CaptureFixture[str],
) -> None:
    args = [
        "check-config",
        "ut_automata",
        "--set",
        "collect.drive=random",
        "--set",
        "route.file=null",
    ]
    assert cli.main(args) == 0
    err = " ".join(line.strip() for line in capsys.readouterr().err.splitlines())  # unwrapped
    assert "warning: collect.geofence_m:" in err
    assert "no geofence" in err
    assert cli.main(["check-config", "ut_automata", "--set", "collect.drive=random"]) == 0
    assert "collect.geofence" not in capsys.readouterr().err  # fenced: nothing to say
