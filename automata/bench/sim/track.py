"""A race track for the bench: the driven path, the walls on both sides of it, the turn labels.

The path is the polyline through the route's nodes in lap order (closed: the lap ends where it
starts); it is what the planner follows and what ``locate`` measures progress and cross-track
error against. The drivable corridor is every point within ``corridor_width / 2`` of the path
or of the path smoothed along its length (a Gaussian of ``SMOOTHING`` m): the union of the two
Minkowski sums with a disc. The smoothed copy widens the corridor on the inside of corners,
where any car that follows the path cuts them; the polyline keeps the outside of corners
where the path puts it. Straight legs are bounded by two parallel walls, the outsides of
corners by arcs. Where legs came closer than the width, the corridors would merge and the
walls between them vanish; on the shipped tracks none do (a test checks it).

The width, ``CORRIDOR_WIDTH`` = 1.0 m wall to wall (0.36 m either side of the 0.281 m wide car
on the centre line), was chosen with a pure-pursuit test controller (carrot 1.3 m ahead on the
path) that assumes ideal kinematics, 2 laps x 3 seeds on the backyard terrain: at 1.6 m/s it
failed 0 of 48 turns, at 1.8 m/s 1, at 2.0 m/s 12, at 2.5 m/s 34 (T4-T7 nearly always),
mostly by understeering into the outer wall; the same controller with a known understeer
correction failed 1 at 2.0 m/s. 0.9 m made 1.6 m/s fail; 1.1 m changed little
(tests/bench/test_sim_track_difficulty.py keeps the 1.6 and 2.5 m/s ends of this). The
planner's sampled-arc baseline (LiDAR free paths, 2 laps x 2 seeds, 32 turns per speed)
failed 0 / 11 / 22 turns at 1.6 / 2.0 / 2.5 m/s with its carrot 1.3 m ahead, and 0 / 2 / 12
when its curvature was corrected for the mean understeer; with the carrot 1.0 m ahead it turns
in too late for T4 (two corners, 119 degrees, 1.3 m apart) and failed 10 / 15 / 23.

Walls are straight segments (arcs are split into pieces of at most ``ARC_STEP_RAD``) in one
array ``walls`` of shape (M, 4): ax, ay, bx, by, in metres in the map frame, each oriented so
that the corridor lies on its left (a ray from inside the corridor can only first hit a wall
from that side, which lets the LiDAR skip the others). Pure: the only I/O is reading the YAML
file in ``load_track``.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from automata.planning.route import Route

CORRIDOR_WIDTH = 1.0
"""Wall to wall, m. Why this value: see the module docstring."""

ARC_STEP_RAD = math.radians(10.0)  # 2.2 mm chord error at r = 0.5 m; fewer walls to ray-cast
SMOOTHING = 0.5
"""m: the corridor follows the path smoothed along its length by a Gaussian of this sd, as a
car that follows the path cuts its corners; see the module docstring."""
_CENTRE_STEP_M = 0.02  # resolution at which the path is smoothed
_CENTRE_TURN_RAD = math.radians(6.0)  # the smoothed centre's polyline: 1.4 mm off at r = 1 m
_CENTRE_MAX_LEG_M = 1.0
_CLIP_STEP_M = 0.005  # resolution at which the legs' walls are cut where corridors overlap
_REFINE_POINTS = 32  # a wall end found to (_CLIP_STEP_M / 31**4), about 5 nm
_REFINE_ROUNDS = 4
_MIN_LEG_M = 1e-6  # two lap entries at one place: the leg has no direction
_GRID_CELL_M = 0.25  # cell of the lookup grid of walls near a point (collision checks)


FloatArray = npt.NDArray[np.float64]
Wall = tuple[float, float, float, float]


class TrackError(ValueError):
    """A track file or description that cannot be used; the message names the key."""


@dataclass(frozen=True, slots=True)
class TurnLabel:
    """A labelled turn: its position (m, map frame) and the arc length ``s`` of its projection."""

    name: str
    x: float
    y: float
    s: float


@dataclass(frozen=True, slots=True)
class PathLocation:
    """Where a point is relative to the path: arc length ``s`` in [0, length) and the signed
    lateral offset ``offset`` (m, left of the driving direction positive)."""

    s: float
    offset: float
    segment: int


@dataclass(frozen=True, slots=True, eq=False)
class Track:
    """A closed track. Build with ``load_track`` or ``Track.build``."""

    name: str
    points: FloatArray  # (N+1, 2) path vertices in driving order, last == first
    cumulative: FloatArray  # (N+1,) arc length at each vertex
    turns: tuple[TurnLabel, ...]
    corridor_width: float
    centre: FloatArray  # (K+1, 2) the corridor's centre line: the path, smoothed
    walls: FloatArray  # (M, 4) wall segments ax, ay, bx, by
    _grid_origin: tuple[float, float]
    _grid_shape: tuple[int, int]
    _grid_cells: tuple[tuple[Wall, ...], ...]
    _all_walls: tuple[Wall, ...]
    _grid_radius: float
    _legs: tuple[tuple[float, float, float, float, float, float], ...]  # ax, ay, ex, ey, s0, len
    _starts: tuple[float, ...]  # arc length at the start of each leg

    @property
    def length(self) -> float:
        """Lap length along the path, m."""
        return float(self.cumulative[-1])

    @staticmethod
    def build(
        name: str,
        points: npt.ArrayLike,
        turns: Mapping[str, tuple[float, float]],
        corridor_width: float = CORRIDOR_WIDTH,
        smoothing: float = SMOOTHING,
        near_radius: float = 0.5,
    ) -> Track:
        """A track from closed path vertices (first == last), turn label positions and a width.

        ``near_radius`` is how far from a query point ``walls_near`` must be complete (the car's
        footprint reaches 0.46 m from the rear axle).
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 4:
            raise TrackError("lap: needs at least three distinct nodes and a closing node")
        if not np.allclose(pts[0], pts[-1]):
            raise TrackError("lap: must end at the node it starts from (a closed loop)")
        if not math.isfinite(corridor_width) or corridor_width <= 0.0:
            raise TrackError(f"corridor_width: must be a positive number, got {corridor_width}")
        legs = np.diff(pts, axis=0)
        lengths = np.hypot(legs[:, 0], legs[:, 1])
        if np.any(lengths < _MIN_LEG_M):
            i = int(np.argmin(lengths))
            raise TrackError(f"lap[{i + 1}]: repeats the previous node (a leg of zero length)")
        cumulative = np.concatenate(([0.0], np.cumsum(lengths)))
        centre = smoothed_centre(pts, smoothing)
        walls = _corridor_walls([pts, centre], corridor_width / 2.0)
        labels = []
        for label, (x, y) in turns.items():
            s, _, _ = _project(pts, cumulative, float(x), float(y))
            labels.append(TurnLabel(str(label), float(x), float(y), s))
        origin, shape, cells = _wall_grid(walls, near_radius)
        return Track(
            name=name,
            points=pts,
            cumulative=cumulative,
            turns=tuple(labels),
            corridor_width=float(corridor_width),
            centre=centre,
            walls=walls,
            _grid_origin=origin,
            _grid_shape=shape,
            _grid_cells=cells,
            _all_walls=tuple(_as_tuples(walls)),
            _grid_radius=near_radius,
            _legs=tuple(
                (float(a[0]), float(a[1]), float(d[0]), float(d[1]), float(s0), float(n))
                for a, d, s0, n in zip(pts[:-1], legs, cumulative[:-1], lengths, strict=True)
            ),
            _starts=tuple(cumulative[:-1].tolist()),
        )

    def point_at(self, s: float) -> tuple[float, float, float]:
        """The path point at arc length ``s`` (wrapped onto the lap): x, y, heading (rad)."""
        s = s % self.length
        i = int(np.searchsorted(self.cumulative, s, side="right")) - 1
        i = min(max(i, 0), len(self.points) - 2)
        a, b = self.points[i], self.points[i + 1]
        seg = float(self.cumulative[i + 1] - self.cumulative[i])
        t = (s - float(self.cumulative[i])) / seg
        x = float(a[0] + t * (b[0] - a[0]))
        y = float(a[1] + t * (b[1] - a[1]))
        return x, y, math.atan2(float(b[1] - a[1]), float(b[0] - a[0]))

    def locate(
        self, x: float, y: float, s_hint: float | None = None, window: float = 3.0
    ) -> PathLocation:
        """Project a point onto the path.

        With ``s_hint`` only the part of the path from ``s_hint - window/2`` to
        ``s_hint + window`` is searched, so a point where two legs pass close is put on the
        leg the car is driving; without it, or if nothing is in the window, the nearest leg.
        """
        if s_hint is None:
            s, offset, seg = _project(self.points, self.cumulative, x, y)
            return PathLocation(s, offset, seg)
        # The hot path (every simulator step): plain Python over the few legs in the window.
        length = self.length
        legs = self._legs
        lo = (s_hint - window / 2.0) % length
        i = min(max(bisect_right(self._starts, lo) - 1, 0), len(legs) - 1)
        best = (math.inf, 0.0, 0.0, 0)
        covered = legs[i][4] + legs[i][5] - lo
        for k in range(len(legs)):
            j = (i + k) % len(legs)
            ax, ay, ex, ey, s0, n = legs[j]
            t = ((x - ax) * ex + (y - ay) * ey) / (n * n)
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            dx, dy = ax + t * ex - x, ay + t * ey - y
            d2 = dx * dx + dy * dy
            if d2 < best[0]:
                best = (d2, s0 + t * n, ex * (y - ay) - ey * (x - ax), j)
            if k > 0:
                covered += n
            if covered >= 1.5 * window:
                break
        d2, s, cross, seg = best
        return PathLocation(s % length, math.copysign(math.sqrt(d2), cross), seg)

    def walls_near(self, x: float, y: float) -> tuple[Wall, ...]:
        """Every wall that passes within ``near_radius`` of (x, y) (and a few more)."""
        ox, oy = self._grid_origin
        nx, ny = self._grid_shape
        i = math.floor((x - ox) / _GRID_CELL_M)
        j = math.floor((y - oy) / _GRID_CELL_M)
        if 0 <= i < nx and 0 <= j < ny:
            return self._grid_cells[i * ny + j]
        return self._all_walls  # off the grid: all of them


