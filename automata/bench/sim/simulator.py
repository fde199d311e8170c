"""The mocked car on a virtual clock: dynamics, terrain, sensors, failures, laps.

``Simulator.step(command, dt)`` advances the virtual clock by ``dt`` (a whole number of
physics steps, 200 Hz by default) under the command the supervisor sent to the VESC; the
command takes effect after the car's latency (a delay line). The sensors are read after a
step, as the runtime would receive them at that instant:

- ``imu_samples()``: the VN-100 samples (200 Hz) produced since the last call;
- ``scan()``: one LiDAR sweep from the current pose (call it at 40 Hz, the sensor's rate);
- ``pose()``: the localization estimate, true pose + slowly wandering error (40 Hz);
- ``odometry()``: VESC telemetry from the motor state (speed = wheel speed; with
  ``SimConfig.wheel_slip`` the wheels also slip with the torque on the ground under them,
  ``wheel_slip.py``: a sensor effect that never moves the car).

With a track, each step checks for a failure (a wall touched, or stuck); a failure is blamed
on the nearest turn, recorded, and (``auto_restart``) the car is put back on the path after
that turn at rest. The simulator also follows progress along the path (``distance``, ``lap``)
and gives the terrain each lap its own jitter (``Terrain.for_lap``).

Deterministic for a seed: the car's bumps, the IMU, the LiDAR and the localization noise each
draw from their own stream spawned from ``seed``, so turning a sensor off or reading it at
another rate does not change the car's trajectory.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from automata.bench.sim.car_model import CarParams, CarState, advance
from automata.bench.sim.failures import Failure, FailureMonitor, Footprint, StuckDetector
from automata.bench.sim.imu_synth import ImuParams, ImuSynth
from automata.bench.sim.lidar_sim import BEAM_ANGLES, LidarSim
from automata.bench.sim.terrain import Ground, Terrain
from automata.bench.sim.track import PathLocation, Track
from automata.bench.sim.wheel_slip import WheelSlip, WheelSlipParams
from automata.config import CarConfig
from automata.messages import Command, ImuSample, Odometry, Pose, Scan

_NOISE_BLOCK = 4096  # bump draws fetched at once
_ODOM_DEADBAND = 0.05  # m/s: |v| below this reads 0 (the odometry's own convention)
_FOLLOW_WINDOW_M = 1.0  # path searched around the last position: a step moves < 0.5 m
_IMU_BOOTED_NS = 2_500_000_000  # the VN-100's TimeStartup at t = 0: it booted before the run
_MAX_DT = 0.1  # s per step: wall contact is checked once per step, so keep steps short


class SimulatorError(ValueError):
    """A call the simulator cannot honour (a bad step length, a non-finite command)."""


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything about a run that is not the car, the IMU, the track or the terrain."""

    physics_hz: int = 200  # a multiple of the IMU rate
    start_ns: int = 1_000_000_000  # the virtual host clock at t = 0
    unix_epoch: float = 1_700_000_000.0  # Pose.stamp at t = 0
    lidar_mount_x: float = 0.2  # m ahead of the rear axle
    lidar_noise: float = 0.01  # m
    pose_noise_xy: float = 0.02  # m, sd of the localization error
    pose_noise_theta: float = 0.01  # rad
    pose_noise_corr: float = 0.9  # correlation of successive localization errors
    detect_failures: bool = True
    auto_restart: bool = True
    stuck_speed: float = 0.1  # m/s
    stuck_seconds: float = 2.0
    jitter_per_lap: bool = True
    imu: bool = True  # synthesise IMU samples (off: faster when nothing reads them)
    v_in: float = 12.0  # battery voltage, V
    amps_per_accel: float = 3.0  # motor current per m/s^2 asked of the wheels, A
    # The reported wheel speed's dynamic slip (wheel_slip.py). Off by default: the shipped
    # models' data were recorded without it, and the collection reads the wheel speed.
    wheel_slip: WheelSlipParams | None = None


