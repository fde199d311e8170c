"""VN-100 readings synthesised from the car's state and the ground under it.

Body frame of the VN-100: x forward, y right, z down. So a left (CCW) turn reads gyro z < 0,
and at rest accel z reads about -9.81 (specific force: the sensor is pushed up, which is -z).
The sensor sits ``mount_x`` ahead of the rear axle, so it also feels the yaw acceleration.

Each sample is
    accel = specific force of the motion and of gravity (through a small fixed mounting tilt)
          + vibration + bias + white noise
    gyro  = (roll, pitch rate of the vibration, -yaw rate) + bias + white noise
The vibration is three damped resonators (vertical, longitudinal, lateral) driven by white
noise and, on leaf/twig cover, by random impulses whose rate grows with clutter and speed.
Amplitude ~ roughness * speed; the resonance frequency rises with speed from the ground's
``vib_hz``. Because it is a random process, a 0.5 s window estimates the roughness only
roughly, and roughness is only partly correlated with understeer (see terrain.py): the IMU
hints at the terrain, it does not name it. A tyre-rotation tone (frequency from the wheel
speed, same on every ground) is added as a distraction that only says how fast the car goes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from automata.bench.sim.car_model import GRAVITY, CarState
from automata.bench.sim.terrain import Ground
from automata.messages import ImuSample

_NOISE_BLOCK = 4096  # samples of random numbers drawn at once (numpy calls are the cost)
_NYQUIST_MARGIN = 0.45  # resonance kept below 0.45 * rate
_F_STEP_HZ = 0.25  # resonance frequency resolution
_TWO_PI = 2.0 * math.pi
_NORMALS_PER_SAMPLE = 11  # 3 resonator drives, 3 accel noise, 3 gyro noise, 2 hit directions


@dataclass(frozen=True, slots=True)
class ImuParams:
    """Noise and vibration model of the synthetic VN-100."""

    rate_hz: int = 200
    mount_x: float = 0.15  # m ahead of the rear axle
    accel_noise: float = 0.04  # m/s^2, white, per sample
    gyro_noise: float = 0.004  # rad/s
    accel_bias: float = 0.05  # m/s^2, sd of the per-run bias
    gyro_bias: float = 0.003  # rad/s
    tilt: float = 0.005  # rad, sd of the per-run mounting tilt (roll and pitch)
    vibration: float = 1.8  # m/s^2 of vertical vibration sd per unit roughness per m/s
    vib_speed_hz: float = 4.0  # Hz the resonance rises per m/s
    damping: float = 0.18  # damping ratio of the resonators
    impulse_per_m: float = 3.0  # twig hits per metre at clutter 1
    impulse: float = 6.0  # m/s^2, mean size of a hit (exponential)
    tyre_tone: float = 0.08  # m/s^2 per m/s
    tyre_circumference: float = 0.35  # m


class ImuSynth:
    """Produces one ``ImuSample`` per call of ``sample`` (call it at ``rate_hz``)."""

    def __init__(self, params: ImuParams, rng: np.random.Generator) -> None:
        self._p = params
        self._rng = rng
        self._h = 1.0 / params.rate_hz
        bias = rng.standard_normal(6)
        self._accel_bias = (bias[:3] * params.accel_bias).tolist()
        self._gyro_bias = (bias[3:] * params.gyro_bias).tolist()
        roll, pitch = (rng.standard_normal(2) * params.tilt).tolist()
        # Specific force of gravity in the tilted body frame (x fwd, y right, z down).
        self._gravity = (
            GRAVITY * math.sin(pitch),
            -GRAVITY * math.sin(roll) * math.cos(pitch),
            -GRAVITY * math.cos(roll) * math.cos(pitch),
        )
        self._normals: list[float] = []
        self._uniforms: list[float] = []
        self._k = 0
        # Resonator states: y[n-1], y[n-2] for vertical, then longitudinal, then lateral.
        self._res = [0.0] * 6
        self._f_key = -1
        self._coef = (0.0, 0.0, 0.0)
        self._tyre_phase = 0.0
        self._tyre_k = 2.0 * math.pi / params.tyre_circumference * self._h  # rad per m/s

    def _refill(self) -> None:
        self._normals = self._rng.standard_normal(_NOISE_BLOCK * _NORMALS_PER_SAMPLE).tolist()
        self._uniforms = self._rng.random(_NOISE_BLOCK * 2).tolist()
        self._k = 0

    def _coefficients(self, f: float) -> tuple[float, float, float]:
        """AR(2) resonator at ``f`` Hz (damping ``p.damping``), gain for unit output sd."""
        p = self._p
        w0 = 2.0 * math.pi * f * self._h
        zeta = p.damping
        rad = math.exp(-zeta * w0)
        a1 = 2.0 * rad * math.cos(w0 * math.sqrt(1.0 - zeta * zeta))
        a2 = -rad * rad
        var = (1.0 - a2) / ((1.0 + a2) * ((1.0 - a2) ** 2 - a1 * a1))
        return a1, a2, 1.0 / math.sqrt(var)

    def sample(self, t_host_ns: int, t_sensor_ns: int, s: CarState, g: Ground) -> ImuSample:
        """The reading at one instant for the car state and the ground under the car."""
        if self._k >= _NOISE_BLOCK or not self._normals:
            self._refill()
        p = self._p
        h = self._h
        k = self._k
        self._k = k + 1
        n = self._normals
        i = _NORMALS_PER_SAMPLE * k
        v = abs(s.speed)

        # The resonance follows the ground and the speed; quantised to _F_STEP_HZ so the
        # coefficients (exp, cos, sqrt) are recomputed only when it moves.
        f = min(g.vib_hz + p.vib_speed_hz * v, _NYQUIST_MARGIN * p.rate_hz)
        key = round(f / _F_STEP_HZ)
        if key != self._f_key:
            self._f_key = key
            self._coef = self._coefficients(key * _F_STEP_HZ)
        a1, a2, b = self._coef
        amp = p.vibration * g.roughness * v

        hit = 0.0
        if self._uniforms[2 * k] < g.clutter * p.impulse_per_m * v * h:
            size = -math.log(max(1.0 - self._uniforms[2 * k + 1], 1e-12)) * p.impulse
            hit = size / (max(amp, 1e-3) * b)
        res = self._res
        z = a1 * res[0] + a2 * res[1] + b * (n[i] + hit)
        x = a1 * res[2] + a2 * res[3] + b * (n[i + 1] + 0.5 * hit * n[i + 9])
        y = a1 * res[4] + a2 * res[5] + b * (n[i + 2] + 0.5 * hit * n[i + 10])
        res[1], res[3], res[5] = res[0], res[2], res[4]
        res[0], res[2], res[4] = z, x, y
        vz, vx, vy = z * amp, x * 0.4 * amp, y * 0.5 * amp

        phase = (self._tyre_phase + self._tyre_k * v) % _TWO_PI
        self._tyre_phase = phase
        tone = p.tyre_tone * v * math.sin(phase)

        lx = p.mount_x
        r = s.yaw_rate
        a_fwd = s.accel - lx * r * r
        a_left = s.speed * r + lx * s.yaw_accel
        gb, ab, grav = self._gyro_bias, self._accel_bias, self._gravity
        an, gn = p.accel_noise, p.gyro_noise
        accel = (
            a_fwd + grav[0] + vx + tone + ab[0] + an * n[i + 3],
            -a_left + grav[1] + vy + ab[1] + an * n[i + 4],
            grav[2] + vz + 0.5 * tone + ab[2] + an * n[i + 5],
        )
        gyro = (
            0.06 * vy + 0.02 * vz + gb[0] + gn * n[i + 6],
            0.05 * vx + 0.03 * vz + gb[1] + gn * n[i + 7],
            -r + 0.01 * vy + gb[2] + gn * n[i + 8],
        )
        return ImuSample(t_host_ns, t_sensor_ns, accel, gyro)
