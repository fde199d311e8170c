"""The one assembly: the step the mode asks for, and how samples reach the step and the recorder.

What `automata run|collect` attach to the drivers is what the fast mode feeds by hand: these
tests drive an assembly both ways and read the recording back.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from automata.bench.sim.lidar_sim import BEAM_ANGLES
from automata.config import Config, ConfigError, load, shipped
from automata.control.controller import Controller
from automata.control.step import StepInputs
from automata.control.teleop import CollectStep
from automata.drivers.car_devices import CarDevices
from automata.messages import ImuSample, JoystickState, Odometry, Pose, Scan
from automata.record import schema
from automata.record.reader import RecordingReader, read_info
from automata.runtime.assembly import (
    SENSOR_TOPICS,
    Assembly,
    RecorderSettings,
    assemble,
    collect_seed,
    control_step,
    onboard,
)

T0 = 1_000_000_000


@pytest.fixture
def cfg(tmp_path: Path) -> Config:
    cfg = load(shipped("bench"))
    return replace(cfg, record=replace(cfg.record, directory=tmp_path))


def samples(k: int) -> tuple[ImuSample, Odometry, Pose, Scan, JoystickState]:
    now = T0 + k * 25_000_000
    field = np.full(BEAM_ANGLES.size, 25.0, dtype=np.float32)
    return (
        ImuSample(now, now, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)),
        Odometry(now, 0.0, 0.0, 16.0, 0),
        Pose(now, now / 1e9, 0.0, 0.0, 0.0, "backyard", k),
        Scan(now, now // 1_000_000, field, BEAM_ANGLES),
        JoystickState(now, (), (False,) * 11),
    )


def topics_of(files: tuple[Path, ...] | list[Path]) -> list[str]:
    return [r.topic for r in RecordingReader(files, order="written")]


def test_the_mode_picks_the_step(cfg: Config) -> None:
    assert isinstance(control_step(cfg, "run"), Controller)
    assert isinstance(control_step(cfg, "collect", seed=3), CollectStep)
    with pytest.raises(ValueError, match="seed"):
        control_step(cfg, "collect")


def test_run_without_a_route_is_a_config_error_naming_the_key(cfg: Config) -> None:
    with pytest.raises(ConfigError, match=r"route\.file"):
        control_step(replace(cfg, route=replace(cfg.route, file=None)), "run")


def test_the_seed_is_the_command_lines_else_the_configs(cfg: Config) -> None:
    assert collect_seed(cfg, 5) == 5
    seeded = replace(cfg, collect=replace(cfg.collect, seed=9))
    assert collect_seed(seeded, None) == 9
    assert collect_seed(seeded, 5) == 5


def test_fed_by_hand_imu_reaches_the_window_and_only_kept_topics_are_recorded(
    cfg: Config,
) -> None:
    settings = RecorderSettings(
        topics=frozenset({schema.TOPIC_IMU, schema.TOPIC_ODOM}), meta={"bench": "test"}
    )
    assembly = assemble(cfg, "run", recording=settings)
    controller = assembly.step_fn
    assert isinstance(controller, Controller)
    assert assembly.recorder is not None
    imu, odom, pose, scan, _ = samples(1)
    assembly.imu(imu)
    assembly.record(schema.TOPIC_ODOM, odom)
    assembly.record(schema.TOPIC_POSE, pose)  # not kept
    assembly.record(schema.TOPIC_SCAN, scan)  # not kept
    assert controller.window.window()[-1][2] == pytest.approx(-9.81)  # the newest az
    result = assembly.step(StepInputs(imu=imu, pose=pose, scan=scan, odometry=odom), T0 + 1)
    assembly.recorder.close()
    files = assembly.recorder.files
    written = topics_of(files)
    assert written[:2] == [schema.TOPIC_IMU, schema.TOPIC_ODOM]
    # The step's records: u_B (a pose was given), the final command, the supervisor.
    assert result.decision is not None
    assert written[2:] == [
        schema.TOPIC_COMMAND_BASELINE,
        schema.TOPIC_COMMAND_FINAL,
        schema.TOPIC_SUPERVISOR,
    ]
    config = read_info(files[0]).config
    assert (config["mode"], config["bench"]) == ("run", "test")


def test_no_recording_asked_none_opened(cfg: Config) -> None:
    assembly = assemble(cfg, "collect", seed=1)
    assert assembly.recorder is None
    imu, odom, _, _, joy = samples(1)
    assembly.imu(imu)
    assembly.record(schema.TOPIC_ODOM, odom)
    assembly.step(StepInputs(imu=imu, odometry=odom, joystick=joy), T0)
    assert not list(cfg.record.directory.iterdir())


def test_attached_to_the_drivers_every_sensor_topic_is_recorded_and_imu_feeds_the_step(
    cfg: Config,
) -> None:
    devices, assembly = onboard(cfg, "run", seed=None, clock=lambda: T0)
    assert isinstance(assembly.step_fn, Controller)
    assert assembly.recorder is not None
    imu, odom, pose, scan, joy = samples(1)
    devices.imu.topic.publish(imu)
    devices.vesc.topic.publish(odom)
    devices.localization.topic.publish(pose)
    devices.lidar.topic.publish(scan)
    devices.joystick.topic.publish(joy)
    assert assembly.step_fn.window.window()[-1][2] == pytest.approx(-9.81)
    assembly.recorder.close()
    assert set(topics_of(assembly.recorder.files)) == SENSOR_TOPICS


def test_recording_off_in_the_config_the_drivers_feed_the_step_alone(cfg: Config) -> None:
    off = replace(cfg, record=replace(cfg.record, enabled=False))
    devices, assembly = onboard(off, "collect", seed=2, clock=lambda: T0)
    assert assembly.recorder is None
    devices.imu.topic.publish(samples(1)[0])  # no recorder to reach: nothing raises
    assert not list(cfg.record.directory.iterdir())


class Heard:
    """A step that notes what reaches it, in order."""

    def __init__(self) -> None:
        self.heard: list[tuple[str, object]] = []

    def imu(self, sample: ImuSample) -> None:
        self.heard.append(("imu", sample))

    def scan(self, scan: Scan) -> None:
        self.heard.append(("scan", scan))

    def pose(self, pose: Pose) -> None:
        self.heard.append(("pose", pose))


def test_attached_each_imu_sample_scan_and_pose_reaches_the_step_as_it_arrives(
    cfg: Config,
) -> None:
    devices = CarDevices.from_config(cfg, clock=lambda: T0)
    step = Heard()
    Assembly(step, None).attach(devices)  # type: ignore[arg-type]
    imu, odom, pose, scan, joy = samples(1)
    devices.lidar.topic.publish(scan)
    devices.imu.topic.publish(imu)
    devices.localization.topic.publish(pose)
    devices.vesc.topic.publish(odom)  # the step reads these at its own time only
    devices.joystick.topic.publish(joy)
    assert step.heard == [("scan", scan), ("imu", imu), ("pose", pose)]
