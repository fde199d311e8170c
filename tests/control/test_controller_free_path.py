"""The control step with the shipped models: the model never drives faster than the free path
lets the car stop, and a blinded LiDAR stops the car.

The scene: a straight open route, the car at rest at its start, a wall across it (or only the
route's end) ahead, and an open field at the sensor's 30 m elsewhere. The IMU shakes as on
rough ground, where the shipped learned model asks for far more than the baseline's creep.
The loop is closed on an ideal kinematic car driven by the final command.
"""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from automata.bench.sim.lidar_sim import BEAM_ANGLES, MAX_RANGE, LidarSim
from automata.config import CarConfig, Config, load, shipped
from automata.control.controller import Controller
from automata.control.ikd import IkdPolicy, PolicyOutput
from automata.control.imu_window import ImuWindow
from automata.control.step import StepInputs, StepResult
from automata.control.supervisor import Limit, State
from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan
from automata.planning.route import Route

sys.path.insert(0, str(Path(__file__).parent))
from onnx_models import constant_weights, write_model

MODELS = Path(__file__).resolve().parents[2] / "models"
PERIOD_NS = 25_000_000  # 40 Hz
IMU_PERIOD_NS = 5_000_000  # 200 Hz
EPS = 1e-9
WALL_X = 3.0  # m from the route's start
# Rough ground: accelerometer and gyro noise of this size (m/s^2, rad/s) makes the shipped
# learned model ask up to about 1.4-1.6 m/s for a desired 0.1 m/s.
ROUGH = (1.0, 0.2)


def config(mode: str, model: Path | None = None) -> Config:
    cfg = load(shipped("bench"))
    return replace(cfg, controller=replace(cfg.controller, mode=mode, model=model))


def straight(length: float) -> Route:
    return Route.from_points([[0.0, 0.0], [length / 2, 0.0], [length, 0.0]], closed=False)


def wall_across(x: float) -> LidarSim:
    return LidarSim(np.array([[x, -10.0, x, 10.0]]), np.random.default_rng(0), noise_sd=0.0)


