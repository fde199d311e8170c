"""A tiny kinematic car world for the wire bench's system tests: ideal Ackermann, no physics.

The car goes exactly where the wire tells it: the speed of the fake VESC's newest SET_RPM
(``Ackermann.speed_from_erpm``; any other motor command, a brake, a release or the firmware
timeout, stops it at once) along the curvature of its newest SET_SERVO_POS. Between two calls
of ``advance`` the previous command is held and integrated exactly along its arc. The IMU
reads a car at rest plus the yaw rate (VN-100 body frame: z down, so a left turn reads
gyro z < 0); the VESC reports the commanded ERPM (0 at rest, as the real one does); the LiDAR
sees ``walls`` (map-frame segments ax, ay, bx, by), or an open field with every beam at the
sensor's maximum range; the pose is the true pose. Pure: time is an argument.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from automata.ackermann import Ackermann
from automata.bench.sim.lidar_sim import MAX_RANGE, N_BEAMS, LidarSim
from automata.bench.wire.devices.fake_vesc import MotorCommand, MotorState
from automata.config import CarConfig

GRAVITY = 9.81
MAX_RANGE_MM = round(MAX_RANGE * 1000)
HISTORY = 20_000  # states kept in ``history``: a minute of the fakes' ~330 queries a second
# A curvature this small is driven as a straight line (the arc formula divides by it).
_STRAIGHT = 1e-9


@dataclass(frozen=True, slots=True)
class KinematicState:
    """The car at ``t_ns``: pose in the map frame, and the speed and curvature it is driving."""

    t_ns: int
    x: float
    y: float
    theta: float
    speed: float
    curvature: float


class KinematicWorld:
    """One ideal car; ``advance`` it with the wire's actuation, then read its sensors."""

    def __init__(
        self,
        car: CarConfig | None = None,
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        walls: npt.ArrayLike | None = None,
        lidar_mount_x: float = 0.2,
    ) -> None:
        self.car = car or CarConfig()
        self.ackermann = Ackermann(self.car)
        self.x, self.y, self.theta = start
        self.speed = 0.0
        self.curvature = 0.0
        self.distance = 0.0  # m driven (odometer), for the tests
        self.t_ns: int | None = None
        self.history: deque[KinematicState] = deque(maxlen=HISTORY)
        self._tacho = 0.0
        self._erpm = 0.0
        self._lidar = (
            None
            if walls is None
            else LidarSim(walls, np.random.default_rng(0), mount_x=lidar_mount_x, noise_sd=0.0)
        )
        self._open_field = np.full(N_BEAMS, MAX_RANGE_MM, dtype=np.float64)

    @property
    def state(self) -> KinematicState:
        return KinematicState(
            self.t_ns or 0, self.x, self.y, self.theta, self.speed, self.curvature
        )

    def advance(self, t_ns: int, motor: MotorCommand, servo: float | None) -> None:
        """Drive the held command up to ``t_ns``, then take up ``motor`` and ``servo``."""
        if self.t_ns is not None and t_ns > self.t_ns:
            self._integrate((t_ns - self.t_ns) / 1e9)
        if self.t_ns is None or t_ns > self.t_ns:
            self.t_ns = t_ns
        if motor.kind == "rpm" and math.isfinite(motor.value):
            self._erpm = motor.value
            self.speed = self.ackermann.speed_from_erpm(motor.value)
        else:
            self._erpm = 0.0
            self.speed = 0.0
        if servo is not None and math.isfinite(servo):
            self.curvature = self.ackermann.curvature_from_servo(servo)
        self.history.append(self.state)

    def _integrate(self, dt: float) -> None:
        v, c, th = self.speed, self.curvature, self.theta
        ds = v * dt
        if abs(c) < _STRAIGHT:
            self.x += ds * math.cos(th)
            self.y += ds * math.sin(th)
        else:
            th1 = th + c * ds
            self.x += (math.sin(th1) - math.sin(th)) / c
            self.y -= (math.cos(th1) - math.cos(th)) / c
            self.theta = math.atan2(math.sin(th1), math.cos(th1))
        self.distance += abs(ds)
        self._tacho += abs(self._erpm) * dt / 60.0 * 6.0

    # --- the sensors ----------------------------------------------------------------------

    def imu(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(accel, gyro): at rest, plus the yaw rate on gyro z (negative turning left)."""
        return (0.0, 0.0, -GRAVITY), (0.0, 0.0, -self.speed * self.curvature)

    def motor(self) -> MotorState:
        return MotorState(erpm=self._erpm, tachometer=round(self._tacho))

    def ranges_mm(self) -> npt.NDArray[np.float64]:
        if self._lidar is None:
            return self._open_field
        r = self._lidar.true_ranges(self.x, self.y, self.theta)
        return np.where(np.isfinite(r), np.minimum(r * 1000.0, MAX_RANGE_MM), MAX_RANGE_MM)

    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta
