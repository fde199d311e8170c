"""The control step offline on a recording: the runtime's own Controller, fed what the car got.

``replay(files, ...)`` reads one session's recording in the order the runtime wrote it (the
order things happened in the process: the recorder is a listener of every device topic and
the control step records itself right after it ran) and, as the runtime does:

- pushes every ``/imu`` sample into the controller's IMU window and keeps the newest sample of
  each input (``/imu``, ``/pose``, ``/scan``, ``/odom``, ``/joystick``);
- at every recorded control step (a ``/command/final`` record at host time t) calls
  ``Controller.step(inputs, t)`` on the newest inputs, with ``shutdown`` set from the first
  step whose recorded supervisor state names ``shutdown`` (SIGTERM is no recorded input, but it
  latches: that step is the first one it reached);
- with the given model in place of the recorded one (or the recorded config's own).

Log-time order would not do: the IMU driver back-dates packets read together, so a packet
that arrived just after a step can carry a stamp from just before it.

It is open loop: the car moved as the recorded commands made it; the replayed controller's
own state (the supervisor's ramp, the baseline's plan) follows its own outputs. Replaying the
recorded model reproduces the recorded final commands exactly, unless the recording misses
something the step saw: records the recorder dropped (its queue full: the writer counts them,
the file cannot), the files before a later one replayed alone, or an input of the step that is
not recorded (every one today is: the samples of the five device topics and the shutdown).

What is usable (anything else is a ``ReplayError`` naming the file and the cause): one
session's files (a later file alone replays with a controller that starts fresh there: a note
says so); control steps (``/command/final``); the IMU; poses (the step plans from them: a
collect-mode recording made without localization has none); odometry; and scans unless the
config does not watch the LiDAR (``lidar.required: false``; the bench's fast-mode collections
record none). A file cut short is read up to its last complete chunk (a note says where).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from automata import config as config_mod
from automata.config import Config, ConfigError
from automata.control.controller import Controller
from automata.control.ikd import IkdError, model_kind
from automata.control.sampled_signal import SampledSignal
from automata.control.step import StepInputs, StepResult
from automata.latency import MAX_IMU_GAP_S, MAX_ODOM_GAP_S, MotionLog
from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan
from automata.planning.route import Route, RouteError
from automata.record import schema
from automata.record.errors import RecordError
from automata.record.reader import RecordingInfo, RecordingReader, read_info

# Top-level keys the runtime adds to the config it records (not config keys).
RECORDING_KEYS: Final = ("mode", "bench")
# The dataset's min_speed: below it curvature = yaw rate / speed is ill-defined.
MIN_SPEED_FOR_CURVATURE: Final = 0.25

F64 = npt.NDArray[np.float64]
Arr = npt.NDArray[Any]


class ReplayError(ValueError):
    """A recording, model or config that cannot be replayed; the message names the cause."""


@dataclass(frozen=True, slots=True)
class RecordedStep:
    """What the recording says one control step did."""

    t_ns: int
    final: Command  # what was sent to the VESC
    baseline: Command | None  # u_B, when the step had a pose
    source: str | None  # where the policy's command came from ("model", "baseline")
    state: str | None  # the supervisor's state
    reasons: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class ReplayedStep:
    recorded: RecordedStep
    result: StepResult  # the offline step's
    measured_speed: float = math.nan  # what the car did over the step's shifted interval
    measured_curvature: float = math.nan


@dataclass(frozen=True)
class RecordingFacts:
    files: tuple[Path, ...]
    session: str
    mode: str | None  # "run" or "collect", as the recording's config says
    counts: dict[str, int]  # records read per topic
    notes: tuple[str, ...]  # what a reader of the result should know (truncation, start)


@dataclass(frozen=True)
class Replay:
    steps: tuple[ReplayedStep, ...]
    recording: RecordingFacts
    config: Config
    model: Path | None
    model_metadata: dict[str, str]  # the replayed model's ONNX metadata ({} without a model)
    mode: str  # the controller mode replayed: baseline, ablation or learned
    route: Route
    latency_s: float  # the shift of "what the car did" (NaN: not measured)
    motion: MotionLog  # commands sent and measurements, for the recording's own latency


@dataclass
class _Inputs:
    imu: ImuSample | None = None
    pose: Pose | None = None
    scan: Scan | None = None
    odometry: Odometry | None = None
    joystick: JoystickState | None = None
    shutdown: bool = False


@dataclass
class _Pending:
    t_ns: int
    final: Command
    baseline: Command | None
    supervisor: Mapping[str, Any] | None = None


@dataclass
class _Trace:
    """The signals kept while replaying, for the measured motion and the latency."""

    odom_t: list[int] = field(default_factory=list)
    odom_v: list[float] = field(default_factory=list)
    imu_t: list[int] = field(default_factory=list)
    gyro_z: list[float] = field(default_factory=list)


def session_files(paths: Sequence[str | Path]) -> tuple[list[RecordingInfo], list[str]]:
    """The files' metadata in rotation order, and notes; one session only (ReplayError)."""
    infos = []
    for p in paths:
        try:
            infos.append(read_info(p))
        except RecordError as e:
            raise ReplayError(f"{p}: not a readable recording: {e}") from e
    if not infos:
        raise ReplayError("no recording given")
    by_session = {i.session for i in infos}
    if len(by_session) > 1:
        raise ReplayError(
            f"{', '.join(str(i.path) for i in infos)}: files of {len(by_session)} recording "
            "sessions; replay one session's files (one run of the process) at a time"
        )
    infos.sort(key=lambda i: i.file_index)
    notes = []
    indices = [i.file_index for i in infos]
    if indices[0] != 0:
        notes.append(
            f"the replay starts at file {indices[0]} of its session: the controller starts "
            "fresh there, so its first steps may differ from what was sent"
        )
    missing = sorted(set(range(indices[0], indices[-1] + 1)) - set(indices))
    if missing:
        notes.append(
            f"files {', '.join(map(str, missing))} of the session are missing: the controller "
            "runs on across the gap, so steps after it may differ from what was sent"
        )
    return infos, notes


