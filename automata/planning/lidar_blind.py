"""Is the LiDAR blind ahead? The share of failed beams that see where the car would go.

A beam the sensor could not measure arrives as NaN (``drivers/hokuyo.py``: error codes below
DMIN and anything beyond DMAX), and the free path never hits a NaN. So a window covered in
mud or tape, or wet, gives fresh scans that read as free space. This check says when a scan
is mostly failures where it matters; the controller passes the answer to the supervisor,
which stops with ``lidar_blind`` (while the LiDAR is monitored).

Where it matters, the forward sector: the beams that see the ground the front of the car
(its envelope: footprint plus ``controller.obstacle_margin``) sweeps along every arc the
baseline may choose, over the distance it needs to stop from ``car.max_speed`` (the
baseline's own stop rule: one step at that speed, braking at ``car.max_decel``, plus
``controller.stop_margin``). That is the region a free path must have seen clear to license
top speed; a blinded patch of window outside it hides nothing the car could reach before
stopping. For the UT Automata car (100 arcs to 1.35 1/m, 1.125 m) it is +-72.5 degrees
about straight ahead, 581 of the UST-10LX's 1081 beams. The sides and the rear swing sweep
only ground the front has swept or the margin ring beside the car, which no beam can watch
for the car anyway.

What counts as failed: NaN, nothing else (a range inside the car's own body is a return).
The scan codec does not tell "no object within range" from "measurement error": both are
codes below DMIN (SCIP 2.0 lists, for the UTM-30LX, 1 = no object in range beside 2..5 =
errors; the UST-10LX's own table was not available to check), and a dark tape or a water
film that swallows the beam plausibly reports the very code an open sky does. So every
failed beam counts, and a car that sees nothing at all ahead within 30 m stops: on the
ground the forward beams of a car in a field hit the ground's undulations or far objects,
and where they truly do not, the operator raises ``supervisor.lidar_blind_fraction``
(1.0 turns the check off) knowing what that gives up.

No hysteresis and no count of scans: the baseline plans each step on the newest scan, so a
blind scan makes this very step's free path unknown. The stop clears with the next scan
that sees, as staleness does; the supervisor's ramps keep that from jerking the car.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from automata.messages import Scan
from automata.planning.baseline import Baseline
from automata.planning.free_path import Footprint

F64 = npt.NDArray[np.float64]

# Sampling of the travel along each arc (m): fine enough that the sector's edge is within a
# tenth of a beam step (0.25 degree) of the exact one at the distances involved.
_SWEEP_STEP_M = 0.005
_MIN_ABS_CURVATURE = 1e-6  # 1/m: below this an arc is the straight line


@dataclass(frozen=True, slots=True)
class ForwardSector:
    """Beams with |angle| <= ``half_angle`` (rad, sensor frame, 0 ahead) see where the car goes."""

    half_angle: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.half_angle <= math.pi:
            raise ValueError(f"half_angle must be in [0, pi], got {self.half_angle!r}")

    @classmethod
    def swept_by(
        cls,
        envelope: Footprint,
        curvatures: npt.ArrayLike,
        length: float,
        mount_x: float,
    ) -> ForwardSector:
        """The sector seeing the envelope's front face on each arc over ``length`` m of travel.

        ``mount_x`` is the LiDAR's position ahead of the rear axle (base frame), looking ahead.
        The sweep of each arc is one connected region that contains the face at rest, which
        straddles straight ahead: the union is one sector about 0, and its edge is the face
        point seen farthest round. Seen from a point off it, a straight segment spans the
        angles between its ends, so the face's two corners are the points to follow.
        """
        c = np.asarray(curvatures, dtype=np.float64).reshape(-1)
        if c.size == 0 or not np.all(np.isfinite(c)):
            raise ValueError("curvatures must be a non-empty array of finite numbers")
        if not (math.isfinite(length) and length >= 0.0):
            raise ValueError(f"length must be finite and not negative, got {length!r}")
        s = np.linspace(0.0, length, max(2, math.ceil(length / _SWEEP_STEP_M) + 1))
        w = envelope.half_width
        v = np.array([-w, w])
        # Poses along each arc (arcs x s): the rear axle's position and heading.
        cc = c[:, None]
        heading = cc * s[None, :]
        straight = np.abs(cc) < _MIN_ABS_CURVATURE
        safe_c = np.where(straight, 1.0, cc)
        px = np.where(straight, s[None, :], np.sin(heading) / safe_c)
        py = np.where(straight, 0.0, (1.0 - np.cos(heading)) / safe_c)
        cos_h, sin_h = np.cos(heading)[..., None], np.sin(heading)[..., None]
        # The front face's corners at each pose (arcs x s x 2), base frame at rest.
        fx = px[..., None] + cos_h * envelope.front - sin_h * v
        fy = py[..., None] + sin_h * envelope.front + cos_h * v
        bearing = np.arctan2(fy, fx - mount_x)
        # Along the travel a corner may come round past behind the sensor: follow it.
        bearing = np.unwrap(bearing, axis=1)
        return cls(min(float(np.max(np.abs(bearing))), math.pi))

    def mask(self, angles: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Which of a scan's beam angles lie in the sector."""
        return np.abs(np.asarray(angles, dtype=np.float64)) <= self.half_angle


