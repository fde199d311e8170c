"""The one figure of merit: RMSE of speed and curvature against the commands sent."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

IDEAL: str = "ideal kinematics"  # u = desired: what the car does without an IKD model


@dataclass(frozen=True, slots=True)
class Rmse:
    """Root mean square error of speed (m/s) and curvature (1/m)."""

    speed: float
    curvature: float


def rmse(pred: npt.NDArray[Any], target: npt.NDArray[Any]) -> Rmse:
    err = (pred.astype(np.float64) - target.astype(np.float64)) ** 2
    r = np.sqrt(err.mean(axis=0))
    return Rmse(speed=float(r[0]), curvature=float(r[1]))


def format_table(table: Mapping[str, Rmse], title: str = "validation RMSE") -> str:
    lines = [
        f"{title:<20} {'speed m/s':>10} {'curvature 1/m':>14}",
        *(f"{name:<20} {r.speed:>10.4f} {r.curvature:>14.4f}" for name, r in table.items()),
    ]
    return "\n".join(lines)
