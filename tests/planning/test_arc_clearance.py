"""The collision check of any arc: the planner's free path with the stop and reaction rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from automata.config import CarConfig, ControllerConfig
from automata.messages import Scan
from automata.planning.arc_clearance import ArcClearance, freest_arc
from automata.planning.speed_profile import stopping_distance

CAR = CarConfig()
CONTROLLER = ControllerConfig()
ANGLES = (2 * np.pi * (np.arange(1081) - 540) / 1440).astype(np.float32)
MOUNT_X = 0.2
LIMITS = (-CAR.max_curvature, CAR.max_curvature)
FRONT = CAR.length - CAR.rear_overhang  # rear axle to the front bumper


def scan_of_points(points: list[tuple[float, float]]) -> Scan:
    """A scan whose only returns are these points (base frame); every other beam empty."""
    ranges = np.full(ANGLES.size, np.nan, dtype=np.float32)
    for x, y in points:
        sx = x - MOUNT_X
        i = round(math.atan2(y, sx) / (2 * math.pi / 1440)) + 540
        if 0 <= i < ANGLES.size:  # the sensor sees 270 degrees, not behind itself
            ranges[i] = math.hypot(sx, y)
    return Scan(0, 0, ranges, ANGLES)


def wall_ahead(x: float) -> Scan:
    """A wall across the way at x (base frame) from y = -3 to 3."""
    return scan_of_points([(x, y) for y in np.linspace(-3.0, 3.0, 241)])


def arcs(reaction: float = 0.3) -> ArcClearance:
    return ArcClearance(CAR, CONTROLLER, mount_x=MOUNT_X, reaction_time=reaction)


def test_need_is_a_periods_and_the_reactions_travel_the_braking_and_the_margin() -> None:
    a = arcs(0.3)
    v = 2.0
    expected = v * (1 / 40 + 0.3) + stopping_distance(v, CAR.max_decel) + 0.3
    assert a.need(v) == pytest.approx(expected)
    assert a.need(0.0) == pytest.approx(CONTROLLER.stop_margin)
    for free in (0.31, 0.5, 1.0, 2.0):
        assert a.need(a.speed_limit(free)) == pytest.approx(free)
    assert a.speed_limit(CONTROLLER.stop_margin) == 0.0
    assert a.speed_limit(0.1) == 0.0


def test_an_obstacle_ahead_on_the_arc_shortens_its_free_path() -> None:
    a = arcs()
    scan = wall_ahead(2.0)
    straight = a.free_path(0.0, scan)
    # The bumper plus the obstacle margin meets the wall.
    assert straight == pytest.approx(2.0 - FRONT - CONTROLLER.obstacle_margin, abs=0.02)
    clear, _ = a.clear(0.0, 1.0, scan)
    assert clear  # 1 m/s stops in 0.7 m
    clear, free = a.clear(0.0, 2.5, scan)
    assert not clear
    assert free == pytest.approx(straight)
    assert a.free_path(1.35, scan) > straight  # turning away meets it later


def test_a_wall_beside_the_arc_does_not_block_it() -> None:
    a = arcs()
    beside = scan_of_points([(x, 0.6) for x in np.linspace(0.3, 4.0, 200)])
    assert a.free_path(0.0, beside) == pytest.approx(a.horizon)
    assert a.free_path(1.35, beside) < 1.0  # the sharp left turn goes into it


def test_no_scan_blocks_every_arc() -> None:
    a = arcs()
    assert a.free_path(0.0, None) == 0.0
    assert not a.clear(0.0, 0.5, None)[0]
    assert a.band_free_path(0.3, -0.3, None, limits=LIMITS) == 0.0


def test_the_band_from_the_driven_arc_is_as_short_as_its_shortest_arc() -> None:
    a = arcs()
    # An obstacle straight ahead: the commanded sharp turn misses it, the driven straight
    # arc (understeering, or the command not yet acting) meets it.
    scan = scan_of_points([(1.5, 0.0), (1.5, 0.05), (1.5, -0.05)])
    commanded = a.free_path(1.35, scan)
    assert commanded == pytest.approx(a.horizon)
    band = a.band_free_path(1.35, 0.0, scan, limits=LIMITS)
    assert band == pytest.approx(a.free_path(0.0, scan), abs=0.01)
    assert band < 1.1 < a.need(2.0)  # too short to stop from 2 m/s; the command alone is not
    assert a.band_free_path(1.35, None, scan, limits=LIMITS) == commanded
    # A driven curvature beyond what the car steers is clipped, not refused.
    assert a.band_free_path(0.0, 25.0, scan, limits=LIMITS) <= a.free_path(0.0, scan)


def test_freest_arc_prefers_the_nearest_among_equals() -> None:
    curvatures = np.linspace(-1.35, 1.35, 11)
    assert freest_arc(curvatures, np.zeros(11), 0.3) == pytest.approx(0.27)
    assert freest_arc(curvatures, np.full(11, 2.0), -1.0) == pytest.approx(-1.08)
    free = np.zeros(11)
    free[9] = 0.5
    assert freest_arc(curvatures, free, -1.35) == pytest.approx(curvatures[9])
