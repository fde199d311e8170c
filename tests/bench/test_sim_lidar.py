"""The simulated Hokuyo: ranges to known walls on the right beams, angle convention, speed-up
tricks that must not change the answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from automata.bench.sim.lidar_sim import BEAM_ANGLES, N_BEAMS, LidarSim
from automata.bench.sim.simulator import Simulator
from automata.bench.sim.terrain import indoor
from automata.bench.sim.track import Track
from automata.messages import STOP


def beam_for(angle_deg: float) -> int:
    return 540 + round(angle_deg * 4)


def lidar(walls: list[list[float]], noise_sd: float = 0.0) -> LidarSim:
    return LidarSim(np.array(walls, dtype=float), np.random.default_rng(0), noise_sd=noise_sd)


def test_beam_angles_follow_the_sensor() -> None:
    assert len(BEAM_ANGLES) == N_BEAMS == 1081
    assert BEAM_ANGLES.dtype == np.float32
    assert BEAM_ANGLES[540] == 0.0
    assert BEAM_ANGLES[0] == pytest.approx(-3 * math.pi / 4)
    assert BEAM_ANGLES[-1] == pytest.approx(3 * math.pi / 4)
    assert BEAM_ANGLES[beam_for(90)] == pytest.approx(math.pi / 2)


def test_wall_ahead_at_known_distance() -> None:
    # Base at the origin facing +x; the sensor is 0.2 m ahead; a wall across x = 3.
    r = lidar([[3.0, -5.0, 3.0, 5.0]]).true_ranges(0.0, 0.0, 0.0)
    assert r[540] == pytest.approx(2.8)
    assert r[beam_for(30)] == pytest.approx(2.8 / math.cos(math.radians(30)))
    assert r[beam_for(-30)] == pytest.approx(2.8 / math.cos(math.radians(30)))


def test_angles_are_counter_clockwise_positive() -> None:
    # A wall to the left (y = +1.5) shows on the +90 degree beam, not the -90 one.
    r = lidar([[-5.0, 1.5, 5.0, 1.5]]).true_ranges(0.0, 0.0, 0.0)
    assert r[beam_for(90)] == pytest.approx(1.5)
    assert np.isinf(r[beam_for(-90)])
    assert np.all(np.isinf(r[:540]))  # the right half sees nothing


def test_pose_rotates_the_scan() -> None:
    # Facing +y (theta = pi/2), the sensor is at (0, 0.2); a wall across y = 3 is ahead.
    r = lidar([[-5.0, 3.0, 5.0, 3.0]]).true_ranges(0.0, 0.0, math.pi / 2)
    assert r[540] == pytest.approx(2.8)
    # A wall at x = -2 is then to the left.
    r = lidar([[-2.0, -5.0, -2.0, 5.0]]).true_ranges(0.0, 0.0, math.pi / 2)
    assert r[beam_for(90)] == pytest.approx(2.0)


def test_nearest_wall_wins_and_ends_are_respected() -> None:
    walls = [[3.0, -5.0, 3.0, 5.0], [2.0, 0.5, 2.0, 5.0]]  # the near one covers only y > 0.5
    r = lidar(walls).true_ranges(0.0, 0.0, 0.0)
    assert r[540] == pytest.approx(2.8)
    left = beam_for(math.degrees(math.atan2(1.0, 1.8)))
    assert r[left] == pytest.approx(math.hypot(1.8, 1.0), rel=1e-3)


def test_no_return_is_nan_and_noise_is_millimetres() -> None:
    sensor = lidar([[3.0, -5.0, 3.0, 5.0]], noise_sd=0.01)
    ranges = np.stack([sensor.ranges(0.0, 0.0, 0.0) for _ in range(50)])
    assert ranges.dtype == np.float32
    assert np.all(np.isnan(ranges[:, beam_for(100)]))
    ahead = ranges[:, 540].astype(float)
    assert ahead.mean() == pytest.approx(2.8, abs=0.005)
    assert 0.005 < ahead.std() < 0.02
    assert np.allclose(ahead * 1000, np.round(ahead * 1000), atol=1e-3)


def test_one_sided_culling_changes_nothing_inside_the_track(backyard_track: Track) -> None:
    both = LidarSim(backyard_track.walls, np.random.default_rng(0))
    one = LidarSim(backyard_track.walls, np.random.default_rng(0), one_sided=True)
    rng = np.random.default_rng(1)
    for _ in range(60):
        x, y, heading = backyard_track.point_at(rng.uniform(0, backyard_track.length))
        off = rng.uniform(-0.25, 0.25)
        x, y = x - off * math.sin(heading), y + off * math.cos(heading)
        theta = heading + rng.uniform(-math.pi, math.pi)
        a, b = one.true_ranges(x, y, theta), both.true_ranges(x, y, theta)
        assert np.all(np.isfinite(a))  # a closed corridor: every beam hits a wall
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_vectorised_cast_matches_brute_force(indoor_track: Track) -> None:
    walls = indoor_track.walls
    sensor = LidarSim(walls, np.random.default_rng(0), one_sided=True)
    x, y, theta = 3.0, 0.1, 0.4
    sx, sy = x + 0.2 * math.cos(theta), y + 0.2 * math.sin(theta)
    phi = BEAM_ANGLES.astype(float) + theta
    dx, dy = np.cos(phi)[:, None], np.sin(phi)[:, None]
    ax, ay = walls[None, :, 0] - sx, walls[None, :, 1] - sy
    ex, ey = walls[None, :, 2] - walls[None, :, 0], walls[None, :, 3] - walls[None, :, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        den = dx * ey - dy * ex
        r = (ax * ey - ay * ex) / den
        t = (ax * dy - ay * dx) / den
    brute = np.where((r > 0) & (t >= 0) & (t <= 1), r, np.inf).min(axis=1)
    # Where a beam grazes the joint of two walls, rounding may pick the other wall: 0.1 mm.
    np.testing.assert_allclose(sensor.true_ranges(x, y, theta), brute, atol=1e-4)


def test_simulator_scan_message(indoor_track: Track) -> None:
    sim = Simulator(indoor_track, indoor(0), seed=4, start=indoor_track.point_at(2.0))
    scan = sim.scan()
    assert scan.t_host_ns == sim.now_ns
    assert scan.ranges_m.shape == (1081,)
    assert scan.ranges_m.dtype == np.float32
    assert np.array_equal(scan.angles, BEAM_ANGLES)
    # On the path, mid-way along a straight: the walls either side are half the corridor away.
    half = indoor_track.corridor_width / 2
    assert scan.ranges_m[beam_for(90)] == pytest.approx(half, abs=0.05)
    assert scan.ranges_m[beam_for(-90)] == pytest.approx(half, abs=0.05)
    sim.step(STOP, 0.1)
    assert sim.scan().t_sensor_ms - scan.t_sensor_ms == 100