def drive(
    controller: Controller,
    steps: int,
    *,
    lidar: LidarSim | None,
    rough: tuple[float, float] = ROUGH,
    blind: tuple[int, int] | None = None,
    seed: int = 0,
) -> list[StepResult]:
    """Close the loop; ``blind`` = (first, last) step whose scan fails everywhere."""
    rng = np.random.default_rng(seed)
    acc_sd, gyro_sd = rough
    now = 10**9
    x = y = theta = speed = 0.0

    def shake(t: int) -> ImuSample:
        a = rng.normal(0.0, acc_sd, 3)
        g = rng.normal(0.0, gyro_sd, 3)
        return ImuSample(t, t, (a[0], a[1], a[2] - 9.81), (g[0], g[1], g[2]))

    # The window is full and fresh from the first step: the model drives from the start.
    for k in range(100):
        sample = shake(now - (99 - k) * IMU_PERIOD_NS)
        controller.window.push(sample)
    results: list[StepResult] = []
    for i in range(steps):
        ranges = (
            np.full(BEAM_ANGLES.size, MAX_RANGE)
            if lidar is None
            else np.minimum(lidar.true_ranges(x, y, theta), MAX_RANGE)
        )
        if blind is not None and blind[0] <= i <= blind[1]:
            ranges = np.full(BEAM_ANGLES.size, np.nan)  # error codes everywhere: mud
        inputs = StepInputs(
            imu=sample,
            pose=Pose(now, now / 1e9, x, y, theta),
            odometry=Odometry(now, speed, 0.0, 16.0, 0),
            scan=Scan(now, now // 1_000_000, ranges.astype(np.float32), BEAM_ANGLES),
            joystick=JoystickState(now, (), (False,) * 11, deadman=True),
        )
        result = controller.step(inputs, now)
        results.append(result)
        speed, c = result.final.command.speed, result.final.command.curvature
        dt = PERIOD_NS / 1e9
        x += speed * math.cos(theta) * dt
        y += speed * math.sin(theta) * dt
        theta += speed * c * dt
        for _ in range(5):
            now += IMU_PERIOD_NS
            sample = shake(now)
            controller.window.push(sample)
    return results


def free_path_cap(cfg: Config, result: StepResult) -> float:
    """sqrt(2 max_decel (free path - stop margin)), and no further than the route's end."""
    d = result.decision
    assert d is not None
    assert result.progress is not None
    remaining = max(WALL_X * 10 - result.progress.distance, 0.0)  # the route is 10 walls long
    room = min(d.free_path - cfg.controller.stop_margin, remaining)
    return math.sqrt(2.0 * cfg.car.max_decel * max(room, 0.0))


@pytest.mark.parametrize("kind", ["learned", "ablation"])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_shipped_models_never_drive_faster_than_the_free_path_allows(
    kind: str, seed: int
) -> None:
    cfg = config(kind, MODELS / f"backyard_{kind}.onnx")
    controller = Controller.from_config(cfg, straight(WALL_X * 10))
    results = drive(controller, 240, lidar=wall_across(WALL_X), seed=seed)  # 6 s
    for i, r in enumerate(results):
        cap = free_path_cap(cfg, r)
        assert r.final.command.speed <= cap + EPS, (i, r.final.command.speed, cap, r.policy)
    # The cap the supervisor applied is the baseline's (a little under the bound above: it
    # also allows for one step driven before braking). Approaching the wall at the cap, the
    # cap falls at max_decel itself, so a command a hair above it follows at max_decel: the
    # final speed is the cap, or the previous one braked at max_decel towards it.
    step_decel = cfg.car.max_decel * PERIOD_NS / 1e9
    for prev, r in zip([None, *results], results, strict=False):
        assert r.decision is not None
        v, cap = r.final.command.speed, r.decision.speed_cap
        if v > cap + EPS:
            assert prev is not None
            assert Limit.DECEL in r.final.limits, (v, cap)
            assert v == pytest.approx(prev.final.command.speed - step_decel, abs=1e-6)
    creeping = [
        r
        for r in results
        if r.decision is not None
        and r.decision.reason == "obstacle"
        and 0.0 < r.decision.command.speed <= 0.2
    ]
    assert creeping, "the baseline never crept towards the wall"
    # The hazard is real: the model asks for more than the free path allows while creeping.
    assert any(
        r.policy is not None
        and r.policy.source == "model"
        and r.policy.command.speed > free_path_cap(cfg, r) + 0.1
        for r in creeping
    )
    assert any(Limit.FREE_PATH in r.final.limits for r in creeping)
    # And the car stopped short of the wall, its bumper outside the margin.
    progress = results[-1].progress
    assert progress is not None
    bumper = progress.distance + cfg.car.length - cfg.car.rear_overhang
    assert bumper <= WALL_X - cfg.controller.obstacle_margin
    assert results[-1].final.command.speed < 0.01  # crept to a standstill


def test_the_model_does_not_run_past_the_end_of_the_route() -> None:
    cfg = config("learned", MODELS / "backyard_learned.onnx")
    end = 2.0
    controller = Controller.from_config(cfg, straight(end))
    results = drive(controller, 200, lidar=None)  # an open field, the route ends at 2 m
    assert any(r.decision is not None and r.decision.reason == "goal" for r in results)
    for r in results:
        assert r.decision is not None
        assert r.progress is not None
        room = min(r.decision.free_path - cfg.controller.stop_margin, end - r.progress.distance)
        cap = math.sqrt(2.0 * cfg.car.max_decel * max(room, 0.0))
        assert r.final.command.speed <= cap + EPS
    assert results[-1].progress is not None
    assert results[-1].progress.distance <= end + EPS


def test_a_model_asking_for_top_speed_creeps_like_the_baseline(tmp_path: Path) -> None:
    # The worst model: whatever is desired, it asks 3 m/s (within the car's limits).
    model = write_model(tmp_path / "fast.onnx", constant_weights("learned", 3.0, 0.0))
    cfg = config("learned", model)
    controller = Controller.from_config(cfg, straight(WALL_X * 10))
    results = drive(controller, 240, lidar=wall_across(WALL_X), rough=(0.0, 0.0))
    # A policy that steers off the planned arc can shorten the next arc's free path faster
    # than the car can brake: then the command is braking at exactly max decel towards it.
    brake_step = cfg.car.max_decel * PERIOD_NS / 1e9
    last = 0.0
    for r in results:
        v = r.final.command.speed
        assert v <= free_path_cap(cfg, r) + EPS or v == pytest.approx(last - brake_step, abs=EPS)
        last = v
    progress = results[-1].progress
    assert progress is not None
    assert progress.distance + cfg.car.length - cfg.car.rear_overhang <= WALL_X


def test_a_blinded_lidar_stops_the_car_and_a_clean_one_lets_it_go_on() -> None:
    cfg = config("baseline")
    controller = Controller.from_config(cfg, straight(WALL_X * 10))
    results = drive(controller, 140, lidar=None, blind=(40, 80))
    assert results[39].final.state is State.ARMED
    assert results[39].final.command.speed > 1.0
    blinded = results[40:81]
    assert all("lidar_blind" in [x.value for x in r.final.reasons] for r in blinded)
    speeds = [r.final.command.speed for r in blinded]
    assert all(b <= a for a, b in itertools.pairwise(speeds))
    assert blinded[-1].final.command.speed == 0.0  # 40 steps of 25 ms: stopped from 2 m/s
    assert results[-1].final.state is State.ARMED  # not latched
    assert results[-1].final.command.speed > 1.0


class ScriptedPolicy(IkdPolicy):
    """A policy whose every output is drawn by Hypothesis: any speed, any curvature."""

    def __init__(self, outputs: list[tuple[float, float]]) -> None:
        super().__init__("baseline", None, car=CarConfig())
        self.outputs = outputs
        self.k = 0

    def command(self, desired: Command, imu: ImuWindow | None, now_ns: int) -> PolicyOutput:
        v, c = self.outputs[self.k % len(self.outputs)]
        self.k += 1
        return PolicyOutput(Command(v, c), "model", None)


@settings(max_examples=10, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(st.floats(0.0, 4.5), st.sampled_from([math.nan, math.inf, 1.36])),
            st.floats(-1.35, 1.35),
        ),
        min_size=1,
        max_size=50,
    )
)
def test_whatever_the_policy_asks_the_final_speed_stays_under_the_free_path_cap(
    outputs: list[tuple[float, float]],
) -> None:
    cfg = config("baseline")
    controller = Controller.from_config(cfg, straight(WALL_X * 10))
    controller.policy = ScriptedPolicy(outputs)
    results = drive(controller, 120, lidar=wall_across(WALL_X), rough=(0.0, 0.0))
    # A policy that steers off the planned arc can shorten the next arc's free path faster
    # than the car can brake: then the command is braking at exactly max decel towards it.
    brake_step = cfg.car.max_decel * PERIOD_NS / 1e9
    last = 0.0
    for r in results:
        v = r.final.command.speed
        assert v <= free_path_cap(cfg, r) + EPS or v == pytest.approx(last - brake_step, abs=EPS)
        last = v
    progress = results[-1].progress
    assert progress is not None
    assert progress.distance + cfg.car.length - cfg.car.rear_overhang <= WALL_X
