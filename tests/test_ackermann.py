"""Speed/curvature <-> ERPM/servo with the car constants of PROTOCOLS.md (automata/ackermann.py);
the rules on the constants themselves (non-zero gains, the servo range) are test_config.py's."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from automata.ackermann import STANDSTILL_SPEED, Ackermann
from automata.config import CarConfig

CAR = CarConfig()  # gain 5356, offset 180, servo gain -0.9015, offset 0.5, L 0.324
ACK = Ackermann(CAR)
# The 2021 experiments' constants (PROTOCOLS.md): another offset, servo centre and limit.
ACK_2021 = Ackermann(
    CarConfig(speed_to_erpm_offset=160.0, steering_angle_to_servo_offset=0.426, erpm_limit=44000)
)


def test_defaults_are_the_documented_constants() -> None:
    assert (CAR.speed_to_erpm_gain, CAR.speed_to_erpm_offset) == (5356.0, 180.0)
    assert (CAR.steering_angle_to_servo_gain, CAR.steering_angle_to_servo_offset) == (-0.9015, 0.5)
    assert (CAR.wheelbase, CAR.servo_min, CAR.servo_max, CAR.erpm_limit) == (
        0.324,
        0.05,
        0.95,
        53740.0,
    )


@pytest.mark.parametrize(
    ("speed", "erpm"),
    [
        (1.0, 5536),
        (-1.0, -5176),
        (2.5, 13570),
        (0.0, 0),  # a stop is ERPM 0, not the offset
        (-0.0, 0),
        (100.0, 53740),  # clamped
        (-100.0, -53740),
    ],
)
def test_to_erpm(speed: float, erpm: int) -> None:
    assert ACK.to_erpm(speed) == erpm


def test_to_erpm_2021_constants() -> None:
    assert ACK_2021.to_erpm(1.0) == 5516
    assert ACK_2021.to_erpm(20.0) == 44000


@pytest.mark.parametrize(
    ("curvature", "servo"),
    [
        (0.0, 0.5),
        (1.0, 0.5 - 0.9015 * math.atan(0.324)),  # left turn: servo below centre
        (-1.0, 0.5 + 0.9015 * math.atan(0.324)),
        (10.0, 0.05),  # clamped
        (-10.0, 0.95),
    ],
)
def test_to_servo(curvature: float, servo: float) -> None:
    assert ACK.to_servo(curvature) == pytest.approx(servo, abs=1e-12)


def test_to_servo_2021_centre() -> None:
    assert ACK_2021.to_servo(0.0) == pytest.approx(0.426)


@pytest.mark.parametrize(
    ("erpm", "speed"),
    [
        (5536, 1.0),
        (-5176, -1.0),
        (180, 0.0),
        (0, 0.0),  # (0 - 180) / 5356 = -0.034 m/s: inside the standstill band
        (180 + 0.049 * 5356, 0.0),
        (180 + 0.051 * 5356, 0.051),
    ],
)
def test_speed_from_erpm(erpm: float, speed: float) -> None:
    assert ACK.speed_from_erpm(erpm) == pytest.approx(speed, abs=1e-9)


def test_curvature_and_omega_from_servo() -> None:
    assert ACK.curvature_from_servo(0.5) == 0.0
    servo = ACK.to_servo(0.5)
    assert ACK.curvature_from_servo(servo) == pytest.approx(0.5)
    assert ACK.omega(2.0, servo) == pytest.approx(1.0)  # v * c
    assert ACK.omega(2.0, 0.5) == 0.0
    assert ACK.steering_angle_from_servo(servo) == pytest.approx(math.atan(0.324 * 0.5))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_is_rejected(bad: float) -> None:
    for convert in (
        ACK.to_erpm,
        ACK.to_servo,
        ACK.speed_from_erpm,
        ACK.curvature_from_servo,
        ACK.steering_angle,
        ACK.curvature_from_steering_angle,
    ):
        with pytest.raises(ValueError, match="must be finite"):
            convert(bad)
    with pytest.raises(ValueError, match="must be finite"):
        ACK.omega(bad, 0.5)


def test_the_ranges_are_what_the_limits_command() -> None:
    # +-53740 ERPM: (53740 - 180) / 5356 forward, (-53740 - 180) / 5356 backward.
    assert ACK.speed_range() == ((-53740 - 180) / 5356, (53740 - 180) / 5356)
    # The servo gain is negative: servo_max is the lowest wheel angle, servo_min the highest.
    assert ACK.steering_angle_range() == ((0.95 - 0.5) / -0.9015, (0.05 - 0.5) / -0.9015)
    lo, hi = ACK.steering_angle_range()
    assert ACK.to_servo(ACK.curvature_from_steering_angle(hi)) == pytest.approx(CAR.servo_min)
    assert ACK.to_servo(ACK.curvature_from_steering_angle(lo)) == pytest.approx(CAR.servo_max)


def test_a_reversed_motor_orders_the_speed_range() -> None:
    lo, hi = Ackermann(CarConfig(speed_to_erpm_gain=-5356.0)).speed_range()
    assert (lo, hi) == ((53740 - 180) / -5356, (-53740 - 180) / -5356)
    assert lo < 0.0 < hi


SPEEDS = st.floats(-10.0, 10.0).filter(lambda v: abs(v) >= STANDSTILL_SPEED + 1e-3)


@given(SPEEDS)
def test_speed_round_trip(speed: float) -> None:
    # ERPM is an integer on the wire: the round trip is exact to half an ERPM step.
    assert abs(ACK.speed_from_erpm(ACK.to_erpm(speed)) - speed) <= 0.5 / 5356 + 1e-12


@given(st.floats(-1e6, 1e6))
def test_erpm_always_within_limit(speed: float) -> None:
    assert abs(ACK.to_erpm(speed)) <= CAR.erpm_limit


# The servo clamp binds at |delta| = 0.45 / 0.9015 rad, |c| = tan(0.499) / 0.324 = 1.68 1/m.
@given(st.floats(-1.6, 1.6))
def test_curvature_round_trip_inside_the_clamp(curvature: float) -> None:
    assert ACK.curvature_from_servo(ACK.to_servo(curvature)) == pytest.approx(curvature, abs=1e-9)


@given(st.floats(-1e6, 1e6))
def test_servo_always_within_clamp(curvature: float) -> None:
    assert CAR.servo_min <= ACK.to_servo(curvature) <= CAR.servo_max


def test_the_plan_keeps_to_max_curvature_and_the_command_to_the_servo() -> None:
    """The baseline's arcs and the collectors plan within max_curvature; what may be commanded
    (the IKD model's correction) reaches what the servo clamp can steer, or
    max_command_curvature; on a lopsided servo both stop at its shorter side."""
    servo = math.tan(0.45 / 0.9015) / 0.324
    a = Ackermann(CAR)
    assert a.plan_curvature_range() == (-CAR.max_curvature, CAR.max_curvature)
    assert a.command_curvature_range() == pytest.approx((-servo, servo))
    held = Ackermann(CarConfig(max_command_curvature=1.5))
    assert held.command_curvature_range() == (-1.5, 1.5)
    # Offset 0.426: 0.376 of servo travel to the left, 0.524 to the right.
    left = math.tan(0.376 / 0.9015) / 0.324
    lopsided = Ackermann(CarConfig(steering_angle_to_servo_offset=0.426, max_curvature=1.36))
    assert lopsided.plan_curvature_range() == pytest.approx((-1.36, 1.36))
    assert lopsided.command_curvature_range()[1] == pytest.approx(left)
    tight = Ackermann(CarConfig(steering_angle_to_servo_offset=0.426, max_curvature=10.0))
    assert tight.plan_curvature_range() == tight.command_curvature_range()
