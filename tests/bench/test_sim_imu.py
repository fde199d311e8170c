"""Statistics of the synthetic VN-100 per terrain, and its frame conventions."""

from __future__ import annotations

import numpy as np
import pytest

from automata.bench.sim.car_model import CarState
from automata.bench.sim.imu_synth import ImuParams, ImuSynth
from automata.bench.sim.simulator import Simulator
from automata.bench.sim.terrain import MATERIALS, Ground, Terrain, TerrainLayout, backyard
from automata.messages import STOP, Command

H_NS = 5_000_000


def synth(seed: int = 0) -> ImuSynth:
    return ImuSynth(ImuParams(), np.random.default_rng(seed))


def readings(
    imu: ImuSynth, state: CarState, ground: Ground, n: int = 2000
) -> tuple[np.ndarray, np.ndarray]:
    samples = [imu.sample(k * H_NS, k * H_NS, state, ground) for k in range(n)]
    return np.array([s.accel for s in samples]), np.array([s.gyro for s in samples])


def cruising(speed: float, yaw_rate: float = 0.0) -> CarState:
    return CarState(wheel_speed=speed, speed=speed, yaw_rate=yaw_rate)


@pytest.mark.parametrize("material", sorted(MATERIALS))
def test_at_rest_gravity_reads_minus_g_on_z(material: str) -> None:
    accel, gyro = readings(synth(1), CarState(), MATERIALS[material])
    assert accel[:, 2].mean() == pytest.approx(-9.81, abs=0.2)
    assert np.abs(accel[:, :2].mean(axis=0)).max() < 0.3  # tilt and bias only
    assert np.abs(gyro.mean(axis=0)).max() < 0.02
    assert accel[:, 2].std() < 0.1  # no vibration without motion: noise only


def test_vibration_grows_with_speed() -> None:
    g = MATERIALS["grass"]
    sd = [readings(synth(2), cruising(v), g)[0][:, 2].std() for v in (0.5, 1.5, 2.5)]
    assert sd[0] < sd[1] < sd[2]


def test_vibration_grows_with_roughness() -> None:
    g = MATERIALS["grass"]
    sd = [
        readings(synth(3), cruising(2.0), g._replace(roughness=r))[0][:, 2].std()
        for r in (0.1, 0.3, 0.6)
    ]
    assert sd[0] < sd[1] < sd[2]


@pytest.mark.parametrize(("smoother", "rougher"), [("wood", "cement"), ("cement", "grass")])
def test_rougher_materials_shake_more(smoother: str, rougher: str) -> None:
    a = readings(synth(4), cruising(2.0), MATERIALS[smoother])[0][:, 2].std()
    b = readings(synth(4), cruising(2.0), MATERIALS[rougher])[0][:, 2].std()
    assert a < b


def test_vibration_spectrum_rises_with_speed() -> None:
    g = MATERIALS["grass"]

    def peak_hz(speed: float) -> float:
        z = readings(synth(5), cruising(speed), g, n=4096)[0][:, 2]
        power = np.abs(np.fft.rfft(z - z.mean())) ** 2
        freqs = np.fft.rfftfreq(len(z), 1 / 200)
        smooth = np.convolve(power, np.ones(41) / 41, mode="same")
        return float(freqs[np.argmax(smooth)])

    assert peak_hz(0.8) < peak_hz(2.8)


def test_leaf_clutter_makes_the_vibration_impulsive() -> None:
    g = MATERIALS["grass"]
    plain = readings(synth(6), cruising(2.0), g, n=4000)[0][:, 2]
    leafy = readings(synth(6), cruising(2.0), g._replace(clutter=1.0), n=4000)[0][:, 2]

    def kurtosis(x: np.ndarray) -> float:
        d = x - x.mean()
        return float((d**4).mean() / (d**2).mean() ** 2)

    assert kurtosis(leafy) > kurtosis(plain) + 1.0


def test_left_turn_reads_negative_gyro_z_and_centripetal_accel_to_the_left() -> None:
    # CCW (left) in the map is -z in the VN-100's z-down frame; the centripetal force
    # pushes the sensor left, which is -y in its y-right frame.
    accel, gyro = readings(synth(7), cruising(2.0, yaw_rate=1.0), MATERIALS["cement"])
    assert gyro[:, 2].mean() == pytest.approx(-1.0, abs=0.02)
    assert accel[:, 1].mean() == pytest.approx(-2.0, abs=0.2)


def test_forward_acceleration_reads_positive_x() -> None:
    state = CarState(wheel_speed=1.0, speed=1.0, accel=3.0)
    accel, _ = readings(synth(8), state, MATERIALS["cement"])
    assert accel[:, 0].mean() == pytest.approx(3.0, abs=0.3)


def test_simulator_samples_at_200_hz_on_the_virtual_clock() -> None:
    layout = TerrainLayout("g", "grass", (), (), (-20.0, -20.0, 20.0, 20.0), cell=1.0)
    sim = Simulator(None, Terrain.generate(layout, 0), seed=1)
    sim.step(STOP, 0.025)
    first = sim.imu_samples()
    sim.step(Command(1.0, 0.0), 0.05)
    second = sim.imu_samples()
    assert len(first) == 5
    assert len(second) == 10
    times = [s.t_host_ns for s in first + second]
    assert np.all(np.diff(times) == H_NS)
    assert times[-1] == sim.now_ns
    sensor = [s.t_sensor_ns for s in first + second]
    assert sensor[0] is not None
    assert np.all(np.diff(np.array(sensor, dtype=np.int64)) == H_NS)
    assert sim.imu_samples() == []


def test_vibration_tells_the_terrain_only_partly() -> None:
    """Half-second windows of vertical vibration, driving freely over the backyard: their
    spread correlates with the understeer under the car, but far from perfectly."""
    terrain = backyard(seed=0)
    sim = Simulator(None, terrain, seed=2, start=(3.0, 2.0, 0.0))
    rng = np.random.default_rng(0)
    vib, understeer = [], []
    speed, curvature = 0.0, 0.0
    for k in range(40 * 60):
        if k % 40 == 0:
            speed, curvature = rng.uniform(1.5, 3.0), rng.uniform(-0.8, 0.8)
        sim.step(Command(speed, curvature), 0.025)
        if k % 20 == 19:
            z = np.array([s.accel[2] for s in sim.imu_samples()])
            if sim.state.speed > 1.0:
                vib.append(z.std() / sim.state.speed)
                understeer.append(sim.ground().understeer)
    r = np.corrcoef(vib, understeer)[0, 1]
    assert 0.1 < r < 0.8
