"""The collect area's fence: a distance from the route, a polygon in the map frame, or both.

``Geofence.read(x, y, theta)`` says how far inside the fence the car is (negative: outside),
whether it is heading out through the nearer fence, and where to steer to get back in: on the
route, the carrot ``carrot_distance`` further along it in the direction the car is travelling
(a random driver has no preferred direction, and turning it round in a corridor would aim it
at a wall); for a polygon, a point that far inwards from the nearest edge. The random
collector steers there when the car is near the fence and heading out. Pure geometry, plain
Python over a handful of edges: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from automata.planning.route import Route

_TINY = 1e-12


@dataclass(frozen=True, slots=True)
class Point:
    """A position in the map frame (m): what the baseline steers towards."""

    x: float
    y: float


@dataclass(frozen=True, slots=True)
class FenceReading:
    """Where the car is relative to the nearest fence."""

    inside: float  # m to the nearest fence; negative outside it
    outward: bool  # the heading takes the car towards that fence (or further out)
    target: Point  # where to steer to get back in
    fence: Literal["route", "polygon"]  # which fence is the nearest


class Geofence:
    """A distance from ``route`` (when both are given) and/or a ``polygon`` [(x, y), ...]."""

    def __init__(
        self,
        *,
        route: Route | None,
        distance: float | None,
        polygon: Sequence[Sequence[float]] = (),
        carrot_distance: float,
    ) -> None:
        if distance is not None and not distance > 0.0:
            raise ValueError(f"distance must be positive, got {distance!r}")
        if polygon and len(polygon) < 3:
            raise ValueError("a fence polygon needs at least 3 corners")
        if not carrot_distance > 0.0:
            raise ValueError(f"carrot_distance must be positive, got {carrot_distance!r}")
        self.route = route if distance is not None else None
        self.distance = distance if route is not None else None
        self.polygon = tuple((float(p[0]), float(p[1])) for p in polygon)
        self.carrot_distance = carrot_distance

    @property
    def active(self) -> bool:
        """Whether there is any fence at all."""
        return self.distance is not None or bool(self.polygon)

    def read(self, x: float, y: float, theta: float) -> FenceReading | None:
        """The nearest fence's reading at a pose (map frame); None without any fence."""
        readings = []
        if self.route is not None and self.distance is not None:
            readings.append(self._route_reading(self.route, self.distance, x, y, theta))
        if self.polygon:
            readings.append(self._polygon_reading(x, y, theta))
        if not readings:
            return None
        return min(readings, key=lambda r: r.inside)

    def _route_reading(
        self, route: Route, distance: float, x: float, y: float, theta: float
    ) -> FenceReading:
        # The nearest point of the whole route, whichever way the car drives along it.
        p = route.locate(x, y)
        rel = theta - p.heading
        across = math.sin(rel)  # left of the route's direction positive, as cross_track
        outward = p.cross_track * across > 0.0
        along = 1.0 if math.cos(rel) >= 0.0 else -1.0
        carrot = route.point_at(p.distance + along * self.carrot_distance)
        return FenceReading(
            distance - abs(p.cross_track), outward, Point(carrot.x, carrot.y), "route"
        )

    def _polygon_reading(self, x: float, y: float, theta: float) -> FenceReading:
        best_d2, qx, qy = math.inf, x, y
        inside = False
        poly = self.polygon
        n = len(poly)
        for i in range(n):
            ax, ay = poly[i]
            bx, by = poly[(i + 1) % n]
            if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
                inside = not inside  # even-odd rule: a ray to +x crosses this edge
            ex, ey = bx - ax, by - ay
            t = ((x - ax) * ex + (y - ay) * ey) / max(ex * ex + ey * ey, _TINY)
            t = min(max(t, 0.0), 1.0)
            cx, cy = ax + t * ex, ay + t * ey
            d2 = (x - cx) ** 2 + (y - cy) ** 2
            if d2 < best_d2:
                best_d2, qx, qy = d2, cx, cy
        d = math.sqrt(best_d2)
        # The unit vector from the car into the polygon, across the nearest edge.
        if d > _TINY:
            nx, ny = ((x - qx) / d, (y - qy) / d) if inside else ((qx - x) / d, (qy - y) / d)
        else:
            nx, ny = -math.cos(theta), -math.sin(theta)  # on the fence: back the way it came
        outward = math.cos(theta) * nx + math.sin(theta) * ny < 0.0
        reach = self.carrot_distance + (0.0 if inside else d)
        signed = d if inside else -d
        return FenceReading(signed, outward, Point(x + nx * reach, y + ny * reach), "polygon")
