"""The operator links over the real process: the heartbeat as the deadman, a 10 ms e-stop tap.

What only the wire shows: that `automata run` binds the heartbeat port from the config,
that the driver's counts reach the supervisor through the runtime, and what the status line
says while the car waits for the operator.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from wire_scenarios import (
    BENCH,
    CRUISE_SPEED,
    EVENT_TIMEOUT_S,
    READY_TIMEOUT_S,
    Car,
    car,
    stop_deadline,
    stopped,
)

from automata.bench.wire.bench import READY_LINE
from automata.bench.wire.devices.fake_heartbeat import FakeHeartbeat
from automata.bench.wire.devices.fake_joystick import FakeJoystick

pytestmark = pytest.mark.system

HEARTBEAT_DEADMAN = {
    "supervisor.require_deadman": "true",
    "supervisor.deadman_link": "heartbeat",
}
# The e-stop tap of the fault matrix: shorter than one 40 Hz control period.
TAP_S = 0.010


def _hb(c: Car) -> FakeHeartbeat:
    assert c.wire.heartbeat is not None
    return c.wire.heartbeat


def _pad(c: Car) -> FakeJoystick:
    assert c.wire.joystick is not None
    return c.wire.joystick


def _status(c: Car, words: str, after: int) -> None:
    c.proc.wait_for_line(rf"run \w+ \([a-z_,]*{words}", EVENT_TIMEOUT_S, after=after)


def test_the_heartbeat_is_the_deadman_and_its_silence_stops_the_car(tmp_path: Path) -> None:
    with car(tmp_path, overrides=HEARTBEAT_DEADMAN, heartbeat=True) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        _status(c, "deadman_released", 0)  # the sender is up, its deadman not yet held
        assert not any(not stopped(x) for x in c.wire.commands)
        mark = len(c.proc.lines)
        c.act(lambda: setattr(_hb(c), "deadman", True))
        c.wait_cruising(CRUISE_SPEED)
        # The laptop leaves the Wi-Fi: nothing arrives, the last datagram ages.
        t_fault = c.act(_hb(c).stall)
        first = c.wait_stopped_after(t_fault, "a brake after the heartbeat stalled", 15)
        peak = max(x.speed for x in c.wire.commands_since(t_fault) if x.t_ns <= first.t_ns)
        took = (first.t_ns - t_fault) / 1e9
        deadline = stop_deadline(BENCH.supervisor.joystick_max_age, peak)
        assert took <= deadline, f"brake {took:.3f} s after the stall, deadline {deadline:.3f}"
        _status(c, "operator_stale", mark)
        # Back, the deadman still held: the car waits for a fresh press.
        mark = len(c.proc.lines)
        t_back = c.act(_hb(c).resume)
        _status(c, "deadman_press_needed", mark)
        assert all(stopped(x) for x in c.wire.commands_since(t_back))
        c.act(lambda: setattr(_hb(c), "deadman", False))
        t_press = c.act(lambda: setattr(_hb(c), "deadman", True))
        c.wait_moving_after(t_press, "driving again after a fresh press")


def test_a_ten_millisecond_estop_tap_latches(tmp_path: Path) -> None:
    with car(tmp_path, joystick=True) as c:  # bench.yaml: no deadman needed to drive
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        c.wait_cruising(CRUISE_SPEED)
        mark = len(c.proc.lines)
        estop = BENCH.joystick.estop_button
        t_tap = c.act_async(lambda: _pad(c).tap(estop, TAP_S))
        c.wait_stopped_after(t_tap, "a brake after a 10 ms e-stop tap", 5)
        _status(c, "estop", mark)
        # Latched: the pad's deadman released (it is) then pressed clears it.
        deadman = BENCH.joystick.deadman_button
        t_press = c.act(lambda: _pad(c).button(deadman, True))
        c.wait_moving_after(t_press, "driving again after a fresh deadman press")
