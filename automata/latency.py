"""The delay from command to motion, measured from a log of commands and measurements.

Used by the training box (``automata train --latency auto`` shifts the measured motion by it),
by the runtime (the car's measured latency, logged beside the model's) and by replay. numpy
only; the log is an argument and nothing reads a clock (reading a model's card is the one file
this module opens).

The method, per session of a log:

1. Resample on a uniform grid of ``GRID_S``: the commanded speed v_c and yaw rate v_c * c_c as
   the VESC holds them (the newest command at each instant), the measured speed (wheel
   odometry) and yaw rate (the gyro's z with its sign flipped: the VN-100's body z points
   down) linearly interpolated. Instants in a gap of a signal (longer than its ``MAX_*_GAP_S``)
   or outside its samples are left out.
2. Cross-correlate, normalised and with the means removed, over lags 0 to ``MAX_LAG_S``: the
   measured speed against the commanded speed, the measured yaw rate against the commanded
   one. The two curves (each of a channel with at least ``MIN_CHANGES`` command changes) are
   averaged. The lag of the peak, refined by a parabola through it and its two neighbours
   (sub-sample resolution), is the latency.

Sessions are pooled by summing their correlation sums. The spread is the standard deviation of
the pooled estimate over ``RESAMPLES`` block-bootstrap resamples of ``BLOCK_S`` blocks (seeded:
the same log gives the same figures); the per-session estimates are reported beside it.

What the figure means: for a car whose motion is its command delayed, the delay (to well under
a millisecond on 4 minutes of data). For a car that also lags behind the delay (a motor's or a
servo's time constant), it is the shift that best aligns the commanded with the measured
motion: the dead time plus part of the lag. That is the shift at which the training samples
are easiest to predict, not the one whose model drives best. On the bench's simulator (0.09 s
of delay, a 0.2 s motor lag) it is 0.22 s, and a model trained with it fails 95-97 turns where
one trained at the fixed 0.08 s fails 18-35 (two training seeds), for a lower validation error;
the shifts that drove best lie at or just below the dead time (``benchmarks/collection_modes.py
--latency``). Neither correlating the changes nor fitting a lag behind a dead time separated
the two on such data (both tried: the correlation hardly moves along dead time + lag = const,
and the measurement chain's own smoothing biases the fitted dead time by as much as the grid
of lags), so the figure stays what it is, a measurement, and the training's default shift a
fixed one.

The commands must drive the motion, not answer it: recordings of the operator or of the random
driver (`automata collect`) are open loop. When the car drives itself (`automata run`) the
controller reacts to the motion it measures, the correlation runs both ways and the figure is
biased (on the bench's lap, speed 22 ms and yaw rate 202 ms against the same 90 ms delay); the
runtime marks that estimate "closed loop".
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from automata import model_contract as mi
from automata.messages import ImuSample, Odometry
from automata.model_contract import (
    META_LATENCY_METHOD,
    META_LATENCY_S,
    META_LATENCY_SPREAD_S,
)

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Arr = npt.NDArray[Any]

METHOD: Final = "xcorr"
# The IMU's period: fine enough that the parabola, not the grid, sets the resolution.
GRID_S: Final = 0.005
# Latencies of a 1/10 car's command path (USB serial, VESC, servo) are tens to a couple of
# hundred ms; half a second is far beyond, yet short enough not to reach the next command hold.
MAX_LAG_S: Final = 0.5
# Longer than the lag range and than a command hold, so that blocks are nearly independent.
BLOCK_S: Final = 10.0
RESAMPLES: Final = 200
SEED: Final = 0
# The same gap limits as the dataset's rules: commands come at 40 Hz, the VESC is polled at
# 50 Hz, the IMU streams at 200 Hz.
MAX_COMMAND_GAP_S: Final = 0.2
MAX_ODOM_GAP_S: Final = 0.1
MAX_IMU_GAP_S: Final = 0.015
# Fewer command changes than this in a channel and its correlation is noise, not a peak.
MIN_CHANGES: Final = 20

# Below this normalised correlation at the peak the motion does not follow the commands: the
# peak is noise. (Driving gives 0.9 and more; rough ground's shaking brings the yaw rate's down.)
MIN_PEAK: Final = 0.2

CHANNELS: Final = ("speed", "yaw_rate")


class LatencyError(ValueError):
    """The log cannot give a latency; the message says why (no driving, no clear peak...)."""


@dataclass(frozen=True, slots=True)
class MotionLog:
    """One session's commands and measurements, host monotonic ns, each in time order."""

    cmd_t_ns: I64
    cmd_speed: F64
    cmd_curvature: F64
    odom_t_ns: I64
    odom_speed: F64
    imu_t_ns: I64
    yaw_rate: F64  # left positive, rad/s: -gyro_z of the VN-100 (body z down)

    @staticmethod
    def of(
        cmd_t_ns: npt.ArrayLike,
        cmd: npt.ArrayLike,
        odom_t_ns: npt.ArrayLike,
        odom_speed: npt.ArrayLike,
        imu_t_ns: npt.ArrayLike,
        gyro_z: npt.ArrayLike,
    ) -> MotionLog:
        """From recorded arrays: commands [m, 2] (v, c) and the gyro's raw z (body z down)."""
        c = np.asarray(cmd, dtype=np.float64).reshape(-1, 2)
        return MotionLog(
            cmd_t_ns=np.asarray(cmd_t_ns, dtype=np.int64),
            cmd_speed=c[:, 0].copy(),
            cmd_curvature=c[:, 1].copy(),
            odom_t_ns=np.asarray(odom_t_ns, dtype=np.int64),
            odom_speed=np.asarray(odom_speed, dtype=np.float64),
            imu_t_ns=np.asarray(imu_t_ns, dtype=np.int64),
            yaw_rate=-np.asarray(gyro_z, dtype=np.float64),  # z down: a left turn reads < 0
        )


