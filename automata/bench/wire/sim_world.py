"""The terrain simulator as the wire bench's world: ``Wire(SimWorld(simulator), ...)``.

The wire's fakes advance the world in host time; the simulator steps its own virtual clock
in whole physics steps (200 Hz by default). The first ``advance`` pins host time to the
simulator's clock; each later one runs the physics steps that fit up to the new host time
(the remainder waits for the next call) under the command held since the previous call,
then takes up the fake VESC's actuation: the speed of a SET_RPM (``speed_from_erpm``) along
the curvature of the newest servo position. A brake current (SET_CURRENT_BRAKE, or the
firmware timeout's ``timeout_brake_current``) is no speed control but a deceleration,
``brake_decel``: the current over the simulator's ``amps_per_accel`` (the same amps per
m/s^2 its telemetry reports for the motor's effort), within the car's max decel and the
ground's grip; a released motor (the timeout at 0 A) coasts on the ground's drag alone.
Any other motor command asks for 0 as before. The sensors are the simulator's: the newest
IMU sample, the VESC telemetry from its motor, a LiDAR sweep and the localization estimate
(with its error) at the present pose. ``history`` keeps the car's speed and place after
each call, for whoever measures what the car did (the fault bench).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from automata.ackermann import Ackermann
from automata.bench.sim.failures import Failure
from automata.bench.sim.simulator import Simulator
from automata.bench.wire.devices.fake_vesc import MotorCommand, MotorState
from automata.config import CarConfig
from automata.messages import STOP, Command

Vec3 = tuple[float, float, float]

# Simulator.step refuses more than 0.1 s at once (walls are checked once per step).
MAX_STEP_S = 0.1
# States kept in ``history``: the fakes advance the world ~330 times a second, so 3 minutes.
HISTORY = 60_000


@dataclass(frozen=True, slots=True)
class SimSample:
    """The simulated car just after one ``advance`` to host time ``t_ns``."""

    t_ns: int
    speed: float  # m/s over the ground
    s: float  # m along the track's path, in [0, length)
    distance: float  # m of progress since the start (jumps forward on a restart)
    motor: str  # the fake VESC's motor command kind taken up ("rpm", "brake", "release" ...)
    failures: int  # failures so far (a wall touched, or stuck: the car was put back)


class SimWorld:
    """A ``Simulator`` behind the wire's ``World`` interface."""

    def __init__(self, simulator: Simulator, car: CarConfig | None = None) -> None:
        self.simulator = simulator
        self.ackermann = Ackermann(car or CarConfig())
        self.failures: list[Failure] = []
        self.command: Command = STOP  # what the car is driving now (held until the next call)
        self.driven = 0.0  # m the wheels have rolled (restarts after a failure jump, not roll)
        self.brake: float | None = None  # the deceleration a brake current asks, m/s^2
        self.history: deque[SimSample] = deque(maxlen=HISTORY)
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
            self.failures += sim.step(self.command, n * self._h_ns / 1e9, brake=self.brake)
            steps -= n
        odometry = sim.odometry()
        self.driven = 10.0 * abs(odometry.tachometer) / abs(self.ackermann.car.speed_to_erpm_gain)
        samples = sim.imu_samples()
        if samples:
            self._imu = (samples[-1].accel, samples[-1].gyro)
        self.command = self._command(motor, servo)
        self.brake = self._brake(motor)
        loc = sim.location
        self.history.append(
            SimSample(
                t_ns,
                sim.state.speed,
                0.0 if loc is None else loc.s,
                sim.distance,
                motor.kind,
                len(self.failures),
            )
        )

    def brake_decel(self, current_a: float) -> float:
        """m/s^2 a brake current asks of the wheels (the car model caps it by the ground)."""
        amps_per_accel = self.simulator.config.amps_per_accel
        if not (math.isfinite(current_a) and current_a > 0.0) or amps_per_accel <= 0.0:
            return 0.0
        return min(current_a / amps_per_accel, self.simulator.car.max_decel)

    def _brake(self, motor: MotorCommand) -> float | None:
        if motor.kind == "release":
            return 0.0
        if motor.kind in ("brake", "handbrake"):
            return self.brake_decel(motor.value)
        return None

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
