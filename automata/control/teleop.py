"""The collect step (`automata collect`): the paper's data collection, under the supervisor.

Who drives is ``collect.drive``:

- ``joystick``: the operator, with the gamepad (the paper);
- ``random``: the random driver's uniform (v, c), behind a collision check against the LiDAR
  and a geofence (``automata.control.random_collector``);
- ``route``: the baseline following the route, with a random target speed and curvature
  perturbation that its free path allows (``automata.control.route_collector``).

All go through the same supervisor as autonomy, so the deadman, the limits and the staleness
rules hold while collecting too; the automatic drives have the supervisor watch the inputs
their checks read (``monitored_inputs(cfg, "collect")``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from automata.ackermann import Ackermann
from automata.config import Config, JoystickConfig, route_file
from automata.control.collect_status import CollectCounters, CollectResult, CollectStatus
from automata.control.random_collector import RandomCollector, RandomDriver
from automata.control.route_collector import RouteCollector
from automata.control.step import StepInputs, StepResult
from automata.control.supervisor import Supervisor, SupervisorInputs, monitored_inputs
from automata.latency import ModelLatency
from automata.messages import STOP, Command, ImuSample, JoystickState, Pose, Scan
from automata.planning.baseline import BaselineDecision
from automata.planning.lidar_blind import LidarBlindness
from automata.planning.route import Progress, Route, load_route

__all__ = ["CollectStep", "RandomDriver", "joystick_command"]


def joystick_command(
    js: JoystickState | None, cfg: JoystickConfig, max_curvature: float
) -> Command:
    """Throttle forward only (the training data are forward driving), steering to curvature."""
    if js is None:
        return STOP
    speed = max(0.0, js.throttle) * cfg.teleop_max_speed
    return Command(speed, max(-1.0, min(1.0, js.steering)) * max_curvature)


class CollectStep:
    """One collect period: the driver's proposal, then the supervisor (a ``ControlStep``)."""

    def __init__(self, cfg: Config, seed: int, route: Route | None = None) -> None:
        """``route``: ``route.file``'s route, already loaded (default: loaded here).

        Without ``route.file`` there is no route, whatever is passed: what the supervisor
        watches follows from the config alone (``monitored_inputs``).
        """
        self.cfg = cfg
        drive = cfg.collect.drive
        if cfg.route.file is None or drive == "joystick":
            route = None
        elif route is None:
            route = load_route(cfg.route.file)
        self.supervisor = Supervisor(
            cfg.supervisor, cfg.car, monitored=monitored_inputs(cfg, "collect")
        )
        # The drives plan as the baseline does; the headroom above is the IKD model's.
        limits = Ackermann(cfg.car).plan_curvature_range()
        self.random = (
            RandomCollector(cfg, seed, route, curvature_range=limits) if drive == "random" else None
        )
        self.route: RouteCollector | None = None
        if drive == "route":
            if route is None:  # no route.file (refused at load): route_file names the key
                route = load_route(route_file(cfg))
            self.route = RouteCollector(cfg, seed, route, curvature_range=limits)
        # The automatic drives plan on the scans: a scan mostly failed ahead is a stop, as in
        # `automata run` (the joystick's operator sees for themselves).
        collector = self.random or self.route
        self.blindness = (
            None
            if collector is None
            else LidarBlindness.for_baseline(
                collector.baseline, cfg.car.max_speed, cfg.supervisor.lidar_blind_fraction
            )
        )

    @property
    def counters(self) -> CollectCounters | None:
        """The collector's intervention counts (None: joystick drive)."""
        collector = self.random or self.route
        return None if collector is None else collector.counters

    def restart(self) -> None:
        """The car was carried somewhere else (the bench's restart after a failure)."""
        if self.route is not None:
            self.route.restart()

    def imu(self, sample: ImuSample) -> None:
        """Nothing: no collector reads the IMU beyond the newest sample (the supervisor's)."""

    def scan(self, scan: Scan) -> None:
        """The automatic drives' free paths and blindness check of the new scan, ahead of the
        step (nothing for the joystick)."""
        collector = self.random or self.route
        if collector is not None and self.blindness is not None:
            collector.baseline.free_paths(scan)
            self.blindness.blind(scan)

    def pose(self, pose: Pose) -> None:
        """Nothing: the drives' plans draw random numbers, which only the step may do."""

    def status(self, last: StepResult | None) -> str:
        """The drive, this step's events and the session's interventions ("" for joystick)."""
        counters = self.counters
        if counters is None:
            return ""
        status = last.collect if isinstance(last, CollectResult) else None
        events = () if status is None else status.events
        now = f" ({','.join(e.value for e in events)})" if events else ""
        return f"{self.cfg.collect.drive}{now}: {counters.line()}"

    def status_data(self, last: StepResult | None) -> dict[str, Any]:
        """The drive, this step's events and the session's counters as data ({}: joystick)."""
        counters = self.counters
        if counters is None:
            return {}
        status = last.collect if isinstance(last, CollectResult) else None
        events = () if status is None else status.events
        return {
            "drive": self.cfg.collect.drive,
            "events": [e.value for e in events],
            **dataclasses.asdict(counters),
        }

    def model_latency(self) -> ModelLatency | None:
        return None  # no learned model collects

    def step(self, inputs: StepInputs, now_ns: int) -> CollectResult:
        last = self.supervisor.last_output
        proposed: Command | None
        fallback: Command | None = None
        decision: BaselineDecision | None = None
        progress: Progress | None = None
        status: CollectStatus | None = None
        lost = False
        if self.random is not None:
            proposed, status = self.random.propose(inputs, now_ns, last)
        elif self.route is not None:
            out = self.route.propose(inputs, now_ns, last)
            proposed, decision, progress, lost, status = (
                out.command,
                out.decision,
                out.progress,
                out.lost,
                out.status,
            )
            fallback = None if decision is None else decision.command
        else:
            proposed = joystick_command(
                inputs.joystick, self.cfg.joystick, self.cfg.car.max_curvature
            )
        final = self.supervisor.step(
            SupervisorInputs.from_step(
                inputs,
                localization_lost=lost,
                lidar_blind=self.blindness is not None and self.blindness.blind(inputs.scan),
            ),
            proposed,
            now_ns,
            fallback=fallback,
            speed_cap=self._speed_cap(status),
        )
        return CollectResult(final, decision, None, progress, collect=status)

    def _speed_cap(self, status: CollectStatus | None) -> float | None:
        """The stoppable speed along the proposed arc (what its check found), for the
        supervisor's free-path cap; None for the joystick or an arc not evaluated."""
        collector = self.random or self.route
        if collector is None or status is None or status.free_path is None:
            return None
        return collector.arcs.speed_limit(status.free_path)
