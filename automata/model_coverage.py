"""Where in (v, |c|) a model's training samples lie: the card's histogram, the policy's check.

The model's input is the motion asked of it, (v, c); it was trained on the motions the car
achieved, (v_r, c_r). Outside those it extrapolates, and at the top of its speed range it is
biased (benchmarks/speed_bias.py). The training box counts its training split's inputs on a
small grid of speed bands x |curvature| bands and writes the counts into the card and the
model's metadata (``model_contract.META_COVERAGE``); the IKD policy reads them back and treats
a desired motion in a cell with fewer than ``controller.coverage_min_samples`` samples (or
beyond the grid) as one the model is not sure of. A model without the key has no check.

Beside ``model_contract`` because both sides read it: constants and pure functions only.
"""

from __future__ import annotations

import bisect
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

# m/s: a quarter of a m/s at the speeds that matter; the top edge is above any car's range.
SPEED_EDGES: Final = (0.0, 0.5, 1.0, 1.5, 2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 4.0, 6.0)
# 1/m, |c|: the paper's range is 1.35; the last band holds what the servo allows beyond it.
CURVATURE_EDGES: Final = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.35, 2.0, 4.0)
VERSION: Final = 1


class CoverageFormatError(ValueError):
    """The metadata's coverage is not a grid this package reads."""


@dataclass(frozen=True, slots=True)
class SampleCoverage:
    """Counts of samples per (speed band, |curvature| band); edges are left-closed."""

    speed_edges: tuple[float, ...]
    curvature_edges: tuple[float, ...]
    counts: tuple[tuple[int, ...], ...]  # [speed band][curvature band]

    def __post_init__(self) -> None:
        for name, edges in (("speed", self.speed_edges), ("curvature", self.curvature_edges)):
            if len(edges) < 2 or any(b <= a for a, b in itertools.pairwise(edges)):
                raise CoverageFormatError(f"{name} edges: need >= 2, increasing, got {edges}")
            if not all(math.isfinite(e) for e in edges):
                raise CoverageFormatError(f"{name} edges: must be finite, got {edges}")
        rows, cols = len(self.speed_edges) - 1, len(self.curvature_edges) - 1
        if len(self.counts) != rows or any(len(r) != cols for r in self.counts):
            raise CoverageFormatError(f"counts: need {rows} x {cols} for the edges")
        if any(n < 0 for r in self.counts for n in r):
            raise CoverageFormatError("counts: must be >= 0")

    @staticmethod
    def of(
        speed: npt.ArrayLike,
        curvature: npt.ArrayLike,
        speed_edges: Sequence[float] = SPEED_EDGES,
        curvature_edges: Sequence[float] = CURVATURE_EDGES,
    ) -> SampleCoverage:
        """The counts of samples (v_i, c_i) (|c_i| is binned); those beyond the grid are not
        counted."""
        v = np.asarray(speed, dtype=np.float64).ravel()
        c = np.abs(np.asarray(curvature, dtype=np.float64).ravel())
        if v.shape != c.shape:
            raise ValueError(f"speed and curvature differ in length: {v.size} and {c.size}")
        grid, _, _ = np.histogram2d(
            v, c, bins=(np.asarray(speed_edges), np.asarray(curvature_edges))
        )
        return SampleCoverage(
            tuple(float(e) for e in speed_edges),
            tuple(float(e) for e in curvature_edges),
            tuple(tuple(int(n) for n in row) for row in grid),
        )

    @property
    def total(self) -> int:
        return sum(sum(r) for r in self.counts)

    def count_at(self, speed: float, curvature: float) -> int:
        """Samples in the cell of (speed, |curvature|); 0 beyond the grid or for a NaN."""
        i = _band(self.speed_edges, speed)
        j = _band(self.curvature_edges, abs(curvature))
        return 0 if i is None or j is None else self.counts[i][j]

    def share_from(self, speed: float) -> float:
        """The share of the counted samples in the speed bands from the one holding ``speed``
        upwards (0 for an empty grid)."""
        i = _band(self.speed_edges, speed)
        total = self.total
        if i is None or total == 0:
            return 0.0
        return sum(sum(r) for r in self.counts[i:]) / total

    def to_json(self) -> dict[str, Any]:
        return {
            "version": VERSION,
            "speed_edges": list(self.speed_edges),
            "abs_curvature_edges": list(self.curvature_edges),
            "counts": [list(r) for r in self.counts],
        }

    @staticmethod
    def from_json(data: object) -> SampleCoverage:
        """The grid of ``to_json``; raises CoverageFormatError naming what is wrong."""
        if not isinstance(data, dict):
            raise CoverageFormatError("expected an object")
        if data.get("version") != VERSION:
            raise CoverageFormatError(f"version: expected {VERSION}, got {data.get('version')!r}")
        try:
            return SampleCoverage(
                tuple(float(e) for e in data["speed_edges"]),
                tuple(float(e) for e in data["abs_curvature_edges"]),
                tuple(tuple(int(n) for n in r) for r in data["counts"]),
            )
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, CoverageFormatError):
                raise
            raise CoverageFormatError(f"malformed grid: {e!r}") from e

    def to_metadata(self) -> str:
        """The compact JSON text for the model's metadata_props."""
        return json.dumps(self.to_json(), separators=(",", ":"))

    @staticmethod
    def from_metadata(text: str) -> SampleCoverage:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise CoverageFormatError(f"not JSON: {e}") from e
        return SampleCoverage.from_json(data)


def _band(edges: Sequence[float], x: float) -> int | None:
    if not (edges[0] <= x < edges[-1]):  # also False for NaN
        return None
    return bisect.bisect_right(edges, x) - 1
