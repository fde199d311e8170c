"""The speed the car achieved over the ground, from the wheels, the poses and the IMU together.

The wheels say how fast they turn, not how fast the car goes: they spin ahead of it when the
motor asks for more grip than mud or wet tile has and fall behind it under a hard brake, and
on loose ground they always roll a few percent faster than the car moves. A model trained on
the wheels' speed learns that the car went faster than it did. Offline, every sample has both
sides of it in time, so a smoother can do better than any one sensor:

- state (v, b, d): the speed over the ground v, the forward accelerometer's bias b and the
  wheels' slip speed d = wheel speed - v (the steady part; both b and d are random walks);
- between instants, v moves by the integral of the IMU's forward acceleration (minus b); where
  the IMU has a gap or a bad sample the speed may move by anything the car can do;
- measurements: the wheel speed, = v + d, whose noise is inflated (Huber) when it disagrees
  with what the accelerometer and the poses predict, so a spin or a lock is believed only as
  far as the other sensors allow; and the pose speed, the arc length between two localization
  poses ``pose_span_s`` apart (the chord, lengthened by the heading change between them) over
  their time difference, at the middle of the two (pairs across a pose gap are skipped);
- a Kalman filter forward in time, then the Rauch-Tung-Striebel pass backward, so the estimate
  at each instant uses what came before and after it.

The result is the fused speed at every odometry sample's time: the dataset averages it over a
command's interval exactly as it averages the wheel speed. Pure numpy and Python floats; the
forward pass is one loop over the odometry and pose instants (about 1 s for 15 minutes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from automata.control.sampled_signal import SampledSignal
from automata.learn.errors import LearnError

F64 = npt.NDArray[np.float64]
Arr = npt.NDArray[Any]


class GroundTruthError(LearnError, ValueError):
    """Signals the smoother cannot fuse: no odometry, no usable pose, time going backwards."""


@dataclass(frozen=True, slots=True)
class SmootherConfig:
    """Noise levels and spans of the smoother (SI units; densities per sqrt(s))."""

    accel_noise: float = 0.3  # m/s^2/sqrt(Hz): vibration, mounting and turn effects in a_x
    bias_walk: float = 0.02  # m/s^2/sqrt(s): the accelerometer's bias drifts slowly
    slip_walk: float = 0.3  # m/s/sqrt(s): the steady slip changes with the ground
    wheel_noise: float = 0.02  # m/s: ERPM resolution and the tyre's own wobble
    pose_noise: float = 0.03  # m: localization error per axis (correlated between poses)
    pose_span_s: float = 0.2  # s between the two poses of one pose speed
    huber: float = 2.5  # sigmas: a larger innovation inflates that measurement's noise
    max_imu_gap_s: float = 0.05  # s: a longer IMU gap leaves the speed to the measurements
    gap_accel: float = 6.0  # m/s^2: what the speed may do where the IMU says nothing
    initial_speed_sd: float = 1.0  # m/s
    initial_bias_sd: float = 0.3  # m/s^2
    initial_slip_sd: float = 0.3  # m/s

    def __post_init__(self) -> None:
        for name in self.__slots__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"smoother {name}: must be finite and > 0, got {value!r}")


@dataclass(frozen=True, slots=True, eq=False)
class FusedSpeed:
    """The smoothed ground speed at each odometry sample, and how the sensors were used."""

    speed: F64  # [n_odom] m/s at the odometry times
    wheel_used: int  # finite wheel readings fused
    wheel_inflated: int  # of those, how many disagreed enough to be down-weighted
    pose_speeds: int  # pose speeds fused
    pose_inflated: int
    imu_gaps: int  # intervals where the speed moved without the accelerometer

    def summary(self) -> dict[str, Any]:
        """Plain data for the model card."""
        return {
            "wheel_used": self.wheel_used,
            "wheel_inflated": self.wheel_inflated,
            "pose_speeds": self.pose_speeds,
            "pose_inflated": self.pose_inflated,
            "imu_gaps": self.imu_gaps,
        }


def _check_times(name: str, t: Arr) -> None:
    if t.ndim != 1:
        raise GroundTruthError(f"{name} times: expected a 1-D array, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise GroundTruthError(f"{name} times: not all finite")
    back = np.flatnonzero(np.diff(t) < 0.0)
    if back.size:
        i = int(back[0])
        raise GroundTruthError(
            f"{name} times go backwards at sample {i + 1} ({t[i + 1]:.6f} s after {t[i]:.6f} s): "
            "the smoother needs them in time order"
        )


def pose_speeds(
    pose_t: Arr, pose: Arr, span_s: float, *, max_gap_s: float | None = None
) -> tuple[F64, F64]:
    """(times, speeds) from pairs of poses about ``span_s`` apart: arc length over time.

    The chord between the two positions is lengthened to the arc of constant curvature whose
    heading turns by the poses' heading difference phi (arc = chord * (phi/2) / sin(phi/2)),
    and signed by whether the car moved along or against its heading. Non-finite poses are
    left out; a pair is skipped when the poses between them leave a gap longer than
    ``max_gap_s`` (default: the span).
    """
    finite = np.isfinite(pose).all(axis=1) & np.isfinite(pose_t)
    t, p = pose_t[finite], pose[finite]
    if t.shape[0] < 2:
        return np.zeros(0), np.zeros(0)
    dts = np.diff(t)
    positive = dts[dts > 0.0]
    if positive.size == 0:
        return np.zeros(0), np.zeros(0)
    m = max(1, round(span_s / float(np.median(positive))))
    if t.shape[0] <= m:
        return np.zeros(0), np.zeros(0)
    gap = span_s if max_gap_s is None else max_gap_s
    gaps = np.concatenate([[0], np.cumsum(dts > gap)])
    a, b = np.arange(t.shape[0] - m), np.arange(m, t.shape[0])
    dt = t[b] - t[a]
    ok = (dt > 0.0) & (gaps[b] == gaps[a]) & (dt <= 2.0 * span_s)
    a, b, dt = a[ok], b[ok], dt[ok]
    dx, dy = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1]
    chord = np.hypot(dx, dy)
    phi = np.angle(np.exp(1j * (p[b, 2] - p[a, 2])))
    half = 0.5 * np.abs(phi)
    arc = chord * np.where(half > 1e-6, half / np.maximum(np.sin(half), 1e-12), 1.0)
    mid_heading = p[a, 2] + 0.5 * phi
    along = dx * np.cos(mid_heading) + dy * np.sin(mid_heading)
    speed: F64 = np.where(along >= 0.0, arc, -arc) / dt
    mid: F64 = 0.5 * (t[a] + t[b])
    return mid, speed


def fuse_speed(
    odom_t: Arr,
    odom_v: Arr,
    pose_t: Arr,
    pose: Arr,
    imu_t: Arr,
    accel_x: Arr,
    config: SmootherConfig | None = None,
) -> FusedSpeed:
    """The smoothed ground speed at ``odom_t`` (see the module docstring).

    Times in seconds on one clock, each stream in time order (equal times allowed); ``pose``
    is [n, 3] (x, y, theta) in a map frame; ``accel_x`` the IMU's forward specific force.
    Non-finite readings are left out (a NaN wheel speed still gets a fused speed, from the
    rest). Raises GroundTruthError when a stream's times go backwards, when there is no
    odometry, or when no two poses make a speed.
    """
    cfg = config or SmootherConfig()
    odom_t, odom_v = np.asarray(odom_t, float), np.asarray(odom_v, float)
    pose_t, pose = np.asarray(pose_t, float), np.asarray(pose, float)
    imu_t, accel_x = np.asarray(imu_t, float), np.asarray(accel_x, float)
    for name, t, x in (("odometry", odom_t, odom_v), ("IMU", imu_t, accel_x)):
        _check_times(name, t)
        if x.shape != t.shape:
            raise GroundTruthError(f"{name}: {x.shape[0]} values for {t.shape[0]} times")
    _check_times("pose", pose_t)
    imu_t, first_of = np.unique(imu_t, return_index=True)  # interpolation needs distinct times
    accel_x = accel_x[first_of]
    if pose.shape != (pose_t.shape[0], 3):
        raise GroundTruthError(f"pose: expected [{pose_t.shape[0]}, 3], got {pose.shape}")
    if odom_t.shape[0] == 0:
        raise GroundTruthError("no odometry: nothing to estimate the speed at")
    p_t, p_v = pose_speeds(pose_t, pose, cfg.pose_span_s)
    if p_t.shape[0] == 0:
        raise GroundTruthError(
            "no two poses make a speed (none, all non-finite, or none within "
            f"{2 * cfg.pose_span_s:g} s of another): the fused ground truth needs localization"
        )

    grid = np.unique(np.concatenate([odom_t, p_t]))
    n = grid.shape[0]
    wheel = _at_grid(grid, odom_t, odom_v)
    posev = _at_grid(grid, p_t, p_v)
    step = np.diff(grid)
    accel_int, accel_ok = _accel_integrals(grid, imu_t, accel_x, cfg.max_imu_gap_s)

    # Each pose speed is the mean over pose_span_s of the speed; successive ones share most of
    # their poses, so their errors are as correlated as the poses': the noise of one speed is
    # the span's position error, inflated by how many of them fall into one span.
    per_span = max(1.0, cfg.pose_span_s * p_t.shape[0] / max(float(p_t[-1] - p_t[0]), 1e-9))
    r_pose = 2.0 * (cfg.pose_noise / cfg.pose_span_s) ** 2 * per_span
    r_wheel = cfg.wheel_noise**2
    qa, qb, qd = cfg.accel_noise**2, cfg.bias_walk**2, cfg.slip_walk**2
    q_gap = cfg.gap_accel**2
    k2 = cfg.huber**2

    xp = np.empty((n, 3))  # predicted (before the instant's measurements)
    xf = np.empty((n, 3))  # filtered
    pp = np.empty((n, 6))  # predicted covariance: p00 p01 p02 p11 p12 p22
    pf = np.empty((n, 6))
    first = wheel[np.isfinite(wheel)]
    v = float(first[0]) if first.size else float(p_v[0])
    b = d = 0.0
    p00, p01, p02 = cfg.initial_speed_sd**2, 0.0, 0.0
    p11, p12, p22 = cfg.initial_bias_sd**2, 0.0, cfg.initial_slip_sd**2
    counts = {"wheel": 0, "wheel_inflated": 0, "pose": 0, "pose_inflated": 0}
    gaps = 0
    step_l, acc_l, ok_l = step.tolist(), accel_int.tolist(), accel_ok.tolist()
    wheel_l, pose_l = wheel.tolist(), posev.tolist()
    for i in range(n):
        if i > 0:
            dt = step_l[i - 1]
            if ok_l[i - 1]:
                v += acc_l[i - 1] - dt * b
                q = qa * dt
            else:
                gaps += 1
                q = q_gap * dt * dt
            p00, p01, p02 = p00 - 2.0 * dt * p01 + dt * dt * p11 + q, p01 - dt * p11, p02 - dt * p12
            p11 += qb * dt
            p22 += qd * dt
        xp[i] = (v, b, d)
        pp[i] = (p00, p01, p02, p11, p12, p22)
        z = pose_l[i]
        if z == z:  # not NaN: a pose speed at this instant (H = [1, 0, 0])
            y = z - v
            s = p00 + r_pose
            counts["pose"] += 1
            if y * y > k2 * s:
                s = y * y / k2
                counts["pose_inflated"] += 1
            g0, g1, g2 = p00 / s, p01 / s, p02 / s
            v, b, d = v + g0 * y, b + g1 * y, d + g2 * y
            p00, p01, p02, p11, p12, p22 = (
                p00 - g0 * p00,
                p01 - g0 * p01,
                p02 - g0 * p02,
                p11 - g1 * p01,
                p12 - g1 * p02,
                p22 - g2 * p02,
            )
        z = wheel_l[i]
        if z == z:  # a wheel speed (H = [1, 0, 1])
            y = z - v - d
            h0, h1, h2 = p00 + p02, p01 + p12, p02 + p22
            s = h0 + h2 + r_wheel
            counts["wheel"] += 1
            if y * y > k2 * s:
                s = y * y / k2
                counts["wheel_inflated"] += 1
            g0, g1, g2 = h0 / s, h1 / s, h2 / s
            v, b, d = v + g0 * y, b + g1 * y, d + g2 * y
            p00, p01, p02, p11, p12, p22 = (
                p00 - g0 * h0,
                p01 - g0 * h1,
                p02 - g0 * h2,
                p11 - g1 * h1,
                p12 - g1 * h2,
                p22 - g2 * h2,
            )
        xf[i] = (v, b, d)
        pf[i] = (p00, p01, p02, p11, p12, p22)

    smooth = _rts(xp, xf, _full(pp), _full(pf), step)
    where = np.searchsorted(grid, odom_t)
    return FusedSpeed(
        speed=smooth[where, 0].copy(),
        wheel_used=counts["wheel"],
        wheel_inflated=counts["wheel_inflated"],
        pose_speeds=counts["pose"],
        pose_inflated=counts["pose_inflated"],
        imu_gaps=gaps,
    )


def _at_grid(grid: F64, t: F64, x: F64) -> F64:
    """The finite readings at their grid instants (the mean where several share one), else NaN."""
    ok = np.isfinite(x)
    idx = np.searchsorted(grid, t[ok])
    total = np.zeros(grid.shape[0])
    count = np.zeros(grid.shape[0])
    np.add.at(total, idx, x[ok])
    np.add.at(count, idx, 1.0)
    with np.errstate(invalid="ignore"):
        out: F64 = np.where(count > 0, total / np.maximum(count, 1.0), np.nan)
    return out


def _accel_integrals(grid: F64, imu_t: F64, accel_x: F64, max_gap: float) -> tuple[F64, Arr]:
    """The integral of a_x over each grid interval, and whether the IMU covers it cleanly."""
    a, b = grid[:-1], grid[1:]
    if imu_t.shape[0] < 2:
        return np.zeros(a.shape), np.zeros(a.shape, dtype=bool)
    sig = SampledSignal.of(imu_t, accel_x, max_gap)
    ok = sig.covered(a, b) & sig.finite(a, b) & (b > a)
    with np.errstate(invalid="ignore", divide="ignore"):
        integral: F64 = np.where(ok, sig.mean(a, np.where(b > a, b, a + 1.0)) * (b - a), 0.0)
    return integral, ok


def _full(p6: F64) -> F64:
    """[n, 6] upper triangles to [n, 3, 3] symmetric matrices."""
    out = np.empty((p6.shape[0], 3, 3))
    for k, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        out[:, i, j] = p6[:, k]
        out[:, j, i] = p6[:, k]
    return out


def _rts(xp: F64, xf: F64, pp: F64, pf: F64, step: F64) -> F64:
    """The Rauch-Tung-Striebel backward pass: smoothed states from the forward pass's."""
    n = xf.shape[0]
    out: F64 = xf.copy()
    if n < 2:
        return out
    f = np.broadcast_to(np.eye(3), (n - 1, 3, 3)).copy()
    f[:, 0, 1] = -step
    # C_i = P_f[i] F_i^T P_p[i+1]^-1, all at once: P_p is symmetric, so C^T = P_p^-1 F P_f.
    gain = np.linalg.solve(pp[1:], f @ pf[:-1]).transpose(0, 2, 1)
    for i in range(n - 2, -1, -1):
        out[i] = xf[i] + gain[i] @ (out[i + 1] - xp[i + 1])
    return out
