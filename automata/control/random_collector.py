"""`collect.drive: random`: the paper's uniform random (v, c), but never driven blind.

``RandomDriver`` holds random (v, c) pairs for random times over the configured ranges (the
paper's v in [0, 3] m/s, c in [-1.35, 1.35] 1/m). ``RandomCollector`` puts two checks between
it and the supervisor:

- Collision check: every step, the commanded arc's free path against the newest scan (the
  planner's free-path function: the footprint plus ``controller.obstacle_margin`` swept along
  the arc), and that of every arc between it and the arc the car is driving (``driven_arc``),
  must hold the stop at the highest of the commanded, the current and the measured speed (one
  period's and ``collect.reaction_time``'s travel, the braking distance at ``car.max_decel``,
  ``controller.stop_margin``).
  If it does not, the collector proposes speed 0, so the supervisor brakes at max decel,
  along the freest of the baseline's arcs; the stop holds until the car is at rest and then a
  fresh pair is drawn. No scan is no knowledge: blocked. Counted, and the step's status says
  ``arc_blocked``.
- Geofence (a distance from the route and/or a polygon, ``automata.planning.geofence``):
  within ``collect.geofence_margin`` of the fence and heading out, or outside it, the random
  curvature is replaced by one towards the fence's target (the route's carrot ahead in the
  direction of travel): pure pursuit, or the nearest of the baseline's arcs clear for the
  stop, until the car is twice the margin inside again. The random speed stays, and the
  collision check still applies to the arc driven.

Pure: the time and the newest inputs are arguments; the driver's seed fixes every draw.
"""

from __future__ import annotations

import math
import random

import numpy as np

from automata.config import CollectConfig, Config
from automata.control.collect_status import CollectCounters, CollectEvent, CollectStatus
from automata.control.driven_arc import driven_curvature
from automata.control.step import StepInputs
from automata.control.supervisor import SupervisorOutput
from automata.messages import STOP, Command, Pose
from automata.planning.arc_clearance import ArcClearance, freest_arc
from automata.planning.baseline import Baseline
from automata.planning.geofence import FenceReading, Geofence, Point
from automata.planning.route import Route


class RandomDriver:
    """Piecewise-constant random commands; pure: the time is passed in, the seed fixed."""

    def __init__(self, cfg: CollectConfig, seed: int) -> None:
        self.cfg = cfg
        self.seed = seed
        self._rng = random.Random(seed)
        self._until_ns: int | None = None
        self._command = STOP

    def command(self, now_ns: int) -> Command:
        """The pair held now; a new one once the hold is over."""
        if self._until_ns is None or now_ns >= self._until_ns:
            self.redraw(now_ns)
        return self._command

    def redraw(self, now_ns: int) -> Command:
        """End the hold now: a fresh pair, held from ``now_ns`` for a fresh random time."""
        rng, c = self._rng, self.cfg
        self._command = Command(
            rng.uniform(c.speed_min, c.speed_max),
            rng.uniform(-c.curvature_max, c.curvature_max),
        )
        self._until_ns = now_ns + round(rng.uniform(c.hold_min, c.hold_max) * 1e9)
        return self._command


