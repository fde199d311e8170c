"""The car's dynamics: a 1/10 Ackermann car with lags, limits and terrain-dependent response.

State is at the base (the rear axle centre), map frame, heading CCW from +x. One step of
``advance`` (a few microseconds of scalar Python: it runs at 200 Hz):

- servo: the steering angle follows the commanded one (delta = atan(wheelbase * c), clamped
  to the servo's range) with a first-order lag and a rate limit;
- motor: the wheel speed follows the commanded speed with a first-order lag, its
  acceleration clipped to the motor's limits and the ground's traction (friction * g), minus
  the ground's rolling drag (drag * g, smoothed through zero so drag never drives the car
  backwards). The drag is what makes the achieved wheel speed fall short on soft ground.
  Without speed control (``brake`` given: a brake current, or a released motor at 0) the
  motor only decelerates the wheels, at that rate within the same limits, and the drag acts
  as before: a released motor coasts on the drag alone;
- ground speed = wheel speed * (1 - slip) (longitudinal slip that odometry cannot see);
- yaw: the kinematic curvature tan(delta)/wheelbase is reduced by understeer,
  c_eff = c / (1 + understeer * v^2), capped so that v^2 * |c_eff| <= friction * g; the yaw
  rate follows v * c_eff with the ground's ``yaw_lag``, is kicked by bumps
  (``bump_yaw`` * roughness * v, a random walk the ideal model cannot know about) and is
  capped so that |v * yaw rate| <= friction * g;
- side slip: the rear axle drifts to the outside of the turn by beta = -side_slip * a_lat
  (rad), lagged like the yaw rate; the position moves along heading + beta.

The command latency is not here: the simulator's delay line feeds ``advance``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from automata.bench.sim.terrain import Ground
from automata.config import CarConfig

GRAVITY = 9.81
_DRAG_SMOOTH_MPS = 0.05  # below this wheel speed the rolling drag fades out (tanh)


@dataclass(frozen=True, slots=True)
class CarParams:
    """The physical car. ``from_config`` takes geometry and limits from the car config."""

    wheelbase: float = 0.324
    length: float = 0.535
    width: float = 0.281
    rear_overhang: float = 0.1055
    top_speed: float = 10.0  # m/s the motor can reach (ERPM limit / gain)
    max_accel: float = 6.0  # m/s^2, motor
    max_decel: float = 6.0  # m/s^2, motor braking
    motor_lag: float = 0.20  # s, first-order wheel speed response
    max_steer: float = 0.499  # rad, from the servo clamp
    servo_lag: float = 0.05  # s
    servo_rate: float = 6.0  # rad/s
    latency: float = 0.09  # s, command to actuation (the simulator's delay line)
    side_slip: float = 0.012  # rad per m/s^2 of lateral acceleration
    bump_yaw: float = 0.25  # rad/s per sqrt(s), per unit roughness and m/s

    @staticmethod
    def from_config(car: CarConfig, **overrides: float) -> CarParams:
        """Geometry and limits from ``car``; dynamics from the defaults or ``overrides``."""
        steer_span = min(
            abs(car.servo_max - car.steering_angle_to_servo_offset),
            abs(car.steering_angle_to_servo_offset - car.servo_min),
        )
        values: dict[str, float] = {
            "wheelbase": car.wheelbase,
            "length": car.length,
            "width": car.width,
            "rear_overhang": car.rear_overhang,
            "top_speed": car.erpm_limit / car.speed_to_erpm_gain,
            "max_accel": car.max_accel,
            "max_decel": car.max_decel,
            "max_steer": steer_span / abs(car.steering_angle_to_servo_gain),
        }
        values.update(overrides)
        return CarParams(**values)

    def steer_for(self, curvature: float) -> float:
        """The steering angle the servo is sent for a commanded curvature (clamped)."""
        delta = math.atan(self.wheelbase * curvature)
        return min(max(delta, -self.max_steer), self.max_steer)


class CarState(NamedTuple):
    """The true state. Speeds in m/s (forward positive), angles in rad, yaw rate CCW positive.

    A NamedTuple rather than a frozen dataclass: one is built per physics step (200 Hz, many
    times faster than real time) and a tuple is several times cheaper to construct.
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    wheel_speed: float = 0.0
    speed: float = 0.0  # over the ground, along the heading + side slip
    steer: float = 0.0
    yaw_rate: float = 0.0
    side_slip: float = 0.0
    accel: float = 0.0  # d(speed)/dt over the last step, m/s^2
    yaw_accel: float = 0.0  # d(yaw_rate)/dt over the last step, rad/s^2
    drive_accel: float = 0.0  # what the motor asked of the wheels, m/s^2 (for the current)


