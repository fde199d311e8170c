"""Terrain: a map of patches with continuous ground properties, jittered lap by lap.

A ``TerrainLayout`` is a background material, material patches (soft-edged ellipses painted
over it in order) and leaf/twig covers (soft ellipses of a density in [0, 1] that add their
effect on top of whatever lies below). ``Terrain.generate(layout, seed, lap)`` rasterises it
onto a grid of ``layout.cell`` metres, with

- a smooth random field (a few seeded Fourier modes) that makes the properties vary inside a
  patch, fixed for the seed;
- per-lap jitter, as when the paper's operators reshuffled the leaves: each patch's properties
  are scaled by log-normal factors drawn for (seed, lap), and covers move and thin or thicken.
  The understeer and the roughness factors share a latent draw (correlation ``_RHO``), so the
  vibration a patch causes says something, but not everything, about how it steers.

Properties (``Ground``): ``understeer`` k (s^2/m^2; achieved curvature = commanded * 1/(1+k v^2)),
``friction`` mu (lateral acceleration cap mu*g), ``drag`` (rolling resistance, deceleration
drag*g at the wheels), ``roughness`` (vibration amplitude per m/s of speed, dimensionless),
``slip`` (longitudinal wheel slip fraction), ``yaw_lag`` (s, time constant of the yaw rate),
``vib_hz`` (natural frequency of the vibration at 1 m/s) and ``clutter`` (twig/leaf density,
which makes the vibration impulsive). Outside its bounds the map repeats periodically, so free
driving off the map (data collection) keeps meeting the same mix of ground.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

_RHO = 0.6  # correlation of the per-patch understeer and roughness jitter (log scale)
_SD_UNDERSTEER = 0.22  # per-lap log-normal jitter of a patch's understeer
_SD_ROUGHNESS = 0.25
_SD_DRAG = 0.2
_SD_FRICTION = 0.06
_FIELD_SD = 0.12  # smooth within-patch variation (log scale) of understeer, roughness, drag
_FIELD_MODES = 6
_COVER_SHIFT_M = 0.3  # per-lap displacement of a leaf cover (sd per axis)
_COVER_DENSITY_SD = 0.15
_CACHED_LAPS = 16  # terrains kept by for_lap (about 1.5 MB each): an experiment's 10 laps


class Ground(NamedTuple):
    """Ground properties at a point (units in the module docstring)."""

    understeer: float
    friction: float
    drag: float
    roughness: float
    slip: float
    yaw_lag: float
    vib_hz: float
    clutter: float


_N_PROPS = len(Ground._fields)

MATERIALS: dict[str, Ground] = {
    "cement": Ground(0.025, 0.95, 0.03, 0.15, 0.01, 0.035, 30.0, 0.0),
    "grass": Ground(0.060, 0.78, 0.09, 0.50, 0.03, 0.06, 16.0, 0.0),
    "mud": Ground(0.090, 0.62, 0.15, 0.30, 0.06, 0.08, 11.0, 0.0),
    "wood": Ground(0.050, 0.72, 0.02, 0.07, 0.01, 0.045, 38.0, 0.0),
    # Glazed floor tile under a film of water: smoother than any training ground (it hums
    # faintly, at a high pitch), yet it grips least of all. It differs from the training
    # terrain in kind, not only in level: there, vibration rose with understeer (grass and
    # mud shake and slide, cement does neither), here the IMU reads easy ground while the car
    # turns much less than commanded. Not in the backyard, so never in the training data.
    "wet_tile": Ground(0.120, 0.55, 0.02, 0.05, 0.07, 0.06, 45.0, 0.0),
}
"""Base properties of each material (before jitter and the smooth field)."""

LEAF_COVER = Ground(0.035, -0.12, 0.04, 0.35, 0.02, 0.02, -4.0, 1.0)
"""What a leaf/twig cover of density 1 adds to the ground under it."""


@dataclass(frozen=True, slots=True)
class Patch:
    """An ellipse of one material: centre, semi-axes (m), rotation (rad), soft edge width (m)."""

    material: str
    cx: float
    cy: float
    rx: float
    ry: float
    angle: float = 0.0
    edge: float = 0.25


@dataclass(frozen=True, slots=True)
class Cover:
    """An ellipse of leaves, stalks and twigs of a density in [0, 1]."""

    cx: float
    cy: float
    rx: float
    ry: float
    density: float
    angle: float = 0.0
    edge: float = 0.3


@dataclass(frozen=True, slots=True)
class TerrainLayout:
    """What lies where. ``bounds`` = (x0, y0, x1, y1) of the rasterised region, m."""

    name: str
    background: str
    patches: tuple[Patch, ...]
    covers: tuple[Cover, ...]
    bounds: tuple[float, float, float, float]
    cell: float = 0.1


BACKYARD = TerrainLayout(
    name="backyard",
    background="grass",
    patches=(
        # The patio: the left end of the lap, so T8 comes right after grass turns to cement.
        Patch("cement", -0.9, 0.5, 1.2, 1.45),
        # A path of pavers along the bottom straight, under T2.
        Patch("cement", 3.0, -0.45, 1.5, 0.45, angle=0.2),
        Patch("mud", 6.9, 2.6, 0.6, 0.9),
        Patch("mud", 4.25, 3.35, 0.55, 0.85),
        Patch("mud", 1.35, 3.75, 0.5, 0.75),
    ),
    covers=(
        Cover(6.3, 4.6, 1.0, 0.8, 0.85),  # T5
        Cover(4.6, 2.25, 0.75, 0.6, 0.55),  # T6
        Cover(1.0, 5.0, 1.0, 0.75, 0.75),  # T7
        Cover(2.0, 0.7, 0.8, 0.6, 0.6),  # T1-T2
        Cover(-0.9, 3.3, 0.5, 0.9, 0.5),
        Cover(5.2, 0.2, 0.6, 0.5, 0.4),  # T3-T4
    ),
    bounds=(-2.5, -1.8, 8.5, 6.8),
)
"""The backyard of the seen-terrain experiment: grass with cement, mud and leaf cover."""

INDOOR = TerrainLayout(
    name="indoor",
    background="wood",
    patches=(),
    covers=(),
    bounds=(-1.5, -1.5, 10.5, 7.5),
)
"""The unseen terrain: a smooth wooden floor (varying only by the smooth field and jitter)."""

HALL = TerrainLayout(
    name="hall",
    background="cement",
    patches=(
        # Wet tile under T2, reaching back into T1's exit and on to T3's entry (the outer
        # wall of the corner, where an understeering car goes).
        Patch("wet_tile", 6.9, 2.5, 0.8, 1.1),
        # Wet tile over the top of the hairpin T4.
        Patch("wet_tile", 2.8, 5.7, 1.2, 0.8),
    ),
    covers=(),
    bounds=(-1.5, -1.5, 8.5, 7.5),
)
"""The harder unseen terrain: sealed concrete with wet tile where two turns are."""


@dataclass(frozen=True, slots=True, eq=False)
class Terrain:
    """A rasterised layout for one lap. ``at(x, y)`` is the hot path (pure Python, O(1))."""

    layout: TerrainLayout
    seed: int
    lap: int
    fields: npt.NDArray[np.float64]  # (nx, ny, len(Ground._fields))
    _cells: tuple[Ground, ...]
    _nx: int
    _ny: int

    @staticmethod
    def generate(layout: TerrainLayout, seed: int, lap: int = 0) -> Terrain:
        """Rasterise ``layout`` with the smooth field of ``seed`` and the jitter of ``lap``."""
        fields = _rasterise(layout, seed, lap)
        cells = tuple(Ground(*row) for row in fields.reshape(-1, _N_PROPS).tolist())
        return Terrain(layout, seed, lap, fields, cells, int(fields.shape[0]), int(fields.shape[1]))

    def for_lap(self, lap: int) -> Terrain:
        """The same layout and seed with the jitter of another lap (memoised: an experiment
        drives the same laps with each controller)."""
        return self if lap == self.lap else _generate_cached(self.layout, self.seed, lap)

    def at(self, x: float, y: float) -> Ground:
        """The ground under a point (the map repeats outside its bounds)."""
        lay = self.layout
        i = math.floor((x - lay.bounds[0]) / lay.cell) % self._nx
        j = math.floor((y - lay.bounds[1]) / lay.cell) % self._ny
        return self._cells[i * self._ny + j]

    def field(self, name: str) -> npt.NDArray[np.float64]:
        """One property as a (nx, ny) raster, e.g. for a plot of the map."""
        return self.fields[:, :, Ground._fields.index(name)]


@functools.lru_cache(maxsize=_CACHED_LAPS)
def _generate_cached(layout: TerrainLayout, seed: int, lap: int) -> Terrain:
    return Terrain.generate(layout, seed, lap)


def backyard(seed: int, lap: int = 0) -> Terrain:
    """The backyard terrain of the seen-terrain experiment."""
    return Terrain.generate(BACKYARD, seed, lap)


def indoor(seed: int, lap: int = 0) -> Terrain:
    """The unseen indoor terrain (wood)."""
    return Terrain.generate(INDOOR, seed, lap)


def hall(seed: int, lap: int = 0) -> Terrain:
    """The hall terrain: concrete with wet tile under T2 and T4 (hall_5turn.yaml)."""
    return Terrain.generate(HALL, seed, lap)


def _grid(layout: TerrainLayout) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    x0, y0, x1, y1 = layout.bounds
    if not (x1 > x0 and y1 > y0 and layout.cell > 0):
        raise ValueError(f"terrain {layout.name!r}: empty bounds or cell")
    nx = math.ceil((x1 - x0) / layout.cell - 1e-9)  # 11.0 / 0.1 is 110.00000000000001
    ny = math.ceil((y1 - y0) / layout.cell - 1e-9)
    xs = x0 + (np.arange(nx) + 0.5) * layout.cell
    ys = y0 + (np.arange(ny) + 0.5) * layout.cell
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return gx, gy


def _ellipse_weight(
    gx: npt.NDArray[np.float64],
    gy: npt.NDArray[np.float64],
    cx: float,
    cy: float,
    rx: float,
    ry: float,
    angle: float,
    edge: float,
) -> npt.NDArray[np.float64]:
    """1 inside, 0 outside, a smooth ramp about ``edge`` wide across the boundary."""
    c, s = math.cos(angle), math.sin(angle)
    u = (gx - cx) * c + (gy - cy) * s
    v = -(gx - cx) * s + (gy - cy) * c
    rho = np.sqrt((u / rx) ** 2 + (v / ry) ** 2)
    # Distance outside the boundary, approximately, in metres (negative inside).
    outside = (rho - 1.0) * min(rx, ry)
    return 1.0 / (1.0 + np.exp(np.clip(outside / (edge / 4.0), -50.0, 50.0)))


def _material(name: str) -> npt.NDArray[np.float64]:
    try:
        return np.array(MATERIALS[name], dtype=np.float64)
    except KeyError as e:
        raise ValueError(f"unknown material {name!r} (known: {', '.join(MATERIALS)})") from e


def _jitter(base: npt.NDArray[np.float64], rng: np.random.Generator) -> npt.NDArray[np.float64]:
    """A patch's properties with its per-lap factors (understeer and roughness correlated)."""
    z1, z2, z3, z4 = rng.standard_normal(4)
    out: npt.NDArray[np.float64] = base.copy()
    out[0] *= math.exp(_SD_UNDERSTEER * z1)
    out[1] *= math.exp(_SD_FRICTION * (-0.5 * z1 + math.sqrt(0.75) * z4))
    out[2] *= math.exp(_SD_DRAG * (0.5 * z1 + math.sqrt(0.75) * z3))
    out[3] *= math.exp(_SD_ROUGHNESS * (_RHO * z1 + math.sqrt(1.0 - _RHO**2) * z2))
    return out


