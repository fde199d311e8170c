"""Bags that break a rule are refused with an error naming the bag, the topic and the rule,
and leave nothing behind; the conversions of the paper's stack's other topics."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from automata.cli import main
from automata.messages import Command, JoystickState, Odometry
from automata.record import schema
from automata.record.reader import read_records
from automata.rosbag_import.bag_writer import (
    ACKERMANN,
    IMU,
    JOY,
    LASER,
    LOCALIZATION,
    ODOM,
    VESC,
    Bag,
    Kind,
)
from automata.rosbag_import.errors import BagImportError, OutputExistsError
from automata.rosbag_import.importer import import_bags
from automata.rosbag_import.topic_map import TopicMap, TopicMapError, load

T0 = 1_700_000_000 * 10**9  # ROS time of the first message
G = 9.81
Message = tuple[str, str, int, Any]


def drive(
    bag: Bag,
    seconds: float = 1.0,
    *,
    imu_hz: float = 200.0,
    accel_z: float = -G,
    yaw_rate: float = 0.3,
    commands: bool = True,
) -> list[Message]:
    """IMU, odometry and commands as the car publishes them, in log-time order."""
    out: list[Message] = []
    n = round(seconds * imu_hz)
    for i in range(n):
        t = T0 + round(i * 1e9 / imu_hz)
        out.append(
            ("/vectornav/IMU", IMU, t, bag.imu(t, (0.1, 0.0, accel_z), (0.0, 0.0, -yaw_rate)))
        )
    for i in range(round(seconds * 50)):
        t = T0 + i * 20_000_000 + 1
        out.append(("/odom", ODOM, t, bag.odometry(t, 1.5)))
    if commands:
        for i in range(round(seconds * 40)):
            t = T0 + i * 25_000_000 + 2
            out.append(("/ackermann_curvature_drive", ACKERMANN, t, bag.command(t, 1.5, 0.2)))
    return sorted(out, key=lambda m: m[2])


def write(tmp_path: Path, kind: Kind, messages: list[Message], name: str = "run") -> Path:
    bag = tmp_path / (f"{name}.bag" if kind == "ros1" else name)
    return Bag(kind).write(bag, messages)


def refused(bags: list[Path], out: Path, rule: str, **kw: Any) -> BagImportError:
    with pytest.raises(BagImportError) as e:
        import_bags(bags, out, **kw)
    assert e.value.rule == rule, e.value
    assert not out.exists()  # nothing half-written
    assert not list(out.parent.glob(f".{out.name}.importing-*"))
    return e.value


@pytest.fixture(params=["ros1", "ros2"])
def kind(request: pytest.FixtureRequest) -> Kind:
    k: Kind = request.param
    return k


def test_a_bag_without_the_imu_names_the_topic(tmp_path: Path, kind: Kind) -> None:
    b = Bag(kind)
    bag = write(tmp_path, kind, [m for m in drive(b) if m[0] != "/vectornav/IMU"])
    e = refused([bag], tmp_path / "out", "missing_topic")
    assert (e.bag, e.topic) == (str(bag), "/vectornav/IMU")
    assert "the IMU" in str(e)
    assert "/odom" in str(e)  # what the bag has instead


def test_a_bag_without_commands_names_both_sources(tmp_path: Path, kind: Kind) -> None:
    bag = write(tmp_path, kind, drive(Bag(kind), commands=False))
    e = refused([bag], tmp_path / "out", "missing_topic")
    assert e.topic == "/ackermann_curvature_drive"
    assert "/joystick" in str(e)


def test_a_topic_of_another_type_is_refused(tmp_path: Path, kind: Kind) -> None:
    b = Bag(kind)
    messages = [m for m in drive(b) if m[0] != "/odom"]
    messages.append(("/odom", IMU, T0 + 5, b.imu(T0 + 5, (0.0, 0.0, -G), (0.0, 0.0, 0.0))))
    bag = write(tmp_path, kind, sorted(messages, key=lambda m: m[2]))
    e = refused([bag], tmp_path / "out", "wrong_type")
    assert e.topic == "/odom"
    assert "sensor_msgs/msg/Imu" in str(e)
    assert "Odometry" in str(e)


def test_an_imu_below_the_models_rate_is_refused(tmp_path: Path, kind: Kind) -> None:
    # The VectorNav driver's default imu_output_rate: 40 Hz.
    bag = write(tmp_path, kind, drive(Bag(kind), imu_hz=40.0))
    e = refused([bag], tmp_path / "out", "imu_rate")
    assert e.topic == "/vectornav/IMU"
    assert "40.0 Hz" in str(e)
    assert "200 Hz" in str(e)


def test_time_going_backwards_is_refused(tmp_path: Path, kind: Kind) -> None:
    b = Bag(kind)
    messages = drive(b)
    # One IMU message stamped 3 ms before the one logged before it.
    i = next(k for k, m in enumerate(messages) if m[0] == "/vectornav/IMU" and m[2] > T0 + 10**8)
    topic, msgtype, t, _ = messages[i]
    messages[i] = (topic, msgtype, t, b.imu(t - 8_000_000, (0.0, 0.0, -G), (0.0, 0.0, 0.0)))
    bag = write(tmp_path, kind, messages)
    e = refused([bag], tmp_path / "out", "time_backwards")
    assert e.topic == "/vectornav/IMU"
    assert "3.000 ms" in str(e)


def test_the_imus_frame_is_checked_and_converted(tmp_path: Path, kind: Kind) -> None:
    # REP 103's body frame: z up (at rest +g), yaw rate left positive.
    bag = write(tmp_path, kind, drive(Bag(kind), accel_z=+G, yaw_rate=-0.3))
    e = refused([bag], tmp_path / "out", "imu_frame")
    assert "+9.81" in str(e)
    assert "flu" in str(e)
    (s,) = import_bags([bag], tmp_path / "out", TopicMap(imu_frame="flu"))
    imu = [r.message for r in read_records(s.files, {schema.TOPIC_IMU})]
    assert imu[0].accel == pytest.approx((0.1, 0.0, -G))  # the VN-100's z down
    assert imu[0].gyro[2] == pytest.approx(-0.3)  # turning left: gyro z negative, as the car's


def test_a_broken_second_bag_leaves_nothing_of_the_first(tmp_path: Path) -> None:
    good = write(tmp_path, "ros1", drive(Bag("ros1")), "good")
    bad = write(tmp_path, "ros1", drive(Bag("ros1"), imu_hz=40.0), "bad")
    refused([good, bad], tmp_path / "out", "imu_rate")


def test_an_output_that_is_not_empty_is_not_overwritten(tmp_path: Path) -> None:
    bag = write(tmp_path, "ros1", drive(Bag("ros1")))
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(OutputExistsError):
        import_bags([bag], out)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_commands_from_the_joystick_at_the_papers_full_scale(tmp_path: Path, kind: Kind) -> None:
    b = Bag(kind)
    messages = drive(b, commands=False)
    held = [0] * 8
    held[4] = 1
    axes = [-1.0, 0.0, -1.0, 0.0, -0.5, -1.0]  # full left, half throttle (Linux: negative)
    for i in range(40):
        t = T0 + i * 25_000_000 + 3
        joy = b.joy(t, axes, held if i < 20 else [0] * 8)  # deadman released after 0.5 s
        messages.append(("/joystick", JOY, t, joy))
    bag = write(tmp_path, kind, sorted(messages, key=lambda m: m[2]))
    (s,) = import_bags([bag], tmp_path / "out")
    assert s.sources[schema.TOPIC_COMMAND_FINAL] == "/joystick"
    cmds = [r.message for r in read_records(s.files, {schema.TOPIC_COMMAND_FINAL})]
    assert isinstance(cmds[0], Command)
    assert cmds[0].speed == pytest.approx(1.5)
    assert cmds[0].curvature == pytest.approx(math.tan(0.417) / 0.324)
    assert cmds[-1] == Command(0.0, 0.0)
    states = [r.message for r in read_records(s.files, {schema.TOPIC_JOYSTICK})]
    assert len(states) == 40
    assert isinstance(states[0], JoystickState)
    assert states[0].deadman
    assert not states[-1].deadman


def test_odometry_from_the_vesc_and_poses_and_scans(tmp_path: Path) -> None:
    b = Bag("ros1")
    messages = [m for m in drive(b) if m[0] != "/odom"]
    for i in range(50):
        t = T0 + i * 20_000_000 + 1
        messages.append(("/vesc/sensors/core", VESC, t, b.vesc(t, 5356.0 * 2.0 + 180.0)))
    ranges = np.full(1081, 5.0, dtype=np.float32)
    ranges[:10] = 0.001  # below range_min: no return
    ranges[10:20] = np.inf
    messages.append(("/scan", LASER, T0 + 7, b.scan(T0 + 7, ranges)))
    messages.append(
        ("/localization", LOCALIZATION, T0 + 8, b.pose(T0 + 8, 1.5, -2.0, 0.25, "GDC1"))
    )
    bag = write(tmp_path, "ros1", sorted(messages, key=lambda m: m[2]))
    (s,) = import_bags([bag], tmp_path / "out")
    assert s.sources[schema.TOPIC_ODOM] == "/vesc/sensors/core"
    odom = [r.message for r in read_records(s.files, {schema.TOPIC_ODOM})]
    assert isinstance(odom[0], Odometry)
    assert odom[0].speed == pytest.approx(2.0)
    assert (odom[0].v_in, odom[0].tachometer) == (12.0, 42)
    (scan,) = [r.message for r in read_records(s.files, {schema.TOPIC_SCAN})]
    assert scan.ranges_m.size == 1081
    assert np.isnan(scan.ranges_m[:20]).all()
    assert scan.ranges_m[20:] == pytest.approx(5.0)
    assert scan.angles[0] == pytest.approx(-2.35619449)
    assert scan.angles[-1] == pytest.approx(2.35619449, abs=1e-5)
    (pose,) = [r.message for r in read_records(s.files, {schema.TOPIC_POSE})]
    assert (pose.x, pose.y, pose.theta, pose.map_name) == (1.5, -2.0, 0.25, "GDC1")
    assert pose.t_host_ns == T0 + 8


def test_a_topic_map_file_renames_and_unknown_keys_are_named(tmp_path: Path) -> None:
    good = tmp_path / "topics.yaml"
    good.write_text("imu: /imu/data\nimu_frame: flu\njoystick_mapping: {full_speed: 2.0}\n")
    tm = load(good)
    assert (tm.imu, tm.imu_frame, tm.joystick_mapping.full_speed) == ("/imu/data", "flu", 2.0)
    assert tm.odom == TopicMap().odom
    bad = tmp_path / "bad.yaml"
    bad.write_text("imu_topic: /imu/data\n")
    with pytest.raises(TopicMapError, match="imu_topic"):
        load(bad)


def test_the_command_imports_and_reports(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write(tmp_path, "ros2", drive(Bag("ros2")))
    assert main(["import", str(bag), "--out", str(tmp_path / "out")]) == 0
    said = capsys.readouterr().out
    assert "200 /command/final" not in said  # 40 commands in a second, not the IMU's count
    assert "40 /command/final (from /ackermann_curvature_drive)" in said
    assert main(["import", str(bag), "--out", str(tmp_path / "out2"), "--imu-topic", "/nope"]) == 2
    err = capsys.readouterr().err
    assert "/nope" in err
    assert "rule: missing_topic" in err
