"""Whatever comes in, what goes to the motor is finite, within limits and within the ramps."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from automata.config import CarConfig, SupervisorConfig
from automata.control.supervisor import MAX_STEP_DT, State, Supervisor, SupervisorInputs
from automata.messages import Command, JoystickState

MS = 1_000_000
EPS = 1e-9

any_float = st.floats(allow_nan=True, allow_infinity=True)
wild_float = st.one_of(any_float, st.floats(-5.0, 5.0), st.sampled_from([0.0, -0.0, 1e308]))
commands = st.one_of(st.none(), st.builds(Command, wild_float, wild_float))
stamps = st.one_of(st.none(), st.integers(-(2**62), 2**62))
joysticks = st.one_of(
    st.none(),
    st.builds(
        JoystickState,
        t_host_ns=st.just(0),
        axes=st.just(()),
        buttons=st.just(()),
        deadman=st.booleans(),
        estop=st.booleans(),
    ),
)


@st.composite
def step_inputs(draw: st.DrawFn, now: int) -> SupervisorInputs:
    """Mostly fresh inputs (so the car does drive), sometimes stale, absent or absurd."""

    def stamp() -> int | None:
        kind = draw(st.sampled_from(["fresh", "fresh", "fresh", "old", "any"]))
        if kind == "fresh":
            return now - draw(st.integers(0, 10 * MS))
        if kind == "old":
            return now - draw(st.integers(10 * MS, 10**10))
        return draw(stamps)

    return SupervisorInputs(
        imu_t_ns=stamp(),
        pose_t_ns=stamp(),
        scan_t_ns=stamp(),
        odometry_t_ns=stamp(),
        joystick=draw(joysticks),
        vesc_fault=draw(st.sampled_from([0, 0, 0, 1])),
        localization_lost=draw(st.booleans()),
        shutdown=draw(st.sampled_from([False] * 20 + [True])),
    )


cars = st.sampled_from(
    [
        CarConfig(),
        CarConfig(steering_angle_to_servo_offset=0.426, speed_to_erpm_offset=160.0),
        CarConfig(speed_to_erpm_gain=-5356.0, max_speed=8.0, max_decel=2.0, max_curvature=5.0),
        CarConfig(max_curvature=1.0, max_command_curvature=1.2),
    ]
)


@settings(max_examples=100, deadline=None)
@given(
    car=cars,
    require_deadman=st.booleans(),
    data=st.data(),
    n=st.integers(1, 40),
)
def test_output_is_finite_bounded_and_ramped(
    car: CarConfig, require_deadman: bool, data: st.DataObject, n: int
) -> None:
    sup = Supervisor(SupervisorConfig(require_deadman=require_deadman), car)
    v_lo, v_hi = sup.speed_range
    c_lo, c_hi = sup.curvature_range
    assert v_lo <= 0.0 <= v_hi
    assert c_lo <= 0.0 <= c_hi
    now = data.draw(st.integers(0, 2**40))
    clock: int | None = None
    prev = sup.last_output.command
    for _ in range(n):
        now += data.draw(st.sampled_from([25 * MS, 25 * MS, 0, 1, -5 * MS, 10**9, 3 * MS]))
        inputs = data.draw(step_inputs(now))
        out = sup.step(inputs, data.draw(commands), now, fallback=data.draw(commands))
        v, c = out.command.speed, out.command.curvature

        assert math.isfinite(v)
        assert math.isfinite(c)
        assert v_lo - EPS <= v <= v_hi + EPS
        assert c_lo - EPS <= c <= c_hi + EPS
        assert abs(v) <= car.max_speed + EPS
        if car.max_command_curvature is not None:
            assert abs(c) <= car.max_command_curvature + EPS

        # The ramp, over the same effective dt the supervisor may use.
        dt = 0.0 if clock is None or now <= clock else min((now - clock) / 1e9, MAX_STEP_DT)
        clock = now if clock is None else max(clock, now)
        assert prev.speed * v >= 0.0, "reversed within one step"
        if abs(v) > abs(prev.speed):
            assert abs(v) - abs(prev.speed) <= car.max_accel * dt + EPS
        else:
            assert abs(prev.speed) - abs(v) <= car.max_decel * dt + EPS

        if out.state is not State.ARMED:
            assert not out.autonomous
            assert abs(v) <= abs(prev.speed) + EPS, "speed grew while not armed"
            assert out.reasons, "not armed without a reason"
        if inputs.shutdown or (inputs.joystick is not None and inputs.joystick.estop):
            assert out.state is not State.ARMED
        if out.brake:
            assert v == 0.0
        prev = out.command
