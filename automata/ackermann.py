"""The car's command and odometry conversions: (speed, curvature) <-> (ERPM, servo).

Pure arithmetic on the constants in CarConfig (PROTOCOLS.md, "The car"):
``ERPM = gain * v + offset`` clamped to +-erpm_limit; ``delta = atan(wheelbase * c)``;
``servo = servo_gain * delta + servo_offset`` clamped to [servo_min, servo_max]; and back,
``v = (ERPM - offset) / gain`` (|v| < 0.05 m/s reads as 0) and
``omega = v * tan(delta) / wheelbase``. Curvature is positive for a left turn.

Standstill: ``to_erpm(0.0)`` is 0, not the offset. The offset compensates the motor's
deadband so that a moving command reaches the speed asked for; at a stop it would ask the
speed controller to creep at ``offset`` ERPM. The driver sends a brake at a stop anyway
(see drivers/vesc.py); 0 is what it records as the commanded ERPM.

Pure, so every layer shares one copy: the VESC driver commands and reads odometry with it,
the supervisor takes its speed and curvature limits from it, and the bench's worlds turn the
wire's commands back into motion with it. The constants are trusted as `automata.config`
validated them (non-zero gains, servo_min below servo_max): that check lives there only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from automata.config import CarConfig

# Steering angles are kept short of 90 degrees, where tan() and so curvature blow up.
MAX_STEERING_ANGLE = 1.5  # rad

# Below this the ERPM is the motor's noise and the offset's remainder, not motion
# (PROTOCOLS.md: "|v| < 0.05 treated as 0").
STANDSTILL_SPEED = 0.05  # m/s


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class Ackermann:
    """Conversions for one car. Every method raises ValueError on a non-finite argument."""

    car: CarConfig

    # --- commands ----------------------------------------------------------------------

    def to_erpm(self, speed: float) -> int:
        """The SET_RPM value for ``speed`` m/s: 0 at exactly 0, else gain*v + offset, clamped."""
        _finite("speed", speed)
        if speed == 0.0:
            return 0
        c = self.car
        erpm = c.speed_to_erpm_gain * speed + c.speed_to_erpm_offset
        limit = c.erpm_limit
        return round(min(max(erpm, -limit), limit))

    def steering_angle(self, curvature: float) -> float:
        """The front wheel angle in rad for ``curvature`` 1/m (unclamped): atan(L * c)."""
        return math.atan(self.car.wheelbase * _finite("curvature", curvature))

    def to_servo(self, curvature: float) -> float:
        """The SET_SERVO_POS value (0..1) for ``curvature`` 1/m, clamped to the servo's range."""
        c = self.car
        servo = (
            c.steering_angle_to_servo_gain * self.steering_angle(curvature)
            + c.steering_angle_to_servo_offset
        )
        return min(max(servo, c.servo_min), c.servo_max)

    # --- odometry ----------------------------------------------------------------------

    def speed_from_erpm(self, erpm: float) -> float:
        """Wheel speed in m/s from telemetry ERPM; |v| < STANDSTILL_SPEED reads as 0."""
        speed = self._speed_at(_finite("erpm", erpm))
        return 0.0 if abs(speed) < STANDSTILL_SPEED else speed

    def steering_angle_from_servo(self, servo: float) -> float:
        """The front wheel angle in rad the servo position commands."""
        _finite("servo", servo)
        c = self.car
        return (servo - c.steering_angle_to_servo_offset) / c.steering_angle_to_servo_gain

    def curvature_from_steering_angle(self, angle: float) -> float:
        """The curvature in 1/m of a front wheel angle in rad: tan(delta) / L."""
        return math.tan(_finite("angle", angle)) / self.car.wheelbase

    def curvature_from_servo(self, servo: float) -> float:
        """The curvature in 1/m the servo position commands: tan(delta) / L."""
        return self.curvature_from_steering_angle(self.steering_angle_from_servo(servo))

    def omega(self, speed: float, servo: float) -> float:
        """Yaw rate in rad/s of ideal Ackermann motion: v * tan(delta) / L."""
        _finite("speed", speed)
        return speed * self.curvature_from_servo(servo)

    # --- what the limits can express ---------------------------------------------------

    def speed_range(self) -> tuple[float, float]:
        """The lowest and highest speed in m/s that +-erpm_limit stands for (no deadband)."""
        limit = self.car.erpm_limit
        a, b = self._speed_at(-limit), self._speed_at(limit)
        return min(a, b), max(a, b)

    def steering_angle_range(self) -> tuple[float, float]:
        """The lowest and highest front wheel angle in rad the servo clamp lets the car steer."""
        a = self.steering_angle_from_servo(self.car.servo_min)
        b = self.steering_angle_from_servo(self.car.servo_max)
        return min(a, b), max(a, b)

    def command_curvature_range(self) -> tuple[float, float]:
        """The curvatures in 1/m the car may be commanded: what the servo clamp can steer
        (lowest <= 0 <= highest), within +-``max_command_curvature`` when that is set."""
        lo, hi = self.steering_angle_range()
        lo, hi = max(lo, -MAX_STEERING_ANGLE), min(hi, MAX_STEERING_ANGLE)
        c_lo = min(self.curvature_from_steering_angle(lo), 0.0)
        c_hi = max(self.curvature_from_steering_angle(hi), 0.0)
        limit = self.car.max_command_curvature
        if limit is None:
            return c_lo, c_hi
        return max(-limit, c_lo), min(limit, c_hi)

    def plan_curvature_range(self) -> tuple[float, float]:
        """The curvatures the car's own drives plan within: ``max_curvature`` (the baseline's
        arcs, the collectors), within what may be commanded. The IKD model's correction alone
        uses the headroom between the two."""
        lo, hi = self.command_curvature_range()
        limit = self.car.max_curvature
        return max(-limit, lo), min(limit, hi)

    def _speed_at(self, erpm: float) -> float:
        c = self.car
        return (erpm - c.speed_to_erpm_offset) / c.speed_to_erpm_gain
