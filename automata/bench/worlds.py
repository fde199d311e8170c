"""The bench's worlds, in one registry: each track, the terrain it lies on, the corridor between
its walls and the planner's carrot on it. The CLI's choices, the fast mode, the experiment, the
fault matrix and the benchmarks all read it, so a new world is one row here.

``route_for``, ``track_for`` and ``terrain_for`` build a world's parts once per process (an
experiment drives the same laps' terrains over and over).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal

from automata.bench.sim.terrain import BACKYARD, HALL, INDOOR, Terrain, TerrainLayout
from automata.bench.sim.track import CORRIDOR_WIDTH, Track, load_track
from automata.planning.route import TRACKS_DIR, Route, load_route

TrackName = Literal["backyard", "indoor", "hall"]
CollectDrive = Literal["random", "route"]
"""How the bench's collections drive (``collect.drive``; a person drives the joystick's)."""

# The planner's carrot, m ahead on the path. The config's default (1.0 m) makes the sampled-arc
# baseline turn in too late for the backyard's double corners even on ideal ground (no
# understeer, no slip, no drag): it failed T2, T4 and T6 in every lap from 2.0 m/s. With 1.3 m
# the same ideal-ground laps were clean up to 2.0 m/s and failed only T4 (3 of 3 laps) at
# 2.3 m/s and T2-T4 at 2.5 m/s, so on the real terrain the failures come from the terrain, not
# from the planner's geometry, which no inverse kinodynamic model could fix.
CARROT_DISTANCE: Final = 1.3

HALL_TRACK: Final = "hall"
"""The harder unseen track's name: the prefix of its own model and controllers."""


@dataclass(frozen=True, slots=True)
class World:
    """A track, the terrain layout it lies on, the route file the controller follows, and how
    the bench drives it."""

    name: TrackName
    route_file: Path
    layout: TerrainLayout
    seed_id: int  # keeps each world's lap and collection seeds apart (never reuse one)
    corridor_width: float = CORRIDOR_WIDTH  # m, wall to wall (sim.track says why)
    carrot_distance: float = CARROT_DISTANCE


WORLDS: Final[dict[str, World]] = {
    "backyard": World("backyard", TRACKS_DIR / "backyard_8turn.yaml", BACKYARD, seed_id=1),
    "indoor": World("indoor", TRACKS_DIR / "indoor_4turn.yaml", INDOOR, seed_id=2),
    # The harder unseen track: low vibration but poor grip under two of its turns.
    "hall": World("hall", TRACKS_DIR / "hall_5turn.yaml", HALL, seed_id=3),
}
TRACK_NAMES: Final = tuple(WORLDS)
"""The worlds' names, for the CLI's choices."""


_ROUTES: dict[Path, Route] = {}
_TRACKS: dict[tuple[Path, float], Track] = {}
_TERRAINS: dict[tuple[TerrainLayout, int, int], Terrain] = {}
_TERRAINS_KEPT = 32  # about 3 MB each: an experiment's 10 laps x 2 tracks, with room


def route_for(path: Path) -> Route:
    """The route of a track file, loaded once per process."""
    if path not in _ROUTES:
        _ROUTES[path] = load_route(path)
    return _ROUTES[path]


def track_for(path: Path, corridor_width: float) -> Track:
    """The simulator's track (walls) for a file and width, built once per process."""
    key = (path, corridor_width)
    if key not in _TRACKS:
        _TRACKS[key] = load_track(path, corridor_width)
    return _TRACKS[key]


def terrain_for(layout: TerrainLayout, seed: int, lap: int) -> Terrain:
    """A terrain with one lap's jitter, rasterised once per process (the settings of an
    experiment drive the same laps' terrains)."""
    key = (layout, seed, lap)
    if key not in _TERRAINS:
        if len(_TERRAINS) >= _TERRAINS_KEPT:
            _TERRAINS.clear()
        _TERRAINS[key] = Terrain.generate(layout, seed, lap)
    return _TERRAINS[key]