class RandomCollector:
    """The random driver behind the collision check and the geofence."""

    def __init__(
        self,
        cfg: Config,
        seed: int,
        route: Route | None,
        *,
        curvature_range: tuple[float, float],
    ) -> None:
        """``curvature_range``: the curvatures it drives, the plan's (``car.max_curvature``)
        within what the supervisor lets through."""
        col = cfg.collect
        self.driver = RandomDriver(col, seed)
        self.arcs = ArcClearance(
            cfg.car,
            cfg.controller,
            mount_x=cfg.lidar.mount_x,
            reaction_time=col.reaction_time,
        )
        self.baseline = Baseline(cfg.car, cfg.controller, mount_x=cfg.lidar.mount_x)
        self.fence = Geofence(
            route=route,
            distance=col.geofence_m,
            polygon=col.geofence_polygon,
            carrot_distance=cfg.controller.carrot_distance,
        )
        self.margin = col.geofence_margin
        self.curvature_range = curvature_range
        self._braking = False
        self._returning = False
        self._outside = False
        self._counts = dict.fromkeys(CollectCounters.__dataclass_fields__, 0)

    @property
    def counters(self) -> CollectCounters:
        return CollectCounters(**self._counts)

    @property
    def returning(self) -> bool:
        """Steering back towards the route (the geofence's target)."""
        return self._returning

    def propose(
        self, inputs: StepInputs, now_ns: int, last: SupervisorOutput
    ) -> tuple[Command, CollectStatus]:
        """This step's proposal for the supervisor, and why it is what it is."""
        counts = self._counts
        counts["steps"] += 1
        events: list[CollectEvent] = []
        current = last.command.speed
        if self._braking and current == 0.0:
            self._braking = False  # stopped for a blocked arc: try another pair
            self.driver.redraw(now_ns)
        draw = self.driver.command(now_ns)
        curvature = draw.curvature
        pose = inputs.pose
        if self.fence.active:
            if pose is None:
                # The supervisor stops too (the pose is monitored with a fence); say why here.
                status = CollectStatus("random", draw, events=(CollectEvent.NO_POSE,))
                return Command(0.0, last.command.curvature), status
            reading = self.fence.read(pose.x, pose.y, pose.theta)
            if reading is not None and self._keep_in(reading, events):
                curvature = self._steer_back(pose, reading.target, max(draw.speed, current), inputs)
        measured = 0.0 if inputs.odometry is None else inputs.odometry.speed
        free = self.arcs.band_free_path(
            curvature,
            driven_curvature(inputs.imu, inputs.odometry),
            inputs.scan,
            limits=self.curvature_range,
        )
        clear = self.arcs.stops_within(max(draw.speed, current, measured), free)
        if self._braking or not clear:
            events.append(CollectEvent.ARC_BLOCKED)
            if current > 0.0:
                if not self._braking:
                    counts["arc_stops"] += 1
                self._braking = True
            else:
                counts["blocked_draws"] += 1
                self.driver.redraw(now_ns)  # at rest: nothing to brake, try another pair
            brake_along = self._freest(curvature, inputs)
            status = CollectStatus("random", draw, free_path=free, events=tuple(events))
            return Command(0.0, brake_along), status
        status = CollectStatus("random", draw, free_path=free, events=tuple(events))
        return Command(draw.speed, curvature), status

    def _keep_in(self, reading: FenceReading, events: list[CollectEvent]) -> bool:
        """Update the return state on a fence reading; whether to steer back this step."""
        counts = self._counts
        outside = reading.inside < 0.0
        if outside:
            events.append(CollectEvent.OUTSIDE_FENCE)
            if not self._outside:
                counts["fence_exits"] += 1
        self._outside = outside
        if not self._returning and (outside or (reading.inside < self.margin and reading.outward)):
            self._returning = True
            counts["geofence_returns"] += 1
        elif self._returning and reading.inside >= 2.0 * self.margin:
            self._returning = False
        if self._returning:
            events.append(CollectEvent.GEOFENCE_RETURN)
        return self._returning

    def _steer_back(self, pose: Pose, target: Point, speed: float, inputs: StepInputs) -> float:
        """The curvature towards ``target``: pure pursuit (the arc through it; the tightest
        turn towards its side when it is behind), then the nearest of the baseline's arcs
        that is clear at ``speed``, if any is."""
        dx, dy = target.x - pose.x, target.y - pose.y
        cos_t, sin_t = math.cos(pose.theta), math.sin(pose.theta)
        ahead, left = cos_t * dx + sin_t * dy, -sin_t * dx + cos_t * dy
        lo, hi = self.curvature_range
        if ahead > 0.0:
            wanted = 2.0 * left / (ahead * ahead + left * left)
        else:
            wanted = lo if left < 0.0 else hi
        wanted = min(max(wanted, lo), hi)
        if inputs.scan is None:
            return wanted
        arcs = self.baseline.curvatures
        clear = self.baseline.free_paths(inputs.scan) >= self.arcs.need(speed)
        if not clear.any():
            return wanted
        return float(arcs[clear][int(np.argmin(np.abs(arcs[clear] - wanted)))])

    def _freest(self, curvature: float, inputs: StepInputs) -> float:
        """The way to brake: the baseline's freest arc, nearest to ``curvature`` among equals.
        Without a scan, the arc already commanded."""
        if inputs.scan is None:
            return curvature
        b = self.baseline
        return freest_arc(b.curvatures, b.free_paths(inputs.scan), curvature)