def replay_config(
    info: RecordingInfo,
    config_path: Path | None,
    overrides: Mapping[str, object],
) -> Config:
    """The config to replay with: ``config_path`` if given, else the recording's own; then the
    overrides (the model and mode among them). ReplayError names the key on a problem."""
    if config_path is not None:
        try:
            return config_mod.load(config_mod.locate(config_path), overrides)
        except ConfigError as e:
            raise ReplayError(f"--config: {e}") from e
    raw = {k: v for k, v in info.config.items() if k not in RECORDING_KEYS}
    if not raw:
        raise ReplayError(
            f"{info.path}: the recording holds no config (not recorded by `automata run` or "
            "`collect`?): give --config"
        )
    try:
        return config_mod.from_dict(raw, Path.cwd(), overrides)
    except ConfigError as e:
        raise ReplayError(
            f"{info.path}: the recorded config does not load here ({e}); give --config, or "
            "--set the keys named"
        ) from e


def model_overrides(model: Path | None) -> dict[str, object]:
    """The overrides that put ``model`` in the controller, in the mode its metadata states."""
    if model is None:
        return {}
    try:
        kind = model_kind(model)
    except IkdError as e:
        raise ReplayError(str(e)) from e
    return {"controller.model": str(model.resolve()), "controller.mode": kind}


def _reasons(sup: Mapping[str, Any] | None) -> tuple[str, ...]:
    if sup is None:
        return ()
    got = sup.get("reasons")
    return tuple(str(r) for r in got) if isinstance(got, list) else ()


