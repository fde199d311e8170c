"""f_B+ in a small pure closed loop: an ideal kinematic car, the route tracker, a ray-cast scan."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from automata.config import CarConfig, ControllerConfig
from automata.messages import Scan
from automata.planning.baseline import Baseline, BaselineDecision
from automata.planning.free_path import Footprint
from automata.planning.route import PathPoint, Progress, Route, Tracker, shipped_route

CAR = CarConfig()
CONTROLLER = ControllerConfig()
MOUNT_X = 0.2
ANGLES = (2 * np.pi * (np.arange(1081) - 540) / 1440).astype(np.float32)
BODY = Footprint.of_car(CAR.length, CAR.width, CAR.rear_overhang, 0.0)


@dataclasses.dataclass
class State:
    x: float
    y: float
    theta: float
    v: float = 0.0


def drive(state: State, command_v: float, curvature: float, dt: float) -> None:
    """Ideal kinematics: the car does exactly what it is told, for ``dt`` seconds."""
    substeps = 10
    h = dt / substeps
    for _ in range(substeps):
        state.x += command_v * math.cos(state.theta) * h
        state.y += command_v * math.sin(state.theta) * h
        state.theta += command_v * curvature * h
    state.v = command_v


def ray_cast(state: State, segments: np.ndarray) -> Scan:
    """A 1081-beam scan of wall segments [[x0, y0, x1, y1], ...] from the car's LiDAR."""
    ox = state.x + MOUNT_X * math.cos(state.theta)
    oy = state.y + MOUNT_X * math.sin(state.theta)
    a = state.theta + ANGLES.astype(np.float64)
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    x0, y0, x1, y1 = (segments[:, k][None, :] for k in range(4))
    ex, ey = x1 - x0, y1 - y0
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - ox) * ey - (y0 - oy) * ex) / denom  # along the beam
        u = ((x0 - ox) * dy - (y0 - oy) * dx) / denom  # along the segment
    hit = (t > 0.02) & (u >= 0.0) & (u <= 1.0)
    ranges = np.where(hit, t, np.inf).min(axis=1)
    ranges[ranges > 10.0] = np.nan  # no return
    return Scan(0, 0, ranges.astype(np.float32), ANGLES)


def closed_loop(
    route: Route,
    state: State,
    seconds: float,
    *,
    controller: ControllerConfig = CONTROLLER,
    walls: np.ndarray | None = None,
) -> list[tuple[State, BaselineDecision, Progress]]:
    baseline = Baseline(CAR, controller, mount_x=MOUNT_X)
    tracker = Tracker(route, search_window=3.0, carrot_distance=controller.carrot_distance)
    log = []
    for _ in range(round(seconds / baseline.dt)):
        progress = tracker.update(state.x, state.y)
        scan = None if walls is None else ray_cast(state, walls)
        decision = baseline.decide(
            state, tracker.carrot(), speed=state.v, scan=scan, remaining=route.remaining(progress)
        )
        log.append((dataclasses.replace(state), decision, progress))
        drive(state, decision.command.speed, decision.command.curvature, baseline.dt)
    return log


