"""Messages to a channel's bytes and back, one function per direction (sans-IO).

The encoder is what the writer thread runs for every record, so a JSON record stays a plain
dict build plus one ``json.dumps`` and a drawn one is one ``wellknown`` build and the SDK's
``encode()`` in Rust. The scan's angle table goes through base64 in C (see ``schema``).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from collections.abc import Callable, Mapping
from typing import Any, Final, TypeAlias

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError as ProtobufDecodeError
from google.protobuf.message import Message as ProtobufMessage

from automata.control.step import StepResult
from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan
from automata.planning.route import Route
from automata.record import wellknown
from automata.record.errors import DecodeError, MessageTypeError, UnknownTopicError
from automata.record.schema import (
    TOPIC_POSE_MAP,
    TOPIC_SCAN,
    TOPIC_SCAN_GEOMETRY,
    TOPIC_SCENE_CAR,
    TOPIC_SCENE_PLAN,
    TOPIC_SCENE_ROUTE,
    TOPIC_TF,
    TOPIC_TF_STATIC,
    TOPICS,
)
from automata.record.wellknown import CarBody

# What ``put`` takes: the sensors' samples, commands, state mappings, and what is drawn.
Message: TypeAlias = (
    ImuSample
    | Odometry
    | Scan
    | Pose
    | JoystickState
    | Command
    | dict[str, Any]
    | CarBody
    | Route
    | StepResult
)


def _f(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _uf(x: object) -> float:
    if x is None:
        return math.nan
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise DecodeError(f"expected a number or null, got {x!r}")
    return float(x)


def _vec(v: tuple[float, float, float]) -> list[float | None]:
    return [_f(v[0]), _f(v[1]), _f(v[2])]


def _uvec(v: object) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise DecodeError(f"expected a list of 3 numbers, got {v!r}")
    return (_uf(v[0]), _uf(v[1]), _uf(v[2]))


def _sanitise(value: Any) -> Any:
    """Plain JSON data from a supervisor state: non-finite floats become null."""
    if isinstance(value, float):
        return _f(value)
    if isinstance(value, Mapping):
        return {str(k): _sanitise(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_sanitise(v) for v in value]
    if isinstance(value, np.generic):
        return _sanitise(value.item())
    return value


def _f32_b64(a: np.ndarray[Any, Any]) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def _b64_f32(s: object, count: int) -> np.ndarray[Any, np.dtype[np.float32]]:
    if not isinstance(s, str):
        raise DecodeError(f"expected a base64 string, got {type(s).__name__}")
    try:
        raw = base64.b64decode(s, validate=True)
    except binascii.Error as e:
        raise DecodeError(f"bad base64 in scan: {e}") from e
    if len(raw) != 4 * count:
        raise DecodeError(f"scan array has {len(raw)} bytes, expected {4 * count}")
    return np.frombuffer(raw, dtype="<f4").astype(np.float32)


def _checked(topic: str, message: object) -> None:
    spec = TOPICS.get(topic)
    if spec is None:
        raise UnknownTopicError(f"{topic!r} is not a recording topic (known: {', '.join(TOPICS)})")
    if not isinstance(message, spec.message_type):
        raise MessageTypeError(
            f"{topic}: expected {spec.message_type.__name__}, got {type(message).__name__}"
        )


def to_json_obj(topic: str, message: Message) -> dict[str, Any]:
    """The JSON object of ``message`` on a JSON ``topic``; raises if the type does not fit."""
    _checked(topic, message)
    if TOPICS[topic].channel.message_encoding != "json":
        raise MessageTypeError(f"{topic}: not a JSON channel")
    m: Any = message
    if isinstance(m, ImuSample):
        return {
            "t_host_ns": m.t_host_ns,
            "t_sensor_ns": m.t_sensor_ns,
            "accel": _vec(m.accel),
            "gyro": _vec(m.gyro),
        }
    if isinstance(m, Pose):
        return {
            "t_host_ns": m.t_host_ns,
            "stamp": _f(m.stamp),
            "x": _f(m.x),
            "y": _f(m.y),
            "theta": _f(m.theta),
            "map_name": m.map_name,
            "seq": m.seq,
        }
    if isinstance(m, Odometry):
        return {
            "t_host_ns": m.t_host_ns,
            "speed": _f(m.speed),
            "erpm": _f(m.erpm),
            "v_in": _f(m.v_in),
            "fault": m.fault,
            "duty": _f(m.duty),
            "motor_current": _f(m.motor_current),
            "tachometer": m.tachometer,
            "temp_fet": _f(m.temp_fet),
        }
    if isinstance(m, JoystickState):
        return {
            "t_host_ns": m.t_host_ns,
            "axes": [_f(a) for a in m.axes],
            "buttons": list(m.buttons),
            "throttle": _f(m.throttle),
            "steering": _f(m.steering),
            "deadman": m.deadman,
            "estop": m.estop,
            "deadman_presses": m.deadman_presses,
            "estop_presses": m.estop_presses,
            "session": m.session,
        }
    if isinstance(m, Command):
        return {"speed": _f(m.speed), "curvature": _f(m.curvature)}
    return dict(_sanitise(m))


# What json.dumps(obj, separators=(",", ":"), allow_nan=False) builds anew on every call:
# made once, the same bytes (an encoder keeps no state between calls; any thread may use it).
_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)

_Drawn: TypeAlias = wellknown.Drawn | None

# The drawn channels and what draws each from its topic's message and the put time.
_DRAWN: Final[dict[str, Callable[[Any, int], _Drawn]]] = {
    TOPIC_SCAN: lambda m, _t: wellknown.laser_scan(m),
    TOPIC_TF: lambda m, _t: wellknown.pose_transform(m),
    TOPIC_POSE_MAP: lambda m, _t: wellknown.pose_in_map(m),
    TOPIC_TF_STATIC: lambda m, _t: wellknown.laser_mount(m),
    TOPIC_SCENE_CAR: lambda m, _t: wellknown.car_scene(m),
    TOPIC_SCENE_ROUTE: lambda m, _t: wellknown.route_scene(m),
    TOPIC_SCENE_PLAN: wellknown.plan_scene,
}


def _json_bytes(topic: str, obj: dict[str, Any]) -> bytes:
    try:
        return _ENCODER.encode(obj).encode()
    except (TypeError, ValueError) as e:
        raise MessageTypeError(f"{topic}: not JSON-serialisable: {e}") from e


def encode(topic: str, message: Message, t_ns: int = 0) -> bytes | None:
    """The bytes of ``message`` on ``topic``'s own channel: compact, strictly valid JSON, or
    a Foxglove message's protobuf. None: nothing to draw (a step without a plan, a pose that
    is not finite). ``t_ns`` is the put time (what a control step's drawing is stamped)."""
    draw = _DRAWN.get(topic)
    if draw is None:
        return _json_bytes(topic, to_json_obj(topic, message))
    _checked(topic, message)
    return _drawn_bytes(topic, draw, message, t_ns)


def encode_view(channel: str, message: Message, t_ns: int) -> bytes | None:
    """The bytes of a channel drawn from another topic's message (``TopicSpec.views``)."""
    return _drawn_bytes(channel, _DRAWN[channel], message, t_ns)


def _drawn_bytes(
    channel: str, draw: Callable[[Any, int], _Drawn], message: Message, t_ns: int
) -> bytes | None:
    # What the SDK's constructors refuse (a time past its 32-bit seconds, a value of the wrong
    # kind) is this message's fault, as a type that does not fit: the caller counts it.
    try:
        drawn = draw(message, t_ns)
        return None if drawn is None else drawn.encode()
    except (ValueError, OverflowError, TypeError) as e:
        raise MessageTypeError(f"{channel}: cannot be drawn: {e}") from e


def encode_geometry(angles: np.ndarray[Any, Any]) -> bytes:
    """The ``/scan/geometry`` record of a scan's angle table."""
    record = {"count": int(angles.shape[0]), "angles_f32le": _f32_b64(angles)}
    return _json_bytes(TOPIC_SCAN_GEOMETRY, record)


def decode_geometry(data: bytes) -> np.ndarray[Any, np.dtype[np.float32]]:
    """The angle table of a ``/scan/geometry`` record."""
    d = _json_object(TOPIC_SCAN_GEOMETRY, data)
    try:
        return _b64_f32(d["angles_f32le"], _int(d["count"]))
    except KeyError as e:
        raise DecodeError(f"{TOPIC_SCAN_GEOMETRY}: missing {e}") from e


def _json_object(topic: str, data: bytes) -> dict[str, Any]:
    try:
        d = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DecodeError(f"{topic}: payload is not JSON: {e}") from e
    if not isinstance(d, dict):
        raise DecodeError(f"{topic}: payload is not a JSON object")
    return d


def decode_scan_v1(data: bytes) -> Scan:
    """A ``/scan`` record of schema version 1 (the JSON ``automata.Scan``)."""
    d = _json_object(TOPIC_SCAN, data)
    try:
        count = _int(d["count"])
        return Scan(
            t_host_ns=_int(d["t_host_ns"]),
            t_sensor_ms=_int(d["t_sensor_ms"]),
            ranges_m=_b64_f32(d["ranges_f32le"], count),
            angles=_b64_f32(d["angles_f32le"], count),
        )
    except (KeyError, TypeError) as e:
        raise DecodeError(f"{TOPIC_SCAN}: payload does not match automata.Scan: {e!r}") from e


class LaserScanDecoder:
    """``foxglove.LaserScan`` records back to ``Scan``, by the protobuf schema in the file.

    The exact angles are the file's last ``/scan/geometry`` (``geometry``); without one (a
    file from elsewhere) they are spread evenly from the first to the last, as Foxglove draws
    them. The sensor's stamp is the record's publish time (see ``schema``).
    """

    def __init__(self, schema_name: str, schema_data: bytes) -> None:
        try:
            files = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
            pool = descriptor_pool.DescriptorPool()
            for f in files.file:
                pool.Add(f)
            self._type = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
        except (ProtobufDecodeError, KeyError, TypeError) as e:
            raise DecodeError(f"{TOPIC_SCAN}: the file's {schema_name} schema: {e}") from e

    def decode(
        self,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        geometry: np.ndarray[Any, np.dtype[np.float32]] | None = None,
    ) -> Scan:
        msg: ProtobufMessage = self._type()
        try:
            msg.ParseFromString(data)
        except ProtobufDecodeError as e:
            raise DecodeError(f"{TOPIC_SCAN}: not a LaserScan: {e}") from e
        m: Any = msg
        ranges = np.array(m.ranges, dtype=np.float64).astype(np.float32)
        angles = geometry
        if angles is None or angles.shape != ranges.shape:
            angles = np.linspace(m.start_angle, m.end_angle, ranges.size).astype(np.float32)
        return Scan(
            t_host_ns=log_time_ns,
            t_sensor_ms=publish_time_ns // 1_000_000,
            ranges_m=ranges,
            angles=angles,
        )


def decode(topic: str, data: bytes) -> Message:
    """The typed message of a JSON payload on ``topic`` (``/scan``: see ``LaserScanDecoder``
    and ``decode_scan_v1``)."""
    spec = TOPICS.get(topic)
    if spec is None or spec.channel.message_encoding != "json":
        raise UnknownTopicError(f"{topic!r} is not a JSON recording topic")
    d = _json_object(topic, data)
    try:
        return _from_obj(spec.message_type, d)
    except (KeyError, TypeError) as e:
        raise DecodeError(f"{topic}: payload does not match {spec.schema_name}: {e!r}") from e


def _int(x: object) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise DecodeError(f"expected an integer, got {x!r}")
    return x


def _from_obj(tp: type, d: dict[str, Any]) -> Message:
    if tp is ImuSample:
        ts = d["t_sensor_ns"]
        return ImuSample(
            t_host_ns=_int(d["t_host_ns"]),
            t_sensor_ns=None if ts is None else _int(ts),
            accel=_uvec(d["accel"]),
            gyro=_uvec(d["gyro"]),
        )
    if tp is Pose:
        return Pose(
            t_host_ns=_int(d["t_host_ns"]),
            stamp=_uf(d["stamp"]),
            x=_uf(d["x"]),
            y=_uf(d["y"]),
            theta=_uf(d["theta"]),
            map_name=str(d.get("map_name", "")),
            seq=_int(d.get("seq", 0)),
        )
    if tp is Odometry:
        return Odometry(
            t_host_ns=_int(d["t_host_ns"]),
            speed=_uf(d["speed"]),
            erpm=_uf(d["erpm"]),
            v_in=_uf(d["v_in"]),
            fault=_int(d["fault"]),
            duty=_uf(d.get("duty", 0.0)),
            motor_current=_uf(d.get("motor_current", 0.0)),
            tachometer=_int(d.get("tachometer", 0)),
            temp_fet=_uf(d.get("temp_fet", 0.0)),
        )
    if tp is JoystickState:
        return JoystickState(
            t_host_ns=_int(d["t_host_ns"]),
            axes=tuple(_uf(a) for a in d["axes"]),
            buttons=tuple(bool(b) for b in d["buttons"]),
            throttle=_uf(d.get("throttle", 0.0)),
            steering=_uf(d.get("steering", 0.0)),
            deadman=bool(d.get("deadman", False)),
            estop=bool(d.get("estop", False)),
            deadman_presses=_int(d.get("deadman_presses", 0)),
            estop_presses=_int(d.get("estop_presses", 0)),
            session=_int(d.get("session", 0)),
        )
    if tp is Command:
        return Command(speed=_uf(d["speed"]), curvature=_uf(d["curvature"]))
    return d
