"""Failures at equal pace: a controller's failed turns against the baseline's at the same lap time.

A controller can fail fewer turns than the baseline by driving slower than asked. The baseline's
failed turns fall as its lap time grows (lower target speeds), so its laps over the target
speeds trace a line of failures against lap time; a controller is judged against that line at
its own lap times: ``baseline_at(times, failures, t)`` is the baseline's failures interpolated
to the lap time ``t``. Past either end the line is held at its end. Past the baseline's
fastest lap that counts the baseline's failures at that pace low, so a faster controller is not
flattered (``faster``); past its slowest it counts them high, which would flatter a slower one,
so those speeds are reported (``slower``).

Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class EqualPace:
    """A controller's failed turns and the baseline's at the controller's lap times."""

    failures: float  # the controller's, summed over its target speeds
    baseline: float  # the baseline's at the same lap times, summed
    faster: int  # target speeds whose lap time is shorter than the baseline's shortest
    slower: int  # target speeds whose lap time is longer than the baseline's longest

    @property
    def ratio(self) -> float | None:
        """The controller's failures over the baseline's at equal pace (None: the baseline
        fails none there)."""
        return self.failures / self.baseline if self.baseline > 0.0 else None


def baseline_at(times: Sequence[float], failures: Sequence[float], t: float) -> float:
    """The baseline's failures at lap time ``t``, linear between its laps' (time, failures)
    points; NaN when there is no finite point or ``t`` is not finite."""
    pairs = zip(times, failures, strict=True)
    pts = sorted((a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b))
    if not pts or not math.isfinite(t):
        return math.nan
    xs, ys = zip(*pts, strict=True)
    return float(np.interp(t, xs, ys))


def equal_pace(
    times: Sequence[float],
    failures: Sequence[float],
    base_times: Sequence[float],
    base_failures: Sequence[float],
) -> EqualPace:
    """A controller's (lap time, failed turns) per target speed against the baseline's line."""
    finite = [t for t in base_times if math.isfinite(t)]
    lo, hi = (min(finite), max(finite)) if finite else (math.nan, math.nan)
    mine = 0.0
    theirs = 0.0
    faster = slower = 0
    for t, f in zip(times, failures, strict=True):
        b = baseline_at(base_times, base_failures, t)
        if not math.isfinite(b) or not math.isfinite(f):
            continue
        mine += f
        theirs += b
        faster += t < lo
        slower += t > hi
    return EqualPace(mine, theirs, faster, slower)
