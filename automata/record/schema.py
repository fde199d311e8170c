"""The recording schema: topics, their channels' schemas and the per-file metadata names.

One MCAP file per rotation, opened by Foxglove without plugins. What the car measured and
decided is on JSON channels with a JSON Schema (``automata.*``); what Foxglove's 3D panel draws
is in its well-known schemas, protobuf-encoded by the foxglove SDK (``foxglove.*``, built in
``wellknown``): the scan, the pose as the map -> base_link transform and as a pose, the laser's
mount, the car's body, the route, and each step's carrot and arcs.

Times: log time and message timestamps are the host time (ns) the caller passed to ``put``
(monotonic on the car, virtual in the bench); the ``automata.recording`` metadata holds the
offset to UNIX time. The publish time is the log time except on ``/scan``, where it is the
sensor's own stamp (``t_sensor_ms`` as ns, the LiDAR's clock): a LaserScan has no field for it.
Non-finite floats, which JSON cannot carry, are written as ``null`` and read back as NaN (the
sign of an infinity is not kept).

Scans are lossless. The LaserScan carries the ranges (float32 made float64, NaN kept) and only
the first and last angle; the exact float32 angle table is on ``/scan/geometry``, written
before the first scan of each file and again whenever the sensor's geometry changes.

Schema versions, in the ``automata.recording`` metadata: "1" wrote ``/scan`` as the JSON
``automata.Scan`` and no drawing channels; "2" is this. The reader tells a channel by its schema
name, so it reads both.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final, Literal

from foxglove import messages as fm

from automata.car_inputs import CAR_INPUTS, CarInput, TableMismatch, recorded_topic
from automata.control.step import StepResult
from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan
from automata.planning.route import Route
from automata.record.wellknown import CarBody, Drawn

RECORD_SCHEMA_VERSION: Final = "2"

# The data: what callers put and the reader yields. The car's inputs' topics are their table's.
TOPIC_IMU: Final = recorded_topic("imu")
TOPIC_SCAN: Final = recorded_topic("lidar")
TOPIC_POSE: Final = recorded_topic("localization")
TOPIC_ODOM: Final = recorded_topic("vesc")
TOPIC_JOYSTICK: Final = recorded_topic("joystick")
TOPIC_COMMAND_BASELINE: Final = "/command/baseline"
TOPIC_COMMAND_FINAL: Final = "/command/final"
TOPIC_SUPERVISOR: Final = "/supervisor"
TOPIC_COLLECT: Final = "/collect"  # the collector's status (random / route drive)
# The scan's exact angles, on change (the recorder writes it; the reader applies it).
TOPIC_SCAN_GEOMETRY: Final = "/scan/geometry"
# What Foxglove draws. /tf and /pose/map come from each /pose; the rest are put.
TOPIC_TF: Final = "/tf"
TOPIC_POSE_MAP: Final = "/pose/map"
TOPIC_TF_STATIC: Final = "/tf_static"  # base_link -> laser
TOPIC_SCENE_CAR: Final = "/scene/car"
TOPIC_SCENE_ROUTE: Final = "/scene/route"
TOPIC_SCENE_PLAN: Final = "/scene/plan"  # every control step: carrot, u_B's arc, the final arc

# The v1 scan's schema name: the reader still decodes it.
SCAN_V1_SCHEMA: Final = "automata.Scan"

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
class ChannelSpec:
    """One MCAP channel: its topic, schema and encodings."""

    topic: str
    schema_name: str
    schema_encoding: Literal["jsonschema", "protobuf"]
    schema_data: bytes
    message_encoding: Literal["json", "protobuf"]

    @property
    def json_schema(self) -> dict[str, Any]:
        """The JSON Schema of a JSON channel ({} for a protobuf one)."""
        if self.schema_encoding != "jsonschema":
            return {}
        schema: dict[str, Any] = json.loads(self.schema_data)
        return schema


@dataclass(frozen=True, slots=True)
class TopicSpec:
    """A topic callers put: the type it takes, its channel, and the channels drawn from it.

    ``readable``: the reader yields its records (the data); the drawing topics it skips.
    """

    topic: str
    message_type: type
    channel: ChannelSpec
    views: tuple[str, ...] = ()
    readable: bool = True

    @property
    def schema_name(self) -> str:
        return self.channel.schema_name


def _json_channel(topic: str, schema: dict[str, Any]) -> ChannelSpec:
    return ChannelSpec(
        topic, str(schema["title"]), "jsonschema", json.dumps(schema).encode(), "json"
    )


def _foxglove_channel(topic: str, message: type[Drawn]) -> ChannelSpec:
    schema = message.get_schema()
    encoding = schema.encoding
    if encoding != "protobuf":  # the SDK's own choice; the reader decodes protobuf only
        raise RuntimeError(f"foxglove SDK: {schema.name} has schema encoding {encoding!r}")
    return ChannelSpec(topic, schema.name, "protobuf", bytes(schema.data), "protobuf")


def _json(topic: str, schema: dict[str, Any], tp: type, views: tuple[str, ...] = ()) -> TopicSpec:
    return TopicSpec(topic, tp, _json_channel(topic, schema), views)


def _drawn(topic: str, message: type[Drawn], tp: type) -> TopicSpec:
    return TopicSpec(topic, tp, _foxglove_channel(topic, message), readable=False)


_SCAN_GEOMETRY_SCHEMA: Final = _object(
    "automata.ScanGeometry",
    {"count": _INT, "angles_f32le": {"type": "string", "contentEncoding": "base64"}},
    ("count", "angles_f32le"),
)

# Channels drawn from another topic's message: no one puts them.
VIEW_CHANNELS: Final[dict[str, ChannelSpec]] = {
    c.topic: c
    for c in (
        _foxglove_channel(TOPIC_TF, fm.FrameTransform),
        _foxglove_channel(TOPIC_POSE_MAP, fm.PoseInFrame),
    )
}
SCAN_GEOMETRY: Final = _json_channel(TOPIC_SCAN_GEOMETRY, _SCAN_GEOMETRY_SCHEMA)


_COMMAND_SCHEMA: Final = _object(
    "automata.Command",
    {"speed": _NUMBER_OR_NULL, "curvature": _NUMBER_OR_NULL},
    ("speed", "curvature"),
)

TOPICS: Final[dict[str, TopicSpec]] = {
    spec.topic: spec
    for spec in (
        _json(
            TOPIC_IMU,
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
        TopicSpec(TOPIC_SCAN, Scan, _foxglove_channel(TOPIC_SCAN, fm.LaserScan)),
        _json(
            TOPIC_POSE,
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
            (TOPIC_TF, TOPIC_POSE_MAP),
        ),
        _json(
            TOPIC_ODOM,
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
        _json(
            TOPIC_JOYSTICK,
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
        _json(TOPIC_COMMAND_BASELINE, _COMMAND_SCHEMA, Command),
        _json(TOPIC_COMMAND_FINAL, _COMMAND_SCHEMA, Command),
        _json(
            TOPIC_SUPERVISOR,
            # Mappings: readers take what they know of them. The properties are what
            # record_step writes (and what Foxglove offers when a path is typed).
            {
                **_object(
                    "automata.SupervisorState",
                    {
                        "state": {"type": "string"},
                        "reasons": {"type": "array", "items": {"type": "string"}},
                        "limits": {"type": "array", "items": {"type": "string"}},
                        "autonomous": {"type": "boolean"},
                        "source": {"type": ["string", "null"]},
                        "fallback": {"type": ["string", "null"]},
                        "uncertainty": _NUMBER_OR_NULL,
                        "blend": _NUMBER_OR_NULL,
                    },
                    (),
                ),
                "description": "The supervisor's state each control step: why it stops or "
                "limits, who commanded, and an ensemble's uncertainty and blend",
            },
            dict,
        ),
        _json(
            TOPIC_COLLECT,
            {
                **_object(
                    "automata.CollectState",
                    {
                        "drive": {"type": "string"},
                        "wanted_speed": _NUMBER_OR_NULL,
                        "wanted_curvature": _NUMBER_OR_NULL,
                        "offset": _NUMBER_OR_NULL,
                        "speed_offset": _NUMBER_OR_NULL,
                        "free_path": _NUMBER_OR_NULL,
                        "events": {"type": "array", "items": {"type": "string"}},
                    },
                    (),
                ),
                "description": "The collector's pick and why the proposal differs from it "
                "(events: arc_blocked, geofence_return, ...), one per control step",
            },
            dict,
        ),
        _drawn(TOPIC_TF_STATIC, fm.FrameTransform, CarBody),
        _drawn(TOPIC_SCENE_CAR, fm.SceneUpdate, CarBody),
        _drawn(TOPIC_SCENE_ROUTE, fm.SceneUpdate, Route),
        _drawn(TOPIC_SCENE_PLAN, fm.SceneUpdate, StepResult),
    )
}


def check_table(table: Sequence[CarInput]) -> None:
    """Raise ``TableMismatch`` unless each recorded input of ``table`` has its topic here,
    carrying its sample type."""
    for row in table:
        if row.topic is None:
            continue
        spec = TOPICS.get(row.topic)
        if spec is None or spec.message_type is not row.sample:
            raise TableMismatch(
                f"{row.topic} of the {row.name} input is not a topic of {row.sample}"
            )


check_table(CAR_INPUTS)

# Every channel of a file, registered when it opens (a channel costs nothing until used).
CHANNELS: Final[dict[str, ChannelSpec]] = (
    {t.channel.topic: t.channel for t in TOPICS.values()}
    | VIEW_CHANNELS
    | {SCAN_GEOMETRY.topic: SCAN_GEOMETRY}
)
# What the reader yields.
DATA_TOPICS: Final = frozenset(t.topic for t in TOPICS.values() if t.readable)
