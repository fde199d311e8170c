"""The terrain simulator as the wire bench's world: ``Wire(SimWorld(simulator), ...)``.

The wire's fakes advance the world in host time; the simulator steps its own virtual clock
in whole physics steps (200 Hz by default). The first ``advance`` pins host time to the
simulator's clock; each later one runs the physics steps that fit up to the new host time
(the remainder waits for the next call) under the command held since the previous call,
then takes up the fake VESC's actuation: the speed of a SET_RPM (``speed_from_erpm``; a
brake, a release or the firmware timeout asks for 0, and the car model's own dynamics slow
it) along the curvature of the newest servo position. The sensors are the simulator's: the
newest IMU sample, the VESC telemetry from its motor, a LiDAR sweep and the localization
estimate (with its error) at the present pose.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from automata.bench.devices.fake_vesc import MotorCommand, MotorState
from automata.bench.failures import Failure
from automata.bench.simulator import Simulator
from automata.config import CarConfig
from automata.drivers.ackermann import Ackermann
from automata.messages import STOP, Command

Vec3 = tuple[float, float, float]

# Simulator.step refuses more than 0.1 s at once (walls are checked once per step).
MAX_STEP_S = 0.1


class SimWorld:
    """A ``Simulator`` behind the wire's ``World`` interface."""

    def __init__(self, simulator: Simulator, car: CarConfig | None = None) -> None:
        self.simulator = simulator
        self.ackermann = Ackermann(car or CarConfig())
        self.failures: list[Failure] = []
        self.command: Command = STOP  # what the car is driving now (held until the next call)
        self.driven = 0.0  # m the wheels have rolled (restarts after a failure jump, not roll)
        self._h_ns = 1_000_000_000 // simulator.config.physics_hz
        self._max_steps = max(1, int(MAX_STEP_S * simulator.config.physics_hz))
        self._offset_ns: int | None = None  # simulator clock minus host clock
        self._imu: tuple[Vec3, Vec3] = ((0.0, 0.0, -9.81), (0.0, 0.0, 0.0))

    def advance(self, t_ns: int, motor: MotorCommand, servo: float | None) -> None:
        sim = self.simulator
        if self._offset_ns is None:
            self._offset_ns = sim.now_ns - t_ns
        steps = (t_ns + self._offset_ns - sim.now_ns) // self._h_ns
        while steps > 0:
            n = min(steps, self._max_steps)
            self.failures += sim.step(self.command, n * self._h_ns / 1e9)
            steps -= n
        odometry = sim.odometry()
        self.driven = 10.0 * abs(odometry.tachometer) / abs(self.ackermann.car.speed_to_erpm_gain)
        samples = sim.imu_samples()
        if samples:
            self._imu = (samples[-1].accel, samples[-1].gyro)
        self.command = self._command(motor, servo)

    def _command(self, motor: MotorCommand, servo: float | None) -> Command:
        ack = self.ackermann
        speed = 0.0
        if motor.kind == "rpm" and math.isfinite(motor.value):
            speed = ack.speed_from_erpm(motor.value)
        curvature = self.command.curvature
        if servo is not None and math.isfinite(servo):
            curvature = ack.curvature_from_servo(servo)
        return Command(speed, curvature)

    def imu(self) -> tuple[Vec3, Vec3]:
        return self._imu

    def motor(self) -> MotorState:
        return MotorState.from_odometry(self.simulator.odometry())

    def ranges_mm(self) -> npt.NDArray[np.float32]:
        ranges: npt.NDArray[np.float32] = self.simulator.scan().ranges_m * np.float32(1000.0)
        return ranges  # NaN (no return) is sent as the sensor's "no echo"

    def pose(self) -> tuple[float, float, float]:
        p = self.simulator.pose()
        return p.x, p.y, p.theta
