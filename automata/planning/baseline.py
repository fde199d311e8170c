"""The paper's classical controller f_B+: sampled arcs and 1-D time-optimal speed.

Each step: sample N curvatures evenly in [-c_max, c_max]; for each, the arc the car would
drive under ideal kinematics over the arc length that reaches the carrot's distance; drop the
arcs whose free path (from the latest LiDAR scan, for the car's footprint plus a margin) is
shorter than the distance needed to stop; choose the remaining arc that passes closest to the
carrot; command the speed of 1-D time-optimal control within that arc's free path minus the
stop margin. The result u_B = (v, c) is the baseline command and the desired motion the learned
models correct.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt

from automata.config import CarConfig, ControllerConfig
from automata.messages import Command, Scan
from automata.planning.free_path import Footprint, FreePath
from automata.planning.scan_points import ScanPoints
from automata.planning.speed_profile import (
    stoppable_speed,
    stopping_distance,
    time_optimal_speed,
)

F64 = npt.NDArray[np.float64]

Reason = Literal["track", "obstacle", "goal", "blocked"]
"""Why the speed is what it is: following the carrot at the target speed (or accelerating to
it); limited by an obstacle's free path; limited by the end of an open route; or no arc is
free for the stopping distance (the freest arc is taken and the car brakes)."""

_HORIZON_SLACK_M = 0.25  # free path looked for beyond what the fastest stop needs
_MIN_ABS_CURVATURE = 1e-3  # 1/m: an arc of 1 km radius stands in for the straight line
# m per 1/m: between arcs that pass the carrot equally close (the carrot reached, or straight
# behind) prefer the straighter one; far below any distance that matters.
_STRAIGHTER_PREFERENCE = 1e-6


class HasPose(Protocol):
    """Anything with a map-frame pose: ``automata.messages.Pose`` or a simulator's state."""

    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def theta(self) -> float: ...


class HasPosition(Protocol):
    """Anything with a map-frame position: ``automata.planning.route.PathPoint``."""

    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...


@dataclass(frozen=True, slots=True)
class BaselineDecision:
    """u_B and why: the chosen arc, its free path, and the carrot in the car's base frame.

    ``speed_cap`` is the fastest speed from which the car still stops within the chosen arc's
    free path less the stop margin, and within what is left of an open route
    (`speed_profile.stoppable_speed`). It binds every command driven this step, not only u_B:
    the supervisor limits the final speed to it, so a model's correction cannot undo a
    slow-down. u_B itself is at most the cap, unless the car is already braking at max decel.
    """

    command: Command
    index: int  # into Baseline.curvatures
    curvature: float
    free_path: float  # m along the chosen arc (capped at Baseline.horizon)
    carrot_x: float  # m, base frame: x forward, y left
    carrot_y: float
    carrot_distance: float  # m, straight line from the base to the carrot
    miss_distance: float  # m, how close the chosen arc passes the carrot
    reason: Reason
    speed_cap: float = math.inf  # m/s, see above


