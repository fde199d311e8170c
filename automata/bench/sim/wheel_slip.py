"""What the wheel odometry reads when the tyres slip on the ground under them.

The car model's wheels already roll a little faster than the car moves (``Ground.slip``, a
steady fraction). That steady slip does not know about the torque: a real tyre slips more the
more of its grip the motor uses, spins up when it asks for nearly all of it on mud or wet tile
and turns slower than the ground goes, down to locked, when the motor brakes hard. This module
adds that part, for the sensor only: the reported wheel speed is

    w_reported = w + kappa * v

with w the motor's wheel speed, v the speed over the ground and kappa the dynamic slip ratio.
kappa follows, with the tyre's relaxation lag, the inverse of a saturating tyre curve
(force share = tanh(kappa / kappa_s), so kappa = kappa_s * atanh(use)), where use is the share
of the ground's grip (friction * g) the motor asks of the wheels in the direction of motion,
and kappa_s = ``gain`` * the ground's slip fraction: loose ground has the broader curve. On
cement (slip 0.01) at half its grip kappa is about 1 %, on mud (0.06) at full acceleration
about 28 %; under a hard brake it goes negative, and never below -1 (a locked wheel).

The car's motion never reads this: it changes what the odometry and the tachometer report,
not where the car goes, so laps and the controller's decisions that do not read the wheel
speed are unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from automata.bench.sim.car_model import GRAVITY, CarState
from automata.bench.sim.terrain import Ground


@dataclass(frozen=True, slots=True)
class WheelSlipParams:
    """The dynamic slip of the reported wheel speed (see the module docstring)."""

    gain: float = 2.0  # kappa_s per unit of the ground's steady slip fraction
    lag: float = 0.04  # s, tyre relaxation and wheel spin-up
    max_use: float = 0.98  # the tyre curve's inverse is read at most this share of the grip

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain >= 0.0):
            raise ValueError(f"wheel slip gain: must be finite and >= 0, got {self.gain!r}")
        if not (math.isfinite(self.lag) and self.lag > 0.0):
            raise ValueError(f"wheel slip lag: must be finite and > 0, got {self.lag!r}")
        if not 0.0 < self.max_use < 1.0:
            raise ValueError(f"wheel slip max_use: must be in (0, 1), got {self.max_use!r}")


class WheelSlip:
    """The slip ratio's state; ``reading`` is called once per physics step of ``h`` seconds."""

    def __init__(self, params: WheelSlipParams, h: float) -> None:
        self.params = params
        self._alpha = 1.0 - math.exp(-h / params.lag)
        self.kappa = 0.0

    def reset(self) -> None:
        """The car was put down at rest: no slip."""
        self.kappa = 0.0

    def reading(self, s: CarState, ground: Ground) -> float:
        """The wheel speed the odometry reports in state ``s`` (m/s, signed as the wheels)."""
        w = s.wheel_speed
        if w == 0.0:
            self.kappa = 0.0
            return 0.0
        p = self.params
        # The share of the grip the motor asks, positive when it pushes along the motion.
        push = s.drive_accel if w > 0.0 else -s.drive_accel
        use = push / max(ground.friction * GRAVITY, 1e-9)
        use = min(max(use, -p.max_use), p.max_use)
        target = p.gain * ground.slip * math.atanh(use)
        self.kappa += (target - self.kappa) * self._alpha
        kappa = max(self.kappa, -1.0)
        return w + kappa * s.speed