@dataclass(frozen=True, slots=True)
class LatencyEstimate:
    """The latency of a log and how sure it is (seconds)."""

    latency_s: float  # pooled over sessions and channels
    spread_s: float  # block-bootstrap standard deviation of latency_s (NaN: one block)
    channels: dict[str, float]  # per channel, pooled (NaN: no excitation or no clear peak)
    sessions: tuple[float, ...]  # per session, both channels (NaN where it gives none)
    peak: float  # the normalised correlation at the peak, 0..1: how clearly motion follows
    seconds: float  # of usable log
    changes: int  # command changes in it (either channel)
    method: str = METHOD
    resamples: int = RESAMPLES
    block_s: float = BLOCK_S
    grid_s: float = GRID_S

    def as_dict(self) -> dict[str, Any]:
        """Plain data for a model card and JSON (NaN as None)."""

        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "value_s": self.latency_s,
            "spread_s": num(self.spread_s),
            "method": self.method,
            "channels_s": {k: num(v) for k, v in self.channels.items()},
            "sessions_s": [num(s) for s in self.sessions],
            "peak_correlation": num(self.peak),
            "seconds": self.seconds,
            "command_changes": self.changes,
            "bootstrap": {"resamples": self.resamples, "block_s": self.block_s},
            "grid_s": self.grid_s,
        }

    def line(self) -> str:
        """One line for people: value, spread and where it came from."""
        spread = f" ± {self.spread_s * 1e3:.1f}" if math.isfinite(self.spread_s) else ""
        chans = ", ".join(f"{k.replace('_', ' ')} {v * 1e3:.1f}" for k, v in self.channels.items())
        sess = ""
        if len(self.sessions) > 1:
            sess = "; sessions " + " ".join(
                "-" if not math.isfinite(s) else f"{s * 1e3:.1f}" for s in self.sessions
            )
        return (
            f"{self.latency_s * 1e3:.1f}{spread} ms ({chans} ms{sess}; "
            f"{self.changes} command changes in {self.seconds:.0f} s, peak correlation "
            f"{self.peak:.2f}; {self.method}, block bootstrap {self.resamples} x "
            f"{self.block_s:g} s)"
        )


@dataclass
class _Channel:
    """One channel's correlation sums, per bootstrap block."""

    num: Arr  # [blocks, lags]: sum of a[t] * b[t + lag] over the block's t
    ea: Arr  # [blocks]: sum of a^2
    eb: Arr  # [blocks]: sum of b^2
    changes: Arr  # [blocks]: command changes


@dataclass
class _Sums:
    session: Arr  # [blocks]: the session index of each block
    seconds: float
    channels: dict[str, _Channel] = field(default_factory=dict)


def _increasing(t: I64) -> I64:
    """Equal stamps (packets read in one go) spread 1 ns apart, as the dataset does."""
    i = np.arange(t.shape[0], dtype=np.int64)
    out: I64 = np.maximum.accumulate(t - i) + i
    return out