def replay(
    paths: Sequence[str | Path],
    *,
    model: Path | None = None,
    config_path: Path | None = None,
    overrides: Mapping[str, object] | None = None,
    latency_s: float | None = None,
) -> Replay:
    """Replay the control step on the recording ``paths`` (one session); see the module doc.

    ``latency_s``: the shift for what the car did (None: measured motion left out).
    """
    infos, notes = session_files(paths)
    settings = dict(overrides or {}) | model_overrides(model)
    cfg = replay_config(infos[0], config_path, settings)
    try:
        controller = Controller.from_config(cfg)
    except (ConfigError, IkdError, RouteError) as e:
        raise ReplayError(str(e)) from e
    files = [i.path for i in infos]
    reader = RecordingReader(files, order="written")
    inputs = _Inputs()
    trace = _Trace()
    counts = dict.fromkeys(schema.TOPICS, 0)
    steps: list[tuple[RecordedStep, StepResult]] = []
    pending: _Pending | None = None
    baseline: tuple[int, Command] | None = None

    def run(p: _Pending) -> None:
        reasons = _reasons(p.supervisor)
        inputs.shutdown = inputs.shutdown or "shutdown" in reasons
        result = controller.step(
            StepInputs(
                imu=inputs.imu,
                pose=inputs.pose,
                scan=inputs.scan,
                odometry=inputs.odometry,
                joystick=inputs.joystick,
                shutdown=inputs.shutdown,
            ),
            p.t_ns,
        )
        sup = p.supervisor or {}
        source = sup.get("source")
        state = sup.get("state")
        recorded = RecordedStep(
            p.t_ns,
            p.final,
            p.baseline,
            None if source is None else str(source),
            None if state is None else str(state),
            reasons,
        )
        steps.append((recorded, result))

    try:
        for rec in reader:
            topic, m, t = rec.topic, rec.message, rec.log_time_ns
            counts[topic] += 1
            if pending is not None:
                if topic == schema.TOPIC_SUPERVISOR and t == pending.t_ns:
                    pending.supervisor = m if isinstance(m, dict) else None
                    run(pending)
                    pending = None
                    continue
                run(pending)  # no supervisor record followed: step on what was seen
                pending = None
            if isinstance(m, ImuSample):
                controller.imu(m)
                inputs.imu = m
                trace.imu_t.append(t)
                trace.gyro_z.append(m.gyro[2])
            elif isinstance(m, Odometry):
                inputs.odometry = m
                trace.odom_t.append(t)
                trace.odom_v.append(m.speed)
            elif isinstance(m, Pose):
                inputs.pose = m
            elif isinstance(m, Scan):
                inputs.scan = m
            elif isinstance(m, JoystickState):
                inputs.joystick = m
            elif isinstance(m, Command):
                if topic == schema.TOPIC_COMMAND_BASELINE:
                    baseline = (t, m)
                else:
                    u_b = baseline[1] if baseline is not None and baseline[0] == t else None
                    pending = _Pending(t, m, u_b)
        if pending is not None:
            run(pending)
    except RecordError as e:
        raise ReplayError(f"{', '.join(map(str, files))}: {e}") from e
    for path, report in reader.reports.items():
        if report.stop is not None:
            notes.append(f"{path}: {report.stop}; read up to there")
        if report.undecodable:
            notes.append(f"{path}: {report.undecodable} records did not decode and were skipped")
    _check_usable(files, counts, cfg)
    mode = str(infos[0].config.get("mode")) if "mode" in infos[0].config else None
    if mode == "collect":
        notes.append(
            "recorded in collect mode: the commands sent came from the operator or the random "
            "driver, not from a controller; the replay compares against them"
        )
    motion = MotionLog.of(
        [r.t_ns for r, _ in steps],
        [(r.final.speed, r.final.curvature) for r, _ in steps],
        trace.odom_t,
        trace.odom_v,
        trace.imu_t,
        trace.gyro_z,
    )
    replayed = _with_measured_motion(steps, motion, latency_s, cfg.controller.rate_hz)
    onnx = controller.policy.model
    return Replay(
        steps=replayed,
        recording=RecordingFacts(
            files=tuple(files),
            session=infos[0].session,
            mode=mode,
            counts=counts,
            notes=tuple(notes),
        ),
        config=cfg,
        model=cfg.controller.model,
        model_metadata={} if onnx is None else dict(onnx.metadata),
        mode=cfg.controller.mode,
        route=controller.route,
        latency_s=math.nan if latency_s is None else latency_s,
        motion=motion,
    )


