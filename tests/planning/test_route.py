"""Route: Pi(s), the windowed projection rho(x), the carrot, laps, and the route file rules."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from automata.config import ControllerConfig, RouteConfig
from automata.planning.route import (
    TRACKS_DIR,
    Progress,
    Route,
    RouteError,
    Tracker,
    load_route,
    route_from_dict,
    shipped_route,
)

BACKYARD = TRACKS_DIR / "backyard_8turn.yaml"


@pytest.fixture(scope="module")
def backyard() -> Route:
    return shipped_route("backyard_8turn")


def wandering_laps(route: Route, laps: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """True arc lengths and positions of a car that wanders up to 0.9 m off the path, noisily."""
    rng = np.random.default_rng(seed)
    s_true = np.arange(0.0, laps * route.length, 0.05)
    xy = np.empty((s_true.size, 2))
    for k, s in enumerate(s_true):
        p = route.point_at(float(s))
        offset = 0.9 * math.sin(2 * math.pi * s / 7.3) + rng.normal(0.0, 0.1)
        xy[k] = (p.x - offset * math.sin(p.heading), p.y + offset * math.cos(p.heading))
    return s_true, xy


def test_backyard_track_is_the_closed_lap_of_the_file(backyard: Route) -> None:
    raw = yaml.safe_load(BACKYARD.read_text())
    lap = raw["lap"]
    assert backyard.closed
    assert backyard.name == "backyard_8turn"
    assert backyard.points.shape == (len(lap), 2)
    want = sum(math.dist(raw["nodes"][a], raw["nodes"][b]) for a, b in itertools.pairwise(lap))
    assert backyard.length == pytest.approx(want)
    for i, node in enumerate(lap):
        p = backyard.point_at(float(backyard.cumulative[i]))
        assert (p.x, p.y) == pytest.approx(tuple(raw["nodes"][node]))


def test_turn_labels_come_in_driving_order(backyard: Route) -> None:
    assert [t.label for t in backyard.turns] == [f"T{i}" for i in range(1, 9)]
    s = [t.s for t in backyard.turns]
    assert s == sorted(s)
    for t in backyard.turns:
        p = backyard.point_at(t.s)
        assert math.hypot(p.x - t.x, p.y - t.y) < 1.0  # labels sit beside the path


def test_pi_wraps_on_a_closed_route_and_clamps_on_an_open_one() -> None:
    square = Route.from_points([[0, 0], [2, 0], [2, 2], [0, 2], [0, 0]])
    assert square.closed
    assert square.length == 8.0
    p = square.point_at(9.0)
    assert (p.x, p.y, p.s) == pytest.approx((1.0, 0.0, 1.0))
    p = square.point_at(3.0)
    assert (p.x, p.y, p.heading) == pytest.approx((2.0, 1.0, math.pi / 2))
    line = Route.from_points([[0, 0], [3, 0]])
    assert not line.closed
    assert (line.point_at(5.0).x, line.point_at(-1.0).x) == (3.0, 0.0)


def test_noisy_laps_never_jump_legs_and_count_laps(backyard: Route) -> None:
    s_true, xy = wandering_laps(backyard, 2.02, seed=0)
    tracker = Tracker(backyard, search_window=3.0, carrot_distance=1.0)
    previous = -math.inf
    for s, (x, y) in zip(s_true, xy, strict=True):
        progress = tracker.update(float(x), float(y))
        assert progress.distance >= previous  # monotone
        # Wandering 0.9 m off the path near a corner shifts the projection by about as much;
        # a jump to another leg would be metres.
        assert abs(progress.distance - s) < 1.5
        assert progress.lap == max(math.floor(progress.distance / backyard.length), 0)
        previous = progress.distance
    assert tracker.progress is not None
    assert tracker.progress.lap == 2


def test_the_window_is_what_keeps_the_projection_on_its_leg(backyard: Route) -> None:
    # The same drive projected onto the whole track does jump: the test above can fail.
    s_true, xy = wandering_laps(backyard, 1.0, seed=0)
    jumps = []
    for s, (x, y) in zip(s_true, xy, strict=True):
        d = (backyard.locate(float(x), float(y)).s - s) % backyard.length
        jumps.append(min(d, backyard.length - d))
    assert max(jumps) > 3.0


def test_carrot_is_delta_ahead_along_the_path(backyard: Route) -> None:
    _s_true, xy = wandering_laps(backyard, 1.0, seed=1)
    for delta in (0.5, 1.0, 2.5):
        tracker = Tracker(backyard, search_window=3.0, carrot_distance=delta)
        for x, y in xy[::7]:
            progress = tracker.update(float(x), float(y))
            carrot = tracker.carrot()
            ahead = (carrot.s - progress.s) % backyard.length
            assert ahead == pytest.approx(delta, abs=1e-9)
            here = backyard.point_at(progress.distance)
            assert math.hypot(carrot.x - here.x, carrot.y - here.y) <= delta + 1e-9


def test_a_start_just_behind_the_start_line_is_a_run_up(backyard: Route) -> None:
    start = backyard.point_at(-0.2)
    tracker = Tracker(backyard, search_window=3.0, carrot_distance=1.0)
    first = tracker.update(start.x, start.y)
    assert first.distance == pytest.approx(-0.2)
    assert first.lap == 0
    for s in np.arange(-0.15, backyard.length - 0.05, 0.1):
        p = backyard.point_at(float(s))
        assert tracker.update(p.x, p.y).lap == 0
    p = backyard.point_at(0.3)
    assert tracker.update(p.x, p.y).lap == 1


def test_progress_does_not_go_back_when_the_car_does() -> None:
    line = Route.from_points([[0, 0], [10, 0]])
    tracker = Tracker(line, search_window=3.0, carrot_distance=1.0)
    assert tracker.update(4.0, 0.0).distance == pytest.approx(4.0)
    assert tracker.update(3.0, 0.0).distance == pytest.approx(4.0)
    assert tracker.update(9.0, 0.0).distance == pytest.approx(7.0)  # at most the window ahead


def test_cross_track_error_is_signed_left_positive() -> None:
    line = Route.from_points([[0, 0], [10, 0]])
    left = line.advance(line.locate(2.0, 0.0), 3.0, 0.4, 3.0)
    right = line.advance(line.locate(2.0, 0.0), 3.0, -0.25, 3.0)
    assert left.cross_track == pytest.approx(0.4)
    assert right.cross_track == pytest.approx(-0.25)
    assert (left.x, left.y, left.s) == pytest.approx((3.0, 0.0, 3.0))


def test_open_route_end_remaining_and_carrot() -> None:
    line = Route.from_points([[0, 0], [4, 0], [4, 3]])
    p = line.locate(3.5, 0.1)
    assert line.remaining(p) == pytest.approx(3.5)
    carrot = line.carrot(p, 10.0)
    assert (carrot.x, carrot.y) == pytest.approx((4.0, 3.0))
    assert p.lap == 0
    closed = Route.from_points([[0, 0], [4, 0], [4, 3]], closed=True)
    assert closed.closed
    assert closed.length == pytest.approx(12.0)
    assert closed.remaining(closed.locate(1.0, 0.0)) == math.inf


def test_tracker_reset_searches_the_whole_route_again() -> None:
    line = Route.from_points([[0, 0], [20, 0]])
    tracker = Tracker(line, search_window=3.0, carrot_distance=1.0)
    tracker.update(1.0, 0.0)
    assert tracker.update(15.0, 0.0).distance == pytest.approx(4.0)
    tracker.reset()
    assert tracker.progress is None
    assert tracker.update(15.0, 0.0).distance == pytest.approx(15.0)
    tracker.reset(Progress(10.0, 10.0, 0, 0.0, 10.0, 0.0, 0.0, 0))
    assert tracker.update(12.0, 0.0).distance == pytest.approx(12.0)
    with pytest.raises(RuntimeError):
        Tracker(line, search_window=3.0, carrot_distance=1.0).carrot()


def test_load_route_reads_yaml_and_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "oval.yaml"
    path.write_text("nodes: {a: [0, 0], b: [3, 0], c: [3, 2]}\nlap: [a, b, c, a]\n")
    route = load_route(path)
    assert route.closed
    assert route.name == "oval"
    with pytest.raises(RouteError, match="cannot read"):
        load_route(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes: [\n")
    with pytest.raises(RouteError, match="not valid YAML"):
        load_route(bad)


@pytest.mark.parametrize(
    ("raw", "key"),
    [
        ({"lap": [0, 1]}, "route.nodes"),
        ({"nodes": {0: [0, 0], 1: [1, 0]}, "lap": [0]}, "route.lap"),
        ({"nodes": {0: [0, 0], 1: [1, 0]}, "lap": [0, 1, 7]}, r"route.lap\[2\]"),
        ({"nodes": {0: [0, 0], 1: "x"}, "lap": [0, 1]}, "route.nodes.1"),
        ({"nodes": {0: [0, 0], 1: [1, float("nan")]}, "lap": [0, 1]}, "route.nodes.1"),
        ({"nodes": {0: [0, 0], 1: [0, 0]}, "lap": [0, 1]}, "coincide"),
        ({"nodes": {0: [0, 0], 1: [1, 0]}, "lap": [0, 1, 0]}, "three distinct"),
        (
            {"nodes": {0: [0, 0], 1: [1, 0], 2: [1, 1]}, "lap": [0, 2], "edges": [[0, 1]]},
            r"route.lap\[0\]..lap\[1\]",
        ),
        ({"nodes": {0: [0, 0], 1: [1, 0]}, "lap": [0, 1], "turns": {"T1": [1]}}, "turns.T1"),
    ],
)
def test_route_errors_name_the_key(raw: object, key: str) -> None:
    with pytest.raises(RouteError, match=key):
        route_from_dict(raw)


def test_tracker_from_config_sections() -> None:
    line = Route.from_points([[0, 0], [20, 0]])
    tracker = Tracker.from_config(
        line, RouteConfig(search_window=2.0), ControllerConfig(carrot_distance=1.5)
    )
    assert (tracker.search_window, tracker.carrot_distance) == (2.0, 1.5)
    tracker.update(1.0, 0.0)
    assert tracker.carrot().x == pytest.approx(2.5)


def test_window_must_be_positive() -> None:
    line = Route.from_points([[0, 0], [1, 0]])
    with pytest.raises(ValueError, match="window"):
        line.advance(line.locate(0.0, 0.0), 0.5, 0.0, 0.0)
    with pytest.raises(ValueError, match="search_window"):
        Tracker(line, search_window=0.0, carrot_distance=1.0)
