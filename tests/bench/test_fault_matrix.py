"""The fault matrix's pure parts: where it injects (from the route's smoothed curvature, not
by hand), and its list of faults."""

from __future__ import annotations

import pytest

from automata.bench.faults.matrix import TRACK_FILE, position_start
from automata.bench.faults.operator import Follow
from automata.bench.faults.scenarios import FAULTS
from automata.bench.sim.track import (
    STRAIGHT_CURVATURE,
    TURN_CURVATURE,
    positions,
    smoothed_curvature,
)
from automata.planning.route import Route, load_route


def test_the_longest_straight_and_the_turn_that_ends_it() -> None:
    # A 12 m bottom leg (s 0..12), a left corner at s = 12, a 4 m leg, a 10 m top leg ...
    route = Route.from_points([(0, 0), (12, 0), (12, 4), (2, 4), (0, 0)], name="box")
    straight, turn = positions(route)
    assert straight.s == pytest.approx(6.0, abs=0.1)
    assert turn.s == pytest.approx(12.0, abs=0.1)


def test_on_the_backyard_the_points_are_a_straight_and_a_turn() -> None:
    route = load_route(TRACK_FILE)
    kappa = smoothed_curvature(route)
    straight, turn = positions(route)
    at = {p.name: abs(kappa[round(p.s / 0.05) % kappa.size]) for p in (straight, turn)}
    assert at["straight"] < STRAIGHT_CURVATURE
    assert at["turn"] > 2 * TURN_CURVATURE  # the sharpest point of T8, about 1 1/m
    # The turn ends the straight, and the car starts before the straight, on the route.
    assert 0.0 < (turn.s - straight.s) % route.length < 4.0
    assert 0.0 < (straight.s - position_start(route)) % route.length < 4.0


def test_every_fault_has_a_distinct_name() -> None:
    names = [f.name for f in FAULTS]
    assert len(set(names)) == len(names) == 14


def test_each_fault_declares_the_flow_its_kind_needs() -> None:
    flows = {f.name: f.follow for f in FAULTS}
    assert flows["sigkill"] is flows["sigkill_default"] is Follow.RESTART
    assert flows["vesc_unplug"] is Follow.SILENT
    assert flows["model_nan"] is Follow.WATCH
    assert flows["model_garbage_restart"] is Follow.REFUSE
    rest = {n for n, f in flows.items() if f is Follow.STOP}
    assert rest == set(flows) - {
        "sigkill",
        "sigkill_default",
        "vesc_unplug",
        "model_nan",
        "model_garbage_restart",
    }
