"""Physics invariants of the bench car: what it must never do, and the effects it must have."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from automata.bench.sim.car_model import CarParams, CarState, advance
from automata.bench.sim.simulator import Simulator
from automata.bench.sim.terrain import MATERIALS, Ground, Terrain, TerrainLayout
from automata.messages import STOP, Command

H = 0.005  # the simulator's physics step

CAR = CarParams()
GRASS = MATERIALS["grass"]
CEMENT = MATERIALS["cement"]
MUD = MATERIALS["mud"]
IDEAL = GRASS._replace(understeer=0.0, friction=5.0, slip=0.0, roughness=0.0)


def run(
    ground: Ground, speed: float, curvature: float, seconds: float, s: CarState | None = None
) -> CarState:
    s = s or CarState()
    steer = CAR.steer_for(curvature)
    for _ in range(round(seconds / H)):
        s = advance(s, CAR, speed, steer, ground, H, 0.0)
    return s


def uniform(material: str) -> Terrain:
    layout = TerrainLayout(material, material, (), (), (-50.0, -50.0, 50.0, 50.0), cell=1.0)
    return Terrain.generate(layout, seed=0)


@pytest.mark.parametrize("material", sorted(MATERIALS))
def test_no_motion_without_command(material: str) -> None:
    s = run(MATERIALS[material], 0.0, 0.0, 5.0, CarState(x=1.0, y=2.0, theta=0.5))
    assert (s.x, s.y, s.theta) == (1.0, 2.0, 0.5)
    assert s.speed == s.wheel_speed == s.yaw_rate == 0.0


def test_no_motion_without_command_in_the_simulator() -> None:
    sim = Simulator(None, uniform("grass"), seed=3, start=(0.5, -0.5, 1.0))
    for _ in range(80):
        sim.step(STOP, 0.025)
    assert (sim.state.x, sim.state.y, sim.state.theta) == (0.5, -0.5, 1.0)
    assert len(sim.imu_samples()) == 400  # the sensors still run


def test_a_curvature_command_alone_does_not_move_the_car() -> None:
    s = run(GRASS, 0.0, 1.0, 2.0)
    assert (s.x, s.y, s.theta) == (0.0, 0.0, 0.0)
    assert s.steer == pytest.approx(CAR.steer_for(1.0))


@settings(max_examples=40, deadline=None)
@given(
    commands=st.lists(
        st.tuples(st.floats(-4.0, 4.0), st.floats(-2.0, 2.0)), min_size=1, max_size=12
    ),
    material=st.sampled_from(sorted(MATERIALS)),
)
def test_speed_bounded_by_commands_and_limits(
    commands: list[tuple[float, float]], material: str
) -> None:
    g = MATERIALS[material]
    s = CarState()
    top = 0.0
    for speed, curvature in commands:
        top = max(top, abs(speed))
        steer = CAR.steer_for(curvature)
        for _ in range(40):
            prev = s
            s = advance(s, CAR, speed, steer, g, H, 0.0)
            assert abs(s.wheel_speed) <= top + 1e-9
            assert abs(s.speed) <= abs(s.wheel_speed) + 1e-12
            assert abs(s.wheel_speed - prev.wheel_speed) / H <= CAR.max_accel + g.drag * 9.81 + 1e-6
            assert abs(s.steer) <= CAR.max_steer + 1e-12
            # The friction cap bounds the lateral acceleration, so energy cannot build up.
            assert abs(s.speed * s.yaw_rate) <= g.friction * 9.81 * 1.01 + 1e-9


def test_speed_approaches_the_command_from_below() -> None:
    s = CarState()
    last = 0.0
    for _ in range(400):
        s = advance(s, CAR, 2.0, 0.0, CEMENT, H, 0.0)
        assert last <= s.wheel_speed <= 2.0
        last = s.wheel_speed
    assert s.wheel_speed > 1.8


def _stop_from(ground: Ground, speed: float, brake: float) -> tuple[float, int]:
    """(m rolled, physics steps) from ``speed`` to under 1 cm/s under ``brake`` (m/s^2)."""
    s = CarState(wheel_speed=speed, speed=speed * (1.0 - ground.slip))
    steps = 0
    # The drag fades out towards 0 (tanh): a coasting car creeps to a stop, never reaching 0.
    while s.wheel_speed > 0.01:
        s = advance(s, CAR, 2.0, 0.0, ground, H, 0.0, brake)  # speed_cmd unused
        assert s.wheel_speed >= 0.0  # a brake stops the wheels, never reverses them
        steps += 1
        assert steps < 10_000
    return s.x, steps


def test_a_brake_decelerates_at_its_rate_plus_the_drag() -> None:
    ground = CEMENT._replace(slip=0.0)
    _, steps = _stop_from(ground, 2.5, 4.0)
    # 2.5 m/s at 4 m/s^2 of brake plus 0.03 g of drag: 0.62 s.
    assert steps * H == pytest.approx(2.5 / (4.0 + ground.drag * 9.81), abs=2 * H)
    # A brake stronger than the motor can give is capped at max_decel.
    _, capped = _stop_from(ground, 2.5, 100.0)
    assert capped * H == pytest.approx(2.5 / (CAR.max_decel + ground.drag * 9.81), abs=2 * H)


def test_a_released_motor_coasts_on_the_drag_alone() -> None:
    rolled, steps = _stop_from(CEMENT._replace(slip=0.0), 2.5, 0.0)
    braked, _ = _stop_from(CEMENT._replace(slip=0.0), 2.5, 6.0)
    decel = CEMENT.drag * 9.81
    assert steps * H == pytest.approx(2.5 / decel, rel=0.05)
    assert rolled == pytest.approx(2.5**2 / (2 * decel), rel=0.05)
    assert rolled > 10 * braked


def test_rolling_drag_depends_on_the_terrain() -> None:
    speeds = {m: run(MATERIALS[m], 2.0, 0.0, 3.0).speed for m in ("cement", "grass", "mud")}
    assert speeds["cement"] > speeds["grass"] > speeds["mud"]
    assert speeds["cement"] < 2.0
    assert run(IDEAL._replace(drag=0.0), 2.0, 0.0, 3.0).speed == pytest.approx(2.0, abs=1e-3)


def achieved_curvature(ground: Ground, speed: float, curvature: float) -> float:
    s = run(ground, speed, curvature, 3.0)
    return float(s.yaw_rate / s.speed)


def test_ideal_ground_gives_the_kinematic_curvature() -> None:
    assert achieved_curvature(IDEAL._replace(drag=0.0), 1.0, 1.0) == pytest.approx(1.0, rel=1e-3)


@pytest.mark.parametrize("material", ["cement", "grass", "mud"])
def test_understeer_is_present_and_grows_with_speed(material: str) -> None:
    g = MATERIALS[material]
    ratios = [achieved_curvature(g, v, 0.8) / 0.8 for v in (1.0, 1.8, 2.6)]
    assert all(r < 1.0 for r in ratios)
    assert ratios[0] > ratios[1] > ratios[2]


def test_understeer_grows_with_slipperiness() -> None:
    at = {m: achieved_curvature(MATERIALS[m], 2.0, 0.8) for m in ("cement", "grass", "mud")}
    assert at["cement"] > at["grass"] > at["mud"]


def test_understeer_follows_the_configured_coefficient() -> None:
    g = IDEAL._replace(drag=0.0, understeer=0.1)
    s = run(g, 2.0, 0.5, 3.0)
    assert s.yaw_rate / s.speed == pytest.approx(
        math.tan(CAR.steer_for(0.5)) / CAR.wheelbase / (1 + 0.1 * 4.0), rel=1e-3
    )


def test_left_turn_is_counter_clockwise() -> None:
    s = run(CEMENT, 1.0, 1.0, 1.0)
    assert s.yaw_rate > 0.0
    assert s.theta > 0.0
    assert s.y > 0.0


@pytest.mark.parametrize("latency", [0.09, 0.05])
def test_latency_delays_the_response(latency: float) -> None:
    car = CarParams(latency=latency)
    sim = Simulator(None, uniform("cement"), seed=0, car=car)
    sim.step(STOP, 0.1)
    t_cmd = sim.time
    moved_at = None
    steered_at = None
    while sim.time < t_cmd + 0.3:
        sim.step(Command(2.0, 1.0), 0.005)
        if moved_at is None and sim.state.wheel_speed > 0.0:
            moved_at = sim.time
        if steered_at is None and sim.state.steer > 0.0:
            steered_at = sim.time
    assert moved_at is not None
    assert steered_at is not None
    # The first physics step after the delay is the first to see the command.
    assert moved_at - t_cmd == pytest.approx(latency + 0.005, abs=1e-9)
    assert steered_at - t_cmd == pytest.approx(latency + 0.005, abs=1e-9)
