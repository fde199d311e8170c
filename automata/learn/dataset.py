"""Training samples <(v_r, c_r), y, (v_c, c_c)> from recordings of joystick driving.

For every command k sent at time t_k (``/command/final``) and held until the next one t_{k+1}:

- (v_c, c_c) is that command: the label;
- the motion it produced is measured over the command's interval shifted by the system
  latency L, [t_k + L, t_{k+1} + L]: v_r is the time average of the wheel-odometry speed
  (``/odom``; with ``ground_truth: fused``, of the ground speed smoothed from the wheels, the
  poses ``/pose`` and the IMU, ``ground_truth.py``, at the same odometry instants) and
  omega_r the time average of the yaw rate left-positive, which is -gyro_z
  because the VN-100 body frame has z down. Both signals are linearly interpolated between
  samples and integrated exactly. c_r = omega_r / v_r, the ratio of the averages: heading
  change over distance travelled, the curvature of the path actually driven in the interval;
- y is the 100 IMU samples (raw body frame, channels as in ``model_contract.IMU_CHANNELS``)
  ending at t_k: what the policy sees when it decides.

Samples failing a rule are dropped, each counted under the first rule it fails (``RULES``, in
order). The split into training and validation is by contiguous time blocks; training samples
close to a validation block are dropped too, so no validation sample shares IMU data with a
training one. Nothing here imports torch.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

from automata.config import SupervisorConfig
from automata.control.imu_window import DEFAULT_MAX_GAP_PERIODS
from automata.control.sampled_signal import SampledSignal
from automata.latency import LatencyEstimate, MotionLog
from automata.learn.errors import DataError
from automata.learn.ground_truth import FusedSpeed, GroundTruthError, fuse_speed
from automata.messages import Command, ImuSample, Odometry, Pose
from automata.model_contract import IMU_CHANNELS, IMU_WINDOW, IMU_WINDOW_RATE_HZ
from automata.model_coverage import SampleCoverage
from automata.record.errors import RecordError
from automata.record.reader import RecordingInfo, RecordingReader, sessions
from automata.record.schema import TOPIC_COMMAND_FINAL, TOPIC_IMU, TOPIC_ODOM, TOPIC_POSE

DATASET_VERSION: Final = "1"

GroundTruth = Literal["odometry", "fused"]
GROUND_TRUTHS: Final[tuple[GroundTruth, ...]] = ("odometry", "fused")

F32 = npt.NDArray[np.float32]
I64 = npt.NDArray[np.int64]
Bool = npt.NDArray[np.bool_]
Arr = npt.NDArray[Any]  # internal arithmetic, where numpy's stubs cannot follow the dtypes

# The drop rules, in the order they are applied; a sample counts under the first it fails.
RULES: Final[dict[str, str]] = {
    "command_gap": "no next command within max_command_gap_s: the interval of the last "
    "command of a recording, or of one before a pause, is unknown",
    "imu_gap": "the IMU does not cover the command's latency-shifted interval without a gap "
    "longer than max_imu_gap_s (on the sensor clock when every sample has it)",
    "odom_gap": "odometry does not cover the command's latency-shifted interval without a gap "
    "longer than max_odom_gap_s",
    "imu_window": "fewer than imu_window IMU samples without a gap > max_imu_gap_s end at the "
    "command time, or the newest is older than max_imu_age_s: a window the policy would refuse",
    "non_finite": "a NaN or infinity in the command, the IMU window or the interval's IMU or "
    "odometry samples",
    "low_speed": "|v_r| < min_speed: curvature omega/v is ill-defined near standstill",
    "reverse": "v_c < 0 or v_r < 0: the model is for forward driving, as the planner is",
    "speed_outlier": "|v_r| or |v_c| > max_speed: wheel spin in the air or an odometry glitch",
    "curvature_outlier": "|c_r| or |c_c| > max_curvature: beyond what the car can turn",
    "split_guard": "a training sample within guard_s of a validation block: it would share "
    "IMU data with validation samples",
}


@dataclass(frozen=True, slots=True)
class DatasetConfig:
    """How samples are built and which are dropped (seconds, m/s, 1/m)."""

    latency_s: float = 0.08
    min_speed: float = 0.25
    max_speed: float = 6.0
    max_curvature: float = 4.0
    # Commands come at 40 Hz (25 ms); a longer gap is a pause in the recording.
    max_command_gap_s: float = 0.2
    # The same limits as the IKD policy's window readiness and the supervisor's IMU age: the
    # model trains only on windows the car would feed it.
    max_imu_gap_s: float = DEFAULT_MAX_GAP_PERIODS / IMU_WINDOW_RATE_HZ
    max_imu_age_s: float = SupervisorConfig().imu_max_age
    # The VESC is polled at 50 Hz (20 ms): 100 ms is four lost replies in a row.
    max_odom_gap_s: float = 0.1
    imu_window: int = IMU_WINDOW
    block_s: float = 10.0
    val_fraction: float = 0.2
    # IMU window (0.5 s) + latency + one command interval, rounded up.
    guard_s: float = 1.0
    # Where v_r comes from: the wheels' speed, or the wheels fused with the poses and the IMU
    # (ground_truth.py). Only "fused" enters the content hash: odometry's hash is the old one.
    ground_truth: GroundTruth = "odometry"

    def __post_init__(self) -> None:
        if self.ground_truth not in GROUND_TRUTHS:
            raise ValueError(
                f"ground_truth: must be one of {', '.join(GROUND_TRUTHS)}, "
                f"got {self.ground_truth!r}"
            )
        for f in dataclasses.fields(self):
            if f.name == "ground_truth":
                continue
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{f.name}: must be a finite number >= 0, got {value!r}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction: must be in (0, 1), got {self.val_fraction}")
        if self.imu_window < 1 or self.block_s <= 0:
            raise ValueError("imu_window and block_s: must be positive")


@dataclass(frozen=True, slots=True)
class SourceFile:
    """One input recording and its content hash."""

    path: str
    sha256: str
    size: int
    session: str
    file_index: int


@dataclass(frozen=True, eq=False)
class Dataset:
    """Samples as arrays (row i is one sample) with their provenance."""

    desired: F32  # [N, 2] (v_r m/s, c_r 1/m): the motion achieved, the model's input
    imu: F32  # [N, imu_window, 6] raw body frame, oldest first
    command: F32  # [N, 2] (v_c m/s, c_c 1/m): the command sent, the label
    t_ns: I64  # [N] command time, host monotonic ns of its session
    session: npt.NDArray[np.int32]  # [N] index of its session, in ``sessions()`` order
    val: Bool  # [N] True: validation sample
    drops: dict[str, int]  # rule -> samples dropped by it
    candidates: int  # commands considered
    sources: tuple[SourceFile, ...]
    config: DatasetConfig
    content_hash: str = field(default="")
    # The latency the motion was shifted by and where it came from (``latency_record``).
    latency: dict[str, Any] = field(default_factory=dict)
    # How v_r was made: the method and, when fused, how the smoother used the sensors.
    ground_truth: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.desired.shape[0])

    @property
    def train_index(self) -> I64:
        return np.flatnonzero(~self.val).astype(np.int64)

    @property
    def val_index(self) -> I64:
        return np.flatnonzero(self.val).astype(np.int64)

    def summary(self) -> dict[str, Any]:
        """Plain data for the model card."""
        return {
            "dataset_version": DATASET_VERSION,
            "content_hash": self.content_hash,
            "samples": len(self),
            "train_samples": int((~self.val).sum()),
            "val_samples": int(self.val.sum()),
            "candidates": self.candidates,
            "dropped": dict(self.drops),
            "rules": dict(RULES),
            "config": dataclasses.asdict(self.config),
            "latency": dict(self.latency) or latency_record(self.config.latency_s),
            "ground_truth": dict(self.ground_truth) or {"method": self.config.ground_truth},
            "imu_channels": list(IMU_CHANNELS),
            "imu_rate_hz": IMU_WINDOW_RATE_HZ,
            "sources": [dataclasses.asdict(s) for s in self.sources],
            "coverage": self.coverage().to_json(),
        }

    def coverage(self) -> SampleCoverage:
        """Where the training split's inputs (v_r, c_r) lie: what the model learned from."""
        tr = self.train_index
        return SampleCoverage.of(self.desired[tr, 0], self.desired[tr, 1])


