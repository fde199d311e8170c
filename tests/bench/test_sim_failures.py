"""Failure detection (a wall touched, stuck), attribution to a turn, restart after it."""

from __future__ import annotations

import math

import pytest

from automata.bench.sim.failures import (
    Failure,
    Footprint,
    StuckDetector,
    nearest_turn_along,
    restart_after,
    touches_wall,
)
from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import backyard
from automata.bench.sim.track import Track
from automata.messages import Command

FP = Footprint()  # 0.535 x 0.281, rear axle 0.1055 from the rear bumper
FRONT = FP.length - FP.rear_overhang  # 0.4295 m ahead of the rear axle


@pytest.mark.parametrize(
    ("wall", "hit"),
    [
        ((FRONT + 0.01, -1.0, FRONT + 0.01, 1.0), False),  # just clear of the front bumper
        ((FRONT - 0.01, -1.0, FRONT - 0.01, 1.0), True),
        ((-0.2, 0.15, 0.3, 0.15), False),  # along the left side, 9 mm clear
        ((-0.2, 0.13, 0.3, 0.13), True),
        ((-0.115, -1.0, -0.115, 1.0), False),  # behind the rear bumper
        ((0.1, 0.0, 0.2, 0.05), True),  # entirely inside the body
        ((0.5, 0.0, 0.0, 0.5), True),  # across the front left corner
        ((0.58, 0.0, 0.0, 0.58), False),  # past the corner (x + y = 0.57 there)
    ],
)
def test_touches_wall_box_geometry(wall: tuple[float, float, float, float], hit: bool) -> None:
    assert touches_wall([wall], FP, 0.0, 0.0, 0.0) is hit


def test_touches_wall_follows_the_pose() -> None:
    # The same bumper test with the car at (2, 1) facing +y.
    wall = (1.0, 1.0 + FRONT - 0.01, 3.0, 1.0 + FRONT - 0.01)
    assert touches_wall([wall], FP, 2.0, 1.0, math.pi / 2)
    wall = (1.0, 1.0 + FRONT + 0.01, 3.0, 1.0 + FRONT + 0.01)
    assert not touches_wall([wall], FP, 2.0, 1.0, math.pi / 2)


def test_stuck_needs_two_seconds_below_the_speed() -> None:
    d = StuckDetector(min_speed=0.1, seconds=2.0)
    s = 1_000_000_000
    d.rearm(0)
    assert not d.update(1 * s, 0.05)
    assert not d.update(1 * s + s // 2, 0.2)  # moving again: the count restarts
    assert not d.update(2 * s, 0.05)
    assert not d.update(3 * s + s // 2, 0.0)
    assert d.update(4 * s, -0.05)


def drive_straight_into_the_outer_wall_of(sim: Simulator, track: Track, turn: str) -> None:
    t = next(t for t in track.turns if t.name == turn)
    x, y, _heading = track.point_at(t.s - 0.5)
    # Face the turn's label (outside the hairpin) and drive: straight into the outer wall.
    sim.place(x, y, math.atan2(t.y - y, t.x - x))


def test_a_drive_into_the_wall_near_t5_is_blamed_on_t5(backyard_track: Track) -> None:
    sim = Simulator(backyard_track, backyard(0), seed=1)
    drive_straight_into_the_outer_wall_of(sim, backyard_track, "T5")
    failures: list[Failure] = []
    for _ in range(200):
        failures += sim.step(Command(1.5, 0.0), 0.025)
        if failures:
            break
    assert [f.kind for f in failures] == ["collision"]
    f = failures[0]
    assert f.turn == "T5"
    assert math.hypot(f.x - 6.7, f.y - 5.0) < 1.5
    # Put back on the path after T5 and before T6, at rest.
    t5, t6 = (next(t for t in backyard_track.turns if t.name == n) for n in ("T5", "T6"))
    assert t5.s < f.restart.s < t6.s
    assert (sim.state.x, sim.state.y, sim.state.theta) == (
        f.restart.x,
        f.restart.y,
        f.restart.theta,
    )
    assert sim.state.speed == 0.0
    assert sim.failures == [f]


def test_the_lap_goes_on_after_a_failure(backyard_track: Track) -> None:
    sim = Simulator(backyard_track, backyard(0), seed=1)
    drive_straight_into_the_outer_wall_of(sim, backyard_track, "T5")
    while not sim.failures:
        sim.step(Command(1.5, 0.0), 0.025)
    assert sim.location is not None
    assert sim.location.s == pytest.approx(sim.failures[0].restart.s, abs=1e-6)
    before = sim.distance
    for _ in range(40):  # the car, at rest, stays where it was put
        sim.step(Command(0.0, 0.0), 0.025)
    assert sim.distance == pytest.approx(before, abs=1e-9)
    assert len(sim.failures) == 1


def test_stuck_in_place_is_a_failure_after_two_seconds(backyard_track: Track) -> None:
    sim = Simulator(backyard_track, backyard(0), seed=2, start=backyard_track.point_at(9.5))
    failures: list[Failure] = []
    steps = 0
    while not failures and steps < 200:
        failures = sim.step(Command(0.03, 0.0), 0.025)  # too slow to count as moving
        steps += 1
    assert [f.kind for f in failures] == ["stuck"]
    assert sim.time == pytest.approx(2.0, abs=0.03)
    assert failures[0].turn == "T4"  # s = 9.5 is between T4 (7.6) and T5 (12.1), nearer T4


def test_no_failures_when_detection_is_off(backyard_track: Track) -> None:
    config = SimConfig(detect_failures=False)
    sim = Simulator(backyard_track, backyard(0), seed=2, config=config)
    for _ in range(120):
        assert sim.step(Command(0.0, 0.0), 0.025) == []


def test_blame_goes_to_the_nearest_label_along_the_path(backyard_track: Track) -> None:
    # Node 13, between the T6 and T7 hairpins, is nearest the T1 label across the infield.
    node13 = (1.2708436250686646, 2.6806514263153076)
    by_air = min(backyard_track.turns, key=lambda t: math.hypot(t.x - node13[0], t.y - node13[1]))
    assert by_air.name == "T1"
    loc = backyard_track.locate(*node13)
    assert nearest_turn_along(backyard_track, loc.s).name == "T7"
    assert nearest_turn_along(backyard_track, loc.s - 1.0).name == "T6"


@pytest.mark.parametrize("name", ["backyard_track", "indoor_track"])
def test_restart_points_are_after_the_turn_and_clear_of_walls(
    name: str, request: pytest.FixtureRequest
) -> None:
    track: Track = request.getfixturevalue(name)
    ordered = sorted(track.turns, key=lambda t: t.s)
    for k, turn in enumerate(ordered):
        r = restart_after(track, turn)
        nxt = ordered[(k + 1) % len(ordered)]
        ahead = (r.s - turn.s) % track.length
        assert 0.0 < ahead < (nxt.s - turn.s) % track.length or len(ordered) == 1
        assert not touches_wall(track.walls_near(r.x, r.y), FP, r.x, r.y, r.theta)
        # Room to set off: the restart lies at least half a metre before the next label.
        assert (nxt.s - r.s) % track.length > 0.5
