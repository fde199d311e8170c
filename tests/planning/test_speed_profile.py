"""1-D time-optimal speed: accelerate, cruise, brake, each at exactly its limit."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from automata.planning.speed_profile import stopping_distance, time_optimal_speed

A, D, DT = 6.0, 4.0, 0.025
EPS = 1e-12


def step(v: float, target: float, distance: float) -> float:
    return time_optimal_speed(v, target, distance, max_accel=A, max_decel=D, dt=DT)


def test_from_rest_it_accelerates_at_max_accel_then_cruises() -> None:
    v, speeds = 0.0, []
    for _ in range(30):
        v = step(v, 2.0, math.inf)
        speeds.append(v)
    ramp = math.ceil(2.0 / (A * DT))
    for k in range(ramp - 1):
        assert speeds[k] == pytest.approx((k + 1) * A * DT, abs=EPS)
    assert speeds[ramp - 1 :] == [2.0] * (30 - ramp + 1)


def test_lowered_target_decelerates_at_max_decel() -> None:
    assert step(2.0, 1.0, math.inf) == pytest.approx(2.0 - D * DT)
    assert step(1.05, 1.0, math.inf) == 1.0


def test_stops_before_the_limit_braking_at_max_decel() -> None:
    # Cruise at 2 m/s towards a point 5 m away, each command held for its whole step.
    stop_at = 5.0
    x, v, braking_steps, previous = 0.0, 2.0, 0, 2.0
    for _ in range(400):
        v_next = step(v, 2.0, stop_at - x)
        assert v - D * DT - EPS <= v_next <= v + A * DT + EPS
        if v_next < v:
            braking_steps += 1
        x += v_next * DT
        v = v_next
        assert x <= stop_at + EPS
        previous = v
    assert previous == 0.0
    # Time-optimal: it cruises until the last moment, so it ends close to the limit and the
    # braking lasts about v / max_decel (a little more: a held command covers more ground than
    # a ramp, so each braking step is a few percent below the limit, and the last metres creep).
    assert stop_at - x < 0.05
    assert braking_steps <= 1.3 * math.ceil(2.0 / (D * DT))


def test_already_too_close_brakes_at_exactly_max_decel() -> None:
    assert step(2.0, 2.0, 0.0) == pytest.approx(2.0 - D * DT)
    assert step(2.0, 2.0, -1.0) == pytest.approx(2.0 - D * DT)
    assert step(0.05, 2.0, -1.0) == 0.0


def test_never_drives_backwards() -> None:
    assert step(-1.0, 2.0, -5.0) == 0.0
    assert step(0.0, -1.0, 10.0) == 0.0


def test_stopping_distance() -> None:
    assert stopping_distance(2.0, 4.0) == pytest.approx(0.5)
    assert stopping_distance(-2.0, 4.0) == 0.0
    with pytest.raises(ValueError, match="max_decel"):
        stopping_distance(1.0, 0.0)


def test_rejects_non_positive_limits() -> None:
    with pytest.raises(ValueError, match="positive"):
        time_optimal_speed(0.0, 1.0, 1.0, max_accel=0.0, max_decel=1.0, dt=0.1)
    with pytest.raises(ValueError, match="positive"):
        time_optimal_speed(0.0, 1.0, 1.0, max_accel=1.0, max_decel=1.0, dt=0.0)


@given(
    v=st.floats(0.0, 5.0),
    target=st.floats(0.0, 5.0),
    distance=st.floats(-2.0, 20.0),
)
def test_every_command_respects_both_limits_and_the_stop(
    v: float, target: float, distance: float
) -> None:
    v_next = step(v, target, distance)
    assert v_next >= 0.0
    assert v - D * DT - 1e-9 <= v_next <= v + A * DT + 1e-9
    assert v_next <= max(target, v - D * DT) + 1e-9
    # Either it can still stop within the distance, or it is braking as hard as it may.
    stops_in = v_next * DT + stopping_distance(v_next, D)
    assert stops_in <= distance + 1e-9 or v_next == pytest.approx(max(v - D * DT, 0.0))
