"""Track geometry: the path, the corridor walls, locating a point, bad files."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from automata.bench.sim.lidar_sim import LidarSim
from automata.bench.sim.track import CORRIDOR_WIDTH, Track, TrackError, load_track, track_from_dict


def test_backyard_is_the_papers_lap(backyard_track: Track) -> None:
    assert backyard_track.name == "backyard_8turn"
    assert [t.name for t in backyard_track.turns] == [f"T{i}" for i in range(1, 9)]
    assert backyard_track.length == pytest.approx(28.32, abs=0.01)
    assert np.array_equal(backyard_track.points[0], backyard_track.points[-1])
    # The labels come in driving order along the lap.
    s = [t.s for t in backyard_track.turns]
    assert s == sorted(s)
    assert backyard_track.corridor_width == CORRIDOR_WIDTH


def test_indoor_track_has_four_turns(indoor_track: Track) -> None:
    assert [t.name for t in indoor_track.turns] == ["T1", "T2", "T3", "T4"]
    assert 15.0 < indoor_track.length < 40.0


def test_hall_track_has_five_turns_in_driving_order(hall_track: Track) -> None:
    assert hall_track.name == "hall_5turn"
    assert [t.name for t in hall_track.turns] == ["T1", "T2", "T3", "T4", "T5"]
    assert hall_track.length == pytest.approx(22.69, abs=0.01)
    s = [t.s for t in hall_track.turns]
    assert s == sorted(s)
    # Each label sits at a corner of the path, not on a straight: the path's heading turns by
    # at least 45 degrees within 1 m either side of it (T3 is the L's inside, a right turn).
    for t in hall_track.turns:
        before = hall_track.point_at(t.s - 1.0)[2]
        after = hall_track.point_at(t.s + 1.0)[2]
        turn = math.remainder(after - before, math.tau)
        assert abs(turn) > math.radians(45.0), t.name
        assert (turn < 0) == (t.name == "T3"), t.name


@pytest.mark.parametrize("name", ["backyard_track", "indoor_track", "hall_track"])
def test_the_path_runs_inside_the_corridor(name: str, request: pytest.FixtureRequest) -> None:
    track: Track = request.getfixturevalue(name)
    half = track.corridor_width / 2
    sensor = LidarSim(track.walls, np.random.default_rng(0), mount_x=0.0)
    left, right = 900, 180  # the beams at +90 and -90 degrees
    for s in np.arange(0.0, track.length, 0.1):
        x, y, heading = track.point_at(float(s))
        r = sensor.true_ranges(x, y, heading)
        # Never closer than half the width (the corridor contains the path's own buffer, less
        # the 2 mm by which an arc's chords cut inside it)...
        assert r.min() >= half - 0.002
        # ...no wall is missing (a beam would escape to infinity)...
        assert np.all(np.isfinite(r))
        # ...and away from the corners, where the smoothed centre adds room, no wider.
        if np.min(np.abs(track.cumulative - s)) > 0.8:
            assert r[left] <= half + 0.05
            assert r[right] <= half + 0.05


@pytest.mark.parametrize("name", ["backyard_track", "indoor_track", "hall_track"])
def test_walls_keep_the_corridor_on_their_left(name: str, request: pytest.FixtureRequest) -> None:
    track: Track = request.getfixturevalue(name)
    a, b = track.walls[:, :2], track.walls[:, 2:]
    mid = (a + b) / 2
    e = b - a
    left = mid + 0.01 * np.stack([-e[:, 1], e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
    right = 2 * mid - left
    inside = [abs(track.locate(px, py).offset) for px, py in left]
    outside = [abs(track.locate(px, py).offset) for px, py in right]
    half = track.corridor_width / 2
    # Inside the corridor within the (smoothing-widened) half width; outside beyond half.
    assert max(inside) < half + 0.4
    assert min(outside) > half - 0.01
    assert np.all(np.array(outside) > np.array(inside))


def test_locate_returns_arc_length_and_signed_offset(backyard_track: Track) -> None:
    for s in (0.5, 4.0, 12.3, 27.9):
        x, y, heading = backyard_track.point_at(s)
        lx, ly = x - 0.2 * math.sin(heading), y + 0.2 * math.cos(heading)  # 0.2 m to the left
        loc = backyard_track.locate(lx, ly, s_hint=s)
        assert loc.s == pytest.approx(s, abs=1e-6)
        assert loc.offset == pytest.approx(0.2, abs=1e-6)
        assert backyard_track.locate(lx, ly).s == pytest.approx(s, abs=1e-6)


def test_locate_with_a_hint_stays_on_the_driven_leg(backyard_track: Track) -> None:
    # Node 13 of the backyard is nearer across the infield to another leg than along the road;
    # with the hint, progress stays where the car is driving.
    for s in np.arange(0.0, backyard_track.length, 0.05):
        x, y, _ = backyard_track.point_at(float(s))
        loc = backyard_track.locate(x, y, s_hint=float(s) - 0.05, window=1.0)
        assert loc.s == pytest.approx(float(s) % backyard_track.length, abs=1e-6)


def test_walls_near_covers_the_footprint(backyard_track: Track) -> None:
    rng = np.random.default_rng(3)
    walls = backyard_track.walls
    for _ in range(200):
        x, y = rng.uniform(-1.5, 7.5), rng.uniform(-1.0, 6.0)
        near = set(backyard_track.walls_near(x, y))
        a, e = walls[:, :2], walls[:, 2:] - walls[:, :2]
        t = np.clip(((x - a[:, 0]) * e[:, 0] + (y - a[:, 1]) * e[:, 1]) / (e**2).sum(1), 0, 1)
        d = np.hypot(a[:, 0] + t * e[:, 0] - x, a[:, 1] + t * e[:, 1] - y)
        for k in np.flatnonzero(d <= 0.5):
            assert tuple(walls[k].tolist()) in near


SQUARE = {
    "nodes": {0: [0.0, 0.0], 1: [4.0, 0.0], 2: [4.0, 4.0], 3: [0.0, 4.0]},
    "edges": [[0, 1], [1, 2], [2, 3], [3, 0]],
    "lap": [0, 1, 2, 3, 0],
    "turns": {"A": [4.2, -0.2]},
}


def test_a_minimal_track_from_data() -> None:
    track = track_from_dict(SQUARE)
    assert track.length == pytest.approx(16.0)
    assert track.turns[0].s == pytest.approx(4.0)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"lap": [0, 1, 2, 3]}, "lap"),
        ({"lap": [0, 2, 1, 3, 0]}, "lap[1]"),
        ({"lap": [0, 1, 7, 3, 0]}, "lap[2]"),
        ({"nodes": {0: [0.0, 0.0], 1: [4.0], 2: [4.0, 4.0], 3: [0.0, 4.0]}}, "nodes.1"),
        ({"turns": {"A": "here"}}, "turns.A"),
        ({"lap": [0, 1, 1, 2, 3, 0], "edges": None}, "lap[2]"),
    ],
)
def test_bad_track_data_names_the_key(change: dict[str, object], key: str) -> None:
    with pytest.raises(TrackError, match="^" + re.escape(key) + ":"):
        track_from_dict({**SQUARE, **change})


def test_unreadable_file_is_a_track_error(tmp_path: Path) -> None:
    with pytest.raises(TrackError, match="cannot read"):
        load_track(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes: [", encoding="utf-8")
    with pytest.raises(TrackError, match="not valid YAML"):
        load_track(bad)
