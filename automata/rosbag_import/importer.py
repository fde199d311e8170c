"""Bags in, recordings out: read each bag with rosbags, keep its rules, write one recording.

Each bag (a ROS 1 ``.bag``, a ROS 2 bag directory, or an ``.mcap`` file) becomes one
recording session in the output directory, in this project's format (``automata.record``),
so that ``train``, ``evaluate-model``, ``replay`` and Foxglove read it as a car's own:

    bag topic (topic map)         ->  recording topic
    /vectornav/IMU                ->  /imu            (frame made the VN-100's: --imu-frame)
    /odom or /vesc/sensors/core   ->  /odom
    /ackermann_curvature_drive    ->  /command/final  (or the joystick's sticks and deadman)
    /joystick                     ->  /joystick
    /localization                 ->  /pose
    /scan                         ->  /scan

Log times are the messages' header stamps (ROS time: UNIX ns, so the recording's offset from
its log time to UNIX time is 0). Nothing is half-written: everything goes to a hidden
directory beside ``--out``, renamed to it only once every bag has imported; a bag that
breaks a rule (``errors.RULES``) stops the import and leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import shutil
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from automata import config as config_mod
from automata.ackermann import Ackermann
from automata.config import Config
from automata.messages import ImuSample
from automata.model_contract import IMU_WINDOW_RATE_HZ
from automata.record import schema
from automata.record.codec import Message
from automata.record.writer import RecordingWriter
from automata.rosbag_import import conversions as conv
from automata.rosbag_import.errors import BagReadError, BagRuleError, OutputExistsError
from automata.rosbag_import.topic_map import TopicMap

__all__ = ["AMRL_MSGS", "BagSummary", "import_bags"]

log = logging.getLogger(__name__)

# amrl_msgs as ut-amrl defines them: a ROS 2 bag recorded without type definitions needs
# them to decode (ROS 1 bags and rosbags-written ROS 2 bags carry their own).
AMRL_MSGS: Final[dict[str, str]] = {
    "amrl_msgs/msg/Pose2Df": "float32 x\nfloat32 y\nfloat32 theta\n",
    "amrl_msgs/msg/Localization2DMsg": "std_msgs/Header header\nPose2Df pose\nstring map\n",
    "amrl_msgs/msg/AckermannCurvatureDriveMsg": (
        "std_msgs/Header header\nfloat32 velocity\nfloat32 curvature\n"
    ),
}
# The IMU is judged too slow below this share of the model's rate (a 200 Hz VN-100 whose
# stamps jitter still passes; the VectorNav driver's 40 Hz default does not).
IMU_RATE_TOLERANCE: Final = 0.9
# At rest or driving on the ground the mean specific force along z (down) is about -g; a bag
# whose mean is above -g/2 after the frame conversion has its z the other way.
GRAVITY: Final = 9.81
# The writer's queue and how far ahead of the disk the import may run (as fast mode's).
_QUEUE: Final = 1 << 16
_BACKLOG: Final = _QUEUE // 4
_BACKLOG_CHECK: Final = 256  # messages between two looks at the backlog (well below it)
# The writer drains a backlog of 16 000 records in well under a second; this bounds a stalled
# disk.
_WAIT_S: Final = 60.0
_FLUSH_S: Final = 0.05

# The message types each source reads, by type name (any package: UT Automata's
# VescStateStamped is ut_automata's, the VESC driver's is vesc_msgs').
_TYPES: Final[dict[str, tuple[str, ...]]] = {
    "imu": ("Imu",),
    "odom": ("Odometry",),
    "vesc": ("VescStateStamped",),
    "ackermann": ("AckermannCurvatureDriveMsg",),
    "joystick": ("Joy",),
    "pose": ("Localization2DMsg",),
    "scan": ("LaserScan",),
}
_WHAT: Final[dict[str, str]] = {
    "imu": "the IMU",
    "odom": "odometry",
    "vesc": "odometry",
    "ackermann": "the commands",
    "joystick": "the commands",
    "pose": "the poses",
    "scan": "the scans",
}


@dataclass(frozen=True, slots=True)
class BagSummary:
    """What one bag became."""

    bag: Path
    files: tuple[Path, ...]  # under the output directory
    counts: dict[str, int]  # recording topic -> messages written
    sources: dict[str, str]  # recording topic -> the bag topic it came from
    seconds: float  # from the first to the last message written
    imu_rate_hz: float
    messages: int  # bag messages read


@dataclass(frozen=True, slots=True)
class _Source:
    role: str
    bag_topic: str
    msgtype: str
    record_topic: str
    convert: Callable[[Any, int], Message]


def _name(msgtype: str) -> str:
    return str(msgtype).rsplit("/", 1)[-1]


@functools.cache  # read only once made: AnyReader copies the definitions it needs
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.LATEST)
    for name, text in AMRL_MSGS.items():
        store.register(get_types_from_msg(text, name))
    return store


def _sources(bag: str, types: dict[str, str], tm: TopicMap, cfg: Config) -> list[_Source]:
    """What each recording topic is read from in this bag (``types``: topic -> msgtype)."""
    ackermann = Ackermann(cfg.car)

    def has(role: str) -> bool:
        return getattr(tm, role) in types

    def need(role: str, why: str) -> str:
        topic = str(getattr(tm, role))
        if topic not in types:
            present = ", ".join(sorted(types)) or "none"
            raise BagRuleError(
                bag, topic, "missing_topic", f"not in the bag: {why} (the bag has: {present})"
            )
        return topic

    def source(role: str, record_topic: str, convert: Callable[[Any, int], Message]) -> _Source:
        topic = getattr(tm, role)
        msgtype = types[topic]
        if _name(msgtype) not in _TYPES[role]:
            want = " or ".join(_TYPES[role])
            raise BagRuleError(
                bag, topic, "wrong_type", f"is {msgtype}; {_WHAT[role]} are read from {want}"
            )
        return _Source(role, topic, msgtype, record_topic, convert)

    out = []
    need("imu", "the IMU (--imu-topic)")
    out.append(source("imu", schema.TOPIC_IMU, lambda m, t: conv.imu_sample(m, t, tm.imu_frame)))
    odom_role = tm.odom_from if tm.odom_from != "auto" else ("odom" if has("odom") else "vesc")
    if tm.odom_from == "auto" and not (has("odom") or has("vesc")):
        need("odom", f"odometry (--odom-topic, or {tm.vesc} with --odom-from vesc)")
    need(odom_role, "odometry (--odom-topic / --vesc-topic)")
    if odom_role == "odom":
        out.append(source("odom", schema.TOPIC_ODOM, lambda m, t: conv.odometry(m, t, ackermann)))
    else:
        out.append(
            source("vesc", schema.TOPIC_ODOM, lambda m, t: conv.vesc_odometry(m, t, ackermann))
        )
    cmd_role = tm.command_from
    if cmd_role == "auto":
        cmd_role = "ackermann" if has("ackermann") else "joystick"
        if not (has("ackermann") or has("joystick")):
            need(
                "ackermann",
                f"the commands (--command-topic, or {tm.joystick} with --command-from joystick)",
            )
    need(cmd_role, "the commands (--command-topic / --joystick-topic)")
    mapping = tm.joystick_mapping
    if cmd_role == "ackermann":
        out.append(
            source("ackermann", schema.TOPIC_COMMAND_FINAL, lambda m, t: conv.ackermann_command(m))
        )
    else:
        out.append(
            source(
                "joystick",
                schema.TOPIC_COMMAND_FINAL,
                lambda m, t: conv.joystick_command(m, mapping, ackermann),
            )
        )
    if has("joystick"):
        out.append(
            source(
                "joystick", schema.TOPIC_JOYSTICK, lambda m, t: conv.joystick_state(m, t, mapping)
            )
        )
    seq = iter(range(1 << 62))
    if has("pose"):
        out.append(source("pose", schema.TOPIC_POSE, lambda m, t: conv.pose(m, t, next(seq))))
    if has("scan"):
        out.append(source("scan", schema.TOPIC_SCAN, conv.scan))
    return out


class _ImuCheck:
    """The IMU's rate and gravity's direction, over the whole bag."""

    def __init__(self) -> None:
        self.t: list[int] = []
        self.accel_z_sum = 0.0

    def add(self, t_ns: int, accel_z: float) -> None:
        self.t.append(t_ns)
        if np.isfinite(accel_z):
            self.accel_z_sum += accel_z

    @property
    def rate_hz(self) -> float:
        if len(self.t) < 2:
            return 0.0
        step = float(np.median(np.diff(np.asarray(self.t, dtype=np.float64))))
        return 1e9 / step if step > 0 else float("inf")

    def check(self, bag: str, topic: str, frame: str) -> None:
        rate = self.rate_hz
        if rate < IMU_WINDOW_RATE_HZ * IMU_RATE_TOLERANCE:
            raise BagRuleError(
                bag,
                topic,
                "imu_rate",
                f"runs at {rate:.1f} Hz (median stamp interval); the model's IMU window is "
                f"sampled at {IMU_WINDOW_RATE_HZ:g} Hz (VectorNav driver: imu_output_rate)",
            )
        mean_z = self.accel_z_sum / len(self.t)
        if mean_z > -GRAVITY / 2:
            raise BagRuleError(
                bag,
                topic,
                "imu_frame",
                f"mean z acceleration is {mean_z:+.2f} m/s^2 after converting from "
                f"--imu-frame {frame}; the recordings' z points down (about -9.81 at rest): "
                "is the IMU in another frame (flu: REP 103, vectornav_enu: tf_ned_to_enu)?",
            )


@contextlib.contextmanager
def _reader(bag: Path) -> Iterator[Any]:
    from rosbags.highlevel import AnyReader, AnyReaderError

    try:
        with AnyReader([bag], default_typestore=_typestore()) as reader:
            yield reader
    except (AnyReaderError, FileNotFoundError) as e:
        raise BagReadError(str(bag), f"rosbags cannot read it: {e}") from e


def _import_bag(bag: Path, directory: Path, tm: TopicMap, cfg: Config) -> BagSummary:
    from rosbags.highlevel import AnyReaderError

    name = str(bag)
    with _reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        sources = _sources(name, types, tm, cfg)
        by_topic: dict[str, list[_Source]] = {}
        for s in sources:
            by_topic.setdefault(s.bag_topic, []).append(s)
        wanted = [c for c in reader.connections if c.topic in by_topic]
        writer = RecordingWriter(
            directory,
            config=config_mod.to_dict(cfg) | {"mode": "import"},
            prefix=bag.stem or bag.name,
            queue_size=_QUEUE,
            flush_interval=_FLUSH_S,
            unix_minus_monotonic_ns=0,  # ROS time is UNIX time
        )
        counts: Counter[str] = Counter()
        last: dict[str, int] = {}
        imu = _ImuCheck()
        first_ns: int | None = None
        newest = 0
        messages = 0
        try:
            for connection, log_ns, raw in reader.messages(connections=wanted):
                topic = connection.topic
                try:
                    msg = reader.deserialize(raw, connection.msgtype)
                except AnyReaderError as e:
                    raise BagReadError(name, f"a message does not decode: {e}", topic) from e
                messages += 1
                t_ns = conv.header_ns(msg, log_ns) if hasattr(msg, "header") else log_ns
                if t_ns < last.get(topic, t_ns):
                    raise BagRuleError(
                        name,
                        topic,
                        "time_backwards",
                        f"a stamp goes back {(last[topic] - t_ns) / 1e6:.3f} ms "
                        f"(from {last[topic]} to {t_ns} ns)",
                    )
                last[topic] = t_ns
                for s in by_topic[topic]:
                    try:
                        message = s.convert(msg, t_ns)
                    except (AttributeError, TypeError, IndexError) as e:
                        raise BagRuleError(
                            name, topic, "wrong_type", f"{s.msgtype} lacks a field: {e}"
                        ) from e
                    if isinstance(message, ImuSample):
                        imu.add(t_ns, message.accel[2])
                    writer.put(s.record_topic, t_ns, message)
                    counts[s.record_topic] += 1
                first_ns = t_ns if first_ns is None else min(first_ns, t_ns)
                newest = max(newest, t_ns)
                if messages % _BACKLOG_CHECK == 0:
                    stats = writer.stats
                    if stats.enqueued - stats.written - stats.invalid > _BACKLOG:
                        writer.wait_flushed(newest - 1, _WAIT_S)
            imu.check(name, tm.imu, tm.imu_frame)
        finally:
            writer.close()
        stats = writer.stats
        if stats.error is not None or stats.dropped or stats.invalid:
            raise BagReadError(
                name,
                f"the recording was not written whole: {stats.dropped} dropped, "
                f"{stats.invalid} invalid, {stats.error or 'no error'}",
            )
    return BagSummary(
        bag=bag,
        files=tuple(writer.files),
        counts=dict(counts),
        sources={s.record_topic: s.bag_topic for s in sources},
        seconds=(newest - (first_ns or newest)) / 1e9,
        imu_rate_hz=imu.rate_hz,
        messages=messages,
    )


def import_bags(
    bags: Sequence[Path], out: Path, topic_map: TopicMap | None = None, cfg: Config | None = None
) -> list[BagSummary]:
    """Each of ``bags`` as a recording under ``out`` (created; an empty one is taken),
    all or nothing. ``cfg``: the car's config, for its ERPM gain and wheelbase (the shipped
    ut_automata.yaml by default)."""
    tm = topic_map or TopicMap()
    car = cfg or config_mod.load(config_mod.shipped("ut_automata"))
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise OutputExistsError(str(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.importing-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        summaries = [_import_bag(bag, staging, tm, car) for bag in bags]
        if out.exists():
            out.rmdir()
        staging.rename(out)
    except BaseException:
        # Whatever stopped it (a broken rule, a full disk, Ctrl-C): nothing is left half-written.
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return [
        BagSummary(
            s.bag,
            tuple(out / f.name for f in s.files),
            s.counts,
            s.sources,
            s.seconds,
            s.imu_rate_hz,
            s.messages,
        )
        for s in summaries
    ]
