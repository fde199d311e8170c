"""Synthetic joystick driving with a known terrain effect, for tests and benchmarks.

A car driven with random smooth commands over terrain that alternates between patches. Each
terrain scales the achieved speed and curvature by fixed gains and shakes the IMU with its
own vibration level, and the motion follows the command after ``latency_s``. So the exact
inverse is known (v_c = v_r / speed_gain, c_c = c_r / curvature_gain), ideal kinematics is
wrong on every patch with a gain != 1, and only a model that reads the IMU can tell the
patches apart. This is a stand-in for data, not a vehicle model (that is ``automata.bench``).
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from automata.messages import Command, ImuSample, Odometry
from automata.record.codec import Message
from automata.record.schema import TOPIC_COMMAND_FINAL, TOPIC_IMU, TOPIC_ODOM
from automata.record.writer import RecordingWriter

GRAVITY = 9.81


@dataclass(frozen=True, slots=True)
class Terrain:
    name: str
    speed_gain: float  # achieved speed / commanded speed
    curvature_gain: float  # achieved curvature / commanded curvature
    vibration: float  # std of the vertical shake, m/s^2 at 1 m/s


SMOOTH = Terrain("smooth", 1.0, 1.0, 0.2)
ROUGH = Terrain("rough", 0.8, 0.6, 3.0)


@dataclass(frozen=True)
class Drive:
    """The generated signals (times in host monotonic ns), plus the truth behind them."""

    imu_t: npt.NDArray[np.int64]
    imu: npt.NDArray[np.float64]  # [n, 6] accel xyz, gyro xyz, body frame z down
    odom_t: npt.NDArray[np.int64]
    odom_v: npt.NDArray[np.float64]
    cmd_t: npt.NDArray[np.int64]
    cmd: npt.NDArray[np.float64]  # [m, 2] (v, c)
    terrain_at_cmd: npt.NDArray[np.int64]  # index into the terrains, at t_cmd + latency

    def messages(self) -> Iterator[tuple[str, int, Message]]:
        """Every record in log-time order, as the runtime would put them."""
        imu = (
            (
                TOPIC_IMU,
                int(t),
                ImuSample(int(t), int(t), (float(r[0]), float(r[1]), float(r[2])), _g(r)),
            )
            for t, r in zip(self.imu_t, self.imu, strict=True)
        )
        odom = (
            (TOPIC_ODOM, int(t), Odometry(int(t), float(v), 5356.0 * float(v) + 180.0, 12.0, 0))
            for t, v in zip(self.odom_t, self.odom_v, strict=True)
        )
        cmd = (
            (TOPIC_COMMAND_FINAL, int(t), Command(float(c[0]), float(c[1])))
            for t, c in zip(self.cmd_t, self.cmd, strict=True)
        )
        return heapq.merge(imu, odom, cmd, key=lambda r: r[1])

    @property
    def count(self) -> int:
        return int(self.imu_t.shape[0] + self.odom_t.shape[0] + self.cmd_t.shape[0])


def _g(r: npt.NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(r[3]), float(r[4]), float(r[5]))


def _ticks(
    rng: np.random.Generator, t0_ns: int, duration_s: float, period_s: float, jitter_s: float
) -> npt.NDArray[np.int64]:
    n = int(duration_s / period_s)
    t = np.arange(n) * period_s + rng.uniform(-jitter_s, jitter_s, n)
    return (t0_ns + np.round(np.maximum.accumulate(t) * 1e9)).astype(np.int64)


def drive(
    duration_s: float,
    seed: int = 0,
    *,
    terrains: Sequence[Terrain] = (SMOOTH, ROUGH),
    latency_s: float = 0.08,
    patch_s: tuple[float, float] = (5.0, 15.0),
    speed_range: tuple[float, float] = (0.5, 3.0),
    max_curvature: float = 1.35,
    t0_ns: int = 10**9,
) -> Drive:
    """Generate ``duration_s`` of driving: IMU 200 Hz, odometry 50 Hz, commands 40 Hz."""
    rng = np.random.default_rng(seed)
    cmd_t = _ticks(rng, t0_ns, duration_s, 0.025, 0.002)
    imu_t = _ticks(rng, t0_ns, duration_s, 0.005, 0.0003)
    odom_t = _ticks(rng, t0_ns, duration_s, 0.02, 0.002)

    # Joystick: a new random target every 1-3 s, approached smoothly as an operator would.
    m = cmd_t.shape[0]
    cmd = np.zeros((m, 2))
    target = np.array([rng.uniform(*speed_range), rng.uniform(-max_curvature, max_curvature)])
    next_change = 0.0
    state = target.copy()
    for k in range(m):
        tk = (cmd_t[k] - t0_ns) * 1e-9
        if tk >= next_change:
            target = np.array(
                [rng.uniform(*speed_range), rng.uniform(-max_curvature, max_curvature)]
            )
            next_change = tk + rng.uniform(1.0, 3.0)
        state += 0.15 * (target - state)
        cmd[k] = state

    # Terrain patches of random length, cycling through the terrains.
    edges = [0.0]
    while edges[-1] < duration_s + 1.0:
        edges.append(edges[-1] + rng.uniform(*patch_s))
    edges_ns = t0_ns + (np.asarray(edges) * 1e9).astype(np.int64)

    def terrain_index(t: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        idx: npt.NDArray[np.int64] = (np.searchsorted(edges_ns, t, "right") - 1) % len(terrains)
        return idx

    gains_v = np.array([tr.speed_gain for tr in terrains])
    gains_c = np.array([tr.curvature_gain for tr in terrains])
    vib = np.array([tr.vibration for tr in terrains])
    lat_ns = int(latency_s * 1e9)

    def motion(t: npt.NDArray[np.int64]) -> tuple[Any, Any, Any]:
        k = np.searchsorted(cmd_t, t - lat_ns, "right") - 1
        active = np.where(k[:, None] >= 0, cmd[np.clip(k, 0, m - 1)], 0.0)
        ti = terrain_index(t)
        v = gains_v[ti] * active[:, 0]
        omega = v * gains_c[ti] * active[:, 1]
        return v, omega, ti

    v, omega, ti = motion(imu_t)
    n = imu_t.shape[0]
    shake = vib[ti] * np.maximum(v, 0.1)
    imu = np.empty((n, 6))
    imu[:, 0] = rng.normal(0.0, 0.2, n)
    imu[:, 1] = -v * omega + rng.normal(0.0, 0.2, n)
    imu[:, 2] = -GRAVITY + shake * rng.normal(0.0, 1.0, n)
    imu[:, 3] = 0.05 * shake * rng.normal(0.0, 1.0, n)
    imu[:, 4] = 0.05 * shake * rng.normal(0.0, 1.0, n)
    imu[:, 5] = -omega + rng.normal(0.0, 0.01, n)  # z down: a left turn reads negative
    ov, _, _ = motion(odom_t)
    odom_v = ov + rng.normal(0.0, 0.02, ov.shape[0])
    return Drive(
        imu_t=imu_t,
        imu=imu,
        odom_t=odom_t,
        odom_v=odom_v,
        cmd_t=cmd_t,
        cmd=cmd,
        terrain_at_cmd=terrain_index(cmd_t + lat_ns),
    )


def write_recording(directory: str | Path, d: Drive, **writer_options: Any) -> list[Path]:
    """Record a generated drive through the real writer; returns the files written."""
    # Offline, nothing may be dropped: the queue holds the whole drive.
    w = RecordingWriter(
        directory, config={"synthetic": True}, queue_size=d.count + 1, **writer_options
    )
    with w:
        for topic, t, msg in d.messages():
            w.put(topic, t, msg)
    if w.stats.dropped or w.stats.invalid:
        raise RuntimeError(f"synthetic recording lost records: {w.stats}")
    return list(w.files)