def _check_usable(files: Sequence[Path], counts: Mapping[str, int], cfg: Config) -> None:
    where = ", ".join(map(str, files))
    rules = [
        (
            schema.TOPIC_COMMAND_FINAL,
            True,
            "no control steps recorded: nothing to replay",
        ),
        (
            schema.TOPIC_IMU,
            True,
            "no IMU samples: the supervisor stops every step without them and a learned model "
            "has no window",
        ),
        (
            schema.TOPIC_POSE,
            True,
            "no poses: the control step plans from the pose (a collect-mode recording made "
            "without localization cannot be replayed as `automata run`)",
        ),
        (
            schema.TOPIC_ODOM,
            True,
            "no odometry: the supervisor stops every step without VESC telemetry, and what the "
            "car did is measured by it",
        ),
        (
            schema.TOPIC_SCAN,
            cfg.lidar.required,
            "no scans while lidar.required is true: every step would stop for lidar_stale (the "
            "bench's fast-mode collections record none); --set lidar.required=false replays "
            "without the LiDAR (no obstacles in the plan), with --set collect.drive=joystick "
            "for a recording of an automatic drive, whose checks need the LiDAR (replay does "
            "not collect)",
        ),
    ]
    for topic, needed, why in rules:
        if needed and counts.get(topic, 0) == 0:
            raise ReplayError(f"{where}: {why} (no {topic} records)")


def _with_measured_motion(
    steps: Sequence[tuple[RecordedStep, StepResult]],
    motion: MotionLog,
    latency_s: float | None,
    rate_hz: float,
) -> tuple[ReplayedStep, ...]:
    """Each step with what the car did over its interval shifted by ``latency_s``: the mean
    wheel speed and the mean yaw rate over it divided by that speed, as the dataset measures."""
    n = len(steps)
    if latency_s is None or n == 0:
        return tuple(ReplayedStep(r, res) for r, res in steps)
    t0 = int(motion.cmd_t_ns[0])
    sec = 1e-9
    tk = (motion.cmd_t_ns - t0) * sec
    period = 1.0 / rate_hz
    t_next = np.append(tk[1:], tk[-1] + period)
    a, b = tk + latency_s, t_next + latency_s
    speed = _interval_means(motion.odom_t_ns, motion.odom_speed, t0, MAX_ODOM_GAP_S, a, b)
    yaw = _interval_means(motion.imu_t_ns, motion.yaw_rate, t0, MAX_IMU_GAP_S, a, b)
    with np.errstate(invalid="ignore", divide="ignore"):
        curvature = np.where(np.abs(speed) >= MIN_SPEED_FOR_CURVATURE, yaw / speed, np.nan)
    return tuple(
        ReplayedStep(r, res, float(speed[i]), float(curvature[i]))
        for i, (r, res) in enumerate(steps)
    )


def _interval_means(
    t_ns: npt.NDArray[np.int64], x: F64, t0: int, max_gap: float, a: Arr, b: Arr
) -> F64:
    """Means over [a, b] (s from t0); NaN where the samples do not cover it."""
    if t_ns.shape[0] < 2:
        return np.full(a.shape, np.nan)
    order = np.argsort(t_ns, kind="stable")
    t = t_ns[order]
    i = np.arange(t.shape[0], dtype=np.int64)
    t = np.maximum.accumulate(t - i) + i  # equal stamps 1 ns apart, as the dataset does
    sig = SampledSignal.of((t - t0) * 1e-9, x[order], max_gap)
    ok = (b > a) & sig.covered(a, b) & sig.finite(a, b)
    means: F64 = np.where(ok, sig.mean(a, np.where(ok, b, a + 1.0)), np.nan)
    return means


def replace_latency(result: Replay, latency_s: float) -> Replay:
    """The same replay with what the car did measured at another shift."""
    pairs = [(s.recorded, s.result) for s in result.steps]
    steps = _with_measured_motion(pairs, result.motion, latency_s, result.config.controller.rate_hz)
    return dataclasses.replace(result, steps=steps, latency_s=latency_s)
