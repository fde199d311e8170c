from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from automata.bench.sim.lidar_sim import BEAM_ANGLES
from automata.config import CollectConfig, JoystickConfig, load, shipped
from automata.control.random_collector import RandomDriver
from automata.control.step import StepInputs
from automata.control.teleop import CollectStep, joystick_command
from automata.messages import ImuSample, JoystickState, Odometry, Scan


def test_joystick_maps_forward_throttle_and_steering() -> None:
    cfg = JoystickConfig(teleop_max_speed=3.0)
    js = JoystickState(0, (), (), throttle=0.5, steering=-1.0, deadman=True)
    cmd = joystick_command(js, cfg, 1.35)
    assert cmd.speed == pytest.approx(1.5)
    assert cmd.curvature == pytest.approx(-1.35)
    back = JoystickState(0, (), (), throttle=-1.0)
    assert joystick_command(back, cfg, 1.35).speed == 0.0  # no reverse in the training data
    assert joystick_command(None, cfg, 1.35).speed == 0.0


def test_random_driver_holds_values_in_range_and_is_seeded() -> None:
    cfg = CollectConfig(drive="random", hold_min=0.5, hold_max=1.0)
    a, b = RandomDriver(cfg, 7), RandomDriver(cfg, 7)
    seq_a = [a.command(t * 100_000_000) for t in range(600)]  # 60 s at 10 Hz
    seq_b = [b.command(t * 100_000_000) for t in range(600)]
    assert seq_a == seq_b
    changes = sum(1 for p, q in itertools.pairwise(seq_a) if p != q)
    assert 50 <= changes <= 130  # one change every 0.5 to 1 s
    assert all(0.0 <= c.speed <= 3.0 and abs(c.curvature) <= 1.35 for c in seq_a)
    assert max(c.speed for c in seq_a) > 2.5
    assert min(c.curvature for c in seq_a) < -1.0


def test_collect_step_drives_only_with_the_deadman() -> None:
    cfg = load(shipped("bench"))
    cfg = replace(
        cfg,
        supervisor=replace(cfg.supervisor, require_deadman=True),
        collect=replace(cfg.collect, drive="random", geofence_m=None),
    )
    step = CollectStep(cfg, seed=1)
    speeds = {True: [], False: []}
    field = np.full(BEAM_ANGLES.size, 25.0, dtype=np.float32)  # an open field, far objects
    for held in (False, True):
        for k in range(80):
            now = (k + 1) * 25_000_000 + (0 if not held else 10**10)
            inputs = StepInputs(
                imu=ImuSample(now, now, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)),
                odometry=Odometry(now, 0.0, 0.0, 16.0, 0),
                joystick=JoystickState(now, (), (False,) * 11, deadman=held),
                scan=Scan(now, now // 1_000_000, field, BEAM_ANGLES),
            )
            speeds[held].append(step.step(inputs, now).final.command.speed)
    assert max(speeds[False]) == 0.0
    assert max(speeds[True]) > 0.0
