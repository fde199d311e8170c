"""`collect.drive: random` never drives blind: the collision check, the stale LiDAR, the fence.

The first tests use only what `CollectStep` always offered, so that they fail where the random
driver drove blind (they did, on main before this change: the car ran into the wall, left
the fence and ignored a stale scan).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from collect_world import PERIOD_NS, IdealCar, World

from automata import config
from automata.config import CollectConfig, Config
from automata.control.supervisor import Limit, Reason
from automata.control.teleop import CollectStep

FRONT = 0.535 - 0.1055  # rear axle to the front bumper
STOP_MARGIN = 0.3
WALL_X = 6.0
WALL_AHEAD = [[WALL_X, 5.0, WALL_X, -5.0]]  # across the way, facing the car


def random_config(tmp_path: Path | None = None, **collect: object) -> Config:
    raw: dict[str, object] = {
        "supervisor": {"require_deadman": False},
        "collect": {"drive": "random", **collect},
    }
    if tmp_path is not None:
        route = tmp_path / "straight.yaml"
        route.write_text("nodes: {a: [-100.0, 0.0], b: [200.0, 0.0]}\nlap: [a, b]\n")
        raw["route"] = {"file": str(route)}
    return config.from_dict(raw)


STRAIGHT_2 = {"speed_min": 2.0, "speed_max": 2.0, "curvature_max": 0.0}


def test_an_obstacle_on_the_commanded_arc_stops_the_car_short_of_it() -> None:
    step = CollectStep(random_config(**STRAIGHT_2), seed=1)
    run = World(IdealCar(), WALL_AHEAD).run(step, 6.0)
    gaps = [WALL_X - car.x - FRONT for _, car in run]
    speeds = [r.final.command.speed for r, _ in run]
    assert max(speeds) == pytest.approx(2.0)  # it drove
    assert speeds[-1] == 0.0  # and stopped ...
    assert min(gaps) > STOP_MARGIN  # ... short of the wall by more than the margin
    # Braked through the supervisor: at max decel, never faster.
    drops = [a - b for a, b in itertools.pairwise(speeds) if b < a]
    assert max(drops) <= 6.0 * PERIOD_NS / 1e9 + 1e-9
    assert any(Limit.DECEL in r.final.limits for r, _ in run)
    # At rest before the wall, every further draw is blocked: it does not creep on.
    assert run[-1][1].x == pytest.approx(run[-40][1].x)


def test_an_obstacle_off_the_arc_does_not_stop_it() -> None:
    beside = [[-1.0, 0.8, 20.0, 0.8], [20.0, -0.8, -1.0, -0.8]]  # a corridor 1.6 m wide
    step = CollectStep(random_config(**STRAIGHT_2), seed=1)
    run = World(IdealCar(), beside).run(step, 4.0)
    assert [r.final.command.speed for r, _ in run][-80:] == [2.0] * 80


def test_at_rest_facing_a_wall_only_a_slow_enough_draw_moves_it() -> None:
    step = CollectStep(random_config(speed_min=0.2, speed_max=3.0, curvature_max=0.0), seed=3)
    run = World(IdealCar(x=WALL_X - FRONT - 1.0), WALL_AHEAD).run(step, 20.0)
    assert min(WALL_X - car.x - FRONT for _, car in run) > STOP_MARGIN
    # From 0.95 m of free path no draw over 1.46 m/s can stop: none was let through.
    assert max(r.final.command.speed for r, _ in run) < 1.46


def test_a_stale_scan_stops_random_collection() -> None:
    step = CollectStep(random_config(**STRAIGHT_2), seed=1)
    world = World(IdealCar())
    world.run(step, 2.0)
    assert step.supervisor.last_output.command.speed == pytest.approx(2.0)
    world.scan_age_ns = 200_000_000  # the newest scan is 0.2 s old (lidar_max_age 0.15)
    run = world.run(step, 1.0)
    assert Reason.LIDAR_STALE in run[0][0].final.reasons
    assert run[-1][0].final.command.speed == 0.0


def test_the_distance_geofence_turns_the_car_back_before_it_leaves(tmp_path: Path) -> None:
    # Straight random commands only, started 30 degrees off a straight route: without the
    # fence the car would leave for good. The fence: 2.0 m from the route, margin 0.8 m.
    cfg = random_config(tmp_path, speed_min=1.5, speed_max=1.5, curvature_max=0.0)
    step = CollectStep(cfg, seed=1)
    run = World(IdealCar(theta=math.radians(30))).run(step, 60.0)
    offsets = [abs(car.y) for _, car in run]
    assert max(offsets) < 2.0
    assert (cfg.collect.geofence_m, cfg.collect.geofence_margin) == (2.0, 0.8)  # the defaults
    assert max(offsets) > 1.2  # it got near the fence (within the margin) ...
    assert min(offsets[len(offsets) // 2 :]) < 0.4  # ... and came back well inside


def test_the_polygon_geofence_keeps_the_car_inside() -> None:
    square = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]
    cfg = random_config(speed_min=1.5, speed_max=1.5, curvature_max=0.0, geofence_polygon=square)
    step = CollectStep(cfg, seed=1)
    run = World(IdealCar(theta=0.3)).run(step, 60.0)
    worst = max(max(abs(car.x), abs(car.y)) for _, car in run)
    assert worst < 5.0  # never out of the square
    counters = step.counters
    assert counters is not None
    assert counters.geofence_returns >= 3
    assert counters.fence_exits == 0
    assert max(abs(car.x) for _, car in run) > 3.5  # it drove across, it did not just circle


def test_a_blocked_arc_is_counted_and_said_in_the_status() -> None:
    from automata.control.collect_status import CollectEvent, CollectResult

    step = CollectStep(random_config(**STRAIGHT_2), seed=1)
    run = World(IdealCar(), WALL_AHEAD).run(step, 6.0)
    statuses = []
    for r, _ in run:
        assert isinstance(r, CollectResult)
        assert r.collect is not None
        statuses.append(r.collect)
    blocked = [s for s in statuses if CollectEvent.ARC_BLOCKED in s.events]
    assert blocked
    assert blocked[0].free_path is not None
    assert blocked[0].free_path < 1.3  # the stop from 2 m/s needs 1.28 m
    counters = step.counters
    assert counters is not None
    assert counters.arc_stops == 1
    assert counters.blocked_draws > 10  # at rest, every further draw was blocked too
    assert "arc_stops 1" in counters.line()


def test_without_any_scan_it_does_not_move() -> None:
    from automata.control.step import StepInputs
    from automata.messages import ImuSample, Odometry

    cfg = random_config(**STRAIGHT_2)
    step = CollectStep(cfg, seed=1)
    for k in range(80):
        t = (k + 1) * PERIOD_NS
        inputs = StepInputs(
            imu=ImuSample(t, t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)),
            odometry=Odometry(t, 0.0, 0.0, 16.0, 0),
        )
        out = step.step(inputs, t)
        assert out.final.command.speed == 0.0
    assert Reason.LIDAR_STALE in out.final.reasons


def test_random_driver_redraw_ends_the_hold() -> None:
    from automata.control.random_collector import RandomDriver

    d = RandomDriver(CollectConfig(hold_min=2.0, hold_max=2.0), seed=5)
    first = d.command(0)
    assert d.command(1_000_000_000) == first
    again = d.redraw(1_000_000_000)
    assert again != first
    assert d.command(2_500_000_000) == again
    assert d.command(3_000_000_000) != again


def test_the_collector_drives_the_plans_curvatures_not_the_models_headroom() -> None:
    """The supervisor passes what the servo can steer (the IKD model's headroom past the plan);
    the random drive, its steer-back and its arcs keep to the plan's car.max_curvature, so a
    collection is the same whatever the command limit."""
    step = CollectStep(random_config(**STRAIGHT_2), seed=1)
    c = step.cfg.car.max_curvature
    assert step.random is not None
    assert step.random.curvature_range == (-c, c)
    lo, hi = step.supervisor.curvature_range
    assert lo < -c
    assert hi > c
