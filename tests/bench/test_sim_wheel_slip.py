"""The reported wheel speed slips with the torque on the ground's grip, and only the sensor."""

from __future__ import annotations

import math

import pytest

from automata.bench.sim.car_model import CarState
from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import Terrain, TerrainLayout
from automata.bench.sim.wheel_slip import WheelSlipParams
from automata.messages import Command, Odometry

SLIP = SimConfig(wheel_slip=WheelSlipParams(), imu=False)


def ground(material: str) -> Terrain:
    return Terrain.generate(TerrainLayout(material, material, (), (), (-5.0, -5.0, 5.0, 5.0)), 0)


def drive(
    material: str, config: SimConfig, phases: list[tuple[float, float, float | None]]
) -> list[tuple[CarState, Odometry]]:
    """(speed command, seconds, brake) phases in 25 ms steps, straight; (state, odometry)."""
    sim = Simulator(None, ground(material), seed=3, config=config)
    out: list[tuple[CarState, Odometry]] = []
    for speed, seconds, brake in phases:
        for _ in range(round(seconds / 0.025)):
            sim.step(Command(speed, 0.0), 0.025, brake=brake)
            out.append((sim.state, sim.odometry()))
    return out


# Away from rest, full throttle to 3 m/s, a cruise, then a hard brake to a stop.
PHASES: list[tuple[float, float, float | None]] = [(3.0, 1.5, None), (3.0, 1.0, None)]
PHASES += [(0.0, 1.0, 6.0)]


@pytest.mark.parametrize("material", ["cement", "mud", "wet_tile"])
def test_the_slip_moves_only_the_sensor(material: str) -> None:
    plain = drive(material, SimConfig(imu=False), PHASES)
    slipping = drive(material, SLIP, PHASES)
    assert [s for s, _ in slipping] == [s for s, _ in plain]
    assert any(a.speed != b.speed for (_, a), (_, b) in zip(plain, slipping, strict=True))


def test_without_the_slip_the_odometry_is_the_wheel_speed() -> None:
    for state, odom in drive("mud", SimConfig(imu=False), PHASES):
        assert odom.speed == (state.wheel_speed if abs(state.wheel_speed) >= 0.05 else 0.0)


def phase_ratios(material: str) -> tuple[float, float, float]:
    """reported / ground speed: the largest while speeding up, the cruise's mean, the
    smallest while braking (above 0.5 m/s)."""
    rows = drive(material, SLIP, PHASES)
    n_up, n_cruise = 60, 40
    up = [o.speed / s.speed for s, o in rows[5:n_up] if s.speed > 0.5]
    cruise = [o.speed / s.speed for s, o in rows[n_up + 20 : n_up + n_cruise]]
    down = [o.speed / s.speed for s, o in rows[n_up + n_cruise :] if s.speed > 0.5]
    return max(up), sum(cruise) / len(cruise), min(down)


def test_wheels_spin_on_low_grip_and_lock_under_the_brake() -> None:
    up_mud, cruise_mud, down_mud = phase_ratios("mud")
    up_cem, cruise_cem, down_cem = phase_ratios("cement")
    # Full throttle on mud uses nearly all its grip: the wheels spin well ahead of the car.
    assert up_mud > 1.15
    # Good ground: a few percent at most, as the steady slip.
    assert 1.0 < up_cem < 1.05
    assert up_mud - 1.0 > 4.0 * (up_cem - 1.0)
    # Cruising on cement asks little of the grip: the steady slip, within half a percent; on
    # mud the motor pushes against the drag, so a little more, far less than at full throttle.
    steady_mud = 1.0 / (1.0 - ground("mud").at(0.0, 0.0).slip)
    assert cruise_cem == pytest.approx(1.0 / (1.0 - ground("cement").at(0.0, 0.0).slip), abs=0.005)
    assert steady_mud < cruise_mud < steady_mud + 0.5 * (up_mud - steady_mud)
    # The brake at the ground's limit: the wheels turn slower than the car slides.
    assert down_mud < 0.85
    assert down_mud < down_cem < 1.0


def test_the_tachometer_counts_the_slipping_wheels() -> None:
    def tacho(config: SimConfig) -> int:
        sim = Simulator(None, ground("mud"), seed=3, config=config)
        for _ in range(60):
            sim.step(Command(3.0, 0.0), 0.025)
        return sim.odometry().tachometer

    assert tacho(SLIP) > 1.02 * tacho(SimConfig(imu=False))


def test_put_down_at_rest_forgets_the_slip() -> None:
    sim = Simulator(None, ground("mud"), seed=3, config=SLIP)
    for _ in range(20):
        sim.step(Command(3.0, 0.0), 0.025)
    assert sim.odometry().speed > sim.state.speed * 1.1
    sim.place(0.0, 0.0, 0.0)
    assert sim.odometry().speed == 0.0
    sim.step(Command(0.0, 0.0), 0.025)
    assert sim.odometry().speed == 0.0


@pytest.mark.parametrize(
    "kwargs", [{"gain": -1.0}, {"gain": math.nan}, {"lag": 0.0}, {"max_use": 1.0}]
)
def test_bad_params_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="wheel slip"):
        WheelSlipParams(**kwargs)
