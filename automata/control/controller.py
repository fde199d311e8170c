"""The control step: newest state in, the one command for the VESC out.

``Controller.step(inputs, now_ns)`` is what the runtime calls at 40 Hz and what the mocked
car's fast mode calls on its virtual clock: rho and the carrot on the route, the baseline
u_B, the IKD policy's u, then the supervisor, the only path to the motor, which holds every
command under the chosen arc's speed cap (``BaselineDecision.speed_cap``) and stops on a blind
LiDAR (``planning.lidar_blind``). Pure: the time is an argument and every input is a value;
the only state is what a step must remember (the progress along the route, the previous
command, the supervisor's latches) and the plan made ahead of it.

Only the policy and the supervisor need the IMU packet that wakes the step. Rho, the carrot
and u_B need the pose, the scan and what the last step left, so ``pose`` and ``scan`` plan
the next step as those arrive; the step takes that plan only if it still sees the very same
inputs (``_Plan.for_step``), and plans for itself otherwise: fed or not, it commands the same.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from automata.config import Config, route_file
from automata.control.ikd import IkdPolicy
from automata.control.imu_window import ImuWindow
from automata.control.step import StepInputs, StepResult
from automata.control.supervisor import (
    Supervisor,
    SupervisorInputs,
    monitored_inputs,
)
from automata.latency import ModelLatency, read_model_latency
from automata.messages import ImuSample, Pose, Scan
from automata.planning.baseline import Baseline, BaselineDecision
from automata.planning.lidar_blind import LidarBlindness
from automata.planning.route import Progress, Route, Tracker, load_route

# Farther than this from the path, the pose (or the car) is not where the route assumes:
# the carrot would pull across a wall. Half a corridor plus the car: stop and say why.
LOST_CROSS_TRACK_M = 1.5


@dataclass(frozen=True, slots=True)
class _Plan:
    """What a step derives without its IMU packet: rho, the carrot and u_B, from the pose,
    the scan, the progress it started from and the speed it continues from. Valid for a
    step that sees the same four (``for_step``), which it then uses as its own."""

    pose: Pose
    scan: Scan | None
    start: Progress | None  # the tracker's progress before
    speed: float
    progress: Progress
    lost: bool
    decision: BaselineDecision

    def for_step(self, pose: Pose, scan: Scan | None, start: Progress | None, speed: float) -> bool:
        return (
            pose is self.pose and scan is self.scan and start is self.start and speed == self.speed
        )


class Controller:
    """The autonomous step of `automata run` (a ``ControlStep``)."""

    def __init__(
        self,
        tracker: Tracker,
        baseline: Baseline,
        policy: IkdPolicy,
        window: ImuWindow,
        supervisor: Supervisor,
        blindness: LidarBlindness,
    ) -> None:
        self.tracker = tracker
        self.baseline = baseline
        self.policy = policy
        self.window = window
        self.supervisor = supervisor
        self.blindness = blindness
        # The baseline plans in desired-motion space: its speed profile continues from its
        # own last u_B, not from the model's corrected command (which already asks for more
        # than the desired speed on slippery ground and would ratchet the plan upwards).
        self._desired_speed = 0.0
        # The newest pose and scan seen as they arrived, and the plan made from them then:
        # the step that the next IMU packet wakes only checks it is still its own.
        self._pose: Pose | None = None
        self._scan: Scan | None = None
        self._ahead: _Plan | None = None

    @classmethod
    def from_config(cls, cfg: Config, route: Route | None = None) -> Controller:
        if route is None:
            route = load_route(route_file(cfg))
        baseline = Baseline(cfg.car, cfg.controller, mount_x=cfg.lidar.mount_x)
        return cls(
            tracker=Tracker(
                route,
                search_window=cfg.route.search_window,
                carrot_distance=cfg.controller.carrot_distance,
            ),
            baseline=baseline,
            policy=IkdPolicy.from_config(cfg.controller, cfg.car, cfg.imu),
            window=ImuWindow.from_config(cfg.imu, cfg.supervisor),
            supervisor=Supervisor(cfg.supervisor, cfg.car, monitored=monitored_inputs(cfg, "run")),
            blindness=LidarBlindness.for_baseline(
                baseline, cfg.car.max_speed, cfg.supervisor.lidar_blind_fraction
            ),
        )

    @property
    def route(self) -> Route:
        """The route the tracker follows (one route: the plan's and the replayer's)."""
        return self.tracker.route

    def imu(self, sample: ImuSample) -> None:
        """Into the policy's IMU window: the model reads the last half second of them."""
        self.window.push(sample)

    def scan(self, scan: Scan) -> None:
        """A new scan: its free paths, its blindness check and, with a pose, the next step's
        plan, now."""
        self._scan = scan
        self.baseline.free_paths(scan)
        self.blindness.blind(scan)
        self._plan_ahead()

    def pose(self, pose: Pose) -> None:
        """A new pose: the next step's plan, now."""
        self._pose = pose
        self._plan_ahead()

    def _plan_ahead(self) -> None:
        if self._pose is not None:
            self._ahead = self._plan(self._pose, self._scan)

    def _plan(self, pose: Pose, scan: Scan | None) -> _Plan:
        """rho, the carrot and u_B for the next step, the tracker not moved."""
        start = self.tracker.progress
        speed = self._continued_speed()
        ahead = self._ahead
        if ahead is not None and ahead.for_step(pose, scan, start, speed):
            return ahead
        progress = self.tracker.project(pose.x, pose.y)
        decision = self.baseline.decide(
            pose,
            self.route.carrot(progress, self.tracker.carrot_distance),
            speed=speed,
            scan=scan,
            remaining=self.route.remaining(progress),
        )
        lost = abs(progress.cross_track) > LOST_CROSS_TRACK_M
        return _Plan(pose, scan, start, speed, progress, lost, decision)

    def _continued_speed(self) -> float:
        """Driving: continue the plan; stopped or ramping down: start from what the car does."""
        last = self.supervisor.last_output
        return self._desired_speed if last.autonomous else last.command.speed

    def step(self, inputs: StepInputs, now_ns: int) -> StepResult:
        """One control period. The IMU window must already hold the samples up to ``now_ns``."""
        pose = inputs.pose
        decision = policy_out = progress = None
        lost = False
        if pose is not None:
            plan = self._plan(pose, inputs.scan)
            self.tracker.accept(plan.progress)
            progress, lost, decision = plan.progress, plan.lost, plan.decision
            self._desired_speed = decision.command.speed
            policy_out = self.policy.command(decision.command, self.window, now_ns)
        final = self.supervisor.step(
            SupervisorInputs.from_step(
                inputs,
                localization_lost=lost,
                lidar_blind=self.blindness.blind(inputs.scan),
            ),
            None if policy_out is None else policy_out.command,
            now_ns,
            fallback=None if decision is None else decision.command,
            speed_cap=None if decision is None else decision.speed_cap,
        )
        return StepResult(final, decision, policy_out, progress)

    def restart(self) -> None:
        self.restart_lap()

    def status(self, last: StepResult | None) -> str:
        """The policy's counts: model steps and fallbacks (by any cause), and the blend's."""
        pc = self.policy.counters()
        return (
            f"{self.policy.mode} model {pc.model} fallback "
            f"{pc.not_ready + pc.non_finite + pc.out_of_range}{pc.blend_line()}"
        )

    def status_data(self, last: StepResult | None) -> dict[str, Any]:
        """The policy's mode and its counters (``PolicyCounters``) as data."""
        pc = self.policy.counters()
        return {
            "policy": self.policy.mode,
            "fallback": pc.not_ready + pc.non_finite + pc.out_of_range,
            **dataclasses.asdict(pc),
        }

    def model_latency(self) -> ModelLatency | None:
        model = self.policy.model
        return None if model is None else read_model_latency(model.path, model.metadata)

    def restart_lap(self, progress: Progress | None = None) -> None:
        """Forget (or set) the progress: the car was carried somewhere else on the route."""
        self.tracker.reset(progress)
        self._desired_speed = 0.0