def _interp_valid(grid: Arr, t: Arr, x: Arr, max_gap: float) -> tuple[Arr, Arr]:
    """Linear interpolation on the grid, and where it is valid (inside, no long gap, finite)."""
    n = t.shape[0]
    if n < 2:
        return np.zeros(grid.shape), np.zeros(grid.shape, dtype=bool)
    finite = np.isfinite(x)
    x = np.where(finite, x, 0.0)
    j = np.clip(np.searchsorted(t, grid, "right") - 1, 0, n - 2)
    ok = (grid >= t[0]) & (grid <= t[-1]) & (t[j + 1] - t[j] <= max_gap)
    ok &= finite[j] & finite[j + 1]
    return np.interp(grid, t, x), ok


def _hold_valid(grid: Arr, t: Arr, x: Arr, max_gap: float) -> tuple[Arr, Arr]:
    """The newest sample at each grid instant (zero-order hold), and where it is valid."""
    n = t.shape[0]
    j = np.searchsorted(t, grid, "right") - 1
    jc = np.clip(j, 0, n - 1)
    nxt = np.clip(j + 1, 0, n - 1)
    ok = (j >= 0) & (grid <= t[-1]) & ((t[nxt] - t[jc] <= max_gap) | (j == n - 1))
    ok &= np.isfinite(x[jc])
    return np.where(ok, x[jc], 0.0), ok


def _lags(max_lag_s: float, grid_s: float) -> I64:
    # One lag below zero, so that a peak at zero still has two neighbours for its parabola.
    out: I64 = np.arange(-1, round(max_lag_s / grid_s) + 1, dtype=np.int64)
    return out


def _block_sums(a: Arr, b: Arr, block: I64, n_blocks: int, lags: I64) -> Arr:
    """[blocks, lags]: the sum over t in each block of a[t] * b[t + lag] (b is 0 outside).

    ``block`` is non-decreasing (blocks are contiguous): one matrix product per block with a
    sliding window over b, rather than a pass over the whole log per lag.
    """
    lo, hi = int(lags[0]), int(lags[-1])
    padded = np.concatenate([np.zeros(max(0, -lo)), b, np.zeros(max(0, hi))])
    window = np.lib.stride_tricks.sliding_window_view(padded, lags.shape[0])
    bounds = np.searchsorted(block, np.arange(n_blocks + 1), "left")
    out = np.zeros((n_blocks, lags.shape[0]))
    for k in range(n_blocks):
        s, e = int(bounds[k]), int(bounds[k + 1])
        if e > s:
            out[k] = a[s:e] @ window[s:e]
    return out


def _session_sums(
    log: MotionLog, lags: I64, grid_s: float, block_s: float
) -> tuple[dict[str, tuple[Arr, Arr, Arr, Arr]], int, float] | None:
    """Per channel (num, ea, eb, changes) per block of one session; None if it has no span."""
    if log.cmd_t_ns.shape[0] < 2:
        return None
    cmd_t = _increasing(log.cmd_t_ns)
    t0 = int(cmd_t[0])
    sec = 1e-9
    ct = (cmd_t - t0) * sec
    ot = (_increasing(log.odom_t_ns) - t0) * sec
    it = (_increasing(log.imu_t_ns) - t0) * sec
    end = float(ct[-1])
    grid = np.arange(0.0, end, grid_s)
    if grid.shape[0] < 3:
        return None
    v_c, ok_c = _hold_valid(grid, ct, log.cmd_speed, MAX_COMMAND_GAP_S)
    c_c, ok_cc = _hold_valid(grid, ct, log.cmd_curvature, MAX_COMMAND_GAP_S)
    ok_c &= ok_cc
    omega_c = v_c * c_c
    v_m, ok_v = _interp_valid(grid, ot, log.odom_speed, MAX_ODOM_GAP_S)
    w_m, ok_w = _interp_valid(grid, it, log.yaw_rate, MAX_IMU_GAP_S)
    n_blocks = max(1, math.ceil(end / block_s))
    block = np.minimum((grid / block_s).astype(np.int64), n_blocks - 1)
    held = ok_c[1:] & ok_c[:-1]
    out: dict[str, tuple[Arr, Arr, Arr, Arr]] = {}
    for name, u, y, ok_y in (("speed", v_c, v_m, ok_v), ("yaw_rate", omega_c, w_m, ok_w)):
        # Levels less each one's mean where both are known: a covariance, not the means'
        # product, which would flatten the peak.
        both = ok_c & ok_y
        mu_u = float(u[both].mean()) if both.any() else 0.0
        mu_y = float(y[both].mean()) if both.any() else 0.0
        a = np.where(ok_c, u - mu_u, 0.0)
        b = np.where(ok_y, y - mu_y, 0.0)
        num = _block_sums(a, b, block, n_blocks, lags)
        ea = np.bincount(block, weights=a * a, minlength=n_blocks)
        eb = np.bincount(block, weights=b * b, minlength=n_blocks)
        changed = held & (np.diff(u) != 0.0)
        changes = np.bincount(block[1:], weights=changed, minlength=n_blocks)
        out[name] = (num, ea, eb, changes)
    seconds = float(np.count_nonzero(ok_c & ok_v & ok_w)) * grid_s
    return out, n_blocks, seconds


