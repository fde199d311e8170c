"""`collect.drive: route`: the baseline on the route, excited by random speeds and curvatures.

Pure, on virtual time, with the ideal car of ``collect_world`` on the bench's walled backyard
track (its walls cast into the scans): the hold schedule stays in its bounds, no
perturbation ever leaves less free path than the stop needs, and without excitation the
collector commands exactly what the baseline commands.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from collect_world import PERIOD_NS, START_NS, IdealCar, World

from automata import config
from automata.bench.sim.failures import Footprint, touches_wall
from automata.bench.sim.track import load_track
from automata.config import Config
from automata.control.collect_status import CollectEvent
from automata.control.route_collector import RouteCollector
from automata.control.step import StepInputs
from automata.control.supervisor import Input, Supervisor, SupervisorInputs, monitored_inputs
from automata.control.teleop import CollectStep
from automata.planning.arc_clearance import ArcClearance
from automata.planning.route import TRACKS_DIR, Route, load_route

BACKYARD = TRACKS_DIR / "backyard_8turn.yaml"
TRACK = load_track(BACKYARD)
ROUTE = load_route(BACKYARD)
BODY = Footprint()


def route_config(**collect: object) -> Config:
    cfg = config.load(config.shipped("bench"))
    return replace(
        cfg,
        collect=replace(cfg.collect, drive="route", **collect),
        controller=replace(cfg.controller, carrot_distance=1.3),  # the bench's corridor carrot
        route=replace(cfg.route, file=BACKYARD),
    )


def collector(cfg: Config, seed: int = 0, route: Route = ROUTE) -> RouteCollector:
    limits = Supervisor(cfg.supervisor, cfg.car).curvature_range
    return RouteCollector(cfg, seed, route, curvature_range=limits)


def start_car() -> IdealCar:
    p = ROUTE.point_at(0.0)
    return IdealCar(p.x, p.y, p.heading)


def test_targets_hold_within_their_bounds_on_virtual_time() -> None:
    cfg = route_config(
        speed_min=0.5, speed_max=2.5, curvature_perturbation=0.4, speed_top_share=0.0
    )
    rc = collector(cfg, seed=11)
    changes: list[tuple[int, float, float]] = []
    for k in range(10 * 60 * 40):  # ten minutes at 40 Hz
        t = START_NS + k * PERIOD_NS
        target, offset = rc.targets(t)
        if not changes or (target, offset) != changes[-1][1:]:
            changes.append((t, target, offset))
    targets = np.array([c[1] for c in changes])
    offsets = np.array([c[2] for c in changes])
    holds = np.diff([c[0] for c in changes]) / 1e9
    assert 0.5 <= targets.min() < 0.7
    assert 2.3 < targets.max() <= 2.5
    assert np.abs(offsets).max() <= 0.4
    assert offsets.min() < -0.3
    assert offsets.max() > 0.3
    # Held 0.5-2 s each, on the 25 ms grid of the steps that see them.
    assert holds.min() >= 0.5
    assert holds.max() <= 2.0 + 0.025
    assert 300 <= len(changes) <= 1200


def test_without_excitation_it_commands_exactly_the_baseline() -> None:
    # One target speed, no offset, no reaction allowance and no IMU (so no driven arc): what
    # is left is `automata run`'s tracker and baseline.
    cfg = route_config(speed_min=2.0, speed_max=2.0, curvature_perturbation=0.0, reaction_time=0.0)
    rc = collector(cfg)
    world = World(start_car(), TRACK.walls)
    sup = Supervisor(cfg.supervisor, cfg.car, monitored=())
    for _ in range(30 * 40):
        inputs = replace(world.inputs(), imu=None)
        out = rc.propose(inputs, world.now_ns, sup.last_output)
        assert out.decision is not None
        assert out.command is not None
        assert out.command.curvature == out.decision.command.curvature
        assert out.command.speed == pytest.approx(out.decision.command.speed, abs=1e-9)
        assert CollectEvent.PLANNER_ARC not in out.status.events
        cmd = sup.step(SupervisorInputs(), out.command, world.now_ns).command
        world.car.drive(cmd.speed, cmd.curvature, PERIOD_NS / 1e9)
        world.now_ns += PERIOD_NS
    assert rc.tracker.progress is not None
    assert rc.tracker.progress.distance > 30.0  # over a lap: it did follow the route


@pytest.mark.parametrize("seed", [0, 1])
def test_a_perturbation_never_leaves_less_free_path_than_the_stop_needs(seed: int) -> None:
    cfg = route_config(speed_top_share=0.0)  # every hold perturbed (top holds are not)
    check = ArcClearance(
        cfg.car, cfg.controller, mount_x=cfg.lidar.mount_x, reaction_time=cfg.collect.reaction_time
    )
    limits = Supervisor(cfg.supervisor, cfg.car).curvature_range
    step = CollectStep(cfg, seed, ROUTE)
    world = World(start_car(), TRACK.walls)
    perturbed = shrunk = steps = 0
    for _ in range(40 * 40):
        inputs = world.inputs()
        result = step.step(inputs, world.now_ns)
        status, decision, cmd = result.collect, result.decision, result.final.command
        assert status is not None
        assert decision is not None
        steps += 1
        if status.offset != 0.0:
            perturbed += 1
            shrunk += CollectEvent.PERTURBATION_SHRUNK in status.events
            assert abs(status.offset) <= cfg.collect.curvature_perturbation + 1e-9
            assert limits[0] <= cmd.curvature <= limits[1]
            # The perturbed arc's own free path, recomputed from the scan this step saw,
            # holds the stop at the speed sent; so does the band the collector checked.
            assert check.free_path(cmd.curvature, inputs.scan) >= check.need(cmd.speed) - 1e-6
            assert status.free_path is not None
            assert check.stops_within(cmd.speed, status.free_path)
        world.car.drive(cmd.speed, cmd.curvature, PERIOD_NS / 1e9)
        world.now_ns += PERIOD_NS
        car = world.car
        assert not touches_wall(TRACK.walls_near(car.x, car.y), BODY, car.x, car.y, car.theta)
    assert perturbed > 0.3 * steps
    assert shrunk > 0


def test_at_the_lane_edge_an_outward_offset_is_dropped_for_the_hold() -> None:
    cfg = route_config(curvature_perturbation=0.5)
    straight = Route.from_points([[-50.0, 0.0], [50.0, 0.0]], name="straight")
    seed = next(s for s in range(100) if collector(cfg, s, straight).targets(START_NS)[1] > 0.2)
    rc = collector(cfg, seed, straight)
    # 0.25 m left of the route (the lane's edge is 0.3 - 0.12 m), heading along it, in an
    # open field: the offset turns left, further out.
    world = World(IdealCar(0.0, 0.25, 0.0, speed=1.0))
    sup = Supervisor(cfg.supervisor, cfg.car)
    out = rc.propose(world.inputs(), START_NS, sup.last_output)
    assert out.progress is not None
    assert out.progress.cross_track == pytest.approx(0.25)
    assert CollectEvent.LANE_EDGE in out.status.events
    assert out.status.offset == 0.0
    assert rc.counters.lane_drops == 1
    # Back on the route within the same hold, the offset stays off.
    world.car.y = 0.0
    again = rc.propose(world.inputs(), START_NS + PERIOD_NS, sup.last_output)
    assert CollectEvent.LANE_EDGE in again.status.events
    assert again.status.offset == 0.0
    assert rc.counters.lane_drops == 1
    # Right of the route the same offset turns back in: it applies.
    rc = collector(cfg, seed, straight)
    world.car.y = -0.25
    inward = rc.propose(world.inputs(), START_NS, sup.last_output)
    assert inward.status.offset > 0.2


def test_a_blocked_planner_brakes_along_the_freest_arc_not_a_swerve(tmp_path: Path) -> None:
    cfg = route_config()
    straight = Route.from_points([[-50.0, 0.0], [50.0, 0.0]], name="straight")
    rc = collector(cfg, route=straight)
    # A wall 3 cm off the car's right side: inside the obstacle margin, so no arc is free.
    wall = [[10.0, -0.1705, -0.5, -0.1705]]
    world = World(IdealCar(speed=1.5), wall)
    sup = Supervisor(cfg.supervisor, cfg.car)
    out = rc.propose(world.inputs(), START_NS, sup.last_output)
    assert out.decision is not None
    assert out.command is not None
    assert out.decision.reason == "blocked"
    assert out.decision.curvature == pytest.approx(-cfg.car.max_curvature)  # the planner's pick
    assert abs(out.command.curvature) < 0.03  # brakes straight on, along the wall
    assert CollectEvent.PLANNER_BLOCKED in out.status.events


def test_no_pose_no_proposal() -> None:
    rc = collector(route_config())
    sup = Supervisor(route_config().supervisor, route_config().car)
    out = rc.propose(StepInputs(), START_NS, sup.last_output)
    assert out.command is None
    assert out.status.events == (CollectEvent.NO_POSE,)


def test_each_drive_watches_what_its_checks_read(tmp_path: Path) -> None:
    bench = config.load(config.shipped("bench"))

    def watched(**collect: object) -> frozenset[Input]:
        return monitored_inputs(
            replace(bench, collect=replace(bench.collect, **collect)), "collect"
        )

    assert watched(drive="joystick") == {Input.IMU, Input.VESC}
    assert watched(drive="route") == set(Input)
    assert watched(drive="random") == set(Input)  # the route's distance fence reads the pose
    assert watched(drive="random", geofence_m=None) == {Input.IMU, Input.VESC, Input.LIDAR}
    polygon = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))
    assert watched(drive="random", geofence_m=None, geofence_polygon=polygon) == set(Input)


def test_without_the_speed_options_the_draws_are_the_uniform_ones() -> None:
    # A seeded collection from before the options must stay the same collection: with both
    # at 0 no extra number is drawn.
    import random

    cfg = route_config(
        speed_min=0.0, speed_max=3.0, curvature_perturbation=0.5, speed_top_share=0.0
    )
    rc = collector(cfg, seed=5)
    rng = random.Random(5)
    t = START_NS
    for _ in range(50):
        target, offset = rc.targets(t)
        assert target == rng.uniform(0.0, 3.0)
        assert offset == rng.uniform(-0.5, 0.5)
        hold = round(rng.uniform(cfg.collect.hold_min, cfg.collect.hold_max) * 1e9)
        assert rc.speed_offset == 0.0
        t += hold


def test_speed_top_share_aims_that_share_of_the_holds_at_speed_max() -> None:
    cfg = route_config(speed_min=0.0, speed_max=3.0, speed_top_share=0.3)
    rc = collector(cfg, seed=2)
    targets = []
    t = START_NS
    for _ in range(400):
        target, offset = rc.targets(t)
        targets.append(target)
        if target == 3.0:
            assert offset == 0.0  # on the planner's own line
        t = rc._until_ns or t  # the next hold
    top = np.mean(np.asarray(targets) == 3.0)
    assert 0.22 < top < 0.38
    assert min(targets) < 0.3  # the rest is still the uniform draw
    assert all(0.0 <= v <= 3.0 for v in targets)


def test_speed_offsets_hold_within_their_bounds() -> None:
    cfg = route_config(speed_perturbation=0.6)
    rc = collector(cfg, seed=4)
    offsets = []
    t = START_NS
    for _ in range(300):
        rc.targets(t)
        offsets.append(rc.speed_offset)
        t = rc._until_ns or t
    assert max(np.abs(offsets)) <= 0.6
    assert min(offsets) < -0.5
    assert max(offsets) > 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_a_speed_perturbation_never_leaves_less_free_path_than_the_stop_needs(seed: int) -> None:
    # Faster than the planner on the walled backyard, at the top of the range: every command
    # the collector speeds up still stops within the free path of the arc it commands (from
    # the scan it saw), and within the band it checked; the supervisor drives what it
    # proposes (its ramps only lag a slow-down, which the stop's reaction time allows for).
    cfg = route_config(speed_min=2.0, speed_max=3.0, speed_top_share=0.5, speed_perturbation=1.0)
    check = ArcClearance(
        cfg.car, cfg.controller, mount_x=cfg.lidar.mount_x, reaction_time=cfg.collect.reaction_time
    )
    rc = collector(cfg, seed)
    sup = Supervisor(cfg.supervisor, cfg.car, monitored=())
    world = World(start_car(), TRACK.walls)
    faster = slower = 0
    for _ in range(40 * 40):
        inputs = world.inputs()
        out = rc.propose(inputs, world.now_ns, sup.last_output)
        status, proposed = out.status, out.command
        assert proposed is not None
        slower += status.speed_offset < 0.0
        if status.speed_offset > 0.0:
            faster += 1
            need = check.need(proposed.speed)
            assert check.free_path(proposed.curvature, inputs.scan) >= need - 1e-6
            assert status.free_path is not None
            assert check.stops_within(proposed.speed, status.free_path)
        if CollectEvent.SPEED_CAPPED in status.events:
            assert status.free_path is not None
            # Lowered to the stop's limit, or to the planner's own speed when that is above
            # it already (braking at max decel): never below the plan, never above both.
            assert status.speed_offset >= 0.0
            at_limit = proposed.speed <= check.speed_limit(status.free_path) + 1e-9
            assert at_limit or status.speed_offset == 0.0
        cap = None if status.free_path is None else check.speed_limit(status.free_path)
        cmd = sup.step(SupervisorInputs(), proposed, world.now_ns, speed_cap=cap).command
        world.car.drive(cmd.speed, cmd.curvature, PERIOD_NS / 1e9)
        world.now_ns += PERIOD_NS
        car = world.car
        assert not touches_wall(TRACK.walls_near(car.x, car.y), BODY, car.x, car.y, car.theta)
    assert faster > 100
    assert slower > 100
    assert rc.counters.speed_caps > 0  # the guard did bind
    assert rc.tracker.progress is not None
    assert rc.tracker.progress.distance > 60.0  # it drove on, at pace


def test_a_speed_offset_rides_on_the_plan_and_never_accumulates() -> None:
    # An open straight, one target and one 3 s hold whose speed offset is larger than a
    # period's braking: the command is the plan's speed plus the offset, not a ramp the
    # offsets feed.
    cfg = route_config(
        speed_min=1.5,
        speed_max=1.5,
        speed_perturbation=0.8,
        curvature_perturbation=0.0,
        hold_min=3.0,
        hold_max=3.0,
    )
    straight = Route.from_points([[-5.0, 0.0], [300.0, 0.0]], name="straight")

    def first_offset(seed: int) -> float:
        rc = collector(cfg, seed, straight)
        rc.targets(START_NS)
        return rc.speed_offset

    seed = next(s for s in range(100) if first_offset(s) > 0.4)
    rc = collector(cfg, seed, straight)
    world = World(IdealCar(-5.0, 0.0, 0.0))
    sup = Supervisor(cfg.supervisor, cfg.car, monitored=())
    sent = []
    for _ in range(round(2.9 * 40)):
        out = rc.propose(world.inputs(), world.now_ns, sup.last_output)
        assert out.command is not None
        assert out.decision is not None
        plan = out.decision.command.speed
        assert out.command.speed == pytest.approx(plan + rc.speed_offset, abs=1e-9)
        assert out.status.speed_offset == pytest.approx(rc.speed_offset)
        cmd = sup.step(SupervisorInputs(), out.command, world.now_ns).command
        sent.append(cmd.speed)
        world.car.drive(cmd.speed, cmd.curvature, PERIOD_NS / 1e9)
        world.now_ns += PERIOD_NS
    assert plan == pytest.approx(1.5)  # the plan reached its target and stayed there
    assert max(sent) == pytest.approx(1.5 + rc.speed_offset)


def test_a_stop_is_never_sped_up() -> None:
    cfg = route_config(speed_perturbation=1.0, speed_top_share=1.0)
    rc = collector(cfg, seed=0)
    assert rc._speed_perturbed(0.0, 10.0, float("inf"), []) == 0.0
