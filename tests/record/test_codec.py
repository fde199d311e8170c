"""Every topic's message survives encode -> decode; the JSON is strict and schema-shaped; the
scan survives its Foxglove LaserScan and its geometry record, and a version-1 scan still reads."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from hypothesis import given
from hypothesis import strategies as st

from automata.control.collect_status import CollectResult, CollectStatus
from automata.control.step import StepResult
from automata.control.supervisor import State, SupervisorOutput
from automata.messages import STOP, Command, ImuSample, JoystickState, Odometry, Pose, Scan
from automata.record import codec
from automata.record.errors import DecodeError, MessageTypeError, UnknownTopicError
from automata.record.schema import TOPICS
from automata.record.steps import record_step
from firmware_protocol.scip import UST_10LX


def _strict(data: bytes) -> object:
    def reject(token: str) -> object:
        raise AssertionError(f"non-standard JSON token {token}")

    return json.loads(data, parse_constant=reject)


SAMPLES = {
    "/imu": ImuSample(5, 7, (0.1, -0.2, -9.81), (0.01, 0.02, -0.5)),
    "/odom": Odometry(9, 1.5, 8214.0, 12.3, 0, 0.2, 3.0, 1234, 41.0),
    "/pose": Pose(11, 1.7e9, 1.0, -2.0, 0.5, "gdc", 42),
    "/joystick": JoystickState(
        13, (0.0, -1.0, 0.5), (True, False), 0.5, -0.25, True, False, 3, 1, 2
    ),
    "/command/baseline": Command(2.0, -0.5),
    "/command/final": Command(1.5, 0.25),
    "/supervisor": {"armed": True, "reason": "ok", "fallbacks": 3, "speed_limit": 2.5},
    "/collect": {
        "drive": "random",
        "wanted_speed": 2.0,
        "wanted_curvature": -0.4,
        "offset": 0.0,
        "free_path": 0.9,
        "events": ["arc_blocked"],
    },
}


@pytest.mark.parametrize("topic", sorted(SAMPLES))
def test_round_trip(topic: str) -> None:
    msg = SAMPLES[topic]
    data = codec.encode(topic, msg)
    assert data is not None
    obj = _strict(data)
    assert isinstance(obj, dict)
    for key in TOPICS[topic].channel.json_schema.get("required", []):
        assert key in obj
    assert codec.decode(topic, data) == msg


def test_every_data_topic_is_covered() -> None:
    readable = {t for t, spec in TOPICS.items() if spec.readable}
    assert set(SAMPLES) | {"/scan"} == readable


def _ust10lx_angles() -> np.ndarray:
    p = UST_10LX
    return p.angles(p.amin, p.amax, 1).astype(np.float32)


def test_scan_round_trip_is_lossless_with_nan() -> None:
    angles = _ust10lx_angles()
    ranges = np.linspace(0.02, 29.9, angles.size).astype(np.float32)
    ranges[[0, 7, 1080]] = np.nan
    data = codec.encode("/scan", Scan(3, 99, ranges, angles), 3)
    assert data is not None
    decoder = codec.LaserScanDecoder("foxglove.LaserScan", TOPICS["/scan"].channel.schema_data)
    geometry = codec.decode_geometry(codec.encode_geometry(angles))
    back = decoder.decode(data, 3, 99_000_000, geometry)
    assert back.t_host_ns == 3
    assert back.t_sensor_ms == 99
    np.testing.assert_array_equal(back.ranges_m, ranges)  # NaN == NaN here
    np.testing.assert_array_equal(back.angles, angles)
    assert back.ranges_m.dtype == np.float32
    assert back.angles.dtype == np.float32


def test_scan_without_geometry_spreads_its_angles_evenly() -> None:
    # A LaserScan from elsewhere: the angles Foxglove would draw (not the exact table: the
    # sensor's float32 angles are not an even float64 spread, which is why the geometry exists).
    angles = _ust10lx_angles()
    data = codec.encode("/scan", Scan(3, 99, np.ones(angles.size, np.float32), angles), 3)
    assert data is not None
    decoder = codec.LaserScanDecoder("foxglove.LaserScan", TOPICS["/scan"].channel.schema_data)
    back = decoder.decode(data, 3, 0)
    assert back.angles[0] == angles[0]
    assert back.angles[-1] == angles[-1]
    np.testing.assert_allclose(back.angles, angles, atol=1e-6)


def test_version_1_scan_still_decodes() -> None:
    ranges = np.array([1.5, np.nan], dtype=np.float32)
    raw = {
        "t_host_ns": 3,
        "t_sensor_ms": 99,
        "count": 2,
        "ranges_f32le": codec._f32_b64(ranges),
        "angles_f32le": codec._f32_b64(np.array([-0.5, 0.5], dtype=np.float32)),
    }
    back = codec.decode_scan_v1(json.dumps(raw).encode())
    assert (back.t_host_ns, back.t_sensor_ms) == (3, 99)
    np.testing.assert_array_equal(back.ranges_m, ranges)


def test_non_finite_become_null_and_read_back_as_nan() -> None:
    data = codec.encode("/command/final", Command(math.nan, math.inf))
    assert _strict(data) == {"speed": None, "curvature": None}
    back = codec.decode("/command/final", data)
    assert isinstance(back, Command)
    assert math.isnan(back.speed)
    assert math.isnan(back.curvature)
    sup = codec.encode("/supervisor", {"x": float("nan"), "nested": [float("-inf"), 1.0]})
    assert _strict(sup) == {"x": None, "nested": [None, 1.0]}


@given(
    accel=st.tuples(*[st.floats(allow_nan=True, allow_infinity=False)] * 3),
    gyro=st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * 3),
    t=st.integers(min_value=0, max_value=2**63 - 1),
    ts=st.none() | st.integers(min_value=0, max_value=2**63 - 1),
)
def test_imu_round_trip_property(
    accel: tuple[float, float, float], gyro: tuple[float, float, float], t: int, ts: int | None
) -> None:
    back = codec.decode("/imu", codec.encode("/imu", ImuSample(t, ts, accel, gyro)))
    assert isinstance(back, ImuSample)
    assert back.t_host_ns == t
    assert back.t_sensor_ns == ts
    assert back.gyro == gyro
    for a, b in zip(back.accel, accel, strict=True):
        assert (math.isnan(a) and math.isnan(b)) or a == b


def test_wrong_type_and_unknown_topic_are_typed_errors() -> None:
    with pytest.raises(MessageTypeError, match="/imu: expected ImuSample, got Command"):
        codec.encode("/imu", Command(1.0, 0.0))
    with pytest.raises(UnknownTopicError, match="/nope"):
        codec.encode("/nope", Command(1.0, 0.0))
    with pytest.raises(DecodeError, match="not JSON"):
        codec.decode("/imu", b"\xff{")
    with pytest.raises(DecodeError, match="does not match"):
        codec.decode("/imu", b'{"t_host_ns": 1}')
    with pytest.raises(DecodeError, match="scan array"):
        codec.decode_scan_v1(
            b'{"t_host_ns":1,"t_sensor_ms":1,"count":3,"ranges_f32le":"AAAAAA==","angles_f32le":""}',
        )
    decoder = codec.LaserScanDecoder("foxglove.LaserScan", TOPICS["/scan"].channel.schema_data)
    with pytest.raises(DecodeError, match="not a LaserScan"):
        decoder.decode(b"\xff\xff\xff", 1, 1)
    with pytest.raises(DecodeError, match="schema"):
        codec.LaserScanDecoder("foxglove.LaserScan", b"not a descriptor set")


@pytest.mark.parametrize("topic", sorted(SAMPLES))
def test_encoder_bytes_are_json_dumps(topic: str) -> None:
    # The encoder is made once (issue 14: the recorder's cost); recordings must not change:
    # the bytes are those of the json.dumps call it replaced, non-finite values included.
    msg = SAMPLES[topic]
    if isinstance(msg, ImuSample):
        msg = ImuSample(5, None, (math.nan, -0.0, 1e300), (math.inf, 2.5e-308, -1.0))
    expected = json.dumps(codec.to_json_obj(topic, msg), separators=(",", ":"), allow_nan=False)
    assert codec.encode(topic, msg) == expected.encode()


def test_drawn_topics_encode_or_say_nothing_to_draw() -> None:
    # A pose that is not finite draws no transform; the pose itself is still recorded.
    pose = Pose(11, 1.7e9, math.nan, -2.0, 0.5)
    assert codec.encode_view("/tf", pose, 11) is None
    assert codec.encode_view("/pose/map", pose, 11) is None
    assert codec.encode("/pose", pose) is not None
    assert codec.encode_view("/tf", SAMPLES["/pose"], 11)  # type: ignore[arg-type]


class _Capture:
    def __init__(self) -> None:
        self.records: dict[str, object] = {}

    def put(self, topic: str, t_ns: int, message: object) -> bool:
        self.records[topic] = message
        return True


def test_the_mapping_topics_declare_every_field_record_step_writes() -> None:
    # /supervisor and /collect are mappings: their schemas list the fields so that Foxglove
    # offers them; a field written but not declared would be missing from that list.
    sink = _Capture()
    status = CollectStatus(drive="route", wanted=Command(1.0, 0.5), free_path=2.0)
    record_step(sink, CollectResult(SupervisorOutput(STOP, State.DISARMED), collect=status), 7)  # type: ignore[arg-type]
    for topic in ("/supervisor", "/collect"):
        record = sink.records[topic]
        assert isinstance(record, dict)
        declared = TOPICS[topic].channel.json_schema["properties"]
        assert set(record) == set(declared), topic


def _scene_update(data: bytes) -> Any:
    """A /scene/plan record decoded by its own schema, as Foxglove decodes it."""
    channel = TOPICS["/scene/plan"].channel
    files = descriptor_pb2.FileDescriptorSet.FromString(channel.schema_data)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    message = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel.schema_name))()
    message.ParseFromString(data)
    return message


def test_a_step_without_a_plan_deletes_the_drawn_one() -> None:
    # A plan the car no longer has (no pose: no decision) must not stay on screen.
    data = codec.encode("/scene/plan", StepResult(SupervisorOutput(STOP, State.DISARMED)), 7)
    assert data is not None
    update = _scene_update(data)
    assert len(update.entities) == 0
    assert [d.id for d in update.deletions] == ["plan"]
    sink = _Capture()
    record_step(sink, StepResult(SupervisorOutput(STOP, State.DISARMED)), 7)  # type: ignore[arg-type]
    assert "/scene/plan" in sink.records
    assert "/command/baseline" not in sink.records
