"""A Hokuyo UST-10LX by ray casting wall segments: 1081 beams over 270 degrees.

Beam i points at ``BEAM_ANGLES[i]`` = 2*pi*(i - 540)/1440 rad in the sensor frame,
counter-clockwise positive, 0 straight ahead (as the real sensor's steps). The sensor sits
``mount_x`` ahead of the rear axle, looking forward.

The cast costs O(beams crossing each wall), not O(beams x walls): each wall is seen from the
sensor under an interval of angles, only the beams inside that interval are intersected with
it (flattened into one vectorised batch, a cosine and a division per pair), and
``np.minimum.at`` keeps the nearest hit per beam. Ranges get Gaussian noise, are rounded to
the sensor's millimetres, and are NaN where a beam hits nothing within ``max_range`` (the
sensor's "no return").
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

N_BEAMS = 1081
ANGLE_STEP = 2.0 * math.pi / 1440.0
FIRST_ANGLE = -540 * ANGLE_STEP
BEAM_ANGLES: npt.NDArray[np.float32] = ((np.arange(N_BEAMS) - 540) * ANGLE_STEP).astype(np.float32)
BEAM_ANGLES.setflags(write=False)

MIN_RANGE = 0.02  # m, the UST-10LX's DMIN
MAX_RANGE = 30.0  # m, its DMAX
_NOISE_SCANS = 64  # range noise drawn for this many scans at once (the draw has a fixed cost)
_SPAN_SLACK = 1e-6  # of a beam step: a beam on a shared wall end is tested against both walls

_BEAM_ANGLES_64 = (np.arange(N_BEAMS) - 540) * ANGLE_STEP


class LidarSim:
    """Ray caster over a fixed set of wall segments (M, 4): ax, ay, bx, by in the map frame."""

    def __init__(
        self,
        walls: npt.ArrayLike,
        rng: np.random.Generator,
        mount_x: float = 0.2,
        noise_sd: float = 0.01,
        max_range: float = MAX_RANGE,
        one_sided: bool = False,
    ) -> None:
        """``one_sided``: the walls are oriented with free space on their left and the sensor is
        always in free space, so a wall seen from its right side is skipped (half the work)."""
        w = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        self._a = w[:, :2].copy()
        self._e = w[:, 2:] - w[:, :2]
        self._rng = rng
        self.mount_x = mount_x
        self._noise_sd = noise_sd
        self._max_range = max_range
        self._one_sided = one_sided
        self._noise = np.zeros((0, N_BEAMS))
        self._noise_k = 0

    def true_ranges(self, x: float, y: float, theta: float) -> npt.NDArray[np.float64]:
        """Exact distance along each beam to the nearest wall (inf: none), base pose given."""
        c, s = math.cos(theta), math.sin(theta)
        sx = x + self.mount_x * c
        sy = y + self.mount_x * s
        out = np.full(N_BEAMS, np.inf)
        if len(self._a) == 0:
            return out
        # Walls in the sensor frame, so the beam directions are constants.
        wx = self._a[:, 0] - sx
        wy = self._a[:, 1] - sy
        ax = c * wx + s * wy
        ay = c * wy - s * wx
        ex = c * self._e[:, 0] + s * self._e[:, 1]
        ey = c * self._e[:, 1] - s * self._e[:, 0]
        if self._one_sided:
            facing = np.flatnonzero(ax * ey - ay * ex > 0.0)  # sensor left of a->b
            ax, ay, ex, ey = ax[facing], ay[facing], ex[facing], ey[facing]
        m = len(ax)
        ang = np.arctan2(np.concatenate((ay, ay + ey)), np.concatenate((ax, ax + ex)))
        ang_a, ang_b = ang[:m], ang[m:]
        sweep = (ang_b - ang_a + math.pi) % (2.0 * math.pi) - math.pi  # < pi: a wall, not a ring
        lo = np.where(sweep >= 0.0, ang_a, ang_b)  # in (-pi, pi]
        hi = lo + np.abs(sweep)  # below lo + pi; past pi it comes round behind to -pi
        i0 = np.maximum(np.ceil((lo - FIRST_ANGLE) / ANGLE_STEP - _SPAN_SLACK), 0.0)
        i1 = np.minimum(np.floor((hi - FIRST_ANGLE) / ANGLE_STEP + _SPAN_SLACK), N_BEAMS - 1.0)
        j1 = np.floor((hi - 2.0 * math.pi - FIRST_ANGLE) / ANGLE_STEP + _SPAN_SLACK)
        first = np.concatenate((i0, np.zeros(m))).astype(np.intp)
        count = np.maximum(np.concatenate((i1 - i0, j1)) + 1.0, 0.0).astype(np.intp)
        total = int(count.sum())
        if total == 0:
            return out
        seg = np.repeat(np.concatenate((np.arange(m), np.arange(m))), count)
        starts = np.cumsum(count) - count
        beam = np.repeat(first - starts, count) + np.arange(total)
        # Each beam only meets walls whose angular span holds it, so it hits the wall's line
        # inside the wall: range = (distance to the line) / cos(beam angle - normal angle).
        cross = ax * ey - ay * ex  # |e| times the signed distance of the line from the sensor
        length = np.hypot(ex, ey)
        side = np.where(cross >= 0.0, 1.0, -1.0)
        dist = np.abs(cross) / length
        normal = np.arctan2(-side * ex, side * ey)  # direction from the sensor to the line
        cos = np.cos(_BEAM_ANGLES_64[beam] - normal[seg])
        with np.errstate(divide="ignore"):
            r = dist[seg] / cos
        ok = cos > 0.0
        np.minimum.at(out, beam[ok], r[ok])
        return out

    def ranges(self, x: float, y: float, theta: float) -> npt.NDArray[np.float32]:
        """What the sensor reports: noisy, in whole millimetres, NaN for no return."""
        true = self.true_ranges(x, y, theta)
        if self._noise_k >= len(self._noise):
            self._noise = self._noise_sd * self._rng.standard_normal((_NOISE_SCANS, N_BEAMS))
            self._noise_k = 0
        noisy = true + self._noise[self._noise_k]
        self._noise_k += 1
        noisy = np.round(noisy, 3)
        noisy[(true > self._max_range) | (noisy < MIN_RANGE)] = np.nan
        out: npt.NDArray[np.float32] = noisy.astype(np.float32)
        return out