def load_track(path: str | Path, corridor_width: float = CORRIDOR_WIDTH) -> Track:
    """Read a track YAML (nodes, edges, lap, turns), check it, build its walls."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise TrackError(f"{path}: cannot read: {e.strerror}") from e
    except yaml.YAMLError as e:
        raise TrackError(f"{path}: not valid YAML: {e}") from e
    try:
        return track_from_dict(raw, corridor_width, default_name=path.stem)
    except TrackError as e:
        raise TrackError(f"{path}: {e}") from e


def track_from_dict(
    raw: object, corridor_width: float = CORRIDOR_WIDTH, default_name: str = "track"
) -> Track:
    """A track from plain data in the shape of the track YAML files."""
    if not isinstance(raw, dict):
        raise TrackError("the top level: expected a mapping")
    nodes = _nodes(raw.get("nodes"))
    lap = raw.get("lap")
    if not isinstance(lap, list) or len(lap) < 4:
        raise TrackError("lap: expected a list of at least four node indices")
    for k, n in enumerate(lap):
        if isinstance(n, bool) or not isinstance(n, int) or n not in nodes:
            raise TrackError(f"lap[{k}]: {n!r} is not a node index")
    edges = raw.get("edges")
    if edges is not None:
        if not isinstance(edges, list):
            raise TrackError("edges: expected a list of [a, b] pairs")
        known = set()
        for k, e in enumerate(edges):
            if not (isinstance(e, list) and len(e) == 2):
                raise TrackError(f"edges[{k}]: expected [a, b]")
            known.add((e[0], e[1]))
            known.add((e[1], e[0]))
        for k in range(len(lap) - 1):
            if (lap[k], lap[k + 1]) not in known:
                raise TrackError(f"lap[{k + 1}]: {lap[k]} -> {lap[k + 1]} is not an edge")
    turns_raw = raw.get("turns", {})
    if not isinstance(turns_raw, dict):
        raise TrackError("turns: expected a mapping of label: [x, y]")
    turns = {str(k): _xy(v, f"turns.{k}") for k, v in turns_raw.items()}
    name = raw.get("name", default_name)
    return Track.build(str(name), [nodes[n] for n in lap], turns, corridor_width)


def _nodes(raw: object) -> dict[int, tuple[float, float]]:
    if not isinstance(raw, dict) or not raw:
        raise TrackError("nodes: expected a mapping of index: [x, y]")
    out = {}
    for k, v in raw.items():
        if isinstance(k, bool) or not isinstance(k, int):
            raise TrackError(f"nodes.{k}: the index must be a whole number")
        out[k] = _xy(v, f"nodes.{k}")
    return out


def _xy(raw: object, key: str) -> tuple[float, float]:
    if (
        not isinstance(raw, list | tuple)
        or len(raw) != 2
        or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in raw)
        or not all(math.isfinite(c) for c in raw)
    ):
        raise TrackError(f"{key}: expected [x, y] with two finite numbers")
    return float(raw[0]), float(raw[1])


def smoothed_centre(pts: FloatArray, sigma: float) -> FloatArray:
    """The closed polyline smoothed along its arc length with a Gaussian of ``sigma`` metres,
    as a polyline whose vertices turn by at most ``_CENTRE_TURN_RAD`` (and are at most
    ``_CENTRE_MAX_LEG_M`` apart)."""
    legs = np.diff(pts, axis=0)
    cumulative = np.concatenate(([0.0], np.cumsum(np.hypot(legs[:, 0], legs[:, 1]))))
    n = max(8, round(float(cumulative[-1]) / _CENTRE_STEP_M))
    s = np.arange(n) * (float(cumulative[-1]) / n)
    dense = np.stack([np.interp(s, cumulative, pts[:, 0]), np.interp(s, cumulative, pts[:, 1])], 1)
    if sigma > 0.0:
        half = min(math.ceil(3.0 * sigma / _CENTRE_STEP_M), n // 2 - 1)
        k = np.arange(-half, half + 1) * _CENTRE_STEP_M
        kernel = np.exp(-0.5 * (k / sigma) ** 2)
        kernel /= kernel.sum()
        wrapped = np.concatenate((dense[-half:], dense, dense[:half]), axis=0)
        dense = np.stack([np.convolve(wrapped[:, d], kernel, mode="valid") for d in (0, 1)], axis=1)
    # Keep a vertex where the heading has turned enough since the last one kept.
    step = np.diff(np.concatenate((dense, dense[:1])), axis=0)
    heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    keep = [0]
    for i in range(1, n):
        if (
            abs(heading[i] - heading[keep[-1]]) >= _CENTRE_TURN_RAD
            or (i - keep[-1]) * _CENTRE_STEP_M >= _CENTRE_MAX_LEG_M
        ):
            keep.append(i)
    out: FloatArray = np.concatenate((dense[keep], dense[:1]), axis=0)
    return out


def _project(
    pts: FloatArray,
    cumulative: FloatArray,
    x: float,
    y: float,
    hint: tuple[float, float] | None = None,
) -> tuple[float, float, int]:
    a = pts[:-1]
    e = pts[1:] - a
    seg_len2 = e[:, 0] ** 2 + e[:, 1] ** 2
    t = np.clip(((x - a[:, 0]) * e[:, 0] + (y - a[:, 1]) * e[:, 1]) / seg_len2, 0.0, 1.0)
    px = a[:, 0] + t * e[:, 0]
    py = a[:, 1] + t * e[:, 1]
    d2 = (px - x) ** 2 + (py - y) ** 2
    s_all = cumulative[:-1] + t * np.sqrt(seg_len2)
    if hint is not None:
        length = float(cumulative[-1])
        s_hint, window = hint
        ahead = (s_all - s_hint + window / 2.0) % length
        d2 = np.where(ahead <= 1.5 * window, d2, np.inf)
        if not np.isfinite(d2).any():
            d2 = (px - x) ** 2 + (py - y) ** 2
    i = int(np.argmin(d2))
    cross = e[i, 0] * (y - a[i, 1]) - e[i, 1] * (x - a[i, 0])
    offset = math.copysign(math.sqrt(float(d2[i])), float(cross))
    return float(s_all[i] % cumulative[-1]), offset, i


Legs = tuple[FloatArray, FloatArray]  # start points (L, 2) and direction vectors (L, 2)


def _legs_of(*paths: FloatArray) -> Legs:
    a = np.concatenate([p[:-1] for p in paths], axis=0)
    e = np.concatenate([np.diff(p, axis=0) for p in paths], axis=0)
    return a, e


def _segment_distance(px: FloatArray, py: FloatArray, legs: Legs) -> FloatArray:
    """Distance from each point to the nearest of the legs, shape of ``px``."""
    a, e = legs
    dx = px[:, None] - a[None, :, 0]
    dy = py[:, None] - a[None, :, 1]
    t = np.clip((dx * e[:, 0] + dy * e[:, 1]) / (e[:, 0] ** 2 + e[:, 1] ** 2), 0.0, 1.0)
    d2 = (dx - t * e[:, 0]) ** 2 + (dy - t * e[:, 1]) ** 2
    dist: FloatArray = np.sqrt(d2.min(axis=1))
    return dist


Curve = Callable[[FloatArray], FloatArray]  # t in [0, 1] (n,) -> points (n, 2)


def _corridor_walls(paths: list[FloatArray], half: float) -> FloatArray:
    """The boundary of {p : dist(p, any of the closed paths) <= half} as segments.

    Candidate boundary pieces are the legs' offset lines and, at each corner, the arc around
    the vertex on the outer side. A piece is kept where it is not inside another leg's
    corridor; where it enters one, the cut is placed exactly (``_kept_spans``), so walls meet
    without gaps a ray could slip through.
    """
    every = _legs_of(*paths)
    tol = half * (1.0 - 1e-6)
    walls: list[FloatArray] = []
    for pts in paths:
        n_legs = len(pts) - 1
        legs = np.diff(pts, axis=0)
        lengths = np.hypot(legs[:, 0], legs[:, 1])
        unit = legs / lengths[:, None]
        normal = np.stack([-unit[:, 1], unit[:, 0]], axis=1)  # left of the driving direction
        for i in range(n_legs):
            for side in (1.0, -1.0):
                # Oriented with the corridor on the left: the left wall runs against the path.
                off = side * half * normal[i]
                p, q = (
                    (pts[i + 1] + off, pts[i] + off)
                    if side > 0
                    else (pts[i] + off, pts[i + 1] + off)
                )
                for t0, t1 in _kept_spans(_line(p, q), float(lengths[i]), every, tol):
                    a, b = p + (q - p) * t0, p + (q - p) * t1
                    walls.append(np.array([[a[0], a[1], b[0], b[1]]]))
        for i in range(n_legs):
            # The outer side of the corner at the vertex ending leg i: an arc around the
            # vertex from this leg's normal to the next one's, on the side the path turns from.
            j = (i + 1) % n_legs
            cross = unit[i, 0] * unit[j, 1] - unit[i, 1] * unit[j, 0]
            turn = math.atan2(float(cross), float(unit[i] @ unit[j]))
            if abs(turn) < 1e-9:
                continue
            side = -1.0 if turn > 0 else 1.0  # left turn: the outer wall is on the right
            start = math.atan2(side * normal[i, 1], side * normal[i, 0])
            # Counter-clockwise around the vertex keeps the corridor on the left.
            a0, sweep = (start, turn) if turn > 0 else (start + turn, -turn)
            arc = _arc(pts[i + 1], half, a0, sweep)
            for t0, t1 in _kept_spans(arc, half * sweep, every, tol):
                n = max(1, math.ceil((t1 - t0) * sweep / ARC_STEP_RAD))
                ends = arc(t0 + (t1 - t0) * np.arange(n + 1) / n)
                walls.append(np.concatenate((ends[:-1], ends[1:]), axis=1))
    return np.concatenate(walls, axis=0) if walls else np.zeros((0, 4))


def _line(p: FloatArray, q: FloatArray) -> Curve:
    def at(t: FloatArray) -> FloatArray:
        out: FloatArray = p[None, :] + (q - p)[None, :] * t[:, None]
        return out

    return at


def _arc(centre: FloatArray, radius: float, a0: float, sweep: float) -> Curve:
    def at(t: FloatArray) -> FloatArray:
        ang = a0 + sweep * t
        out: FloatArray = np.stack(
            [centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)], axis=1
        )
        return out

    return at


def _kept_spans(curve: Curve, length: float, legs: Legs, tol: float) -> list[tuple[float, float]]:
    """The parameter intervals of ``curve`` that lie outside every leg's corridor.

    Sampled every ``_CLIP_STEP_M``; an interval's end inside (0, 1) is refined to where the
    curve crosses into a corridor (found by repeatedly sampling the bracket).
    """
    n = max(1, math.ceil(length / _CLIP_STEP_M))
    mid = (np.arange(n) + 0.5) / n
    pts = curve(mid)
    kept = _segment_distance(pts[:, 0], pts[:, 1], legs) >= tol
    edges = np.flatnonzero(np.diff(np.concatenate(([0], kept.astype(np.int8), [0]))))
    spans = []
    for lo, hi in zip(edges[0::2], edges[1::2], strict=True):
        t0 = 0.0 if lo == 0 else _crossing(curve, (lo - 0.5) / n, (lo + 0.5) / n, legs, tol)
        t1 = 1.0 if hi == n else _crossing(curve, (hi + 0.5) / n, (hi - 0.5) / n, legs, tol)
        spans.append((t0, t1))
    return spans


def _crossing(curve: Curve, t_out: float, t_in: float, legs: Legs, tol: float) -> float:
    """The parameter between t_out (inside a corridor) and t_in (outside) where it emerges.

    Refines the bracket by sampling it (``_REFINE_POINTS`` at a time, ``_REFINE_ROUNDS``
    times): a few vectorised calls instead of dozens of scalar bisection steps.
    """
    for _ in range(_REFINE_ROUNDS):
        t = np.linspace(t_out, t_in, _REFINE_POINTS)
        p = curve(t)
        inside = _segment_distance(p[:, 0], p[:, 1], legs) < tol
        k = int(np.flatnonzero(inside).max())  # t[0] is inside, t[-1] is not
        t_out, t_in = float(t[k]), float(t[k + 1])
    return t_in


def _as_tuples(walls: FloatArray) -> list[Wall]:
    return [(a, b, c, d) for a, b, c, d in walls.tolist()]


def _wall_grid(
    walls: FloatArray, radius: float
) -> tuple[tuple[float, float], tuple[int, int], tuple[tuple[Wall, ...], ...]]:
    lo = walls[:, :2].min(axis=0).tolist()
    lo = [min(lo[0], float(walls[:, 2].min())), min(lo[1], float(walls[:, 3].min()))]
    hi = [max(float(walls[:, 0].max()), float(walls[:, 2].max())) + radius]
    hi.append(max(float(walls[:, 1].max()), float(walls[:, 3].max())) + radius)
    origin = (lo[0] - radius, lo[1] - radius)
    nx = math.ceil((hi[0] - origin[0]) / _GRID_CELL_M)
    ny = math.ceil((hi[1] - origin[1]) / _GRID_CELL_M)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    cx = origin[0] + (ii.ravel() + 0.5) * _GRID_CELL_M
    cy = origin[1] + (jj.ravel() + 0.5) * _GRID_CELL_M
    reach = radius + _GRID_CELL_M * math.sqrt(0.5)  # anywhere in the cell, plus the radius
    a = walls[:, :2]
    e = walls[:, 2:] - a
    dx = cx[:, None] - a[None, :, 0]
    dy = cy[:, None] - a[None, :, 1]
    t = np.clip(
        (dx * e[:, 0] + dy * e[:, 1]) / np.maximum(e[:, 0] ** 2 + e[:, 1] ** 2, 1e-12), 0, 1
    )
    near = (dx - t * e[:, 0]) ** 2 + (dy - t * e[:, 1]) ** 2 <= reach**2
    rows = _as_tuples(walls)
    cells = tuple(tuple(rows[k] for k in np.flatnonzero(row)) for row in near)
    return origin, (nx, ny), cells


# --- points of the route ---------------------------------------------------------------

# Where the faults go, from the route's geometry (``positions``): its curvature smoothed over
# the 0.5 m a car cuts corners by (the track's own SMOOTHING), a straight where it stays
# under STRAIGHT_CURVATURE, a turn where it exceeds TURN_CURVATURE.
CURVATURE_STEP_M = 0.05
CURVATURE_SMOOTHING_M = 0.5
STRAIGHT_CURVATURE = 0.15  # 1/m: a radius over 6.7 m, straight for a 1/10 car
TURN_CURVATURE = 0.5  # 1/m: a radius under 2 m


@dataclass(frozen=True, slots=True)
class Position:
    """Where a fault is injected: ``s`` m along the route's path."""

    name: str
    s: float


