"""The plan made as a pose or a scan arrives is the step's own: the same commands as without it.

The runtime feeds ``Controller.pose`` and ``Controller.scan`` as the samples arrive, so the
step that the IMU packet wakes needs only the policy and the supervisor. Whatever the order
of arrivals, and whether the step's inputs were fed at all, every step must command exactly
what a controller never fed would.
"""

from __future__ import annotations

import math
import random
from dataclasses import replace
from typing import Any

import numpy as np

from automata.config import Config, load, shipped, with_target_speed
from automata.control.controller import Controller
from automata.control.step import StepInputs, StepResult
from automata.messages import ImuSample, JoystickState, Odometry, Pose, Scan

PERIOD_NS = 25_000_000
IMU_PERIOD_NS = 5_000_000
ANGLES = (2 * np.pi * (np.arange(1081) - 540) / 1440).astype(np.float32)


def config() -> Config:
    return with_target_speed(load(shipped("bench")), 2.0)


def cluttered(rng: np.random.Generator) -> np.ndarray:
    """Open ahead with posts about: the free paths differ from arc to arc and scan to scan."""
    ranges = np.full(ANGLES.size, 30.0, np.float32)
    for _ in range(6):
        i = int(rng.integers(0, ANGLES.size - 20))
        ranges[i : i + 20] = rng.uniform(0.8, 4.0)
    return ranges


class Counted:
    """The controller's baseline, counting its decisions (where the plan was made)."""

    def __init__(self, controller: Controller) -> None:
        self.calls = 0
        self._baseline = controller.baseline
        controller.baseline = self  # type: ignore[assignment]

    def decide(self, *args: Any, **kwargs: Any) -> Any:
        self.calls += 1
        return self._baseline.decide(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._baseline, name)


def drive_both(steps: int, seed: int) -> tuple[list[StepResult], list[StepResult], Counted]:
    """A fed and an unfed controller on the same inputs; poses and scans arrive at random
    (sometimes two in a period, sometimes none), and the fed one hears of each arrival."""
    fed, plain = Controller.from_config(config()), Controller.from_config(config())
    counted = Counted(fed)
    rng = np.random.default_rng(seed)
    order = random.Random(seed)
    now = 1_000_000_000
    x, y, theta = -0.3, 0.05, 0.33
    pose = scan = None
    fed_results, plain_results = [], []
    for _ in range(steps):
        for k in range(5):
            t = now - PERIOD_NS + (k + 1) * IMU_PERIOD_NS
            sample = ImuSample(t, t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
            fed.imu(sample)
            plain.imu(sample)
        arrivals = order.choices(["pose", "scan", "both", "none", "twice"], k=1)[0]
        for what in {"both": ["scan", "pose"], "twice": ["pose", "pose"]}.get(arrivals, [arrivals]):
            if what == "pose":
                pose = Pose(now - 1_000_000, now / 1e9, x, y, theta)
                fed.pose(pose)
            elif what == "scan":
                scan = Scan(now - 2_000_000, now // 1_000_000, cluttered(rng), ANGLES)
                fed.scan(scan)
        inputs = StepInputs(
            imu=sample,
            pose=pose,
            scan=scan,
            odometry=Odometry(now, 0.0, 0.0, 16.0, 0),
            joystick=JoystickState(now, (), (False,) * 11, deadman=True),
        )
        a, b = fed.step(inputs, now), plain.step(inputs, now)
        fed_results.append(a)
        plain_results.append(b)
        v, c = a.final.command.speed, a.final.command.curvature
        x += v * math.cos(theta) * PERIOD_NS / 1e9
        y += v * math.sin(theta) * PERIOD_NS / 1e9
        theta += v * c * PERIOD_NS / 1e9
        now += PERIOD_NS
    return fed_results, plain_results, counted


def test_every_step_commands_what_a_controller_never_fed_would() -> None:
    for seed in range(3):
        fed, plain, _ = drive_both(400, seed)
        assert any(r.final.command.speed > 0.5 for r in fed)  # it drove, among the posts
        for i, (a, b) in enumerate(zip(fed, plain, strict=True)):
            assert a.final == b.final, f"seed {seed}, step {i}"
            assert a.decision == b.decision, f"seed {seed}, step {i}"
            assert a.progress == b.progress, f"seed {seed}, step {i}"


def test_a_step_after_an_arrival_uses_the_plan_made_then() -> None:
    controller = Controller.from_config(config())
    counted = Counted(controller)
    now = 1_000_000_000
    for k in range(100):
        t = now - 100 * IMU_PERIOD_NS + k * IMU_PERIOD_NS
        controller.imu(ImuSample(t, t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)))
    scan = Scan(now, now // 1_000_000, np.full(ANGLES.size, 30.0, np.float32), ANGLES)
    pose = Pose(now, now / 1e9, -0.3, 0.05, 0.33)
    controller.scan(scan)
    controller.pose(pose)
    planned = counted.calls
    assert planned >= 1
    inputs = StepInputs(imu=None, pose=pose, scan=scan)
    controller.step(inputs, now)
    assert counted.calls == planned  # nothing left to decide when the IMU packet came
    # The next step, with no new pose: the previous step moved the state, so it plans again.
    controller.step(replace(inputs), now + PERIOD_NS)
    assert counted.calls == planned + 1


def test_free_paths_are_computed_once_per_scan_and_cannot_be_changed() -> None:
    controller = Controller.from_config(config())
    rng = np.random.default_rng(0)
    ranges = cluttered(rng)
    scan = Scan(1, 1, ranges, ANGLES)
    first = controller.baseline.free_paths(scan)
    assert controller.baseline.free_paths(scan) is first
    assert not first.flags.writeable
    again = controller.baseline.free_paths(Scan(2, 2, ranges.copy(), ANGLES))
    assert again is not first
    np.testing.assert_array_equal(again, first)
