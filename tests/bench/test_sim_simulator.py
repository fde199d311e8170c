"""The simulator as a whole: determinism, the clock, the sensor messages, laps, bad calls."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sim_pursuit import drive

from automata.bench.sim.car_model import CarState
from automata.bench.sim.simulator import SimConfig, Simulator, SimulatorError
from automata.bench.sim.terrain import backyard, indoor
from automata.bench.sim.track import Track
from automata.config import CarConfig
from automata.messages import STOP, Command, ImuSample, Odometry, Pose, Scan


def record(track: Track, seed: int, terrain_seed: int = 0) -> dict[str, list[object]]:
    sim = Simulator(track, backyard(terrain_seed), seed=seed)
    out: dict[str, list[object]] = {"state": [], "imu": [], "pose": [], "scan": [], "odom": []}
    rng = np.random.default_rng(99)  # the same commands for every run
    for k in range(120):
        command = Command(float(rng.uniform(0.5, 2.5)), float(rng.uniform(-1.0, 1.0)))
        sim.step(command, 0.025)
        out["state"].append(sim.state)
        out["imu"].extend(sim.imu_samples())
        out["pose"].append(sim.pose())
        out["odom"].append(sim.odometry())
        if k % 10 == 0:
            out["scan"].append(sim.scan().ranges_m.tobytes())
    return out


def test_same_seed_same_everything(backyard_track: Track) -> None:
    assert record(backyard_track, seed=7) == record(backyard_track, seed=7)


@pytest.mark.parametrize("what", ["state", "imu", "pose", "scan"])
def test_other_seed_differs(backyard_track: Track, what: str) -> None:
    assert record(backyard_track, seed=7)[what] != record(backyard_track, seed=8)[what]


def test_other_terrain_seed_changes_the_ride(backyard_track: Track) -> None:
    a = record(backyard_track, seed=7, terrain_seed=0)["state"]
    b = record(backyard_track, seed=7, terrain_seed=1)["state"]
    assert a != b


def test_a_closed_loop_lap_is_reproducible(indoor_track: Track) -> None:
    def lap(seed: int) -> list[CarState]:
        sim = Simulator(indoor_track, indoor(3), seed=seed, config=SimConfig(imu=False))
        trace: list[CarState] = []
        drive(sim, speed=1.8, laps=0.5, trace=trace)
        return trace

    first = lap(1)
    assert len(first) > 100
    assert lap(1) == first
    assert lap(2) != first


def test_virtual_clock_and_message_times(indoor_track: Track) -> None:
    sim = Simulator(indoor_track, indoor(0), seed=0, config=SimConfig(start_ns=5_000_000_000))
    assert sim.now_ns == 5_000_000_000
    assert sim.time == 0.0
    sim.step(STOP, 0.05)
    assert sim.now_ns == 5_050_000_000
    assert sim.time == pytest.approx(0.05)
    imu = sim.imu_samples()
    assert all(isinstance(s, ImuSample) for s in imu)
    assert [s.t_host_ns for s in imu] == [5_000_000_000 + 5_000_000 * k for k in range(1, 11)]
    pose, odom, scan = sim.pose(), sim.odometry(), sim.scan()
    assert isinstance(pose, Pose)
    assert isinstance(odom, Odometry)
    assert isinstance(scan, Scan)
    assert pose.t_host_ns == odom.t_host_ns == scan.t_host_ns == sim.now_ns
    assert pose.stamp == pytest.approx(SimConfig().unix_epoch + 0.05)
    assert pose.map_name == indoor_track.name
    assert sim.pose().seq == pose.seq + 1


def test_localization_is_the_true_pose_plus_small_noise(indoor_track: Track) -> None:
    sim = Simulator(indoor_track, indoor(0), seed=0)
    errors = []
    for _ in range(400):
        sim.step(Command(1.5, 0.2), 0.025)
        p, s = sim.pose(), sim.state
        errors.append(
            (p.x - s.x, p.y - s.y, (p.theta - s.theta + math.pi) % (2 * math.pi) - math.pi)
        )
    e = np.array(errors)
    assert np.all(np.abs(e[:, :2]) < 0.1)
    assert np.all(np.abs(e[:, 2]) < 0.05)
    assert 0.005 < e[:, 0].std() < 0.04
    assert np.abs(e.mean(axis=0)).max() < 0.02


def test_odometry_reports_the_wheel_speed_through_the_car_constants() -> None:
    cfg = CarConfig()
    sim = Simulator(None, backyard(0), seed=0, car_config=cfg, start=(3.0, 2.0, 0.0))
    assert sim.odometry().erpm == 0.0
    assert sim.odometry().speed == 0.0
    for _ in range(80):
        sim.step(Command(2.0, 0.0), 0.025)
    odom = sim.odometry()
    w = sim.state.wheel_speed
    assert odom.speed == w
    assert (odom.erpm - cfg.speed_to_erpm_offset) / cfg.speed_to_erpm_gain == pytest.approx(w)
    # Wheel odometry cannot see the longitudinal slip: the ground speed is lower.
    assert sim.state.speed < w
    assert odom.tachometer > 0
    assert odom.fault == 0


def test_laps_are_counted_and_the_terrain_jitters_each_lap(indoor_track: Track) -> None:
    sim = Simulator(indoor_track, indoor(0), seed=0, config=SimConfig(imu=False))
    assert sim.lap == 0
    assert sim.terrain.lap == 0
    drive(sim, speed=1.8, laps=1.05)
    assert sim.lap == 1
    assert sim.terrain.lap == 1
    assert sim.distance == pytest.approx(1.05 * indoor_track.length, abs=0.1)


def test_no_jitter_when_switched_off(indoor_track: Track) -> None:
    config = SimConfig(imu=False, jitter_per_lap=False)
    sim = Simulator(indoor_track, indoor(0), seed=0, config=config)
    drive(sim, speed=1.8, laps=1.05)
    assert sim.lap == 1
    assert sim.terrain.lap == 0


def test_free_driving_without_a_track() -> None:
    sim = Simulator(None, backyard(0), seed=0)
    for _ in range(40 * 20):
        assert sim.step(Command(2.5, 0.3), 0.025) == []
    assert sim.location is None
    assert sim.lap == 0
    assert np.all(np.isnan(sim.scan().ranges_m))  # no walls: no returns
    assert math.hypot(sim.state.x, sim.state.y) > 1.0


@pytest.mark.parametrize("dt", [0.0, 0.0049, 0.0123, 0.2, -0.025])
def test_step_length_must_be_whole_physics_steps(dt: float) -> None:
    sim = Simulator(None, backyard(0), seed=0)
    with pytest.raises(SimulatorError, match="dt="):
        sim.step(STOP, dt)


@pytest.mark.parametrize("command", [Command(math.nan, 0.0), Command(1.0, math.inf)])
def test_non_finite_commands_are_refused(command: Command) -> None:
    sim = Simulator(None, backyard(0), seed=0)
    with pytest.raises(SimulatorError, match="non-finite"):
        sim.step(command, 0.025)
    assert sim.time == 0.0