def positions(route: Route) -> tuple[Position, Position]:
    """The middle of the route's longest straight and the sharpest point of the next turn."""
    kappa = smoothed_curvature(route)
    n = kappa.size
    straight = np.abs(kappa) < STRAIGHT_CURVATURE
    if straight.all() or not straight.any():
        raise ValueError(f"route {route.name!r} has no straight between turns")
    # Runs of straight samples around the closed path, starting just after a turn.
    first_turn = int(np.argmin(straight))
    order = (np.arange(n) + first_turn) % n
    best_start, best_len, run_start, run_len = 0, 0, 0, 0
    for k, i in enumerate(order):
        if straight[i]:
            if run_len == 0:
                run_start = k
            run_len += 1
            if run_len > best_len:
                best_start, best_len = run_start, run_len
        else:
            run_len = 0
    mid = order[(best_start + best_len // 2) % n]
    end = best_start + best_len
    # The turn that ends the straight: from its end to where the curvature falls back.
    sharp = np.abs(kappa[order]) >= TURN_CURVATURE
    if not sharp.any():
        raise ValueError(f"route {route.name!r} has no turn sharper than {TURN_CURVATURE} 1/m")
    k = end
    while not sharp[k % n]:
        k += 1
    peak = k
    while sharp[k % n] and k < end + n:
        if abs(kappa[order[k % n]]) > abs(kappa[order[peak % n]]):
            peak = k
        k += 1
    return (
        Position("straight", float(mid) * CURVATURE_STEP_M),
        Position("turn", float(order[peak % n]) * CURVATURE_STEP_M),
    )


def smoothed_curvature(route: Route) -> np.ndarray:
    """1/m every CURVATURE_STEP_M along the closed route, smoothed (Gaussian, circular)."""
    n = int(route.length / CURVATURE_STEP_M)
    s = np.arange(n) * CURVATURE_STEP_M
    heading = np.array([route.point_at(float(x)).heading for x in s])
    turn = np.angle(np.exp(1j * (np.roll(heading, -1) - heading)))  # wrapped to (-pi, pi]
    sigma = CURVATURE_SMOOTHING_M / CURVATURE_STEP_M
    offsets = np.arange(n) - n // 2
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    kernel = np.roll(kernel / kernel.sum(), -(n // 2))
    smoothed = np.real(np.fft.ifft(np.fft.fft(turn) * np.fft.fft(kernel)))
    return smoothed / CURVATURE_STEP_M