class Baseline:
    """f_B+ for one car. Pure: every input is an argument; it keeps only precomputed geometry."""

    __slots__ = (
        "_free",
        "_free_path",
        "_points",
        "_radius",
        "_scan",
        "_sign",
        "_straighter",
        "curvatures",
        "dt",
        "horizon",
        "max_accel",
        "max_decel",
        "mount_x",
        "stop_margin",
        "target_speed",
    )

    def __init__(self, car: CarConfig, controller: ControllerConfig, *, mount_x: float) -> None:
        """``mount_x``: the LiDAR's position ahead of the rear axle (``LidarConfig.mount_x``)."""
        self.curvatures: F64 = np.linspace(
            -car.max_curvature, car.max_curvature, controller.samples
        )
        self.curvatures.flags.writeable = False
        self._sign = np.where(self.curvatures < 0.0, -1.0, 1.0)
        self._radius = 1.0 / np.maximum(np.abs(self.curvatures), _MIN_ABS_CURVATURE)
        self._straighter = _STRAIGHTER_PREFERENCE * np.abs(self.curvatures)
        self.target_speed = min(controller.target_speed, car.max_speed)
        self.max_accel = car.max_accel
        self.max_decel = car.max_decel
        self.stop_margin = controller.stop_margin
        self.dt = 1.0 / controller.rate_hz
        self.mount_x = mount_x
        self.horizon = max(controller.carrot_distance, self.stopping_room(car.max_speed))
        self.horizon += _HORIZON_SLACK_M
        self._free_path = FreePath(
            self.curvatures,
            body=Footprint.of_car(car.length, car.width, car.rear_overhang, 0.0),
            envelope=Footprint.of_car(
                car.length, car.width, car.rear_overhang, controller.obstacle_margin
            ),
            horizon=self.horizon,
        )
        self._points = ScanPoints(mount_x)
        # The newest scan's free paths: a scan is an immutable value, and the runtime asks for
        # them when it arrives (``Controller.scan``), off the path from IMU packet to command.
        self._scan: Scan | None = None
        self._free: F64 = np.empty(0)

    @property
    def envelope(self) -> Footprint:
        """The shape that must touch nothing: the car's footprint plus the obstacle margin."""
        return self._free_path.envelope

    def stopping_room(self, speed: float) -> float:
        """Free path (m) a command of ``speed`` needs: one step held, braking, the margin."""
        return self.stop_margin + speed * self.dt + stopping_distance(speed, self.max_decel)

    def free_paths(self, scan: Scan | None) -> F64:
        """Free path (m, capped at ``horizon``) of every sampled arc; all free without a scan.

        Computed once per scan (the newest is kept): read-only, shared by every caller.
        """
        if scan is None:
            return np.full(self.curvatures.size, self.horizon)
        if scan is not self._scan:
            free = self._free_path.compute(*self._points.of(scan))
            free.flags.writeable = False
            self._scan, self._free = scan, free
        return self._free

    def miss_distances(self, carrot_x: float, carrot_y: float) -> F64:
        """How close each arc passes the carrot (base frame), over the arc length reaching it."""
        length = math.hypot(carrot_x, carrot_y)
        r = self._radius
        y = self._sign * carrot_y  # mirrored: every arc turns left about (0, r)
        # The carrot's angle about the centre, from the car, in the direction of travel.
        phi = np.arctan2(carrot_x, r - y)
        phi = np.where(phi < 0.0, phi + 2.0 * math.pi, phi)
        sweep = np.minimum(length / r, 2.0 * math.pi)
        on_arc = np.abs(np.hypot(carrot_x, y - r) - r)
        end_x, end_y = r * np.sin(sweep), r * (1.0 - np.cos(sweep))
        to_end = np.hypot(carrot_x - end_x, y - end_y)
        return np.where(phi <= sweep, on_arc, np.minimum(to_end, length))

    def decide(
        self,
        pose: HasPose,
        carrot: HasPosition,
        *,
        speed: float,
        scan: Scan | None,
        remaining: float = math.inf,
    ) -> BaselineDecision:
        """u_B for the car at ``pose`` going ``speed`` (m/s) towards ``carrot``.

        ``speed`` is the current speed command (the previous step's; measured speed lags);
        ``remaining`` is the arc length left on an open route, where the car must stop.
        """
        dx, dy = carrot.x - pose.x, carrot.y - pose.y
        cos_t, sin_t = math.cos(pose.theta), math.sin(pose.theta)
        cx, cy = cos_t * dx + sin_t * dy, -sin_t * dx + cos_t * dy
        free = self.free_paths(scan)
        miss = self.miss_distances(cx, cy)
        need = stopping_distance(speed, self.max_decel) + self.stop_margin
        feasible = free >= need
        if feasible.any():
            i = int(np.argmin(np.where(feasible, miss + self._straighter, np.inf)))
            blocked = False
        else:
            i = int(np.argmax(free))
            blocked = True
        free_i = float(free[i])
        room = free_i - self.stop_margin
        stop_within = min(room, remaining)
        v = time_optimal_speed(
            speed,
            self.target_speed,
            stop_within,
            max_accel=self.max_accel,
            max_decel=self.max_decel,
            dt=self.dt,
        )
        free_speed = time_optimal_speed(
            speed,
            self.target_speed,
            math.inf,
            max_accel=self.max_accel,
            max_decel=self.max_decel,
            dt=self.dt,
        )
        reason: Reason
        if blocked:
            reason = "blocked"
        elif v >= free_speed:
            reason = "track"
        elif remaining <= room:
            reason = "goal"
        else:
            reason = "obstacle"
        curvature = float(self.curvatures[i])
        return BaselineDecision(
            command=Command(v, curvature),
            index=i,
            curvature=curvature,
            free_path=free_i,
            carrot_x=cx,
            carrot_y=cy,
            carrot_distance=math.hypot(cx, cy),
            miss_distance=float(miss[i]),
            reason=reason,
            speed_cap=stoppable_speed(stop_within, max_decel=self.max_decel, dt=self.dt),
        )