def test_converges_onto_a_straight_path() -> None:
    route = Route.from_points([[0, 0], [60, 0]])
    log = closed_loop(route, State(0.0, 0.6, -0.4), 12.0)
    errors = [abs(p.cross_track) for _, _, p in log]
    assert errors[0] == pytest.approx(0.6)
    settled = errors[len(errors) // 2 :]
    assert max(settled) < 0.03
    final, _, _ = log[-1]
    assert abs(final.theta) < 0.05
    assert final.v == pytest.approx(CONTROLLER.target_speed)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_converges_onto_a_circle(side: float) -> None:
    # A closed circle of radius 3 m (curvature 0.33, well inside the samples' range).
    k = np.linspace(0.0, 2 * np.pi, 121)
    points = np.stack([3 * np.sin(k), side * 3 * (1 - np.cos(k))], axis=1)
    points[-1] = points[0]
    route = Route.from_points(points)
    log = closed_loop(route, State(0.0, -side * 0.5, 0.0), 20.0)
    settled = [abs(p.cross_track) for _, _, p in log[len(log) // 2 :]]
    # Following a carrot 1 m ahead cuts inside the circle a little; converged means it stays
    # at that small offset instead of oscillating or drifting.
    assert max(settled) < 0.1
    assert max(settled) - min(settled) < 0.05
    chosen = [d.curvature for _, d, _ in log[len(log) // 2 :]]
    assert np.mean(chosen) == pytest.approx(side / 3, abs=0.03)


def test_drives_a_lap_of_the_backyard_track() -> None:
    # Ideal kinematics at the default 2 m/s: the sharp turns are within the curvature range,
    # so the baseline alone stays close to the path all the way round and the lap counts.
    route = shipped_route("backyard_8turn")
    start = route.point_at(0.0)
    seconds = route.length / CONTROLLER.target_speed + 1.0
    log = closed_loop(route, State(start.x, start.y, start.heading), seconds)
    assert max(abs(p.cross_track) for _, _, p in log) < 0.35
    assert log[0][2].lap == 0
    assert log[-1][2].lap == 1


def test_an_obstacle_in_the_way_slows_and_stops_the_car_before_contact() -> None:
    route = Route.from_points([[0, 0], [30, 0]])
    wall = np.array([[6.0, -2.0, 6.0, 2.0]])
    log = closed_loop(route, State(0.0, 0.0, 0.0), 8.0, walls=wall)
    speeds = [d.command.speed for _, d, _ in log]
    assert max(speeds) == pytest.approx(CONTROLLER.target_speed)
    final, last, _ = log[-1]
    assert last.command.speed == 0.0
    front = final.x + BODY.front * math.cos(final.theta)
    assert front < 6.0  # never touched
    gap = 6.0 - front
    # It stops at the stop margin plus the footprint margin, not metres before.
    assert gap >= CONTROLLER.stop_margin + CONTROLLER.obstacle_margin - 0.05
    assert gap <= CONTROLLER.stop_margin + CONTROLLER.obstacle_margin + 0.2
    reasons = {d.reason for _, d, _ in log}
    assert "obstacle" in reasons


def test_commands_obey_the_accel_and_decel_limits_in_the_loop() -> None:
    route = Route.from_points([[0, 0], [30, 0]])
    wall = np.array([[7.0, -2.0, 7.0, 2.0]])
    log = closed_loop(route, State(0.0, 0.0, 0.0), 8.0, walls=wall)
    speeds = np.array([0.0] + [d.command.speed for _, d, _ in log])
    dt = 1.0 / CONTROLLER.rate_hz
    dv = np.diff(speeds)
    assert dv.max() <= CAR.max_accel * dt + 1e-9
    assert dv.min() >= -CAR.max_decel * dt - 1e-9
    assert dv.max() == pytest.approx(CAR.max_accel * dt)  # and uses them: time-optimal
    # Braking onto a stop point follows v = sqrt(2 d s): each step close to the limit.
    assert dv.min() <= -0.95 * CAR.max_decel * dt


def test_stops_at_the_end_of_an_open_route() -> None:
    route = Route.from_points([[0, 0], [5, 0]])
    log = closed_loop(route, State(0.0, 0.0, 0.0), 8.0)
    final, last, _ = log[-1]
    assert last.command.speed == 0.0
    assert final.x == pytest.approx(5.0, abs=0.05)
    assert final.x <= 5.0 + 1e-9
    assert "goal" in {d.reason for _, d, _ in log}


def test_no_free_arc_is_blocked_and_brakes() -> None:
    baseline = Baseline(CAR, CONTROLLER, mount_x=MOUNT_X)
    state = State(0.0, 0.0, 0.0, v=2.0)
    # A wall right in front and along both sides: nothing is free for a 2 m/s stop.
    walls = np.array([[0.75, -3.0, 0.75, 3.0], [-3.0, 0.4, 3.0, 0.4], [-3.0, -0.4, 3.0, -0.4]])
    d = baseline.decide(
        state, PathPoint(1.0, 0.0, 0.0, 0.0), speed=2.0, scan=ray_cast(state, walls)
    )
    assert d.reason == "blocked"
    assert d.free_path == pytest.approx(float(baseline.free_paths(ray_cast(state, walls)).max()))
    assert d.command.speed == pytest.approx(2.0 - CAR.max_decel * baseline.dt)


def test_a_blocked_straight_arc_is_avoided_when_another_is_free() -> None:
    baseline = Baseline(CAR, CONTROLLER, mount_x=MOUNT_X)
    state = State(0.0, 0.0, 0.0, v=2.0)
    post = np.array([[0.9, -0.15, 0.9, 0.15]])  # a narrow post right ahead
    d = baseline.decide(state, PathPoint(1.5, 0.0, 0.0, 0.0), speed=2.0, scan=ray_cast(state, post))
    free = baseline.free_paths(ray_cast(state, post))
    straight = int(np.argmin(np.abs(baseline.curvatures)))
    assert free[straight] < 0.6
    assert d.free_path >= 2.0**2 / (2 * CAR.max_decel) + CONTROLLER.stop_margin
    assert d.curvature != pytest.approx(0.0, abs=0.05)


def test_diagnostics_carry_the_carrot_in_the_base_frame() -> None:
    baseline = Baseline(CAR, CONTROLLER, mount_x=MOUNT_X)
    state = State(1.0, 1.0, math.pi / 2)
    d = baseline.decide(state, PathPoint(0.0, 2.0, 0.0, 0.0), speed=0.0, scan=None)
    assert (d.carrot_x, d.carrot_y) == pytest.approx((1.0, 1.0))
    assert d.carrot_distance == pytest.approx(math.sqrt(2))
    assert d.curvature > 0  # the carrot is to the left
    assert d.reason == "track"
    assert d.command.speed == pytest.approx(CAR.max_accel * baseline.dt)
    assert d.free_path == baseline.horizon
    assert d.curvature == baseline.curvatures[d.index]


def test_carrot_reached_prefers_the_straightest_arc() -> None:
    baseline = Baseline(CAR, dataclasses.replace(CONTROLLER, samples=101), mount_x=MOUNT_X)
    d = baseline.decide(State(0.0, 0.0, 0.0), PathPoint(0.0, 0.0, 0.0, 0.0), speed=0.0, scan=None)
    assert d.curvature == 0.0


def test_miss_distance_matches_sampling_along_the_arcs() -> None:
    baseline = Baseline(CAR, CONTROLLER, mount_x=MOUNT_X)
    rng = np.random.default_rng(3)
    for _ in range(20):
        cx, cy = rng.uniform(-1.5, 2.0), rng.uniform(-2.0, 2.0)
        got = baseline.miss_distances(cx, cy)
        length = math.hypot(cx, cy)
        s = np.linspace(0.0, length, 4001)[None, :]
        c = baseline.curvatures[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            ax = np.where(c == 0, s, np.sin(c * s) / c)
            ay = np.where(c == 0, 0.0, (1 - np.cos(c * s)) / c)
        want = np.hypot(ax - cx, ay - cy).min(axis=1)
        np.testing.assert_allclose(got, want, atol=length / 4000 + 2e-3)


def test_scan_geometry_is_reused_for_the_same_angles_and_redone_for_new_ones() -> None:
    # An odd number of samples has the straight line among them.
    baseline = Baseline(CAR, dataclasses.replace(CONTROLLER, samples=101), mount_x=MOUNT_X)
    state = State(0.0, 0.0, 0.0)
    wall = np.array([[1.5, -2.0, 1.5, 2.0]])
    scan = ray_cast(state, wall)
    first = baseline.free_paths(scan)
    copy = Scan(0, 0, scan.ranges_m, scan.angles.copy())
    np.testing.assert_array_equal(baseline.free_paths(copy), first)
    # Half the beams, same directions: a new angle array must not use the cached one.
    half = Scan(0, 0, scan.ranges_m[::2].copy(), scan.angles[::2].copy())
    np.testing.assert_allclose(baseline.free_paths(half), first, atol=0.01)
    straight = int(np.argmin(np.abs(baseline.curvatures)))
    assert first[straight] == pytest.approx(
        1.5 - (CAR.length - CAR.rear_overhang) - CONTROLLER.obstacle_margin, abs=1e-3
    )