def failed_fraction(ranges_m: npt.ArrayLike, in_sector: npt.NDArray[np.bool_]) -> float:
    """The share of the sector's beams that failed (NaN); 1.0 when no beam lies in it."""
    r = np.asarray(ranges_m)
    if r.shape != in_sector.shape:
        raise ValueError(f"{r.shape[0] if r.ndim else 0} ranges for {in_sector.size} angles")
    n = int(np.count_nonzero(in_sector))
    if n == 0:
        return 1.0  # a scan that does not look ahead shows nothing there
    return int(np.count_nonzero(np.isnan(r[in_sector]))) / n


class LidarBlindness:
    """The blindness check of one car: its forward sector and the share that is a stop."""

    __slots__ = ("_angles", "_blind", "_mask", "_scan", "max_fraction", "sector")

    def __init__(self, sector: ForwardSector, max_fraction: float) -> None:
        """``max_fraction``: a scan with more of the sector failed than this is blind."""
        if not 0.0 <= max_fraction <= 1.0:
            raise ValueError(f"max_fraction must be in [0, 1], got {max_fraction!r}")
        self.sector = sector
        self.max_fraction = max_fraction
        self._angles: npt.NDArray[np.float32] | None = None
        self._mask: npt.NDArray[np.bool_] = np.zeros(0, dtype=np.bool_)
        self._scan: Scan | None = None  # the newest scan judged, and its answer
        self._blind = False

    @classmethod
    def for_baseline(
        cls, baseline: Baseline, max_speed: float, max_fraction: float
    ) -> LidarBlindness:
        """The check for the car ``baseline`` plans for: its arcs, its envelope, and the room
        it needs to stop from ``max_speed`` (``car.max_speed``)."""
        sector = ForwardSector.swept_by(
            baseline.envelope,
            baseline.curvatures,
            baseline.stopping_room(max_speed),
            baseline.mount_x,
        )
        return cls(sector, max_fraction)

    def fraction(self, scan: Scan) -> float:
        """The share of the scan's forward-sector beams that failed."""
        if scan.angles is not self._angles:
            # The driver computes the angles once per session: the mask follows them.
            self._mask = self.sector.mask(scan.angles)
            self._angles = scan.angles
        return failed_fraction(scan.ranges_m, self._mask)

    def blind(self, scan: Scan | None) -> bool:
        """Whether ``scan`` is blind ahead; no scan is not blind (staleness covers that).
        Judged once per scan (the runtime asks when it arrives, ``Controller.scan``)."""
        if scan is None:
            return False
        if scan is not self._scan:
            self._scan, self._blind = scan, self.fraction(scan) > self.max_fraction
        return self._blind
