"""`automata run` on the mocked car: it arms, follows the route, and reacts to each fault.

Each test starts its own mocked car and process (a harness shared across tests would open
and close fds and sockets inside tests that did not make them): it waits for the car to
cruise, injects the fault, checks the reaction on the VESC wire, then lets the device
return and waits for the car to drive again.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from wire_scenarios import (
    BENCH,
    CRUISE_SPEED,
    EVENT_TIMEOUT_S,
    READY_TIMEOUT_S,
    ROUTE,
    Car,
    car,
    finite,
    progress_along,
    states_since,
    stop_deadline,
    stopped,
)

from automata.bench.wire.bench import READY_LINE

pytestmark = pytest.mark.system

SUP = BENCH.supervisor


@pytest.fixture
def driving(tmp_path: Path) -> Iterator[Car]:
    with car(tmp_path) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        yield c


def _fault_reaction(c: Car, max_age: float, inject: Callable[[], object], what: str) -> int:
    """Inject a fault at a cruise; check the brake arrives by its deadline; its time."""
    c.wait_cruising(CRUISE_SPEED)
    t_fault = c.act(inject)
    first = c.wait_stopped_after(t_fault, f"a brake after {what}", EVENT_TIMEOUT_S)
    after = c.wire.commands_since(t_fault)
    ramp = [x for x in after if x.t_ns <= first.t_ns]
    peak = max(x.speed for x in ramp)
    deadline = stop_deadline(max_age, peak)
    took = (first.t_ns - t_fault) / 1e9
    assert took <= deadline, f"{what}: brake {took:.3f} s after the fault, deadline {deadline:.3f}"
    # Past the reaction time the supervisor is ramping down: no command speeds up again.
    reacting = t_fault + round((max_age + 0.1) * 1e9)
    ramp_down = [x.speed for x in ramp if x.t_ns >= reacting]
    assert all(b <= a for a, b in itertools.pairwise(ramp_down)), ramp_down
    return t_fault


def test_arms_and_follows_the_route(driving: Car) -> None:
    c = driving
    t0, d0 = c.now_ns(), c.world.distance
    c.wait(lambda: c.world.distance >= d0 + 8.0, "8 m driven")
    assert c.proc.wait_for_line(r"run armed \|", EVENT_TIMEOUT_S)
    progress = progress_along(states_since(c, t0))
    gained = progress[-1].distance - progress[0].distance
    assert gained >= 6.0, f"only {gained:.2f} m of progress along {ROUTE.name}"
    worst = max(abs(p.cross_track) for p in progress)
    assert worst <= 0.5, f"cross-track error reached {worst:.2f} m"
    cmds = c.wire.commands_since(t0)
    assert finite(cmds)
    assert max(x.speed for x in cmds) <= BENCH.car.max_speed + 0.01
    assert all(
        x.servo is None or BENCH.car.servo_min <= x.servo <= BENCH.car.servo_max for x in cmds
    )


def test_imu_stall_stops_the_car_and_it_drives_again(driving: Car) -> None:
    c = driving
    imu = c.wire.imu
    # Streaming, the IMU clocks the loop; stalled, the timer takes over and the supervisor
    # (its imu age) still stops the car; resumed, the IMU clocks it again.
    # (A busy machine may delay a packet past the grace: switches are compared, not fixed.)
    c.proc.wait_for_line(r": run .* clock imu switches \d+", EVENT_TIMEOUT_S)
    mark = c.proc.mark()
    _fault_reaction(c, SUP.imu_max_age, imu.stall, "the IMU stalled")
    stalled = c.proc.wait_for_line(r" clock timer switches (\d+)", EVENT_TIMEOUT_S, after=mark)
    mark = c.proc.mark()
    t_back = c.act(imu.resume)
    c.wait_moving_after(t_back, "driving again after the IMU resumed")
    back = c.proc.wait_for_line(r" clock imu switches (\d+)", EVENT_TIMEOUT_S, after=mark)
    assert int(stalled[1]) >= 1
    assert int(back[1]) > int(stalled[1])


def test_localization_stall_stops_the_car_and_it_drives_again(driving: Car) -> None:
    c = driving
    poses = c.wire.poses
    _fault_reaction(c, SUP.localization_max_age, poses.stall, "localization stalled")
    t_back = c.act(poses.resume)
    c.wait_moving_after(t_back, "driving again after localization resumed")


def test_localization_lag_stops_the_car_and_it_drives_again(driving: Car) -> None:
    # Poses that arrive on time but are 300 ms old by their stamps: stale from the first one
    # (the bench binds loopback, so age_from auto judges by stamp), within the age's deadline.
    c = driving
    poses = c.wire.poses
    _fault_reaction(c, SUP.localization_max_age, lambda: poses.lag(0.3), "localization lagged")
    t_back = c.act(lambda: poses.lag(0))
    c.wait_moving_after(t_back, "driving again after localization caught up")


def test_lidar_drop_stops_the_car_and_it_reconnects(driving: Car) -> None:
    c = driving
    lidar = c.wire.lidar
    connections = lidar.connections
    c.wait_cruising(CRUISE_SPEED)
    t_fault = c.act_async(lidar.unplug)
    first = c.wait_stopped_after(t_fault, "a brake after the LiDAR dropped", EVENT_TIMEOUT_S)
    peak = max(x.speed for x in c.wire.commands_since(t_fault) if x.t_ns <= first.t_ns)
    took = (first.t_ns - t_fault) / 1e9
    assert took <= stop_deadline(SUP.lidar_max_age, peak), took
    t_back = c.act_async(lidar.replug)
    c.wait_moving_after(t_back, "driving again after the LiDAR came back")
    assert lidar.connections > connections  # the driver connected anew


def test_vesc_unplug_releases_the_motor_and_reconnects(driving: Car) -> None:
    c = driving
    vesc = c.wire.vesc
    c.wait_cruising(CRUISE_SPEED)
    mark = c.proc.mark()
    c.act_async(vesc.unplug)
    # Nothing reaches an unplugged VESC: its firmware timeout releases the motor by itself.
    c.wait(
        lambda: vesc.timed_out and vesc.timeouts >= 1 and c.world.speed == 0.0,
        "the fake VESC's command timeout to release the motor",
        EVENT_TIMEOUT_S,
    )
    # Meanwhile the supervisor stopped on the missing telemetry.
    c.proc.wait_for_line(r"(disarmed|stopping) \([^)]*vesc_stale", EVENT_TIMEOUT_S, after=mark)
    t_back = c.act_async(vesc.replug)
    c.wait(lambda: bool(c.wire.commands_since(t_back)), "a command after the VESC returned")
    first = c.wire.commands_since(t_back)[0]
    assert stopped(first), f"the first command after reconnecting was {first}"
    c.wait_moving_after(t_back, "driving again after the VESC returned")
    # It re-arms from rest at max accel, not at the speed it had before the unplug.
    ramp_up = [x for x in c.wire.commands_since(t_back) if not stopped(x)]
    assert ramp_up[0].speed <= 0.5, ramp_up[0]


def test_garbage_on_every_line_does_not_stop_the_process(driving: Car) -> None:
    c = driving
    c.wait_cruising(CRUISE_SPEED)
    w = c.wire

    def garbage() -> None:
        w.imu.garbage(200)
        w.vesc.inject_garbage(200)
        w.lidar.inject_garbage(200)

    t_fault = c.act(garbage)
    t_more = c.act(garbage)
    distance_then = c.world.distance
    # The decoders resynchronise: the car keeps (or resumes) driving on good data.
    c.wait(
        lambda: c.world.distance > distance_then and _moving_for(c, t_more, 1.0),
        "a second of driving",
    )
    assert finite(c.wire.commands_since(t_fault))
    assert c.proc.returncode is None
    assert not re.search(r"Traceback|CRITICAL", c.proc.output)


def _moving_for(c: Car, t_ns: int, seconds: float) -> bool:
    cmds = c.wire.commands_since(t_ns)
    if not cmds or stopped(cmds[-1]):
        return False
    start = next((x.t_ns for x in reversed(cmds) if stopped(x)), cmds[0].t_ns)
    return cmds[-1].t_ns - start >= seconds * 1e9
