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
    cfg = route_config(speed_min=0.5, speed_max=2.5, curvature_perturbation=0.4)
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
    cfg = route_config()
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
