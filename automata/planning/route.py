"""The global route: a polyline through named nodes, parameterised by arc length.

``Route.point_at(s)`` is the paper's Pi(s); ``Route.advance`` is rho(x): the projection of a
position onto the path, searched only in a window ahead of the previous progress so that it
never jumps to another leg where the track passes close to itself. ``Route.carrot`` is
Pi(rho(x) + Delta). Progress is an unwrapped arc length (it keeps growing lap after lap), so
lap counting is a division. Pure: no clock, no I/O apart from reading the YAML file.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from automata.config import ControllerConfig, RouteConfig

TRACKS_DIR = Path(__file__).resolve().parent.parent / "tracks"
"""The routes shipped with the package (``automata/tracks/*.yaml``)."""

_MIN_SEGMENT_M = 1e-6  # a shorter leg has no direction: two lap entries at the same place


class RouteError(ValueError):
    """A route file or description that cannot be used; the message names the key."""


@dataclass(frozen=True, slots=True)
class PathPoint:
    """A point of the path: position (m, map frame), heading of the path there (rad), s (m)."""

    x: float
    y: float
    heading: float
    s: float


@dataclass(frozen=True, slots=True)
class Turn:
    """A labelled turn of the track and the arc length of its projection onto the path."""

    label: str
    x: float
    y: float
    s: float


@dataclass(frozen=True, slots=True)
class Progress:
    """Where the car is along the route.

    ``distance`` is the unwrapped arc length travelled along the route (monotone; it keeps
    growing over laps; it starts in [-L/2, L/2) on a closed route, so a start just behind the
    start line is a run-up, not a lap). ``s`` is the same position on the path, in [0, L).
    ``cross_track`` is the signed distance from the path, left of the driving direction positive.
    """

    distance: float
    s: float
    lap: int
    cross_track: float
    x: float  # the closest path point
    y: float
    heading: float
    segment: int


@dataclass(frozen=True, slots=True, eq=False)
class Route:
    """A polyline route. Build with ``load_route``, ``route_from_dict`` or ``Route.from_points``."""

    name: str
    points: npt.NDArray[np.float64]  # (M+1, 2) vertices in driving order; closed: last == first
    closed: bool
    turns: tuple[Turn, ...]
    cumulative: npt.NDArray[np.float64]  # (M+1,) arc length at each vertex
    directions: npt.NDArray[np.float64]  # (M, 2) unit vector of each segment
    length: float
    _cum_list: tuple[float, ...]
    _segments: tuple[tuple[float, float, float, float], ...]  # x0, y0, dx, dy per leg

    @classmethod
    def from_points(
        cls,
        points: Sequence[Sequence[float]] | npt.ArrayLike,
        *,
        closed: bool | None = None,
        name: str = "",
        turns: Mapping[str, Sequence[float]] | None = None,
    ) -> Route:
        """A route through ``points`` in order; closed if asked or if it ends where it starts."""
        pts = np.array(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise RouteError(f"route {name!r}: points must be a list of at least two [x, y] pairs")
        if not np.all(np.isfinite(pts)):
            raise RouteError(f"route {name!r}: points must be finite numbers")
        ends_at_start = bool(np.all(pts[0] == pts[-1]))
        if closed is None:
            closed = ends_at_start
        if closed and not ends_at_start:
            pts = np.vstack([pts, pts[:1]])
        deltas = np.diff(pts, axis=0)
        seg_len = np.hypot(deltas[:, 0], deltas[:, 1])
        short = np.flatnonzero(seg_len < _MIN_SEGMENT_M)
        if short.size:
            i = int(short[0])
            raise RouteError(
                f"route {name!r}: points {i} and {i + 1} coincide (a leg needs a length)"
            )
        if closed and pts.shape[0] < 4:
            raise RouteError(f"route {name!r}: a closed route needs at least three distinct points")
        cumulative = np.concatenate([[0.0], np.cumsum(seg_len)])
        for arr in (pts, cumulative):
            arr.flags.writeable = False
        directions = deltas / seg_len[:, None]
        directions.flags.writeable = False
        segments = tuple(
            (float(p[0]), float(p[1]), float(d[0]), float(d[1]))
            for p, d in zip(pts[:-1], directions, strict=True)
        )
        route = cls(
            name=name,
            points=pts,
            closed=closed,
            turns=(),
            cumulative=cumulative,
            directions=directions,
            length=float(cumulative[-1]),
            _cum_list=tuple(float(v) for v in cumulative),
            _segments=segments,
        )
        if not turns:
            return route
        labelled = []
        for label, xy in turns.items():
            x, y = float(xy[0]), float(xy[1])
            labelled.append(Turn(str(label), x, y, route.locate(x, y).s))
        return cls(
            name=name,
            points=pts,
            closed=closed,
            turns=tuple(labelled),
            cumulative=cumulative,
            directions=directions,
            length=route.length,
            _cum_list=route._cum_list,
            _segments=segments,
        )

    # -- Pi(s) -------------------------------------------------------------------------------

    def wrap(self, distance: float) -> float:
        """The path position of an unwrapped distance: modulo L (closed) or clamped (open)."""
        if self.closed:
            return distance % self.length
        return min(max(distance, 0.0), self.length)

    def point_at(self, distance: float) -> PathPoint:
        """Pi(s): the path point at arc length ``distance`` (unwrapped on closed routes)."""
        s = self.wrap(distance)
        i = min(bisect_right(self._cum_list, s) - 1, len(self._cum_list) - 2)
        t = s - self._cum_list[i]
        dx, dy = self.directions[i]
        x0, y0 = self.points[i]
        return PathPoint(
            float(x0 + t * dx), float(y0 + t * dy), math.atan2(float(dy), float(dx)), s
        )

    # -- rho(x) ------------------------------------------------------------------------------

    def locate(self, x: float, y: float) -> Progress:
        """The projection onto the whole route: for the first pose, before any progress."""
        progress = self._project(x, y, 0.0, self.length)
        if self.closed and progress.distance >= self.length / 2:
            # Just behind the start line is the run-up to lap 0, not the end of lap 0.
            return self._progress(progress.distance - self.length, x, y)
        return progress

    def advance(self, previous: Progress, x: float, y: float, window: float) -> Progress:
        """rho(x): the closest path point no earlier than ``previous`` and at most ``window`` ahead.

        Monotone by construction: progress never decreases, and it cannot reach a part of the
        track more than ``window`` further along, however close that part passes.
        """
        if not window > 0.0:
            raise ValueError(f"window must be positive, got {window!r}")
        lo = previous.distance
        span = min(window, self.length) if self.closed else window
        return self._project(x, y, lo, lo + span)

    def carrot(self, progress: Progress, delta: float) -> PathPoint:
        """Pi(rho(x) + Delta): the point ``delta`` further along (or the end of an open route)."""
        return self.point_at(progress.distance + delta)

    def remaining(self, progress: Progress) -> float:
        """Arc length left to the end of an open route; infinite on a closed one."""
        if self.closed:
            return math.inf
        return max(self.length - progress.distance, 0.0)

    def _project(self, x: float, y: float, lo: float, hi: float) -> Progress:
        # Plain Python over the few legs the window overlaps: faster than numpy at this size.
        cum, segs, n = self._cum_list, self._segments, len(self._segments)
        if self.closed:
            # Unroll two laps from the lap the window starts in; the window spans at most one.
            base = math.floor(lo / self.length) * self.length
            s_lo, s_hi, last = lo - base, hi - base, 2 * n
        else:
            base = 0.0
            s_lo = min(max(lo, 0.0), self.length)
            s_hi, last = min(max(hi, s_lo), self.length), n
        j = min(bisect_right(cum, s_lo) - 1, n - 1)
        best, best_d2 = s_lo, math.inf
        while j < last:
            seg = j % n
            start = cum[seg] + (self.length if j >= n else 0.0)
            if start > s_hi:
                break
            a = max(start, s_lo) - start
            b = min(cum[seg + 1] - cum[seg], s_hi - start)
            if a <= b:
                x0, y0, dx, dy = segs[seg]
                t = min(max((x - x0) * dx + (y - y0) * dy, a), b)
                d2 = (x - x0 - t * dx) ** 2 + (y - y0 - t * dy) ** 2
                if d2 < best_d2:  # strict: the earliest of equally close candidates
                    best, best_d2 = start + t, d2
            j += 1
        return self._progress(base + best, x, y)

    def _progress(self, distance: float, x: float, y: float) -> Progress:
        s = self.wrap(distance)
        i = min(bisect_right(self._cum_list, s) - 1, len(self._cum_list) - 2)
        dx, dy = float(self.directions[i, 0]), float(self.directions[i, 1])
        t = s - self._cum_list[i]
        cx = float(self.points[i, 0]) + t * dx
        cy = float(self.points[i, 1]) + t * dy
        side = dx * (y - cy) - dy * (x - cx)
        offset = math.hypot(x - cx, y - cy)
        lap = max(math.floor(distance / self.length), 0) if self.closed else 0
        return Progress(
            distance=distance,
            s=s,
            lap=lap,
            cross_track=offset if side >= 0.0 else -offset,
            x=cx,
            y=cy,
            heading=math.atan2(dy, dx),
            segment=i,
        )


class Tracker:
    """rho and the carrot for one drive along a route: holds the previous progress only.

    The runtime and the bench call ``update`` once per control step with the newest pose.
    """

    __slots__ = ("_progress", "carrot_distance", "route", "search_window")

    def __init__(self, route: Route, *, search_window: float, carrot_distance: float) -> None:
        if not search_window > 0.0:
            raise ValueError(f"search_window must be positive, got {search_window!r}")
        if not carrot_distance > 0.0:
            raise ValueError(f"carrot_distance must be positive, got {carrot_distance!r}")
        self.route = route
        self.search_window = search_window
        self.carrot_distance = carrot_distance
        self._progress: Progress | None = None

    @classmethod
    def from_config(cls, route: Route, cfg: RouteConfig, controller: ControllerConfig) -> Tracker:
        """A tracker with ``route.search_window`` and ``controller.carrot_distance``."""
        return cls(
            route, search_window=cfg.search_window, carrot_distance=controller.carrot_distance
        )

    @property
    def progress(self) -> Progress | None:
        """The latest progress, or None before the first update (or after ``reset``)."""
        return self._progress

    def update(self, x: float, y: float) -> Progress:
        """Project the car's position: globally the first time, in the window afterwards."""
        self._progress = self.project(x, y)
        return self._progress

    def project(self, x: float, y: float) -> Progress:
        """What ``update`` would return, without moving: to plan ahead of the step that
        commits it (``accept``)."""
        if self._progress is None:
            return self.route.locate(x, y)
        return self.route.advance(self._progress, x, y, self.search_window)

    def accept(self, progress: Progress) -> None:
        """Move to ``progress``, a ``project`` of the current progress: the update it planned."""
        self._progress = progress

    def carrot(self) -> PathPoint:
        """Pi(rho(x) + Delta) for the latest progress."""
        if self._progress is None:
            raise RuntimeError("Tracker.carrot() before the first update()")
        return self.route.carrot(self._progress, self.carrot_distance)

    def reset(self, progress: Progress | None = None) -> None:
        """Forget the progress (the next update searches globally), or set it (a car put back)."""
        self._progress = progress


def route_from_dict(raw: object, *, name: str = "", where: str = "route") -> Route:
    """A route from plain data: ``nodes`` {id: [x, y]}, ``lap`` [ids...], optional ``turns``."""
    if not isinstance(raw, Mapping):
        raise RouteError(f"{where}: expected a mapping with nodes and lap")
    nodes_raw = raw.get("nodes")
    if not isinstance(nodes_raw, Mapping) or not nodes_raw:
        raise RouteError(f"{where}.nodes: expected a mapping of node id to [x, y]")
    nodes = {str(k): _xy(v, f"{where}.nodes.{k}") for k, v in nodes_raw.items()}
    lap_raw = raw.get("lap")
    if not isinstance(lap_raw, list) or len(lap_raw) < 2:
        raise RouteError(f"{where}.lap: expected a list of at least two node ids")
    lap = [str(n) for n in lap_raw]
    for i, node in enumerate(lap):
        if node not in nodes:
            raise RouteError(f"{where}.lap[{i}]: node {lap_raw[i]!r} is not in {where}.nodes")
    edges_raw = raw.get("edges")
    if edges_raw is not None:
        if not isinstance(edges_raw, list) or not all(
            isinstance(e, list) and len(e) == 2 for e in edges_raw
        ):
            raise RouteError(f"{where}.edges: expected a list of [id, id] pairs")
        edges = {frozenset((str(a), str(b))) for a, b in edges_raw}
        for i in range(len(lap) - 1):
            if frozenset((lap[i], lap[i + 1])) not in edges:
                raise RouteError(
                    f"{where}.lap[{i}]..lap[{i + 1}]: {lap_raw[i]!r} -> {lap_raw[i + 1]!r} "
                    f"is not an edge of {where}.edges"
                )
    turns_raw = raw.get("turns") or {}
    if not isinstance(turns_raw, Mapping):
        raise RouteError(f"{where}.turns: expected a mapping of label to [x, y]")
    turns = {str(k): _xy(v, f"{where}.turns.{k}") for k, v in turns_raw.items()}
    route_name = str(raw.get("name", name) or name)
    try:
        return Route.from_points(
            [nodes[n] for n in lap], closed=lap[0] == lap[-1], name=route_name, turns=turns
        )
    except RouteError as e:
        raise RouteError(f"{where}.lap: {e}") from e


def load_route(path: str | Path) -> Route:
    """Read a route YAML file (see ``automata/tracks/backyard_8turn.yaml``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise RouteError(f"{path}: cannot read: {e.strerror}") from e
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise RouteError(f"{path}: not valid YAML: {e}") from e
    return route_from_dict(raw, name=path.stem, where=str(path))


def shipped_route(name: str) -> Route:
    """A route shipped with the package, by name (``backyard_8turn``)."""
    return load_route(TRACKS_DIR / f"{name}.yaml")


def _xy(value: object, where: str) -> tuple[float, float]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise RouteError(f"{where}: expected [x, y] numbers, got {value!r}")
    x, y = float(value[0]), float(value[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise RouteError(f"{where}: must be finite, got {value!r}")
    return x, y
