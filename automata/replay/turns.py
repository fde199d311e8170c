"""The turns of a route, found from its curvature, named by its turn labels.

A replay reports per turn, so the route's path is cut into turn zones: where the path's
heading, smoothed over ``SMOOTH_M``, changes faster than ``TURN_CURVATURE`` 1/m, joined when
closer than ``MERGE_M``, kept when it turns by at least ``MIN_TURN_RAD``. A zone takes the name
of the route's turn labels (``turns:`` in the route file, as the bench's tracks have) whose
projection is nearest along the path (several stretches nearest one label are one turn), as the
bench blames a failure on the nearest label; on a route without labels a zone is named by
where it starts. Pure: the route in, the zones out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from automata.planning.route import Route

DS_M: Final = 0.05  # the path is sampled this finely
# Heading changes are averaged over a metre: the polyline's corners become arcs of a car's
# size, and the small kinks of a hand-made route do not split a turn.
SMOOTH_M: Final = 1.0
# Turning faster than this (a radius under 4 m) is a turn; the straights of a 1/10 track's
# route bend far less.
TURN_CURVATURE: Final = 0.25
MERGE_M: Final = 0.5  # two turning stretches closer than this are one turn
MIN_TURN_RAD: Final = math.radians(20.0)  # less is a kink, not a turn


@dataclass(frozen=True, slots=True)
class TurnZone:
    """A turn of the route: where it is on the path and how far it turns."""

    label: str
    start_s: float  # m along the path, in [0, length)
    end_s: float  # m, > start_s; beyond the length when the zone wraps over the start line
    heading_change: float  # rad, left positive

    def contains(self, s: float, length: float) -> bool:
        """Whether the path position ``s`` lies in the zone (wrapping on a closed route)."""
        return self.start_s <= s <= self.end_s or self.start_s <= s + length <= self.end_s


def turn_zones(route: Route) -> tuple[TurnZone, ...]:
    """The route's turns in driving order."""
    length = route.length
    n = max(8, round(length / DS_M))
    ds = length / n
    s = np.arange(n) * ds
    heading = np.unwrap([route.point_at(float(x)).heading for x in s])
    if route.closed:
        # Heading change per sample, across the start line too.
        step = np.diff(np.concatenate([heading, [heading[0] + _lap_turn(heading)]]))
    else:
        step = np.append(np.diff(heading), 0.0)
    w = max(1, round(SMOOTH_M / ds))
    kernel = np.ones(w) / (w * ds)
    if route.closed:
        padded = np.concatenate([step[-w:], step, step[:w]])
        curvature = np.convolve(padded, kernel, "same")[w:-w]
    else:
        curvature = np.convolve(step, kernel, "same")
    runs = _runs(np.abs(curvature) > TURN_CURVATURE, route.closed)
    runs = _merge(runs, round(MERGE_M / ds), n, route.closed)
    zones: list[TurnZone] = []
    for a, b in runs:  # sample indices, b exclusive, b may exceed n when wrapping
        change = float(np.sum(step[np.arange(a, b) % n]))
        if abs(change) < MIN_TURN_RAD:
            continue
        start, end = a * ds, b * ds
        label = _nearest_label(route, start, end) or f"at {start:.1f} m"
        if zones and zones[-1].label == label:  # one labelled turn in several stretches
            last = zones.pop()
            zones.append(TurnZone(label, last.start_s, end, last.heading_change + change))
        else:
            zones.append(TurnZone(label, start, end, change))
    return tuple(zones)


def _lap_turn(heading: np.ndarray) -> float:
    """A closed route's heading change over one lap: a whole number of turns (2 pi each)."""
    total = float(heading[-1] - heading[0])
    return 2.0 * math.pi * round(total / (2.0 * math.pi))


def _runs(mask: np.ndarray, closed: bool) -> list[tuple[int, int]]:
    n = mask.shape[0]
    if not mask.any():
        return []
    if mask.all():
        return [(0, n)]
    edges = np.diff(mask.astype(np.int8))
    starts = [int(i) + 1 for i in np.flatnonzero(edges == 1)]
    ends = [int(i) + 1 for i in np.flatnonzero(edges == -1)]
    if mask[0]:
        starts.insert(0, 0)
    if mask[-1]:
        ends.append(n)
    runs = list(zip(starts, ends, strict=True))
    if closed and mask[0] and mask[-1] and len(runs) > 1:
        first = runs.pop(0)
        last = runs.pop()
        runs.append((last[0], first[1] + n))  # one run over the start line
    return runs


def _merge(runs: list[tuple[int, int]], gap: int, n: int, closed: bool) -> list[tuple[int, int]]:
    runs = sorted(runs)
    out: list[tuple[int, int]] = []
    for a, b in runs:
        if out and a - out[-1][1] < gap:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    if closed and len(out) > 1 and out[0][0] + n - out[-1][1] < gap:
        first = out.pop(0)
        last = out.pop()
        out.append((last[0], first[1] + n))
    return out


def _nearest_label(route: Route, start: float, end: float) -> str | None:
    """The route's turn label nearest the stretch [start, end] along the path, as the bench
    blames a failure on the nearest label (``automata.bench.sim.failures``)."""
    length = route.length
    best: tuple[float, str] | None = None
    for turn in route.turns:
        shifts = (0.0, length, -length) if route.closed else (0.0,)
        d = min(max(start - (turn.s + k), (turn.s + k) - end, 0.0) for k in shifts)
        if best is None or d < best[0]:
            best = (d, turn.label)
    return None if best is None else best[1]


def zone_at(zones: tuple[TurnZone, ...], s: float, length: float) -> TurnZone | None:
    """The turn zone the path position ``s`` is in, if any."""
    for z in zones:
        if z.contains(s, length):
            return z
    return None
