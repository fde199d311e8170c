"""Failed turns: the body touching a wall, or the car stuck; whom to blame; where to restart.

As the paper's operators did: a failure is attributed to the nearest turn label, and the car is
put back on the path after that turn, at rest, heading along the path, and the lap goes on.
"Nearest" is measured along the path (between the car's and the labels' projections onto it),
not straight across: on the backyard track node 13, where the T6 hairpin hands over to T7, is
nearer the T1 label straight across the infield than any label along the road. "After the
turn" is the middle of the longest straight piece between that turn's label and the next one
(``restart_after``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final, Literal

from automata.bench.sim.car_model import CarParams, CarState
from automata.bench.sim.track import Track, TurnLabel

STUCK_SPEED = 0.1  # m/s: slower than this counts as not moving
STUCK_SECONDS = 2.0  # s not moving before it is a failure (the definition)

FailureKind = Literal["collision", "stuck"]


# Collecting, the car stands still on purpose (a drawn speed near 0, a stop for a blocked arc,
# then a fresh draw): only this long at rest is the collector stuck, reported as a failure.
COLLECT_STUCK_S: Final = 30.0


@dataclass(frozen=True, slots=True)
class Footprint:
    """The car's body as a box in the base frame: x from -rear_overhang to length-rear_overhang."""

    length: float = 0.535
    width: float = 0.281
    rear_overhang: float = 0.1055

    @staticmethod
    def of(car: CarParams) -> Footprint:
        return Footprint(car.length, car.width, car.rear_overhang)


def touches_wall(
    walls: Iterable[tuple[float, float, float, float]],
    fp: Footprint,
    x: float,
    y: float,
    theta: float,
) -> bool:
    """Whether the body at pose (x, y, theta) overlaps any wall segment (ax, ay, bx, by).

    Separating-axis test of each segment against the box, in the box's frame. Plain Python:
    a handful of nearby walls per call, where numpy's per-call overhead would dominate.
    """
    c, s = math.cos(theta), math.sin(theta)
    hx = fp.length / 2.0
    hy = fp.width / 2.0
    cx = x + (hx - fp.rear_overhang) * c
    cy = y + (hx - fp.rear_overhang) * s
    for ax, ay, bx, by in walls:
        dx0, dy0, dx1, dy1 = ax - cx, ay - cy, bx - cx, by - cy
        px0, py0 = dx0 * c + dy0 * s, dy0 * c - dx0 * s
        px1, py1 = dx1 * c + dy1 * s, dy1 * c - dx1 * s
        if (px0 > hx and px1 > hx) or (px0 < -hx and px1 < -hx):
            continue
        if (py0 > hy and py1 > hy) or (py0 < -hy and py1 < -hy):
            continue
        nx, ny = py0 - py1, px1 - px0  # the segment's normal
        if abs(nx * px0 + ny * py0) > hx * abs(nx) + hy * abs(ny):
            continue
        return True
    return False


class StuckDetector:
    """True once the speed has stayed below ``min_speed`` for ``seconds`` (time in ns)."""

    def __init__(self, min_speed: float = STUCK_SPEED, seconds: float = STUCK_SECONDS) -> None:
        self._min_speed = min_speed
        self._limit_ns = round(seconds * 1e9)
        self._slow_since: int | None = None

    def rearm(self, t_ns: int) -> None:
        """Start counting afresh (after a reset the car is at rest on purpose)."""
        self._slow_since = t_ns

    def update(self, t_ns: int, speed: float) -> bool:
        if abs(speed) >= self._min_speed:
            self._slow_since = None
            return False
        if self._slow_since is None:
            self._slow_since = t_ns
        return t_ns - self._slow_since >= self._limit_ns


@dataclass(frozen=True, slots=True)
class RestartPoint:
    """Where the car is put back after a failure: on the path, heading along it."""

    x: float
    y: float
    theta: float
    s: float


@dataclass(frozen=True, slots=True)
class Failure:
    """A failed turn: when, what, which turn, where the car was and where it restarts."""

    t_ns: int
    kind: FailureKind
    turn: str
    x: float
    y: float
    theta: float
    restart: RestartPoint


def nearest_turn_along(track: Track, s: float) -> TurnLabel:
    """The turn label whose projection onto the path is nearest to arc length ``s``."""
    if not track.turns:
        raise ValueError(f"track {track.name!r} has no turn labels to blame")
    length = track.length

    def gap(t: TurnLabel) -> float:
        d = (t.s - s) % length
        return min(d, length - d)

    return min(track.turns, key=gap)


def restart_after(track: Track, turn: TurnLabel) -> RestartPoint:
    """Where to restart after a failure at ``turn``: the middle of the longest piece of one leg
    of the path between this turn's label and the next label (projections onto the path).

    A leg rather than simply the midpoint between the labels: the midpoint can fall just
    before a sharp corner (on the backyard track, the exit of the T6 hairpin), where a car
    starting from rest has no room to line up.
    """
    ordered = sorted(track.turns, key=lambda t: t.s)
    k = next(i for i, t in enumerate(ordered) if t.name == turn.name)
    nxt = ordered[(k + 1) % len(ordered)]
    length = track.length
    gap = (nxt.s - turn.s) % length or length
    lo, hi = turn.s, turn.s + gap
    best = (-1.0, lo + gap / 2.0)
    cum = track.cumulative
    for lap in (0.0, length):  # the interval may wrap past the end of the lap
        for i in range(len(cum) - 1):
            a = max(lo, float(cum[i]) + lap)
            b = min(hi, float(cum[i + 1]) + lap)
            if b - a > best[0]:
                best = (b - a, (a + b) / 2.0)
    s = best[1] % length
    x, y, heading = track.point_at(s)
    return RestartPoint(x, y, heading, s)


class FailureMonitor:
    """Checks the car after each simulator step; one instance per run."""

    def __init__(
        self,
        track: Track,
        footprint: Footprint,
        stuck: StuckDetector | None = None,
    ) -> None:
        self._track = track
        self._fp = footprint
        self._stuck = stuck or StuckDetector()
        self._restarts = {t.name: restart_after(track, t) for t in track.turns}

    def rearm(self, t_ns: int) -> None:
        self._stuck.rearm(t_ns)

    def check(self, t_ns: int, s: CarState, s_path: float) -> Failure | None:
        """A failure if the car touches a wall or has been stuck too long, else None.

        ``s_path`` is the car's arc length on the path (the simulator follows it).
        """
        kind: FailureKind | None = None
        if touches_wall(self._track.walls_near(s.x, s.y), self._fp, s.x, s.y, s.theta):
            kind = "collision"
        elif self._stuck.update(t_ns, s.speed):
            kind = "stuck"
        if kind is None:
            return None
        turn = nearest_turn_along(self._track, s_path)
        return Failure(t_ns, kind, turn.name, s.x, s.y, s.theta, self._restarts[turn.name])