def latency_record(latency_s: float, estimate: LatencyEstimate | None = None) -> dict[str, Any]:
    """How the latency shift was chosen, for the card: estimated from the data, or fixed."""
    if estimate is None:
        return {"value_s": latency_s, "method": "fixed"}
    return estimate.as_dict() | {"value_s": latency_s, "estimate_s": estimate.latency_s}


def content_hash(
    desired: F32,
    imu: F32,
    command: F32,
    t_ns: I64,
    val: Bool,
    config: DatasetConfig,
) -> str:
    """sha256 over the sample arrays, the split and the rules' parameters."""
    h = hashlib.sha256()
    h.update(f"automata.dataset/{DATASET_VERSION}".encode())
    params = dataclasses.asdict(config)
    if config.ground_truth == "odometry":
        del params["ground_truth"]  # the datasets made before the choice existed
    h.update(json.dumps(params, sort_keys=True).encode())
    for a in (desired, imu, command, t_ns, val):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return "sha256:" + h.hexdigest()


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class SessionSignals:
    """One session's recorded signals, as read (log-time order)."""

    files: tuple[RecordingInfo, ...]
    imu_t: I64
    imu_sensor_t: I64  # the sensor's clock, -1 where a sample has none
    imu: Arr  # [n, 6]
    odom_t: I64
    odom_v: Arr
    cmd_t: I64
    cmd: Arr  # [m, 2]
    # The localization poses (x, y, theta), read only for the fused ground truth.
    pose_t: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pose: Arr = field(default_factory=lambda: np.zeros((0, 3)))

    def motion_log(self) -> MotionLog:
        """What the latency estimator reads: commands, odometry and the gyro's z."""
        gyro_z = self.imu[:, 5]
        return MotionLog.of(self.cmd_t, self.cmd, self.odom_t, self.odom_v, self.imu_t, gyro_z)


