"""The collect area's fence: how far inside, heading out or not, and where to steer back."""

from __future__ import annotations

import math

import pytest

from automata.planning.geofence import Geofence
from automata.planning.route import Route

STRAIGHT = Route.from_points([[0.0, 0.0], [100.0, 0.0]], name="straight")
SQUARE = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]


def distance_fence(distance: float = 2.0) -> Geofence:
    return Geofence(route=STRAIGHT, distance=distance, carrot_distance=1.0)


def test_distance_fence_inside_and_heading() -> None:
    fence = distance_fence()
    out = fence.read(50.0, 1.5, math.radians(30))  # left of the route, heading further left
    assert out is not None
    assert out.inside == pytest.approx(0.5)
    assert out.outward
    assert out.fence == "route"
    back = fence.read(50.0, 1.5, math.radians(-30))
    assert back is not None
    assert not back.outward
    right = fence.read(50.0, -1.8, math.radians(-10))  # right of it, heading right
    assert right is not None
    assert right.outward
    assert right.inside == pytest.approx(0.2)
    beyond = fence.read(50.0, 2.5, 0.0)
    assert beyond is not None
    assert beyond.inside == pytest.approx(-0.5)


def test_distance_fence_target_is_the_carrot_in_the_direction_of_travel() -> None:
    fence = distance_fence()
    ahead = fence.read(50.0, 1.5, math.radians(20))
    assert ahead is not None
    assert (ahead.target.x, ahead.target.y) == pytest.approx((51.0, 0.0))
    # Driving the route the wrong way: the carrot is behind, along the way it goes.
    against = fence.read(50.0, 1.5, math.radians(160))
    assert against is not None
    assert against.outward
    assert (against.target.x, against.target.y) == pytest.approx((49.0, 0.0))


def test_polygon_fence_inside_outside_and_target() -> None:
    fence = Geofence(route=None, distance=None, polygon=SQUARE, carrot_distance=1.0)
    near = fence.read(9.5, 5.0, 0.0)  # 0.5 m from the right edge, heading at it
    assert near is not None
    assert near.inside == pytest.approx(0.5)
    assert near.outward
    assert near.fence == "polygon"
    assert (near.target.x, near.target.y) == pytest.approx((8.5, 5.0))
    away = fence.read(9.5, 5.0, math.pi)
    assert away is not None
    assert not away.outward
    out = fence.read(11.0, 5.0, 0.0)
    assert out is not None
    assert out.inside == pytest.approx(-1.0)
    assert out.outward
    assert (out.target.x, out.target.y) == pytest.approx((9.0, 5.0))  # back in, 1 m past
    coming_back = fence.read(11.0, 5.0, math.pi)
    assert coming_back is not None
    assert not coming_back.outward


def test_both_fences_the_nearer_one_counts() -> None:
    both = Geofence(route=STRAIGHT, distance=3.0, polygon=SQUARE, carrot_distance=1.0)
    # 2 m from the route (1 m inside that fence), 2 m from the square's bottom edge... and
    # 0.4 m from its left edge: the polygon is the nearer fence.
    r = both.read(0.4, 2.0, math.pi)
    assert r is not None
    assert r.fence == "polygon"
    assert r.inside == pytest.approx(0.4)
    r = both.read(5.0, 2.5, math.pi / 2)
    assert r is not None
    assert r.fence == "route"
    assert r.inside == pytest.approx(0.5)


def test_no_fence_reads_nothing() -> None:
    assert not Geofence(route=None, distance=2.0, carrot_distance=1.0).active
    assert Geofence(route=STRAIGHT, distance=None, carrot_distance=1.0).read(0, 0, 0) is None
    with pytest.raises(ValueError, match="at least 3 corners"):
        Geofence(route=None, distance=None, polygon=[(0, 0), (1, 1)], carrot_distance=1.0)