def _rasterise(layout: TerrainLayout, seed: int, lap: int) -> npt.NDArray[np.float64]:
    gx, gy = _grid(layout)
    lap_rng = np.random.default_rng(np.random.SeedSequence([seed, lap, 1]))
    field_rng = np.random.default_rng(np.random.SeedSequence([seed, 0, 2]))

    props = np.empty((*gx.shape, _N_PROPS))
    props[:] = _jitter(_material(layout.background), lap_rng)
    for p in layout.patches:
        w = _ellipse_weight(gx, gy, p.cx, p.cy, p.rx, p.ry, p.angle, p.edge)[..., None]
        props = props * (1.0 - w) + w * _jitter(_material(p.material), lap_rng)

    clear = np.ones(gx.shape)  # probability of no cover, combining overlapping covers
    for c in layout.covers:
        dx, dy = lap_rng.normal(0.0, _COVER_SHIFT_M, 2)
        density = float(np.clip(c.density + lap_rng.normal(0.0, _COVER_DENSITY_SD), 0.0, 1.0))
        w = _ellipse_weight(gx, gy, c.cx + dx, c.cy + dy, c.rx, c.ry, c.angle, c.edge)
        clear *= 1.0 - density * w
    cover = (1.0 - clear)[..., None]
    leaf = _jitter(np.array(LEAF_COVER, dtype=np.float64), lap_rng)
    props = props + cover * leaf

    # Smooth variation inside patches: the same for every lap of a seed.
    size = max(layout.bounds[2] - layout.bounds[0], layout.bounds[3] - layout.bounds[1])
    for k in (0, 2, 3):
        f = np.zeros(gx.shape)
        for _ in range(_FIELD_MODES):
            wavelength = field_rng.uniform(1.0, size / 2.0)
            direction = field_rng.uniform(0.0, 2.0 * math.pi)
            phase = field_rng.uniform(0.0, 2.0 * math.pi)
            kx = 2.0 * math.pi / wavelength * math.cos(direction)
            ky = 2.0 * math.pi / wavelength * math.sin(direction)
            f += np.cos(kx * gx + ky * gy + phase)
        props[:, :, k] *= np.exp(_FIELD_SD * f * math.sqrt(2.0 / _FIELD_MODES))

    props[:, :, 1] = np.clip(props[:, :, 1], 0.2, 1.2)
    props[:, :, 2] = np.clip(props[:, :, 2], 0.0, 0.5)
    props[:, :, 4] = np.clip(props[:, :, 4], 0.0, 0.3)
    props[:, :, 7] = np.clip(props[:, :, 7], 0.0, 1.0)
    return props
