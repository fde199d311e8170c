"""The terrain map: continuous properties, the backyard's layout, per-lap jitter, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from automata.bench.sim.terrain import (
    BACKYARD,
    HALL,
    MATERIALS,
    Terrain,
    TerrainLayout,
    backyard,
    hall,
    indoor,
)
from automata.bench.sim.track import Track

TRAINING = {p.material for p in BACKYARD.patches} | {BACKYARD.background}  # what it learns on


def test_properties_are_continuous_not_a_few_classes() -> None:
    t = backyard(0)
    k = t.field("understeer")
    assert len(np.unique(np.round(k, 4))) > 500
    # Soft patch edges: from one cell to the next, no jump of even half the contrast
    # between cement and mud.
    contrast = MATERIALS["mud"].understeer - MATERIALS["cement"].understeer
    assert np.abs(np.diff(k, axis=0)).max() < contrast / 2
    assert np.abs(np.diff(k, axis=1)).max() < contrast / 2


def test_same_seed_and_lap_same_map_other_lap_other_map() -> None:
    a, b = backyard(5, lap=3), backyard(5, lap=3)
    assert np.array_equal(a.fields, b.fields)
    c = a.for_lap(4)
    assert c.lap == 4
    assert not np.array_equal(a.fields, c.fields)
    assert a.for_lap(3) is a
    assert not np.array_equal(backyard(6, lap=3).fields, a.fields)


def test_jitter_keeps_the_layout() -> None:
    # Laps differ, but a cement cell stays far less slippery than a mud cell.
    for lap in range(5):
        t = backyard(1, lap)
        cement = t.at(-1.2, 0.0).understeer  # the patio at T8
        mud = t.at(4.25, 3.35).understeer  # the mud before T6
        assert cement < 0.6 * mud


def test_turn_8_comes_right_after_grass_turns_to_cement(backyard_track: Track) -> None:
    # Driving down the left side towards T8, roughness falls from grass to cement.
    t = backyard(0)
    t8 = next(turn for turn in backyard_track.turns if turn.name == "T8")
    before = [t.at(*backyard_track.point_at(t8.s - d)[:2]).roughness for d in (4.0, 3.5)]
    at = [t.at(*backyard_track.point_at(t8.s - d)[:2]).roughness for d in (0.5, 0.0)]
    assert min(before) > 2 * max(at)


def test_understeer_and_roughness_are_related_but_not_the_same() -> None:
    # Across many laps of jitter, cell by cell over the track region.
    k, r = [], []
    for lap in range(8):
        t = backyard(2, lap)
        k.append(t.field("understeer")[::4, ::4].ravel())
        r.append(t.field("roughness")[::4, ::4].ravel())
    corr = np.corrcoef(np.concatenate(k), np.concatenate(r))[0, 1]
    assert 0.2 < corr < 0.9


def test_indoor_floor_is_smooth_wood() -> None:
    t = indoor(0)
    wood = MATERIALS["wood"]
    assert t.field("roughness").max() < 0.15
    assert t.field("clutter").max() == 0.0
    assert np.median(t.field("understeer")) == pytest.approx(wood.understeer, rel=0.5)


def test_outside_the_bounds_the_map_repeats() -> None:
    t = backyard(0)
    x0, y0, x1, y1 = BACKYARD.bounds
    w, h = x1 - x0, y1 - y0
    for x, y in [(0.33, 0.47), (6.04, 4.06), (-1.07, 2.02)]:  # not on a cell boundary
        assert t.at(x + w, y) == t.at(x, y)
        assert t.at(x - 3 * w, y + 2 * h) == t.at(x, y)


def test_a_terrain_needs_known_materials() -> None:
    with pytest.raises(ValueError, match="unknown material 'lava'"):
        Terrain.generate(TerrainLayout("x", "lava", (), (), (0.0, 0.0, 1.0, 1.0)), seed=0)


def test_wet_tile_is_smooth_but_grips_worst_of_all() -> None:
    assert sorted(TRAINING) == ["cement", "grass", "mud"]
    tile = MATERIALS["wet_tile"]
    training = [MATERIALS[m] for m in TRAINING]
    # The IMU's view: no rougher than the smoothest training ground (cement)...
    assert tile.roughness <= min(g.roughness for g in training)
    assert tile.clutter == 0.0
    # ...and the car's: it turns less and slips more than on any of them, with less grip.
    assert tile.understeer > max(g.understeer for g in training)
    assert tile.friction < min(g.friction for g in training)
    assert tile.slip > max(g.slip for g in training)


def test_hall_tile_differs_in_kind_from_the_backyard() -> None:
    """In the backyard smooth ground steers well; the hall's tile is as smooth and steers worst."""
    k, r = [], []
    for lap in range(1, 6):
        t = backyard(0, lap)
        k.append(t.field("understeer").ravel())
        r.append(t.field("roughness").ravel())
    yard_k, yard_r = np.concatenate(k), np.concatenate(r)
    h = hall(0, 1)
    tile = h.field("understeer") > 2 * MATERIALS["cement"].understeer
    assert tile.sum() > 200  # two patches of about 1 m across, in 0.1 m cells
    tile_r = h.field("roughness")[tile]
    smooth = yard_r <= np.percentile(tile_r, 90)
    assert smooth.sum() > 100  # the backyard has ground this smooth (its cement)...
    # ...where it understeers far less than the tile does.
    assert np.percentile(yard_k[smooth], 99) < 0.5 * np.median(h.field("understeer")[tile])
    assert HALL.background == "cement"
    assert {p.material for p in HALL.patches} == {"wet_tile"}


def test_hall_tile_lies_under_t2_and_t4(hall_track: Track) -> None:
    """The patches are where the turns are: T2 and T4 on tile, T1, T3 and T5 on concrete."""
    cement, tile = MATERIALS["cement"], MATERIALS["wet_tile"]
    for lap in range(1, 4):
        t = hall(0, lap)
        for turn in hall_track.turns:
            # The path through the turn, 0.5 m either side of the label.
            ground = [
                t.at(*hall_track.point_at(float(s))[:2])
                for s in np.arange(turn.s - 0.5, turn.s + 0.51, 0.1)
            ]
            mean_k = float(np.mean([g.understeer for g in ground]))
            if turn.name in ("T2", "T4"):
                assert mean_k > 0.7 * tile.understeer, (lap, turn.name)
                assert max(g.friction for g in ground) < 0.75, (lap, turn.name)
                assert max(g.roughness for g in ground) < cement.roughness, (lap, turn.name)
            else:
                assert mean_k < 2 * cement.understeer, (lap, turn.name)