def _peak(curve: Arr, lags: I64, grid_s: float) -> Arr:
    """Sub-sample lag (s) of the maximum of each row of ``curve`` [k, lags]; NaN where the
    maximum sits at the end of the range (the latency may be longer: no peak seen)."""
    curve = np.atleast_2d(curve)
    k = np.argmax(curve[:, 1:], axis=1) + 1  # lags >= 0 only; index 0 is lag -1
    last = curve.shape[1] - 1
    inner = np.clip(k, 1, last - 1)
    rows = np.arange(curve.shape[0])
    y0, y1, y2 = curve[rows, inner - 1], curve[rows, inner], curve[rows, inner + 1]
    denom = y0 - 2.0 * y1 + y2
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.where(denom < 0.0, 0.5 * (y0 - y2) / denom, 0.0)
    offset = np.clip(offset, -0.5, 0.5)
    # A peak at lag 0 whose parabola leans below it is noise around 0: motion cannot precede
    # its command.
    lag = np.maximum((lags[inner] + offset) * grid_s, 0.0)
    bad = (k >= last) | ~np.isfinite(curve[rows, k])
    return np.where(bad, np.nan, lag)


def _normalised(num: Arr, ea: Arr, eb: Arr) -> Arr:
    with np.errstate(invalid="ignore", divide="ignore"):
        out: Arr = num / np.sqrt(ea * eb)[..., None]
    return out


def _combined(
    chans: dict[str, _Channel], weights: Arr | None
) -> tuple[Arr, dict[str, Arr], dict[str, bool]]:
    """The normalised curves of each channel and their mean over the usable ones, for block
    weights [k, blocks] (None: every block once)."""
    curves: dict[str, Arr] = {}
    usable: dict[str, bool] = {}
    for name, ch in chans.items():
        if weights is None:
            num, ea, eb = ch.num.sum(axis=0)[None], ch.ea.sum()[None], ch.eb.sum()[None]
        else:
            num, ea, eb = weights @ ch.num, weights @ ch.ea, weights @ ch.eb
        changes = float(ch.changes.sum())
        curves[name] = _normalised(num, ea, eb)
        whole = (
            curves[name]
            if weights is None
            else _normalised(ch.num.sum(axis=0)[None], ch.ea.sum()[None], ch.eb.sum()[None])
        )
        # A channel that never correlates positively (a sign flipped, no motion) is left out.
        usable[name] = (
            changes >= MIN_CHANGES
            and float(ch.ea.sum()) > 0
            and float(ch.eb.sum()) > 0
            and bool(np.nanmax(whole) > 0.0)
        )
    used = [curves[k] for k in curves if usable[k]]
    if not used:
        first = next(iter(curves.values()))
        return np.full(first.shape, np.nan), curves, usable
    return np.mean(used, axis=0), curves, usable


def _select(sums: _Sums, mask: Arr) -> dict[str, _Channel]:
    return {
        k: _Channel(ch.num[mask], ch.ea[mask], ch.eb[mask], ch.changes[mask])
        for k, ch in sums.channels.items()
    }