def _load_session(files: Sequence[RecordingInfo], poses: bool = False) -> SessionSignals:
    imu_t: list[int] = []
    imu_sensor_t: list[int] = []
    imu: list[tuple[float, ...]] = []
    odom_t: list[int] = []
    odom_v: list[float] = []
    cmd_t: list[int] = []
    cmd: list[tuple[float, float]] = []
    pose_t: list[int] = []
    pose: list[tuple[float, float, float]] = []
    topics = {TOPIC_IMU, TOPIC_ODOM, TOPIC_COMMAND_FINAL} | ({TOPIC_POSE} if poses else set())
    reader = RecordingReader([f.path for f in files], topics)
    for rec in reader:
        m = rec.message
        if isinstance(m, ImuSample):
            imu_t.append(rec.log_time_ns)
            imu_sensor_t.append(-1 if m.t_sensor_ns is None else m.t_sensor_ns)
            imu.append((*m.accel, *m.gyro))
        elif isinstance(m, Odometry):
            odom_t.append(rec.log_time_ns)
            odom_v.append(m.speed)
        elif isinstance(m, Command):
            cmd_t.append(rec.log_time_ns)
            cmd.append((m.speed, m.curvature))
        elif isinstance(m, Pose):
            pose_t.append(rec.log_time_ns)
            pose.append((m.x, m.y, m.theta))
    where = ", ".join(str(f.path) for f in files)
    for topic, values in ((TOPIC_COMMAND_FINAL, cmd), (TOPIC_IMU, imu), (TOPIC_ODOM, odom_v)):
        if not values:
            raise DataError(
                where,
                f"needs {topic}",
                f"no {topic} records: a training recording must hold the commands sent, the IMU "
                "and the odometry (record with `automata collect`)",
            )
    return SessionSignals(
        files=tuple(files),
        imu_t=np.asarray(imu_t, dtype=np.int64),
        imu_sensor_t=np.asarray(imu_sensor_t, dtype=np.int64),
        imu=np.asarray(imu, dtype=np.float64).reshape(-1, 6),
        odom_t=np.asarray(odom_t, dtype=np.int64),
        odom_v=np.asarray(odom_v, dtype=np.float64),
        cmd_t=np.asarray(cmd_t, dtype=np.int64),
        cmd=np.asarray(cmd, dtype=np.float64).reshape(-1, 2),
        pose_t=np.asarray(pose_t, dtype=np.int64),
        pose=np.asarray(pose, dtype=np.float64).reshape(-1, 3),
    )


