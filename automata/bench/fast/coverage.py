"""How much of the (v, c) space a collection's training samples cover.

The model is asked for commands at the motions the planner wants: its training samples must
cover the speeds and curvatures of the route and beyond. This counts them on a grid over the
paper's ranges (v in [0, 3] m/s in 0.25 m/s bins, c in [-1.35, 1.35] 1/m in 0.15 1/m bins):
the speed and curvature histograms, and the share of grid cells holding at least
``MIN_SAMPLES`` samples, for the commands sent (the labels) and the motion achieved (the
model's input).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

SPEED_EDGES: Final = np.linspace(0.0, 3.0, 13)  # m/s
CURVATURE_EDGES: Final = np.linspace(-1.35, 1.35, 19)  # 1/m
# A cell with fewer samples than this is not covered: at 40 Hz it is a quarter of a second of
# driving, too little to tell the terrain's response there from noise.
MIN_SAMPLES: Final = 10
_EDGE_TOLERANCE: Final = 1e-6  # relative: float32 rounding of a value on the edge


@dataclass(frozen=True, slots=True)
class Coverage:
    """Histograms of one set of (v, c) samples and the share of the grid they fill."""

    samples: int
    speed_counts: tuple[int, ...]  # per SPEED_EDGES bin
    curvature_counts: tuple[int, ...]  # per CURVATURE_EDGES bin
    cells_covered: int
    cells: int
    outside: int  # samples beyond the grid (faster, or turning harder)

    @property
    def fraction(self) -> float:
        """Grid cells with at least ``MIN_SAMPLES`` samples, of all cells."""
        return self.cells_covered / self.cells

    def to_json(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "coverage": round(self.fraction, 4),
            "cells_covered": self.cells_covered,
            "cells": self.cells,
            "outside_grid": self.outside,
            "speed_edges": [round(float(e), 3) for e in SPEED_EDGES],
            "speed_counts": list(self.speed_counts),
            "curvature_edges": [round(float(e), 3) for e in CURVATURE_EDGES],
            "curvature_counts": list(self.curvature_counts),
        }

    def lines(self, title: str) -> list[str]:
        """A short text report: the coverage figure and both histograms as bars."""
        out = [
            f"{title}: {self.samples} samples, {self.cells_covered}/{self.cells} (v, c) cells "
            f"with >= {MIN_SAMPLES} samples ({100 * self.fraction:.1f}%), "
            f"{self.outside} beyond the grid"
        ]
        out += _bars("v m/s", SPEED_EDGES, self.speed_counts)
        out += _bars("c 1/m", CURVATURE_EDGES, self.curvature_counts)
        return out


def coverage(speed: npt.ArrayLike, curvature: npt.ArrayLike) -> Coverage:
    """The coverage of samples (v_i, c_i) on the grid."""
    v = np.asarray(speed, dtype=np.float64).ravel()
    c = np.asarray(curvature, dtype=np.float64).ravel()
    if v.shape != c.shape:
        raise ValueError(f"speed and curvature differ in length: {v.size} and {c.size}")
    # On the grid's edge within float32 rounding (a command of 1.35 read back from a
    # recording is 1.3500000238) counts as on the edge.
    v = _onto_edges(v, SPEED_EDGES)
    c = _onto_edges(c, CURVATURE_EDGES)
    grid, _, _ = np.histogram2d(v, c, bins=(SPEED_EDGES, CURVATURE_EDGES))
    inside = (
        (v >= SPEED_EDGES[0])
        & (v <= SPEED_EDGES[-1])
        & (c >= CURVATURE_EDGES[0])
        & (c <= CURVATURE_EDGES[-1])
    )
    return Coverage(
        samples=int(v.size),
        speed_counts=tuple(int(n) for n in np.histogram(v, SPEED_EDGES)[0]),
        curvature_counts=tuple(int(n) for n in np.histogram(c, CURVATURE_EDGES)[0]),
        cells_covered=int((grid >= MIN_SAMPLES).sum()),
        cells=int(grid.size),
        outside=int((~inside).sum()),
    )


def _onto_edges(x: F64, edges: F64) -> F64:
    lo, hi = float(edges[0]), float(edges[-1])
    tol = _EDGE_TOLERANCE * max(abs(lo), abs(hi), 1.0)
    out: F64 = np.where((x < lo) & (x >= lo - tol), lo, np.where((x > hi) & (x <= hi + tol), hi, x))
    return out


def _bars(label: str, edges: npt.NDArray[np.float64], counts: tuple[int, ...]) -> list[str]:
    top = max(max(counts), 1)
    width = 40
    rows = [f"  {label}"]
    for lo, hi, n in zip(edges[:-1], edges[1:], counts, strict=True):
        rows.append(f"  {lo:+6.2f}..{hi:+6.2f} {n:7d} {'#' * round(width * n / top)}")
    return rows