def estimate_latency(
    logs: Sequence[MotionLog],
    *,
    max_lag_s: float = MAX_LAG_S,
    grid_s: float = GRID_S,
    block_s: float = BLOCK_S,
    resamples: int = RESAMPLES,
    seed: int = SEED,
) -> LatencyEstimate:
    """The latency of ``logs`` (one per session); raises LatencyError when they give none."""
    if not (grid_s > 0 and max_lag_s > 2 * grid_s and block_s > max_lag_s):
        raise ValueError("need grid_s > 0, max_lag_s > 2 grid_s and block_s > max_lag_s")
    lags = _lags(max_lag_s, grid_s)
    nums: dict[str, list[Arr]] = {k: [] for k in CHANNELS}
    eas: dict[str, list[Arr]] = {k: [] for k in CHANNELS}
    ebs: dict[str, list[Arr]] = {k: [] for k in CHANNELS}
    chg: dict[str, list[Arr]] = {k: [] for k in CHANNELS}
    session_of: list[Arr] = []
    seconds = 0.0
    for i, log in enumerate(logs):
        got = _session_sums(log, lags, grid_s, block_s)
        if got is None:
            continue
        per, n_blocks, secs = got
        seconds += secs
        session_of.append(np.full(n_blocks, i, dtype=np.int64))
        for k in CHANNELS:
            num, ea, eb, block_changes = per[k]
            nums[k].append(num)
            eas[k].append(ea)
            ebs[k].append(eb)
            chg[k].append(block_changes)
    if not session_of:
        raise LatencyError("no commands with measurements after them: nothing to correlate")
    sums = _Sums(session=np.concatenate(session_of), seconds=seconds)
    for k in CHANNELS:
        sums.channels[k] = _Channel(
            np.concatenate(nums[k]),
            np.concatenate(eas[k]),
            np.concatenate(ebs[k]),
            np.concatenate(chg[k]),
        )
    changes = int(max(float(ch.changes.sum()) for ch in sums.channels.values()))
    curve, curves, usable = _combined(sums.channels, None)
    if not any(usable.values()):
        raise LatencyError(
            f"too little driving to see a latency: fewer than {MIN_CHANGES} command changes "
            "with measured motion after them in every channel"
        )
    latency = float(_peak(curve, lags, grid_s)[0])
    if not math.isfinite(latency):
        raise LatencyError(
            f"no peak within 0-{max_lag_s:g} s: the measured motion does not follow the "
            "commands within that delay (a wrong sign, or no motion at all)"
        )
    channels = {
        k: float(_peak(curves[k], lags, grid_s)[0]) if usable[k] else math.nan for k in CHANNELS
    }
    peak_index = int(np.argmin(np.abs(lags * grid_s - latency)))
    peak = float(curve[0, peak_index])
    if not peak >= MIN_PEAK:
        raise LatencyError(
            f"the measured motion hardly follows the commands (peak correlation {peak:.2f} < "
            f"{MIN_PEAK}): no latency to read from it"
        )

    sessions = []
    for i in range(len(logs)):
        mask = sums.session == i
        if not mask.any():
            sessions.append(math.nan)
            continue
        c, _, ok = _combined(_select(sums, mask), None)
        sessions.append(float(_peak(c, lags, grid_s)[0]) if any(ok.values()) else math.nan)

    n_blocks = sums.session.shape[0]
    spread = math.nan
    if n_blocks >= 2 and resamples >= 2:
        rng = np.random.default_rng(seed)
        picks = rng.integers(0, n_blocks, size=(resamples, n_blocks))
        weights = np.zeros((resamples, n_blocks))
        np.add.at(weights, (np.arange(resamples)[:, None], picks), 1.0)
        boot, _, _ = _combined(sums.channels, weights)
        lat = _peak(boot, lags, grid_s)
        lat = lat[np.isfinite(lat)]
        if lat.shape[0] >= 2:
            spread = float(np.std(lat, ddof=1))
    return LatencyEstimate(
        latency_s=latency,
        spread_s=spread,
        channels=channels,
        sessions=tuple(sessions),
        peak=peak,
        seconds=sums.seconds,
        changes=changes,
        resamples=resamples,
        block_s=block_s,
        grid_s=grid_s,
    )


# --- the runtime's side ----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ModelLatency:
    """The latency a model's training motion was shifted by, and where that was read."""

    latency_s: float
    method: str  # "fixed" (given to `automata train`) or the estimator's method
    spread_s: float | None  # when estimated
    source: str  # "metadata", or the card file it came from

    def line(self) -> str:
        spread = f" ± {self.spread_s * 1e3:.1f}" if self.spread_s is not None else ""
        return f"{self.latency_s * 1e3:.1f}{spread} ms ({self.method}, from the {self.source})"