@dataclass
class _SessionSamples:
    desired: F32
    imu: F32
    command: F32
    t_ns: I64
    drops: dict[str, int]
    candidates: int
    fused: FusedSpeed | None = None


def _strictly_increasing(t: I64) -> I64:
    """Equal stamps (packets read in one go) spread 1 ns apart: interpolation needs order,
    and every sample stays in the window. The reader yields records in log-time order."""
    i = np.arange(t.shape[0], dtype=np.int64)
    out: I64 = np.maximum.accumulate(t - i) + i
    return out


def _samples_from_arrays(s: SessionSignals, cfg: DatasetConfig) -> _SessionSamples:
    """Apply the sample construction and the drop rules to one session's signals."""
    imu_t, raw_imu, sensor_t = _strictly_increasing(s.imu_t), s.imu, s.imu_sensor_t
    odom_t, odom_v = _strictly_increasing(s.odom_t), s.odom_v
    t0 = min(int(imu_t[0]), int(odom_t[0]), int(s.cmd_t.min()))
    sec = 1e-9
    # Host receive times bunch when the driver reads several packets at once; the sensor's
    # clock does not, so gaps are measured on it when every sample carries it (as the policy).
    gap_t = sensor_t * sec if bool(np.all(sensor_t >= 0)) else None
    imu_sig = SampledSignal.of((imu_t - t0) * sec, raw_imu, cfg.max_imu_gap_s, gap_t)
    yaw = SampledSignal.of((imu_t - t0) * sec, -raw_imu[:, 5], cfg.max_imu_gap_s, gap_t)  # z down
    odom = SampledSignal.of((odom_t - t0) * sec, odom_v, cfg.max_odom_gap_s)
    # The rules read the wheels' own samples either way; only the averaged speed changes.
    speed, fused = odom, None
    if cfg.ground_truth == "fused":
        fused = fuse_speed(
            (odom_t - t0) * sec,
            odom_v,
            (_strictly_increasing(s.pose_t) - t0) * sec,
            s.pose,
            (imu_t - t0) * sec,
            raw_imu[:, 0],  # forward specific force: x forward in the body frame
        )
        v = np.where(np.isfinite(odom_v), fused.speed, np.nan)
        speed = SampledSignal.of((odom_t - t0) * sec, v, cfg.max_odom_gap_s)
    order = np.argsort(s.cmd_t, kind="stable")
    cmd_t, cmd = s.cmd_t[order], s.cmd[order]
    m = cmd_t.shape[0]
    tk = (cmd_t - t0) * sec
    t_next = np.append(tk[1:], np.inf)
    a, b = tk + cfg.latency_s, t_next + cfg.latency_s
    b_safe = np.where(np.isfinite(b), b, a + 1.0)

    alive = np.ones(m, dtype=bool)
    drops: dict[str, int] = {}

    def rule(name: str, ok: Arr) -> None:
        failing = alive & ~ok
        drops[name] = int(failing.sum())
        alive[failing] = False

    rule("command_gap", (t_next - tk <= cfg.max_command_gap_s) & (t_next > tk))
    rule("imu_gap", imu_sig.covered(a, b_safe))
    rule("odom_gap", odom.covered(a, b_safe))

    w = cfg.imu_window
    n_imu = imu_sig.t.shape[0]
    end = np.searchsorted(imu_sig.t, tk, "right")  # window = samples [end - w, end)
    start = end - w
    okw = start >= 0
    s_c = np.clip(start, 0, n_imu - 1)
    e_c = np.clip(end - 1, 0, n_imu - 1)
    okw &= imu_sig.gap_cs[e_c] - imu_sig.gap_cs[s_c] == 0
    okw &= tk - imu_sig.t[e_c] <= cfg.max_imu_age_s
    rule("imu_window", okw)

    v_r = np.where(alive, speed.mean(a, b_safe), np.nan)
    omega = np.where(alive, yaw.mean(a, b_safe), np.nan)
    finite = np.isfinite(cmd).all(axis=1)
    finite &= imu_sig.finite(a, b_safe) & odom.finite(a, b_safe)
    finite &= imu_sig.bad_cs[np.clip(end, 0, n_imu)] - imu_sig.bad_cs[s_c] == 0
    finite &= np.isfinite(v_r) & np.isfinite(omega)
    rule("non_finite", finite)

    with np.errstate(invalid="ignore", divide="ignore"):
        c_r = omega / v_r
        rule("low_speed", np.abs(v_r) >= cfg.min_speed)
        rule("reverse", (cmd[:, 0] >= 0) & (v_r >= 0))
        rule("speed_outlier", (np.abs(v_r) <= cfg.max_speed) & (np.abs(cmd[:, 0]) <= cfg.max_speed))
        rule(
            "curvature_outlier",
            (np.abs(c_r) <= cfg.max_curvature) & (np.abs(cmd[:, 1]) <= cfg.max_curvature),
        )

    keep = np.flatnonzero(alive)
    win = start[keep, None] + np.arange(w)[None, :]
    return _SessionSamples(
        desired=np.stack([v_r[keep], c_r[keep]], axis=1).astype(np.float32),
        imu=raw_imu[win].astype(np.float32).reshape(keep.shape[0], w, 6),
        command=cmd[keep].astype(np.float32),
        t_ns=cmd_t[keep],
        drops=drops,
        candidates=m,
        fused=fused,
    )


