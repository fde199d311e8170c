"""The LiDAR's one bridge: its direction, port and steps come from the runtime's own config."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from automata import config as config_mod
from automata import exit_codes
from automata.bridges import lidar, udp_scan, urg_udp
from automata.config import ConfigError

SHIPPED = config_mod.shipped("ut_automata")


def _car_config(tmp_path: Path, name: str, **lidar_keys: object) -> Path:
    """The car's config with the ``lidar`` keys given (None: the key removed), written where
    its route file still resolves."""
    raw = yaml.safe_load(SHIPPED.read_text(encoding="utf-8"))
    for key, value in lidar_keys.items():
        if value is None:
            raw["lidar"].pop(key, None)
        else:
            raw["lidar"][key] = value
    raw["route"]["file"] = str((SHIPPED.parent / raw["route"]["file"]).resolve())
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


def _ros_owns(tmp_path: Path) -> Path:
    """The car's config as the README's "ROS owns the sensor" makes it, steps 100-980 by 2."""
    return _car_config(
        tmp_path,
        "ros_owns.yaml",
        transport="udp",
        republish=None,
        first_step=100,
        last_step=980,
        cluster=2,
        port=40123,
    )


def test_the_runtime_owning_the_sensor_receives_on_its_republish_address() -> None:
    cfg = config_mod.load(SHIPPED)
    assert cfg.lidar.topology == "runtime-shares"
    chosen = lidar.direction(cfg.lidar, "scan", "laser")
    assert chosen.name == "udp_scan"
    assert chosen.main is udp_scan.main
    host, port = cfg.lidar.republish_target or ("", 0)
    argv = list(chosen.argv)
    assert argv[argv.index("--bind") + 1] == host
    assert argv[argv.index("--port") + 1] == str(port)
    assert argv[argv.index("--frame") + 1] == "laser"


def test_ros_owning_the_sensor_forwards_to_the_runtimes_input_with_its_steps(
    tmp_path: Path,
) -> None:
    cfg = config_mod.load(_ros_owns(tmp_path))
    assert cfg.lidar.topology == "ros"
    chosen = lidar.direction(cfg.lidar, "/urg/scan", "laser")
    assert chosen.name == "urg_udp"
    assert chosen.main is urg_udp.main
    argv = list(chosen.argv)
    pairs = dict(zip(argv[::2], argv[1::2], strict=True))
    assert pairs == {
        "--host": cfg.lidar.bind_host,
        "--port": "40123",
        "--first-step": "100",
        "--last-step": "980",
        "--cluster": "2",
        "--topic": "/urg/scan",
    }


def test_a_runtime_that_shares_no_scans_has_nothing_to_bridge() -> None:
    cfg = config_mod.load(SHIPPED)
    alone = replace(cfg.lidar, republish="")
    with pytest.raises(ConfigError, match=r"lidar\.transport is tcp and lidar\.republish is empty"):
        lidar.direction(alone, "scan", "laser")


def test_main_runs_the_chosen_bridge_with_those_arguments(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[Sequence[str] | None] = []

    def fake_main(argv: Sequence[str] | None = None) -> int:
        calls.append(argv)
        return 7

    monkeypatch.setattr(urg_udp, "main", fake_main)
    assert lidar.main(["--config", str(_ros_owns(tmp_path))]) == 7
    (argv,) = calls
    assert argv is not None
    assert "--port" in argv
    assert argv[list(argv).index("--port") + 1] == "40123"


@pytest.mark.parametrize("which", ["runtime-shares", "ros"])
def test_each_bridge_accepts_the_arguments_it_is_given(
    which: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # Without ROS each bridge parses its arguments, then says ROS is missing (exit 2): an
    # argument it did not know would have been argparse's exit instead.
    path = SHIPPED if which == "runtime-shares" else _ros_owns(tmp_path)
    chosen = lidar.direction(config_mod.load(path).lidar, "scan", "laser")
    with caplog.at_level(logging.ERROR):
        status = chosen.main(list(chosen.argv))
    assert status == exit_codes.USAGE
    assert "ROS" in caplog.text


def test_a_config_without_a_bridge_exits_2_naming_the_keys(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = _car_config(tmp_path, "alone.yaml", republish=None)
    with caplog.at_level(logging.ERROR):
        assert lidar.main(["--config", str(path)]) == exit_codes.USAGE
    assert "lidar.republish" in caplog.text
    assert str(path) in caplog.text