def _finite_float(value: object) -> float | None:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def model_latency(
    metadata: Mapping[str, str], card: Mapping[str, Any] | None
) -> ModelLatency | None:
    """A model's latency from its ONNX metadata, else from its card (models exported before the
    metadata carried it); None when neither says."""
    value = _finite_float(metadata.get(META_LATENCY_S))
    if value is not None:
        return ModelLatency(
            value,
            metadata.get(META_LATENCY_METHOD, "fixed"),
            _finite_float(metadata.get(META_LATENCY_SPREAD_S)),
            "metadata",
        )
    data = card.get("data") if card is not None else None
    if not isinstance(data, Mapping):
        return None
    record = data.get("latency")
    if isinstance(record, Mapping) and _finite_float(record.get("value_s")) is not None:
        return ModelLatency(
            float(record["value_s"]),
            str(record.get("method", "fixed")),
            _finite_float(record.get("spread_s")),
            "card",
        )
    config = data.get("config")
    value = _finite_float(config.get("latency_s")) if isinstance(config, Mapping) else None
    return None if value is None else ModelLatency(value, "fixed", None, "card")


def read_model_latency(model_path: Path, metadata: Mapping[str, str]) -> ModelLatency | None:
    """``model_latency`` of a model file: its metadata, else the card beside it, if there."""
    card = None
    try:
        with open(mi.card_json_path(model_path), encoding="utf-8") as f:
            card = json.load(f)
    except (OSError, ValueError):  # no card copied along, or not one: the metadata must say
        card = None
    return model_latency(metadata, card if isinstance(card, dict) else None)


class _Ring:
    """The newest ``capacity`` (t, values) rows, preallocated; ``push`` writes one row."""

    __slots__ = ("_n", "t", "x")

    def __init__(self, capacity: int, width: int) -> None:
        self.t = np.zeros(capacity, dtype=np.int64)
        self.x = np.zeros((capacity, width))
        self._n = 0

    def push(self, t_ns: int, *values: float) -> None:
        i = self._n % self.t.shape[0]
        self.t[i] = t_ns
        self.x[i] = values
        self._n += 1

    def ordered(self) -> tuple[I64, Arr]:
        """Copies, oldest first."""
        cap = self.t.shape[0]
        if self._n <= cap:
            return self.t[: self._n].copy(), self.x[: self._n].copy()
        i = self._n % cap
        return np.roll(self.t, -i), np.roll(self.x, -i, axis=0)


class MotionHistory:
    """The newest commands and measurements, for the car's own latency.

    ``command`` (the control step), ``odometry`` and ``imu`` (listeners of the drivers' topics)
    each write one row of a preallocated ring: nothing allocates on the control loop's path.
    ``log()`` copies the last ``seconds`` out in time order; ``estimate_latency`` then runs on
    the copy, off the loop.
    """

    __slots__ = ("_cmd", "_imu", "_odom", "seconds")

    # Rings hold twice the nominal rate: a device faster than configured still fills the span.
    _HEADROOM = 2.0

    def __init__(self, seconds: float, *, command_hz: float, odom_hz: float, imu_hz: float):
        if not seconds > 0:
            raise ValueError(f"seconds: must be positive, got {seconds!r}")
        self.seconds = seconds

        def size(hz: float) -> int:
            return max(16, math.ceil(seconds * hz * self._HEADROOM))

        self._cmd = _Ring(size(command_hz), 2)
        self._odom = _Ring(size(odom_hz), 1)
        self._imu = _Ring(size(imu_hz), 1)

    def command(self, t_ns: int, speed: float, curvature: float) -> None:
        self._cmd.push(t_ns, speed, curvature)

    def odometry(self, sample: Odometry) -> None:
        self._odom.push(sample.t_host_ns, sample.speed)

    def imu(self, sample: ImuSample) -> None:
        self._imu.push(sample.t_host_ns, sample.gyro[2])

    def log(self) -> MotionLog:
        """The rings' contents within ``seconds`` of the newest command, oldest first."""
        ct, c = self._cmd.ordered()
        ot, o = self._odom.ordered()
        it, g = self._imu.ordered()
        if ct.shape[0]:
            start = int(ct[-1]) - round(self.seconds * 1e9)
            kc, ko, ki = ct >= start, ot >= start, it >= start
            ct, c, ot, o, it, g = ct[kc], c[kc], ot[ko], o[ko], it[ki], g[ki]
        return MotionLog.of(ct, c, ot, o[:, 0], it, g[:, 0])
