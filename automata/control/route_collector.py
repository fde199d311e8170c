"""`collect.drive: route`: the baseline follows the route while the collector excites the car.

The route is followed exactly as `automata run` follows it: the route tracker (rho and the
carrot) and the baseline f_B+ (sampled arcs, LiDAR free path, obstacle stop, 1-D time-optimal
speed), with the supervisor watching every input. On top, every hold period (``collect.hold_min``
to ``hold_max``) the collector draws a target speed over [``speed_min``, ``speed_max``] for the
baseline and a curvature offset over [-``curvature_perturbation``, +] that it adds to the
planner's chosen curvature, so the recordings cover the speeds and curvatures of the route and
beyond them, on the terrain the car will drive. Two options push the speeds to the top of the
range: ``speed_top_share`` of the holds aim at ``speed_max`` itself, on the planner's own
line (a uniform draw rarely gets there, and the planner slows for every turn and a perturbed
arc's free path is short, so the top speeds are otherwise thin), and a
speed offset over [-``speed_perturbation``, +] is added to the planner's speed, as the
curvature offset is to its curvature. With both at 0 the draws, and so the drive, are as
without them.

A faster speed never shortens the stop either: it is lowered to the fastest speed the
commanded arc's free path (the one its stop was checked on) stops from with the reaction
time, and to what stops within an open route's end; the planner continues from its own
speed, not the perturbed one, so offsets never accumulate.

The perturbation never shortens the stop: the perturbed arc's own free path (the planner's
free-path function on the newest scan) must hold the stop at the speed commanded on it, which
is the time-optimal speed within that free path, as the baseline computes it on its own arc,
and no faster than the stop allows with the car's ``collect.reaction_time``. If it does not,
the offset is halved, then quartered, and then dropped: the planner's own command drives.

Three things the baseline alone does not do, because the collector drives the whole speed
range in a corridor where the baseline's own stop rule put the car into the walls:

- the stop is driven from the arc the car is on (``driven_arc``: latency and understeer put
  it wide of the command at speed), so "its free path" is the shortest among the arcs from
  the driven one (widened further) to the commanded one, and the planner's own command is
  slowed to that too;
- the planner settles a constant offset at about offset * carrot^2 / 2 beside the route, so
  an offset that pushes the car further out once it is ``geofence_m - geofence_margin`` off
  the route is dropped until the next hold;
- a blocked planner (no arc free for the stop) is never perturbed, and brakes along the
  freest arc nearest the one driven (the planner's own pick when every arc's free path is 0,
  beside a wall, is its first: the hardest right).

Pure: the time and the newest inputs are arguments; the seed fixes every draw.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from automata.config import Config
from automata.control.collect_status import CollectCounters, CollectEvent, CollectStatus
from automata.control.controller import LOST_CROSS_TRACK_M
from automata.control.driven_arc import driven_curvature
from automata.control.step import StepInputs
from automata.control.supervisor import SupervisorOutput
from automata.messages import Command, Scan
from automata.planning.arc_clearance import ArcClearance, freest_arc
from automata.planning.baseline import Baseline, BaselineDecision
from automata.planning.route import Progress, Route, Tracker
from automata.planning.speed_profile import stoppable_speed, time_optimal_speed

# The perturbation's share tried in turn until the perturbed arc's free path holds the stop.
PERTURBATION_SCALES = (1.0, 0.5, 0.25)


@dataclass(frozen=True, slots=True)
class RouteProposal:
    """One step of the route collector: the proposal for the supervisor and its context."""

    command: Command | None  # None: no pose yet, nothing to follow
    decision: BaselineDecision | None  # the planner's own u_B (the supervisor's fallback)
    progress: Progress | None
    lost: bool  # too far from the route: the pose or the car is not where the route is
    status: CollectStatus


class RouteCollector:
    """The baseline on the route, with a random target speed and curvature perturbation."""

    def __init__(
        self,
        cfg: Config,
        seed: int,
        route: Route,
        *,
        curvature_range: tuple[float, float],
    ) -> None:
        """``curvature_range``: the curvatures it drives, the plan's (``car.max_curvature``)
        within what the supervisor lets through."""
        self.collect = cfg.collect
        self.route = route
        self.tracker = Tracker(
            route,
            search_window=cfg.route.search_window,
            carrot_distance=cfg.controller.carrot_distance,
        )
        self.baseline = Baseline(cfg.car, cfg.controller, mount_x=cfg.lidar.mount_x)
        self.arcs = ArcClearance(
            cfg.car,
            cfg.controller,
            mount_x=cfg.lidar.mount_x,
            reaction_time=cfg.collect.reaction_time,
        )
        self.max_speed = cfg.car.max_speed
        self.curvature_range = curvature_range
        self._rng = random.Random(seed)
        self._until_ns: int | None = None
        self._target = 0.0
        self._offset = 0.0
        self._speed_offset = 0.0
        self._offset_dropped = False  # at the lane's edge: the offset is off until the next hold
        # Farther off the route than this, an offset pushing further out is dropped.
        col = cfg.collect
        self.lane = None if col.geofence_m is None else col.geofence_m - col.geofence_margin
        # As the controller's: the plan continues from its own last speed, not the car's.
        self._desired_speed = 0.0
        self._counts = dict.fromkeys(CollectCounters.__dataclass_fields__, 0)

    @property
    def counters(self) -> CollectCounters:
        return CollectCounters(**self._counts)

    def targets(self, now_ns: int) -> tuple[float, float]:
        """(target speed m/s, curvature offset 1/m) held now; fresh ones once the hold is over."""
        if self._until_ns is None or now_ns >= self._until_ns:
            rng, c = self._rng, self.collect
            self._target = rng.uniform(c.speed_min, c.speed_max)
            self._offset = rng.uniform(-c.curvature_perturbation, c.curvature_perturbation)
            self._until_ns = now_ns + round(rng.uniform(c.hold_min, c.hold_max) * 1e9)
            self._offset_dropped = False
            # Drawn after the three above and only when set: without the options the
            # sequence of draws, and so a seeded collection, is the same as before them.
            if c.speed_top_share > 0.0 and rng.random() < c.speed_top_share:
                # On the planner's own line: an offset arc's free path in a corridor is too
                # short to stop from the top speed, so it would never be reached.
                self._target = c.speed_max
                self._offset = 0.0
            if c.speed_perturbation > 0.0:
                p = c.speed_perturbation
                self._speed_offset = rng.uniform(-p, p)
        return self._target, self._offset

    @property
    def speed_offset(self) -> float:
        """The hold's speed offset, m/s (0 without ``collect.speed_perturbation``)."""
        return self._speed_offset

    def restart(self, progress: Progress | None = None) -> None:
        """Forget (or set) the progress: the car was carried somewhere else on the route."""
        self.tracker.reset(progress)
        self._desired_speed = 0.0

    def propose(self, inputs: StepInputs, now_ns: int, last: SupervisorOutput) -> RouteProposal:
        """This step's proposal: the planner's command with the hold's speed and offset."""
        self._counts["steps"] += 1
        target, offset = self.targets(now_ns)
        pose = inputs.pose
        if pose is None:
            status = CollectStatus("route", Command(target, 0.0), events=(CollectEvent.NO_POSE,))
            return RouteProposal(None, None, None, False, status)
        progress = self.tracker.update(pose.x, pose.y)
        lost = abs(progress.cross_track) > LOST_CROSS_TRACK_M
        # Driving: continue the plan; stopped or ramping down: start from what the car does.
        speed = self._desired_speed if last.autonomous else last.command.speed
        remaining = self.route.remaining(progress)
        self.baseline.target_speed = min(target, self.max_speed)
        decision = self.baseline.decide(
            pose, self.tracker.carrot(), speed=speed, scan=inputs.scan, remaining=remaining
        )
        events: list[CollectEvent] = []
        if self._offset_dropped or self._at_lane_edge(progress.cross_track, offset):
            if not self._offset_dropped:
                self._counts["lane_drops"] += 1
            self._offset_dropped = True
            events.append(CollectEvent.LANE_EDGE)
        driven = driven_curvature(inputs.imu, inputs.odometry)
        applied = sped = 0.0
        if decision.reason == "blocked":
            command, free = self._braking(decision, last, driven, inputs.scan)
            events.append(CollectEvent.PLANNER_BLOCKED)
        else:
            wanted = 0.0 if self._offset_dropped else offset
            command, free = self._perturbed(
                decision, wanted, speed, remaining, driven, inputs.scan, events
            )
            applied = command.curvature - decision.curvature
        # The plan continues from its own speed: an offset added to it is not carried on.
        self._desired_speed = command.speed
        if decision.reason != "blocked" and self._speed_offset != 0.0:
            perturbed = self._speed_perturbed(command.speed, free, remaining, events)
            sped = perturbed - command.speed
            command = Command(perturbed, command.curvature)
        status = CollectStatus(
            "route",
            Command(target, decision.curvature + offset),
            offset=applied,
            speed_offset=sped,
            free_path=free,
            events=tuple(events),
        )
        return RouteProposal(command, decision, progress, lost, status)

    def _at_lane_edge(self, cross_track: float, offset: float) -> bool:
        """Whether the offset pushes the car further out when it is at the lane's edge (the
        planner's compensation settles the car about offset * carrot^2 / 2 off the route)."""
        lane = self.lane
        return lane is not None and offset * cross_track > 0.0 and abs(cross_track) >= lane

    def _perturbed(
        self,
        decision: BaselineDecision,
        offset: float,
        speed: float,
        remaining: float,
        driven: float | None,
        scan: Scan | None,
        events: list[CollectEvent],
    ) -> tuple[Command, float]:
        """The perturbed command whose stop is clear, or the planner's within its own stop.

        A stop is clear when every arc from the one driven to the one commanded holds it
        (``ArcClearance.band_free_path``); the speed is the time-optimal one within that.
        """
        limits = self.curvature_range
        if offset != 0.0:
            lo, hi = limits
            for k, scale in enumerate(PERTURBATION_SCALES):
                c = min(max(decision.curvature + scale * offset, lo), hi)
                free = self.arcs.band_free_path(c, driven, scan, limits=limits)
                v = self._speed_within(speed, free, remaining)
                if self.arcs.stops_within(v, free):
                    if k > 0:
                        self._counts["perturbations_shrunk"] += 1
                        events.append(CollectEvent.PERTURBATION_SHRUNK)
                    return Command(v, c), free
            self._counts["planner_arcs"] += 1
            events.append(CollectEvent.PLANNER_ARC)
        # The planner's command, slowed further if the stop from the arc driven is shorter.
        c = decision.curvature
        free = self.arcs.band_free_path(c, driven, scan, limits=limits)
        v = min(decision.command.speed, self._speed_within(speed, free, remaining))
        return Command(v, c), min(free, decision.free_path)

    def _speed_perturbed(
        self, speed: float, free: float, remaining: float, events: list[CollectEvent]
    ) -> float:
        """The planned ``speed`` plus the hold's offset: at least 0, and never faster than
        the car's limit, the stop within ``free`` (m, the free path the command's stop was
        checked on) with the reaction time, or the stop within an open route's end."""
        if speed <= 0.0:
            return speed  # a stop stays a stop
        wanted = speed + self._speed_offset
        if wanted <= speed:
            return max(wanted, 0.0)
        b = self.baseline
        top = min(
            self.max_speed,
            self.arcs.speed_limit(free),
            stoppable_speed(remaining, max_decel=b.max_decel, dt=b.dt),
        )
        if wanted <= top:
            return wanted
        self._counts["speed_caps"] += 1
        events.append(CollectEvent.SPEED_CAPPED)
        return max(speed, top)

    def _braking(
        self,
        decision: BaselineDecision,
        last: SupervisorOutput,
        driven: float | None,
        scan: Scan | None,
    ) -> tuple[Command, float]:
        """No arc holds the stop: brake at the planner's rate along the freest arc, the
        nearest to the one driven among equals (beside a wall every arc's free path is 0,
        and the planner's first arc would be a swerve to the hardest right)."""
        b = self.baseline
        near = last.command.curvature if driven is None else driven
        if scan is None:
            return Command(decision.command.speed, near), 0.0
        c = freest_arc(b.curvatures, b.free_paths(scan), near)
        return Command(decision.command.speed, c), decision.free_path

    def _speed_within(self, speed: float, free: float, remaining: float) -> float:
        """The baseline's time-optimal speed towards its target within ``free`` (m), and no
        faster than a stop there allows with the reaction time; never dropping faster than
        max decel (the command the car can follow)."""
        b = self.baseline
        v = time_optimal_speed(
            speed,
            b.target_speed,
            min(free - b.stop_margin, remaining),
            max_accel=b.max_accel,
            max_decel=b.max_decel,
            dt=b.dt,
        )
        return max(min(v, self.arcs.speed_limit(free)), speed - b.max_decel * b.dt, 0.0)