def block_split(t_ns: I64, session: npt.NDArray[np.int32], cfg: DatasetConfig) -> tuple[Bool, Bool]:
    """(val, guard): contiguous time blocks, every ``round(1/val_fraction)``-th for validation.

    Blocks are counted from each session's first sample, numbered on across sessions; a
    training sample within ``guard_s`` of the edge of a validation block is marked ``guard``.
    """
    period = max(2, round(1.0 / cfg.val_fraction))
    val = np.zeros(t_ns.shape, dtype=bool)
    guard = np.zeros(t_ns.shape, dtype=bool)
    offset = 0
    for sess in np.unique(session):
        idx = np.flatnonzero(session == sess)
        rel = (t_ns[idx] - t_ns[idx].min()) * 1e-9
        local = np.floor(rel / cfg.block_s).astype(np.int64)
        block = local + offset
        is_val = block % period == period - 1
        val[idx] = is_val
        pos = rel - local * cfg.block_s  # time since the block started
        near_next = (
            (cfg.block_s - pos < cfg.guard_s)
            & ((block + 1) % period == period - 1)
            & (local < local.max())
        )
        near_prev = (pos < cfg.guard_s) & ((block - 1) % period == period - 1) & (local > 0)
        guard[idx] = ~is_val & (near_next | near_prev)
        offset += int(local.max()) + 1
    return val, guard


