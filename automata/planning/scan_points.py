"""A scan's returns as points in the base frame, with the beams' trig kept between scans."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from automata.messages import Scan

F64 = npt.NDArray[np.float64]


class ScanPoints:
    """x, y (m, base frame; NaN where a beam saw nothing) of a scan from a LiDAR ``mount_x``
    ahead of the rear axle. The beam angles rarely change, so their cos and sin are computed
    once per angle set, not per scan."""

    __slots__ = ("_angles", "_cos", "_sin", "mount_x")

    def __init__(self, mount_x: float) -> None:
        self.mount_x = mount_x
        self._angles: npt.NDArray[np.float32] | None = None
        self._cos: F64 = np.empty(0)
        self._sin: F64 = np.empty(0)

    def of(self, scan: Scan) -> tuple[F64, F64]:
        if scan.angles is not self._angles:
            if self._angles is None or not np.array_equal(scan.angles, self._angles):
                angles = np.asarray(scan.angles, dtype=np.float64)
                self._cos, self._sin = np.cos(angles), np.sin(angles)
            self._angles = scan.angles
        ranges = np.asarray(scan.ranges_m, dtype=np.float64)
        return self.mount_x + ranges * self._cos, ranges * self._sin
