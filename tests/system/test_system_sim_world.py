"""The terrain simulator behind the wire (SimWorld): the adapter alone, then under the process."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from wire_scenarios import BENCH, EVENT_TIMEOUT_S, READY_TIMEOUT_S

from automata.ackermann import Ackermann
from automata.bench.sim.simulator import Simulator
from automata.bench.sim.terrain import backyard
from automata.bench.sim.track import load_track
from automata.bench.wire.bench import READY_LINE, RuntimeProcess, Wire, WireThread
from automata.bench.wire.devices.fake_vesc import RELEASED, MotorCommand
from automata.bench.wire.sim_world import SimWorld
from automata.planning.route import TRACKS_DIR

pytestmark = pytest.mark.system

TRACK = TRACKS_DIR / "backyard_8turn.yaml"


def _world() -> SimWorld:
    return SimWorld(Simulator(load_track(TRACK), backyard(0), seed=0), BENCH.car)


def test_the_adapter_steps_the_simulator_in_host_time() -> None:
    world = _world()
    sim = world.simulator
    ack = Ackermann(BENCH.car)
    drive = MotorCommand("rpm", ack.to_erpm(1.5))
    straight = ack.to_servo(0.0)
    t0 = 7_000_000_000  # any host clock: the first call pins it to the simulator's
    start = sim.now_ns
    world.advance(t0, drive, straight)
    for k in range(1, 121):  # 1.2 s in 10 ms calls, as the fakes would (T1 is 2 m ahead)
        world.advance(t0 + k * 10_000_000, drive, straight)
    assert sim.now_ns - start == 1_200_000_000
    assert not world.failures
    assert sim.distance > 1.0  # it drove ahead along the path
    accel, gyro = world.imu()
    assert -15.0 < accel[2] < -5.0  # gravity on z (body z down), and the terrain's shaking
    assert gyro != (0.0, 0.0, 0.0)  # the simulator's sample, not the adapter's default
    assert world.motor().erpm > 3000
    ranges = np.asarray(world.ranges_mm())
    assert ranges.shape == (1081,)
    assert np.nanmin(ranges) > 20  # walls on either side, none touching the sensor
    x, y, _ = world.pose()
    assert abs(x - sim.state.x) < 0.2
    assert abs(y - sim.state.y) < 0.2
    # A release coasts: only the ground's drag slows the car (the patio's cement: little).
    for k in range(121, 151):
        world.advance(t0 + k * 10_000_000, RELEASED, straight)
    coasting = sim.state.speed
    assert world.brake == 0.0
    assert coasting > 1.0
    # The driver's brake current stops it at the brake's deceleration.
    brake = MotorCommand("brake", BENCH.vesc.brake_current_a)
    for k in range(151, 251):
        world.advance(t0 + k * 10_000_000, brake, straight)
    assert world.brake == world.brake_decel(BENCH.vesc.brake_current_a) > 0.0
    assert sim.state.speed == 0.0


def test_the_real_process_drives_the_simulated_car(tmp_path: Path) -> None:
    world = _world()
    sim = world.simulator
    bench = WireThread(lambda: Wire(world, tmp_path, car=BENCH.car))
    with bench, RuntimeProcess("run", bench.wire.overrides()) as proc:
        proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        d0 = world.driven
        ok = bench.wire.wait_until(lambda: world.driven >= d0 + 3.0, EVENT_TIMEOUT_S)
        assert ok, f"the simulated car rolled {world.driven - d0:.2f} m\n{proc.output}"
        assert proc.terminate() == 0
    # The baseline on this terrain may fail a turn (the paper's point): the simulator puts
    # the car back, and the process drives on.
    assert sim.distance > 2.0
