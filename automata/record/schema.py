"""The recording schema: topics, their JSON schemas and the per-file metadata names.

One MCAP file per rotation, every channel JSON-encoded with a JSON Schema so that Foxglove
opens it without plugins. Log time and publish time of a message are the host monotonic time
(ns) the caller passed to ``put``; the ``automata.recording`` metadata holds the offset to UNIX
time. Non-finite floats, which JSON cannot carry, are written as ``null`` and read back as NaN
(the sign of an infinity is not kept).

Scans are compact and lossless: ``ranges_f32le`` and ``angles_f32le`` are the base64 of the
float32 little-endian arrays (NaN preserved). That costs one C call on the car rather than a
Python loop over 1081 ranges, and the repeated angle array compresses away inside a zstd chunk.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan

RECORD_SCHEMA_VERSION: Final = "1"

TOPIC_IMU: Final = "/imu"
TOPIC_SCAN: Final = "/scan"
TOPIC_POSE: Final = "/pose"
TOPIC_ODOM: Final = "/odom"
TOPIC_JOYSTICK: Final = "/joystick"
TOPIC_COMMAND_BASELINE: Final = "/command/baseline"
TOPIC_COMMAND_FINAL: Final = "/command/final"
TOPIC_SUPERVISOR: Final = "/supervisor"
TOPIC_COLLECT: Final = "/collect"  # the collector's status (random / route drive)

# Names of the MCAP metadata records written at the start of every file.
META_RECORDING: Final = "automata.recording"  # schema version, session, file index, clocks
META_CONFIG: Final = "automata.config"  # the car's config, dotted keys -> JSON values

_NUMBER_OR_NULL: Final = {"type": ["number", "null"]}
_VEC3: Final = {"type": "array", "items": _NUMBER_OR_NULL, "minItems": 3, "maxItems": 3}
_INT: Final = {"type": "integer"}


def _object(name: str, properties: dict[str, Any], required: tuple[str, ...]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": name,
        "type": "object",
        "properties": properties,
        "required": list(required),
    }


@dataclass(frozen=True, slots=True)
class TopicSpec:
    """One channel: its topic, schema name, JSON Schema and the Python type it carries."""

    topic: str
    schema_name: str
    json_schema: dict[str, Any]
    message_type: type


_COMMAND_SCHEMA: Final = _object(
    "automata.Command",
    {"speed": _NUMBER_OR_NULL, "curvature": _NUMBER_OR_NULL},
    ("speed", "curvature"),
)

TOPICS: Final[dict[str, TopicSpec]] = {
    spec.topic: spec
    for spec in (
        TopicSpec(
            TOPIC_IMU,
            "automata.ImuSample",
            _object(
                "automata.ImuSample",
                {
                    "t_host_ns": _INT,
                    "t_sensor_ns": {"type": ["integer", "null"]},
                    "accel": _VEC3,
                    "gyro": _VEC3,
                },
                ("t_host_ns", "t_sensor_ns", "accel", "gyro"),
            ),
            ImuSample,
        ),
        TopicSpec(
            TOPIC_SCAN,
            "automata.Scan",
            _object(
                "automata.Scan",
                {
                    "t_host_ns": _INT,
                    "t_sensor_ms": _INT,
                    "count": _INT,
                    "ranges_f32le": {"type": "string", "contentEncoding": "base64"},
                    "angles_f32le": {"type": "string", "contentEncoding": "base64"},
                },
                ("t_host_ns", "t_sensor_ms", "count", "ranges_f32le", "angles_f32le"),
            ),
            Scan,
        ),
        TopicSpec(
            TOPIC_POSE,
            "automata.Pose",
            _object(
                "automata.Pose",
                {
                    "t_host_ns": _INT,
                    "stamp": _NUMBER_OR_NULL,
                    "x": _NUMBER_OR_NULL,
                    "y": _NUMBER_OR_NULL,
                    "theta": _NUMBER_OR_NULL,
                    "map_name": {"type": "string"},
                    "seq": _INT,
                },
                ("t_host_ns", "stamp", "x", "y", "theta", "map_name", "seq"),
            ),
            Pose,
        ),
        TopicSpec(
            TOPIC_ODOM,
            "automata.Odometry",
            _object(
                "automata.Odometry",
                {
                    "t_host_ns": _INT,
                    "speed": _NUMBER_OR_NULL,
                    "erpm": _NUMBER_OR_NULL,
                    "v_in": _NUMBER_OR_NULL,
                    "fault": _INT,
                    "duty": _NUMBER_OR_NULL,
                    "motor_current": _NUMBER_OR_NULL,
                    "tachometer": _INT,
                    "temp_fet": _NUMBER_OR_NULL,
                },
                ("t_host_ns", "speed", "erpm", "v_in", "fault"),
            ),
            Odometry,
        ),
        TopicSpec(
            TOPIC_JOYSTICK,
            "automata.JoystickState",
            _object(
                "automata.JoystickState",
                {
                    "t_host_ns": _INT,
                    "axes": {"type": "array", "items": _NUMBER_OR_NULL},
                    "buttons": {"type": "array", "items": {"type": "boolean"}},
                    "throttle": _NUMBER_OR_NULL,
                    "steering": _NUMBER_OR_NULL,
                    "deadman": {"type": "boolean"},
                    "estop": {"type": "boolean"},
                    "deadman_presses": _INT,
                    "estop_presses": _INT,
                    "session": _INT,
                },
                ("t_host_ns", "axes", "buttons"),
            ),
            JoystickState,
        ),
        TopicSpec(TOPIC_COMMAND_BASELINE, "automata.Command", _COMMAND_SCHEMA, Command),
        TopicSpec(TOPIC_COMMAND_FINAL, "automata.Command", _COMMAND_SCHEMA, Command),
        TopicSpec(
            TOPIC_SUPERVISOR,
            "automata.SupervisorState",
            {
                "$schema": "https://json-schema.org/draft/2020-12/schema",
                "title": "automata.SupervisorState",
                "type": "object",
                "description": "The supervisor's state as a flat mapping (armed, reason, counts)",
            },
            dict,
        ),
        TopicSpec(
            TOPIC_COLLECT,
            "automata.CollectState",
            {
                "$schema": "https://json-schema.org/draft/2020-12/schema",
                "title": "automata.CollectState",
                "type": "object",
                "description": "The collector's pick and why the proposal differs from it "
                "(events: arc_blocked, geofence_return, ...), one per control step",
            },
            dict,
        ),
    )
}