def read_sessions(paths: Iterable[str | Path], *, poses: bool = False) -> list[SessionSignals]:
    """The recordings' signals, one entry per session; raises DataError naming the file.
    ``poses``: also the localization poses (the fused ground truth needs them)."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise DataError("--data", "needs recordings", "no recording files given")
    try:
        groups = sessions(paths)
    except RecordError as e:
        raise DataError(", ".join(map(str, paths)), "readable recording", str(e)) from e
    out: list[SessionSignals] = []
    for group in groups:
        try:
            out.append(_load_session(group, poses))
        except RecordError as e:
            where = ", ".join(str(g.path) for g in group)
            raise DataError(where, "readable recording", str(e)) from e
    return out


def build_dataset(
    paths: Iterable[str | Path],
    config: DatasetConfig | None = None,
    split: Literal["blocks", "none"] = "blocks",
) -> Dataset:
    """Read recordings and build the dataset; raises DataError naming the file and rule."""
    cfg = config or DatasetConfig()
    return dataset_from_sessions(
        read_sessions(paths, poses=cfg.ground_truth == "fused"), cfg, split
    )


def dataset_from_sessions(
    signals: Sequence[SessionSignals],
    config: DatasetConfig | None = None,
    split: Literal["blocks", "none"] = "blocks",
    latency: dict[str, Any] | None = None,
) -> Dataset:
    """The dataset of sessions already read; ``latency``: how ``config.latency_s`` was chosen
    (``latency_record``; default: fixed)."""
    cfg = config or DatasetConfig()
    if not signals:
        raise DataError("--data", "needs recordings", "no recording sessions given")
    paths = [g.path for s in signals for g in s.files]
    parts: list[_SessionSamples] = []
    sources: list[SourceFile] = []
    for sig in signals:
        try:
            parts.append(_samples_from_arrays(sig, cfg))
        except GroundTruthError as e:
            where = ", ".join(str(g.path) for g in sig.files)
            raise DataError(where, "ground_truth", f"--ground-truth fused: {e}") from e
        sources += [
            SourceFile(
                str(g.path), file_sha256(g.path), g.path.stat().st_size, g.session, g.file_index
            )
            for g in sig.files
        ]
    drops = {name: sum(p.drops.get(name, 0) for p in parts) for name in RULES}
    desired = np.concatenate([p.desired for p in parts])
    imu = np.concatenate([p.imu for p in parts])
    command = np.concatenate([p.command for p in parts])
    t_ns = np.concatenate([p.t_ns for p in parts])
    session = np.concatenate([np.full(len(p.t_ns), i, dtype=np.int32) for i, p in enumerate(parts)])
    candidates = sum(p.candidates for p in parts)
    where = ", ".join(str(p) for p in paths)
    if desired.shape[0] == 0:
        worst = max(drops, key=lambda k: drops[k])
        raise DataError(
            where,
            worst,
            f"all {candidates} samples were dropped ("
            + ", ".join(f"{k} {v}" for k, v in drops.items() if v)
            + f"); most by {worst}: {RULES[worst]}",
        )
    if split == "blocks":
        val, guard = block_split(t_ns, session, cfg)
        drops["split_guard"] = int(guard.sum())
        keep = ~guard
        desired, imu, command, t_ns, session, val = (
            desired[keep],
            imu[keep],
            command[keep],
            t_ns[keep],
            session[keep],
            val[keep],
        )
        if not val.any() or val.all():
            n_blocks = max(2, round(1.0 / cfg.val_fraction))
            raise DataError(
                where,
                "block split",
                f"{len(val)} samples do not fill both splits: the block split needs at least "
                f"{n_blocks} blocks of {cfg.block_s} s of usable driving",
            )
    else:
        val = np.zeros(t_ns.shape, dtype=bool)
    return Dataset(
        desired=desired,
        imu=imu,
        command=command,
        t_ns=t_ns,
        session=session,
        val=val,
        drops=drops,
        candidates=candidates,
        sources=tuple(sources),
        config=cfg,
        content_hash=content_hash(desired, imu, command, t_ns, val, cfg),
        latency=dict(latency or latency_record(cfg.latency_s)),
        ground_truth=_ground_truth_record(cfg, parts),
    )


def _ground_truth_record(cfg: DatasetConfig, parts: Sequence[_SessionSamples]) -> dict[str, Any]:
    """How v_r was made, for the card: the method, and the smoother's counts summed."""
    record: dict[str, Any] = {"method": cfg.ground_truth}
    fused = [p.fused for p in parts if p.fused is not None]
    if fused:
        keys = fused[0].summary().keys()
        record |= {k: sum(f.summary()[k] for f in fused) for k in keys}
    return record
