"""The latency estimator on synthetic logs whose delay is known.

A log here is a car driven by commands at 40 Hz (with jitter), whose speed and yaw rate follow
the command after exactly ``delay`` (optionally through a dead band, a saturation and a
first-order lag), measured by odometry at 50 Hz and a gyro at 200 Hz with noise. Tolerances:
3 ms for a pure delay (the grid is 5 ms; the parabola resolves well below it), which four
minutes of driving meet with a wide margin (the errors seen are under 2 ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pytest

from automata import model_contract as mi
from automata.latency import (
    BLOCK_S,
    LatencyError,
    ModelLatency,
    MotionHistory,
    MotionLog,
    estimate_latency,
    model_latency,
)
from automata.messages import ImuSample, Odometry

F64 = npt.NDArray[np.float64]
FINE_S = 0.001  # the truth is computed on a 1 ms grid
PURE_TOLERANCE_S = 0.003
SUB_SAMPLE_TOLERANCE_S = 0.0015


@dataclass(frozen=True)
class Car:
    delay: float
    motor_lag: float = 0.0  # s, first-order speed response after the delay
    dead_band: float = 0.0  # m/s: commands below it do not move the car
    top_speed: float = math.inf  # m/s: the motor saturates
    max_curvature: float = math.inf  # 1/m: the steering saturates
    odom_noise: float = 0.02  # m/s
    gyro_noise: float = 0.02  # rad/s
    smooth: bool = False  # joystick-like: commands approach each target gradually
    hold: tuple[float, float] = (0.5, 2.0)  # s a random target is held


def _lag(x: F64, tau: float) -> F64:
    if tau <= 0.0:
        return x
    a = FINE_S / (tau + FINE_S)
    y = np.empty_like(x)
    s = 0.0
    for i, v in enumerate(x.tolist()):
        s += a * (v - s)
        y[i] = s
    return y


def drive(car: Car, seconds: float = 120.0, seed: int = 0, t0_ns: int = 10**9) -> MotionLog:
    rng = np.random.default_rng(seed)
    base = np.arange(0.0125, seconds - 1.0, 0.025)
    cmd_t = np.maximum.accumulate(base + rng.uniform(-0.002, 0.002, base.shape[0]))
    cmd = np.zeros((cmd_t.shape[0], 2))
    target = state = np.zeros(2)
    next_change = 0.0
    for k, t in enumerate(cmd_t.tolist()):
        if t >= next_change:
            target = np.array([rng.uniform(0.0, 3.0), rng.uniform(-1.35, 1.35)])
            next_change = t + rng.uniform(*car.hold)
        state = state + 0.15 * (target - state) if car.smooth else target
        cmd[k] = state
    fine = np.arange(0.0, seconds, FINE_S)
    k = np.searchsorted(cmd_t, fine - car.delay, "right") - 1
    acting = np.where(k[:, None] >= 0, cmd[np.clip(k, 0, None)], 0.0)
    v_in = np.where(acting[:, 0] < car.dead_band, 0.0, np.minimum(acting[:, 0], car.top_speed))
    v = _lag(v_in, car.motor_lag)
    omega = v * np.clip(acting[:, 1], -car.max_curvature, car.max_curvature)
    odom_t = np.maximum.accumulate(np.arange(0.0, seconds, 0.02) + rng.uniform(-0.002, 0.002))
    imu_t = np.arange(0.0, seconds, 0.005)
    odom_v = np.interp(odom_t, fine, v) + rng.normal(0.0, car.odom_noise, odom_t.shape[0])
    yaw = np.interp(imu_t, fine, omega) + rng.normal(0.0, car.gyro_noise, imu_t.shape[0])

    def ns(t: F64) -> npt.NDArray[np.int64]:
        return (t0_ns + np.round(t * 1e9)).astype(np.int64)

    # The VN-100's z points down: a left turn (omega > 0) reads negative.
    return MotionLog.of(ns(cmd_t), cmd, ns(odom_t), odom_v, ns(imu_t), -yaw)


@pytest.mark.parametrize("delay", [0.09, 0.14])
def test_a_pure_delay_is_recovered(delay: float) -> None:
    est = estimate_latency([drive(Car(delay), seed=s) for s in range(2)])
    assert est.latency_s == pytest.approx(delay, abs=PURE_TOLERANCE_S)
    for name, value in est.channels.items():
        assert value == pytest.approx(delay, abs=PURE_TOLERANCE_S), name
    assert len(est.sessions) == 2
    assert all(s == pytest.approx(delay, abs=PURE_TOLERANCE_S) for s in est.sessions)
    assert 0.0 < est.spread_s < PURE_TOLERANCE_S
    assert est.peak > 0.9
    assert est.seconds > 200.0


@pytest.mark.parametrize("delay", [0.09, 0.14])
def test_a_dead_band_saturation_and_noise_do_not_move_it(delay: float) -> None:
    car = Car(
        delay,
        dead_band=0.5,
        top_speed=2.0,
        max_curvature=1.0,
        odom_noise=0.15,
        gyro_noise=0.3,
    )
    est = estimate_latency([drive(car, seed=s + 10) for s in range(2)])
    assert est.latency_s == pytest.approx(delay, abs=PURE_TOLERANCE_S)
    assert est.spread_s < PURE_TOLERANCE_S


def test_smooth_commands_as_a_joystick_gives_them() -> None:
    est = estimate_latency([drive(Car(0.11, smooth=True, hold=(1.0, 3.0)), seed=4)])
    assert est.latency_s == pytest.approx(0.11, abs=PURE_TOLERANCE_S)


def test_a_lag_behind_the_delay_moves_the_estimate_later_but_by_less_than_the_lag() -> None:
    """Dead time 90 ms, then a 0.2 s motor lag: the best-aligning shift of the speed lies
    between the dead time and the dead time plus the lag (the docstring's meaning)."""
    car = Car(0.09, motor_lag=0.2)
    est = estimate_latency([drive(car, seed=5)])
    assert 0.09 + 0.02 < est.channels["speed"] < 0.09 + 0.2
    # The yaw rate is speed times curvature: it lags too, less (the curvature does not).
    assert 0.09 < est.channels["yaw_rate"] < est.channels["speed"]


def test_per_session_estimates_and_a_pooled_spread() -> None:
    """Two sessions of different delays: each session's own value, the pool between them, and
    a bootstrap spread that shows the disagreement."""
    est = estimate_latency([drive(Car(0.09), seed=6), drive(Car(0.14), seed=7)])
    assert est.sessions[0] == pytest.approx(0.09, abs=PURE_TOLERANCE_S)
    assert est.sessions[1] == pytest.approx(0.14, abs=PURE_TOLERANCE_S)
    assert 0.09 < est.latency_s < 0.14
    assert est.spread_s > 0.005


def test_the_same_log_gives_the_same_figures() -> None:
    log = drive(Car(0.1), seed=8)
    assert estimate_latency([log]) == estimate_latency([log])


def test_gaps_in_the_measurements_are_left_out() -> None:
    log = drive(Car(0.12), seed=9)
    # Two seconds without odometry and one without IMU, in different places.
    t0 = int(log.odom_t_ns[0])
    keep_o = (log.odom_t_ns < t0 + 30 * 10**9) | (log.odom_t_ns > t0 + 32 * 10**9)
    keep_i = (log.imu_t_ns < t0 + 60 * 10**9) | (log.imu_t_ns > t0 + 61 * 10**9)
    gappy = MotionLog(
        log.cmd_t_ns,
        log.cmd_speed,
        log.cmd_curvature,
        log.odom_t_ns[keep_o],
        log.odom_speed[keep_o],
        log.imu_t_ns[keep_i],
        log.yaw_rate[keep_i],
    )
    est = estimate_latency([gappy])
    assert est.latency_s == pytest.approx(0.12, abs=PURE_TOLERANCE_S)
    assert est.seconds < estimate_latency([log]).seconds - 2.5


def test_the_gyro_sign_convention_is_z_down() -> None:
    """MotionLog.of takes the gyro's raw z: with the sign the VN-100 gives (left turn < 0) the
    yaw channel peaks at the delay; fed the other sign it would be anticorrelated."""
    log = drive(Car(0.1), seed=11)
    wrong = MotionLog(
        log.cmd_t_ns,
        log.cmd_speed,
        log.cmd_curvature,
        log.odom_t_ns,
        log.odom_speed,
        log.imu_t_ns,
        -log.yaw_rate,
    )
    right = estimate_latency([log])
    assert right.channels["yaw_rate"] == pytest.approx(0.1, abs=PURE_TOLERANCE_S)
    flipped = estimate_latency([wrong])
    assert math.isnan(flipped.channels["yaw_rate"])  # left out: it never correlates positively
    assert flipped.latency_s == pytest.approx(0.1, abs=PURE_TOLERANCE_S)  # the speed's alone


def test_no_driving_is_an_error_that_says_so() -> None:
    log = drive(Car(0.1), seconds=60.0, seed=12)
    still = MotionLog(
        log.cmd_t_ns,
        np.zeros_like(log.cmd_speed),
        np.zeros_like(log.cmd_curvature),
        log.odom_t_ns,
        np.zeros_like(log.odom_speed),
        log.imu_t_ns,
        np.zeros_like(log.yaw_rate),
    )
    with pytest.raises(LatencyError, match="too little driving"):
        estimate_latency([still])


def test_motion_that_does_not_follow_the_commands_gives_no_latency() -> None:
    """Measurements from another drive than the commands: no peak worth the name."""
    a, b = drive(Car(0.1), seed=15), drive(Car(0.1), seed=16)
    unrelated = MotionLog(
        a.cmd_t_ns, a.cmd_speed, a.cmd_curvature, b.odom_t_ns, b.odom_speed, b.imu_t_ns, b.yaw_rate
    )
    with pytest.raises(LatencyError, match=r"hardly follows|no peak"):
        estimate_latency([unrelated])


def test_a_delay_beyond_the_search_range_is_not_reported_as_one_inside_it() -> None:
    log = drive(Car(0.6, hold=(2.0, 4.0)), seconds=120.0, seed=13)
    with pytest.raises(LatencyError, match=r"no peak within 0-0\.5 s"):
        estimate_latency([log], max_lag_s=0.5)
    assert estimate_latency([log], max_lag_s=1.0).latency_s == pytest.approx(0.6, abs=0.005)


def test_a_short_log_has_no_bootstrap_spread() -> None:
    log = drive(Car(0.1, hold=(0.1, 0.3)), seconds=BLOCK_S - 1.0, seed=14)
    est = estimate_latency([log])
    assert math.isnan(est.spread_s)
    assert est.as_dict()["spread_s"] is None
    assert est.latency_s == pytest.approx(0.1, abs=0.005)


@pytest.mark.parametrize("delay", [0.0925, 0.1375])
def test_sub_sample_resolution(delay: float) -> None:
    """Half-way between two grid points (5 ms apart): only the parabola can get within 1.5 ms."""
    est = estimate_latency([drive(Car(delay), seed=s + 20) for s in range(2)])
    assert est.latency_s == pytest.approx(delay, abs=SUB_SAMPLE_TOLERANCE_S)


# --- the runtime's side ------------------------------------------------------------------


def _replay_into(history: MotionHistory, log: MotionLog) -> None:
    """Feed a log through the listeners' interfaces, in time order, as the runtime would."""
    events: list[tuple[int, int, int]] = []
    events += [(int(t), 0, i) for i, t in enumerate(log.cmd_t_ns)]
    events += [(int(t), 1, i) for i, t in enumerate(log.odom_t_ns)]
    events += [(int(t), 2, i) for i, t in enumerate(log.imu_t_ns)]
    for t, kind, i in sorted(events):
        if kind == 0:
            history.command(t, float(log.cmd_speed[i]), float(log.cmd_curvature[i]))
        elif kind == 1:
            history.odometry(Odometry(t, float(log.odom_speed[i]), 0.0, 12.0, 0))
        else:
            gyro_z = -float(log.yaw_rate[i])  # what the VN-100 reports: z down
            history.imu(ImuSample(t, None, (0.0, 0.0, -9.81), (0.0, 0.0, gyro_z)))


def test_the_runtime_history_keeps_the_last_window_and_gives_the_latency() -> None:
    log = drive(Car(0.1), seconds=120.0, seed=30)
    history = MotionHistory(60.0, command_hz=40.0, odom_hz=50.0, imu_hz=200.0)
    _replay_into(history, log)  # twice the window: every ring has wrapped
    got = history.log()
    newest = int(log.cmd_t_ns[-1])
    assert int(got.cmd_t_ns[-1]) == newest
    assert int(got.cmd_t_ns[0]) >= newest - 60 * 10**9
    assert int(got.cmd_t_ns[0]) < newest - 59 * 10**9  # the whole minute is there
    for t in (got.cmd_t_ns, got.odom_t_ns, got.imu_t_ns):
        assert np.all(np.diff(t) >= 0)
    tail = log.cmd_t_ns >= got.cmd_t_ns[0]
    assert np.array_equal(got.cmd_speed, log.cmd_speed[tail])
    assert np.allclose(got.yaw_rate, log.yaw_rate[log.imu_t_ns >= got.imu_t_ns[0]])
    est = estimate_latency([got])
    assert est.latency_s == pytest.approx(0.1, abs=PURE_TOLERANCE_S)
    assert 55.0 < est.seconds <= 60.0


def test_an_empty_history_is_no_latency_and_no_crash() -> None:
    history = MotionHistory(60.0, command_hz=40.0, odom_hz=50.0, imu_hz=200.0)
    with pytest.raises(LatencyError):
        estimate_latency([history.log()])


def test_the_model_latency_comes_from_its_metadata_else_its_card() -> None:
    meta = {
        mi.META_LATENCY_S: "0.0934",
        mi.META_LATENCY_METHOD: "xcorr",
        mi.META_LATENCY_SPREAD_S: "0.0012",
    }
    card = {"data": {"config": {"latency_s": 0.08}}}
    from_meta = model_latency(meta, card)
    assert from_meta == ModelLatency(0.0934, "xcorr", 0.0012, "metadata")
    assert from_meta.line() == "93.4 ± 1.2 ms (xcorr, from the metadata)"
    # A model exported before the metadata had it (the shipped ones): its card's record ...
    record = {"value_s": 0.11, "method": "xcorr", "spread_s": 0.002}
    assert model_latency({}, {"data": {"latency": record, "config": {"latency_s": 0.11}}}) == (
        ModelLatency(0.11, "xcorr", 0.002, "card")
    )
    # ... or, older still, the dataset config's fixed shift.
    assert model_latency({}, card) == ModelLatency(0.08, "fixed", None, "card")
    assert model_latency({mi.META_LATENCY_S: "soon"}, card) == ModelLatency(
        0.08, "fixed", None, "card"
    )
    assert model_latency({}, None) is None
    assert model_latency({}, {"data": "junk"}) is None