class Simulator:
    """One car on one terrain (and optionally one track), for one seeded run."""

    def __init__(
        self,
        track: Track | None,
        terrain: Terrain,
        seed: int,
        *,
        car: CarParams | None = None,
        car_config: CarConfig | None = None,
        imu: ImuParams | None = None,
        config: SimConfig | None = None,
        start: tuple[float, float, float] | None = None,
    ) -> None:
        """``start`` = (x, y, theta); by default the start of the track's path (or the origin).

        ``car_config`` supplies the ERPM constants of the odometry (and, if ``car`` is not
        given, the geometry and limits of the car).
        """
        self.track = track
        self._car_config = car_config or CarConfig()
        self.car = car or CarParams.from_config(self._car_config)
        self.config = cfg = config or SimConfig()
        imu_params = imu or ImuParams()
        if cfg.physics_hz % imu_params.rate_hz != 0:
            raise SimulatorError("physics_hz must be a multiple of the IMU rate")
        if 1_000_000_000 % cfg.physics_hz != 0:
            raise SimulatorError("physics_hz must divide one second into whole nanoseconds")
        self._h_ns = 1_000_000_000 // cfg.physics_hz
        self._h = self._h_ns / 1e9
        self._imu_every = cfg.physics_hz // imu_params.rate_hz
        self._latency_ns = round(self.car.latency * 1e9)

        streams = np.random.SeedSequence(seed).spawn(4)
        self._car_rng = np.random.default_rng(streams[0])
        self._imu = ImuSynth(imu_params, np.random.default_rng(streams[1]))
        self._pose_rng = np.random.default_rng(streams[2])
        walls = track.walls if track is not None else np.zeros((0, 4))
        self._lidar = LidarSim(
            walls,
            np.random.default_rng(streams[3]),
            mount_x=cfg.lidar_mount_x,
            noise_sd=cfg.lidar_noise,
            one_sided=track is not None,
        )
        self._lidar_clock_ms = 12_345  # where the sensor's millisecond counter starts
        self._bumps: list[float] = []
        self._bump_k = 0

        self._terrain_lap0 = terrain.lap
        self.terrain = terrain
        self._monitor: FailureMonitor | None = None
        if track is not None and cfg.detect_failures:
            stuck = StuckDetector(cfg.stuck_speed, cfg.stuck_seconds)
            self._monitor = FailureMonitor(track, Footprint.of(self.car), stuck)

        self._now_ns = cfg.start_ns
        self._tick = 0
        # (due ns, speed, steer, brake): the delay line of commands on their way to the car.
        self._queue: deque[tuple[int, float, float, float | None]] = deque()
        self._speed_cmd = 0.0
        self._steer_cmd = 0.0
        self._brake_cmd: float | None = None
        self._imu_out: list[ImuSample] = []
        self._pose_err = [0.0, 0.0, 0.0]
        self._pose_seq = 0
        self._tacho = 0.0
        self._slip = None if cfg.wheel_slip is None else WheelSlip(cfg.wheel_slip, self._h)
        self._wheel_reading = 0.0  # what the odometry reports, m/s (with the slip on)
        self.failures: list[Failure] = []

        if start is None:
            start = track.point_at(0.0) if track is not None else (0.0, 0.0, 0.0)
        self.state = CarState(x=start[0], y=start[1], theta=start[2])
        self._location: PathLocation | None = None
        self.distance = 0.0
        """Unwrapped progress along the path since the start, m (jumps forward on restarts)."""
        self.driven = 0.0
        """The part of ``distance`` the car drove itself, m: the restarts' jumps left out, so
        ``driven / time`` is the pace it drove, however often it was carried past a turn."""
        if track is not None:
            self._location = track.locate(start[0], start[1])
            s0 = self._location.s
            self.distance = s0 - track.length if s0 >= track.length / 2 else s0
        if self._monitor is not None:
            self._monitor.rearm(self._now_ns)

    # The clock and the state.

    @property
    def now_ns(self) -> int:
        """The virtual host clock (what ``time.monotonic_ns()`` would read), ns."""
        return self._now_ns

    @property
    def time(self) -> float:
        """Seconds since the start of the run."""
        return (self._now_ns - self.config.start_ns) / 1e9

    @property
    def lap(self) -> int:
        """Laps completed: how often the car has passed the start of the path (s = 0), counting
        the progress skipped by restarts; 0 without a track."""
        if self.track is None:
            return 0
        return max(0, math.floor(self.distance / self.track.length))

    @property
    def location(self) -> PathLocation | None:
        """The car's projection on the path (s, lateral offset); None without a track."""
        return self._location

    def ground(self) -> Ground:
        """The ground under the car now."""
        return self.terrain.at(self.state.x, self.state.y)

    # Driving.

    def step(self, command: Command, dt: float, *, brake: float | None = None) -> list[Failure]:
        """Send ``command`` now and advance ``dt`` seconds; the failures in that time (0 or 1).

        ``brake`` (m/s^2, >= 0): the motor is not speed-controlled but brakes the wheels at this
        rate (0: released, the car coasts on the ground's drag); ``command.speed`` is then
        unused, ``command.curvature`` still steers. It goes through the same latency.
        """
        if not (math.isfinite(command.speed) and math.isfinite(command.curvature)):
            raise SimulatorError(f"non-finite command {command}: the supervisor must stop it")
        if brake is not None and not (math.isfinite(brake) and brake >= 0.0):
            raise SimulatorError(f"brake={brake}: must be a finite deceleration >= 0")
        n = round(dt / self._h)
        if n < 1 or abs(n * self._h - dt) > 1e-9 or dt > _MAX_DT + 1e-12:
            raise SimulatorError(
                f"dt={dt}: must be a whole number of {self._h * 1e3:g} ms steps, "
                f"at most {_MAX_DT} s"
            )
        steer = self.car.steer_for(command.curvature)
        self._queue.append((self._now_ns + self._latency_ns, command.speed, steer, brake))

        car = self.car
        h = self._h
        s = self.state
        terrain = self.terrain
        queue = self._queue
        slip = self._slip
        for _ in range(n):
            # A command acts from the first physics step that starts at or after it is due.
            while queue and queue[0][0] <= self._now_ns:
                _, self._speed_cmd, self._steer_cmd, self._brake_cmd = queue.popleft()
            self._now_ns += self._h_ns
            self._tick += 1
            if self._bump_k >= len(self._bumps):
                self._bumps = self._car_rng.standard_normal(_NOISE_BLOCK).tolist()
                self._bump_k = 0
            noise = self._bumps[self._bump_k]
            self._bump_k += 1
            g = terrain.at(s.x, s.y)
            s = advance(s, car, self._speed_cmd, self._steer_cmd, g, h, noise, self._brake_cmd)
            if slip is None:
                self._tacho += abs(s.wheel_speed) * h
            else:
                self._wheel_reading = slip.reading(s, g)
                self._tacho += abs(self._wheel_reading) * h
            if self.config.imu and self._tick % self._imu_every == 0:
                t_sensor = self._now_ns - self.config.start_ns + _IMU_BOOTED_NS
                self._imu_out.append(self._imu.sample(self._now_ns, t_sensor, s, g))
        self.state = s
        return self._after_step()

    def _after_step(self) -> list[Failure]:
        track = self.track
        if track is None:
            return []
        self._follow(track, self.state.x, self.state.y)
        if self._monitor is None:
            return []
        loc = self._location
        failure = self._monitor.check(self._now_ns, self.state, 0.0 if loc is None else loc.s)
        if failure is None:
            return []
        self.failures.append(failure)
        if self.config.auto_restart:
            r = failure.restart
            self.place(r.x, r.y, r.theta)
        return [failure]

    def _follow(self, track: Track, x: float, y: float, jumped: bool = False) -> None:
        prev = self._location
        hint = None if prev is None or jumped else prev.s
        loc = track.locate(x, y, hint, _FOLLOW_WINDOW_M)
        if prev is not None:
            length = track.length
            ds = (loc.s - prev.s + length / 2) % length - length / 2
            self.distance += ds
            if not jumped:
                self.driven += ds
            if self.config.jitter_per_lap:
                self.terrain = self.terrain.for_lap(self._terrain_lap0 + self.lap)
        self._location = loc

    def place(self, x: float, y: float, theta: float) -> None:
        """Put the car at a pose, at rest, wheels straight, with no command in flight."""
        self.state = CarState(x=x, y=y, theta=theta)
        self._queue.clear()
        self._speed_cmd = 0.0
        self._steer_cmd = 0.0
        self._brake_cmd = None
        self._wheel_reading = 0.0
        if self._slip is not None:
            self._slip.reset()
        if self.track is not None:
            self._follow(self.track, x, y, jumped=True)
        if self._monitor is not None:
            self._monitor.rearm(self._now_ns)

    # Sensors.

    def imu_samples(self) -> list[ImuSample]:
        """The IMU samples produced since the last call, oldest first."""
        out, self._imu_out = self._imu_out, []
        return out

    def scan(self) -> Scan:
        """One LiDAR sweep from the current pose."""
        s = self.state
        ranges = self._lidar.ranges(s.x, s.y, s.theta)
        t_ms = self._lidar_clock_ms + (self._now_ns - self.config.start_ns) // 1_000_000
        return Scan(t_host_ns=self._now_ns, t_sensor_ms=t_ms, ranges_m=ranges, angles=BEAM_ANGLES)

    def pose(self) -> Pose:
        """The localization estimate now: the true pose plus a correlated error."""
        cfg = self.config
        rho = cfg.pose_noise_corr
        n = self._pose_rng.standard_normal(3).tolist()
        k = math.sqrt(1.0 - rho * rho)
        e = self._pose_err
        e[0] = rho * e[0] + k * cfg.pose_noise_xy * n[0]
        e[1] = rho * e[1] + k * cfg.pose_noise_xy * n[1]
        e[2] = rho * e[2] + k * cfg.pose_noise_theta * n[2]
        s = self.state
        theta = (s.theta + e[2] + math.pi) % (2.0 * math.pi) - math.pi
        self._pose_seq += 1
        return Pose(
            t_host_ns=self._now_ns,
            stamp=cfg.unix_epoch + self.time,
            x=s.x + e[0],
            y=s.y + e[1],
            theta=theta,
            map_name=self.track.name if self.track is not None else self.terrain.layout.name,
            seq=self._pose_seq,
        )

    def odometry(self) -> Odometry:
        """VESC telemetry now: ERPM = gain * wheel speed + offset (the odometry's inverse), or 0
        at rest. The wheel speed is the slipping wheels' with ``SimConfig.wheel_slip``."""
        cc = self._car_config
        s = self.state
        w = s.wheel_speed if self._slip is None else self._wheel_reading
        # A wheel at rest reads 0 ERPM (not the offset), as the real VESC's does.
        erpm = 0.0 if w == 0.0 else cc.speed_to_erpm_gain * w + cc.speed_to_erpm_offset
        current = self.config.amps_per_accel * s.drive_accel
        return Odometry(
            t_host_ns=self._now_ns,
            speed=w if abs(w) >= _ODOM_DEADBAND else 0.0,
            erpm=erpm,
            v_in=self.config.v_in - 0.01 * abs(current),
            fault=0,
            duty=max(-1.0, min(1.0, erpm / cc.erpm_limit)),
            motor_current=current,
            tachometer=round(self._tacho * cc.speed_to_erpm_gain / 60.0 * 6.0),
            temp_fet=35.0,
        )