def advance(
    s: CarState,
    p: CarParams,
    speed_cmd: float,
    steer_cmd: float,
    ground: Ground,
    h: float,
    noise: float,
    brake: float | None = None,
) -> CarState:
    """The state ``h`` seconds later under a command already through the latency.

    ``steer_cmd`` is a steering angle (``CarParams.steer_for``); ``noise`` a standard normal
    draw for the bump disturbance. ``brake`` (m/s^2, >= 0) replaces the speed control: the
    motor decelerates the wheels at that rate (0: released, coasting), ``speed_cmd`` unused.
    """
    # Servo.
    target = min(max(steer_cmd, -p.max_steer), p.max_steer)
    d_steer = (target - s.steer) * (1.0 - math.exp(-h / p.servo_lag))
    lim = p.servo_rate * h
    steer = s.steer + min(max(d_steer, -lim), lim)

    # Motor and rolling drag.
    w = s.wheel_speed
    traction = ground.friction * GRAVITY
    if brake is None:
        v_cmd = min(max(speed_cmd, -p.top_speed), p.top_speed)
        a_drive = (v_cmd - w) / max(p.motor_lag, h)
        a_drive = min(max(a_drive, -min(p.max_decel, traction)), min(p.max_accel, traction))
    else:
        # Against the motion only; the zero crossing below stops the wheels, never reverses.
        v_cmd = 0.0
        a_drive = 0.0 if w == 0.0 else -math.copysign(min(brake, p.max_decel, traction), w)
    drag = ground.drag * GRAVITY * math.tanh(w / _DRAG_SMOOTH_MPS)
    w_new = w + (a_drive - drag) * h
    if w_new * w < 0.0 and v_cmd * w <= 0.0:
        w_new = 0.0  # braking or drag stops the wheels; it does not reverse them
    v = w_new * (1.0 - ground.slip)

    # Yaw: understeer and the friction cap on the kinematic curvature, then the lag.
    curvature = math.tan(steer) / p.wheelbase
    curvature /= 1.0 + ground.understeer * v * v
    cap = traction / max(v * v, 1e-9)
    curvature = min(max(curvature, -cap), cap)
    alpha = 1.0 - math.exp(-h / ground.yaw_lag)
    r = s.yaw_rate + (v * curvature - s.yaw_rate) * alpha
    r += p.bump_yaw * ground.roughness * abs(v) * math.sqrt(h) * noise
    # Whatever the lag left over from a slower moment, the tyres cannot hold more than mu*g.
    r_cap = traction / max(abs(v), 1e-9)
    r = min(max(r, -r_cap), r_cap)
    beta_target = -p.side_slip * v * r
    beta = s.side_slip + (beta_target - s.side_slip) * alpha

    heading = s.theta + 0.5 * r * h + beta
    return CarState(
        s.x + v * math.cos(heading) * h,
        s.y + v * math.sin(heading) * h,
        _wrap(s.theta + r * h),
        w_new,
        v,
        steer,
        r,
        beta,
        (v - s.speed) / h,
        (r - s.yaw_rate) / h,
        a_drive,
    )


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
