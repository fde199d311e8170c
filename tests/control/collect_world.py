"""A tiny closed loop for the collect step's tests: an ideal car, a ray-cast LiDAR, fresh inputs.

The car does exactly what the final command says, at once (no latency, no understeer): what
the tests check is the collector's logic, not the car's dynamics (the bench collection on the
simulator covers those). The sensors read the true state: the IMU's yaw rate (z down, so a
left turn reads gyro z < 0), the wheel speed, the pose, and the LiDAR on ``walls`` (map-frame
segments ax, ay, bx, by), in an open field whose far objects return every beam at
``FIELD_RANGE_M`` (a scan of nothing but failed beams is a blind LiDAR, not a field).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from automata.bench.sim.lidar_sim import BEAM_ANGLES, LidarSim
from automata.control.step import StepInputs, StepResult
from automata.messages import ImuSample, Odometry, Pose, Scan

PERIOD_NS = 25_000_000  # the control step at 40 Hz
FIELD_RANGE_M = 25.0  # where an open field's far objects are, within the sensor's 30 m
START_NS = 10**9


@dataclass
class IdealCar:
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    speed: float = 0.0
    curvature: float = 0.0

    def drive(self, speed: float, curvature: float, dt: float) -> None:
        """Follow (speed, curvature) exactly for ``dt`` seconds, on the arc."""
        self.speed, self.curvature = speed, curvature
        n = 10
        h = dt / n
        for _ in range(n):
            self.x += speed * math.cos(self.theta) * h
            self.y += speed * math.sin(self.theta) * h
            self.theta += speed * curvature * h


@dataclass
class World:
    car: IdealCar
    walls: Sequence[Sequence[float]] = ()
    now_ns: int = START_NS
    scan_age_ns: int = 0  # how old the newest scan is at each step
    _lidar: LidarSim = field(init=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.walls, dtype=np.float64).reshape(-1, 4)
        self._lidar = LidarSim(w, np.random.default_rng(0), noise_sd=0.0)

    def inputs(self) -> StepInputs:
        c, t = self.car, self.now_ns
        ranges = self._lidar.ranges(c.x, c.y, c.theta)
        ranges[np.isnan(ranges)] = FIELD_RANGE_M
        return StepInputs(
            imu=ImuSample(t, t, (0.0, 0.0, -9.81), (0.0, 0.0, -c.speed * c.curvature)),
            pose=Pose(t, t / 1e9, c.x, c.y, c.theta),
            scan=Scan(t - self.scan_age_ns, t // 1_000_000, ranges, BEAM_ANGLES),
            odometry=Odometry(t, c.speed, 0.0, 16.0, 0),
        )

    def run(self, step: object, seconds: float) -> list[tuple[StepResult, IdealCar]]:
        """Step ``step`` (a CollectStep) for ``seconds``; each result with the car after it."""
        out = []
        for _ in range(round(seconds * 1e9 / PERIOD_NS)):
            result = step.step(self.inputs(), self.now_ns)
            cmd = result.final.command
            self.car.drive(cmd.speed, cmd.curvature, PERIOD_NS / 1e9)
            self.now_ns += PERIOD_NS
            out.append((result, IdealCar(**vars(self.car))))
        return out
