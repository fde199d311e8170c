"""Whether the car can drive a given arc at a given speed: its free path against the newest scan.

The baseline evaluates its own fixed set of sampled arcs; a collector commands arcs of its own
(a random curvature, the planner's plus a perturbation) and must check those exactly. This is
the planner's free-path function (``FreePath``: the car's rectangle plus
``controller.obstacle_margin`` swept along the arc) for any curvature, with the baseline's
stopping rule, plus the car's reaction: an arc is clear at speed v when its free path holds the
distance covered in one control period and the ``reaction_time`` at v, the braking distance
v^2 / (2 max_decel) and ``controller.stop_margin``.
``band_free_path`` checks the arcs between the one the car is driving and the one commanded:
the stop is driven from one towards the other.
Pure: the scan is an argument; the only state is a small cache of arc geometry.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from automata.config import CarConfig, ControllerConfig
from automata.messages import Scan
from automata.planning.free_path import Footprint, FreePath
from automata.planning.scan_points import ScanPoints
from automata.planning.speed_profile import stopping_distance

F64 = npt.NDArray[np.float64]

_HORIZON_SLACK_M = 0.25  # looked for beyond what the fastest stop needs (as the baseline)
# Arc sets whose geometry is kept (least recently used out): a random curvature is held for a
# whole hold and a perturbed planner arc repeats while the planner's choice and the driven
# arc's grid cell do; building one costs ~0.1 ms, keeping one ~30 kB.
_CACHED_ARC_SETS = 512
BAND_ARCS = 6  # arcs checked from the driven to the commanded one (they cost as much as one)
# The share by which the driven arc is widened (made straighter) at the band's far end.
BAND_WIDENING = 0.25
BAND_STEP = 0.02  # 1/m: the grid the driven ones are put on (the gyro's noise is below it)


class ArcClearance:
    """Free paths of arbitrary arcs for one car; ``clear`` applies the stopping rule."""

    __slots__ = (
        "_body",
        "_cache",
        "_envelope",
        "_scan_points",
        "dt",
        "horizon",
        "max_decel",
        "mount_x",
        "reaction_time",
        "stop_margin",
    )

    def __init__(
        self,
        car: CarConfig,
        controller: ControllerConfig,
        *,
        mount_x: float,
        reaction_time: float = 0.0,
    ) -> None:
        """``mount_x``: the LiDAR's position ahead of the rear axle (``LidarConfig.mount_x``);
        ``reaction_time``: s from a brake command to braking at max decel."""
        self._body = Footprint.of_car(car.length, car.width, car.rear_overhang, 0.0)
        self._envelope = Footprint.of_car(
            car.length, car.width, car.rear_overhang, controller.obstacle_margin
        )
        self.max_decel = car.max_decel
        self.stop_margin = controller.stop_margin
        self.dt = 1.0 / controller.rate_hz
        if not reaction_time >= 0.0:
            raise ValueError(f"reaction_time must be >= 0, got {reaction_time!r}")
        self.reaction_time = reaction_time
        self.mount_x = mount_x
        self.horizon = self.need(max(car.max_speed, 0.0)) + _HORIZON_SLACK_M
        self._cache: dict[tuple[float, ...], FreePath] = {}
        self._scan_points = ScanPoints(mount_x)

    def need(self, speed: float) -> float:
        """Free path (m) the car needs at ``speed``: one period's and the reaction's travel,
        the braking, the margin."""
        v = max(speed, 0.0)
        return (
            v * (self.dt + self.reaction_time)
            + stopping_distance(v, self.max_decel)
            + self.stop_margin
        )

    def speed_limit(self, free_path: float) -> float:
        """The highest speed whose stop fits in ``free_path`` (m): the inverse of ``need``."""
        room = free_path - self.stop_margin
        if not room > 0.0:
            return 0.0
        t, a = self.dt + self.reaction_time, self.max_decel
        return a * (math.sqrt(t * t + 2.0 * room / a) - t)

    def free_paths(self, curvatures: Sequence[float], scan: Scan | None) -> F64:
        """Free path (m, capped at ``horizon``) along each arc; 0 for all without a scan.

        No scan is no knowledge: every arc is blocked, never free.
        """
        if scan is None:
            return np.zeros(len(curvatures))
        key = tuple(float(c) for c in curvatures)
        free_path = self._cache.pop(key, None)
        if free_path is None:
            if len(self._cache) >= _CACHED_ARC_SETS:
                del self._cache[next(iter(self._cache))]  # the least recently used
            free_path = FreePath(
                np.asarray(key), body=self._body, envelope=self._envelope, horizon=self.horizon
            )
        self._cache[key] = free_path  # (re)inserted last: the most recently used
        x, y = self._points(scan)
        return free_path.compute(x, y)

    def free_path(self, curvature: float, scan: Scan | None) -> float:
        """Free path (m) along one arc."""
        return float(self.free_paths((curvature,), scan)[0])

    def band_free_path(
        self,
        commanded: float,
        driven: float | None,
        scan: Scan | None,
        *,
        limits: tuple[float, float],
    ) -> float:
        """Free path (m) of the stop from the arc ``driven`` now towards ``commanded``.

        The car turns from the arc it is on to the one commanded while it stops, so the stop
        is clear only if every arc between them is: the shortest free path among
        ``BAND_ARCS`` arcs from one to the other (the driven ones on a ``BAND_STEP`` grid,
        so that their geometry is reused). Without ``driven``, the commanded arc's alone.
        ``limits``: the curvatures the car can steer (a noisy driven arc is clipped to them).
        """
        lo, hi = limits
        commanded = min(max(commanded, lo), hi)
        if driven is None:
            return self.free_path(commanded, scan)
        driven = min(max(driven, lo), hi)
        # The car may yet run wider than it does now (understeer grows as it turns in).
        wider = driven * (1.0 - BAND_WIDENING)
        first, last = min(commanded, driven, wider), max(commanded, driven, wider)
        arcs = {commanded}
        for k in range(BAND_ARCS):
            c = first + (last - first) * k / (BAND_ARCS - 1)
            arcs.add(min(max(round(c / BAND_STEP) * BAND_STEP, lo), hi))
        return float(np.min(self.free_paths(sorted(arcs), scan)))

    def stops_within(self, speed: float, free_path: float) -> bool:
        """Whether a car going ``speed`` stops within ``free_path`` by the stopping rule."""
        return math.isfinite(free_path) and self.need(speed) <= free_path + 1e-9

    def clear(self, curvature: float, speed: float, scan: Scan | None) -> tuple[bool, float]:
        """(whether the arc is clear at ``speed``, its free path in m)."""
        free = self.free_path(curvature, scan)
        return self.stops_within(speed, free), free

    def _points(self, scan: Scan) -> tuple[F64, F64]:
        """The scan's returns in the base frame (NaN where a beam saw nothing)."""
        return self._scan_points.of(scan)


# Among arcs whose free paths tie (an open field; or all 0 beside a wall), the one nearest the
# curvature driven: m of free path given up per 1/m of steering change, below any that matters.
_NEARER_PREFERENCE = 1e-3


def freest_arc(curvatures: F64, free_paths: F64, near: float) -> float:
    """The arc with the longest free path, the nearest to ``near`` among equals: where to
    brake when no arc holds the stop (never a swerve to the first arc of a blocked set)."""
    score = free_paths - _NEARER_PREFERENCE * np.abs(curvatures - near)
    return float(curvatures[int(np.argmax(score))])
