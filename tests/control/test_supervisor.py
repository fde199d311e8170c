"""The supervisor's rules, one by one, on exact virtual times."""

from __future__ import annotations

import math

import numpy as np
import pytest

from automata import config
from automata.config import CarConfig, SupervisorConfig
from automata.control.step import StepInputs
from automata.control.supervisor import (
    MAX_STEP_DT,
    Input,
    Limit,
    Reason,
    State,
    Supervisor,
    SupervisorInputs,
    monitored_inputs,
)
from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan

MS = 1_000_000  # ns
PERIOD = 25 * MS  # 40 Hz
CAR = CarConfig()
STEP_ACCEL = CAR.max_accel * PERIOD / 1e9  # m/s gained per 40 Hz step at max accel


def joystick(deadman: bool = True, estop: bool = False) -> JoystickState:
    # A connected F710 reports its 11 buttons; only a lost gamepad reads as no buttons.
    buttons = (False,) * 11
    return JoystickState(t_host_ns=0, axes=(), buttons=buttons, deadman=deadman, estop=estop)


def fresh(now: int, **changes: object) -> SupervisorInputs:
    """Every input received just now, deadman held."""
    values: dict[str, object] = {
        "imu_t_ns": now,
        "pose_t_ns": now,
        "scan_t_ns": now,
        "odometry_t_ns": now,
        "joystick": joystick(),
    }
    values.update(changes)
    return SupervisorInputs(**values)  # type: ignore[arg-type]


def make(require_deadman: bool = True, *, pressed: bool = True, **kw: object) -> Supervisor:
    """A supervisor; ``pressed``: it has seen the deadman released at t = 0, so a held
    deadman from then on is the fresh press that the first arming of a process needs."""
    sup = Supervisor(SupervisorConfig(require_deadman=require_deadman), CAR, **kw)  # type: ignore[arg-type]
    if pressed:
        sup.step(fresh(0, joystick=joystick(deadman=False)), None, 0)
    return sup


def drive_up(sup: Supervisor, speed: float, steps: int = 40, t0: int = 0) -> int:
    """Step with fresh inputs until the output reaches ``speed``; returns the time reached."""
    t = t0
    for _ in range(steps):
        t += PERIOD
        out = sup.step(fresh(t), Command(speed, 0.5), t)
    assert out.command.speed == pytest.approx(speed)
    assert out.state is State.ARMED
    return t


# --- arming and limits --------------------------------------------------------------------


def test_starts_disarmed_at_rest() -> None:
    sup = make()
    assert sup.last_output.state is State.DISARMED
    assert sup.last_output.command == Command(0.0, 0.0)


def test_arms_with_fresh_inputs_and_the_deadman_and_ramps_at_max_accel() -> None:
    sup = make()
    first = sup.step(fresh(0), Command(2.0, 0.5), 0)
    assert first.state is State.ARMED
    assert first.autonomous
    assert first.command.speed == 0.0  # no time has passed yet: no room to accelerate
    out = sup.step(fresh(PERIOD), Command(2.0, 0.5), PERIOD)
    assert out.command.speed == pytest.approx(STEP_ACCEL)
    assert out.command.curvature == 0.5
    assert out.limits == (Limit.ACCEL,)
    assert out.reasons == ()


def test_speed_is_clipped_to_max_speed() -> None:
    sup = make()
    drive_up(sup, CAR.max_speed)
    out = sup.step(fresh(10**10), Command(50.0, 0.0), 10**10)
    assert out.command.speed == CAR.max_speed
    assert Limit.SPEED in out.limits


def test_reverse_speed_is_clipped_too() -> None:
    sup = make()
    t = 0
    for _ in range(40):
        t += PERIOD
        out = sup.step(fresh(t), Command(-50.0, 0.0), t)
    assert out.command.speed == -CAR.max_speed


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_curvature_is_clipped_to_the_command_limit(sign: float) -> None:
    """What the servo clamp can steer (0.45 / 0.9015 rad each way, about 1.68 1/m), not the
    plan's max_curvature: the IKD model may steer beyond the plan's arcs."""
    sup = make()
    out = sup.step(fresh(0), Command(0.0, sign * 9.0), 0)
    assert out.command.curvature == pytest.approx(sign * math.tan(0.45 / 0.9015) / 0.324)
    assert abs(out.command.curvature) > CAR.max_curvature
    assert out.limits == (Limit.CURVATURE,)


def test_max_command_curvature_holds_the_command_below_the_servo() -> None:
    sup = Supervisor(SupervisorConfig(), CarConfig(max_command_curvature=1.5))
    sup.step(fresh(0, joystick=joystick(deadman=False)), None, 0)
    assert sup.curvature_range == (-1.5, 1.5)
    out = sup.step(fresh(0), Command(0.0, -9.0), 0)
    assert out.command.curvature == -1.5


def test_curvature_is_limited_by_the_servo_clamp() -> None:
    # Offset 0.426 (the 2021 car) leaves 0.376 of servo travel on one side: an asymmetric range.
    car = CarConfig(steering_angle_to_servo_offset=0.426, max_curvature=10.0)
    sup = Supervisor(SupervisorConfig(), car)
    sup.step(fresh(0, joystick=joystick(deadman=False)), None, 0)  # then a fresh press
    lo, hi = sup.curvature_range
    # servo = gain * delta + offset with gain < 0: left (c > 0) moves the servo down to 0.05.
    assert hi == pytest.approx(math.tan((0.426 - 0.05) / 0.9015) / 0.324)
    assert lo == pytest.approx(-math.tan((0.95 - 0.426) / 0.9015) / 0.324)
    out = sup.step(fresh(0), Command(0.0, 10.0), 0)
    assert out.command.curvature == pytest.approx(hi)


def test_speed_is_limited_by_the_erpm_limit() -> None:
    car = CarConfig(erpm_limit=5536.0, max_speed=15.0)  # (5536 - 180) / 5356 = 1.0 m/s
    sup = Supervisor(SupervisorConfig(), car)
    assert sup.speed_range[1] == pytest.approx(1.0)
    assert sup.speed_range[0] == pytest.approx(-(5536 + 180) / 5356)


def test_decelerates_at_max_decel_when_asked_for_less() -> None:
    sup = make()
    t = drive_up(sup, 3.0)
    t += PERIOD
    out = sup.step(fresh(t), Command(0.0, 0.5), t)
    assert out.command.speed == pytest.approx(3.0 - CAR.max_decel * PERIOD / 1e9)
    assert out.limits == (Limit.DECEL,)
    assert out.state is State.ARMED  # slowing down on request is still driving


def test_a_late_step_does_not_license_a_jump() -> None:
    sup = make()
    sup.step(fresh(0), Command(3.0, 0.0), 0)
    late = 5_000 * MS
    out = sup.step(fresh(late), Command(3.0, 0.0), late)
    assert out.command.speed == pytest.approx(CAR.max_accel * MAX_STEP_DT)


def test_a_clock_that_goes_back_gives_no_ramp_room() -> None:
    sup = make()
    t = drive_up(sup, 1.0)
    out = sup.step(fresh(t), Command(3.0, 0.0), t - 10 * PERIOD)
    assert out.command.speed == pytest.approx(1.0)


def test_reversal_stops_at_zero_first() -> None:
    sup = make()
    t = drive_up(sup, 0.1)
    t += PERIOD
    out = sup.step(fresh(t), Command(-2.0, 0.0), t)
    assert out.command.speed == 0.0
    t += PERIOD
    out = sup.step(fresh(t), Command(-2.0, 0.0), t)
    assert out.command.speed == pytest.approx(-STEP_ACCEL)


# --- non-finite and missing commands -------------------------------------------------------


@pytest.mark.parametrize(
    "bad", [Command(math.nan, 0.0), Command(1.0, math.inf), Command(-math.inf, math.nan)]
)
def test_non_finite_command_without_fallback_stops_and_is_counted(bad: Command) -> None:
    sup = make()
    t = drive_up(sup, 2.0)
    t += PERIOD
    out = sup.step(fresh(t), bad, t)
    assert math.isfinite(out.command.speed)
    assert math.isfinite(out.command.curvature)
    assert out.command.speed == pytest.approx(2.0 - CAR.max_decel * PERIOD / 1e9)
    assert out.command.curvature == 0.5  # the last curvature is held while braking
    assert out.state is State.STOPPING
    assert Reason.NONFINITE_COMMAND in out.reasons
    assert not out.autonomous
    assert sup.counters.nonfinite_commands == 1
    assert sup.counters.stops == 1


def test_non_finite_command_drives_on_a_finite_fallback() -> None:
    sup = make()
    t = drive_up(sup, 2.0)
    t += PERIOD
    out = sup.step(fresh(t), Command(math.nan, 0.2), t, fallback=Command(2.0, -0.3))
    assert out.state is State.ARMED
    assert out.command == Command(2.0, -0.3)
    assert out.reasons == (Reason.NONFINITE_COMMAND,)
    assert sup.counters.nonfinite_commands == 1
    assert sup.counters.fallbacks == 1


def test_a_non_finite_fallback_is_no_fallback() -> None:
    sup = make()
    t = drive_up(sup, 2.0) + PERIOD
    out = sup.step(fresh(t), Command(math.nan, 0.0), t, fallback=Command(math.inf, 0.0))
    assert out.state is State.STOPPING
    assert Reason.NO_COMMAND in out.reasons


def test_no_command_stops() -> None:
    sup = make()
    t = drive_up(sup, 2.0) + PERIOD
    out = sup.step(fresh(t), None, t)
    assert out.reasons == (Reason.NO_COMMAND,)
    assert out.state is State.STOPPING


# --- staleness ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "max_age_ms", "reason"),
    [
        ("imu_t_ns", 20, Reason.IMU_STALE),
        ("pose_t_ns", 250, Reason.LOCALIZATION_STALE),
        ("scan_t_ns", 150, Reason.LIDAR_STALE),
        ("odometry_t_ns", 250, Reason.VESC_STALE),
    ],
)
def test_each_input_goes_stale_after_its_age(field: str, max_age_ms: int, reason: Reason) -> None:
    sup = make()
    t = drive_up(sup, 2.0)
    last_seen = t
    t = last_seen + max_age_ms * MS  # exactly at the age: still fresh
    out = sup.step(fresh(t, **{field: last_seen}), Command(2.0, 0.5), t)
    assert out.state is State.ARMED
    t += 1  # one nanosecond later: stale
    out = sup.step(fresh(t, **{field: last_seen}), Command(2.0, 0.5), t)
    assert out.reasons == (reason,)
    assert out.state is State.STOPPING
    assert out.command.speed < 2.0
    assert not out.brake


def test_stale_input_brakes_to_zero_at_max_decel_then_disarms_with_brake() -> None:
    sup = make()
    t = drive_up(sup, 3.0)
    imu_last = t
    speeds = []
    for _ in range(40):
        t += PERIOD
        out = sup.step(fresh(t, imu_t_ns=imu_last), Command(3.0, 0.5), t)
        speeds.append(out.command.speed)
        assert out.command.curvature == 0.5
    steps = [a - b for a, b in zip([3.0, *speeds], speeds, strict=False)]
    assert max(steps) == pytest.approx(CAR.max_decel * PERIOD / 1e9)
    # 3 m/s at 6 m/s^2 is 0.5 s = 20 steps of 25 ms.
    assert speeds[19] == pytest.approx(0.0, abs=1e-9)
    assert speeds[18] > 0.0
    assert out.state is State.DISARMED
    assert out.brake
    assert out.stopped
    assert out.reasons == (Reason.IMU_STALE,)


def test_an_input_never_received_is_stale() -> None:
    sup = make()
    out = sup.step(fresh(0, pose_t_ns=None), Command(1.0, 0.0), 0)
    assert out.reasons == (Reason.LOCALIZATION_STALE,)
    assert out.state is State.DISARMED


def test_a_stamp_far_in_the_future_is_stale() -> None:
    sup = make()
    out = sup.step(fresh(0, imu_t_ns=10**12), Command(1.0, 0.0), 0)
    assert Reason.IMU_STALE in out.reasons


def test_several_stale_inputs_are_all_reported_in_a_fixed_order() -> None:
    sup = make()
    out = sup.step(SupervisorInputs(joystick=joystick()), Command(1.0, 0.0), 10**9)
    assert out.reasons == (
        Reason.IMU_STALE,
        Reason.LOCALIZATION_STALE,
        Reason.LIDAR_STALE,
        Reason.VESC_STALE,
    )


def test_unmonitored_inputs_are_ignored() -> None:
    # collect mode: teleop needs no localization or LiDAR.
    sup = make(monitored={Input.IMU, Input.VESC})
    out = sup.step(fresh(0, pose_t_ns=None, scan_t_ns=None, localization_lost=True), None, 0)
    assert out.reasons == (Reason.NO_COMMAND,)


def test_staleness_does_not_latch() -> None:
    sup = make()
    t = drive_up(sup, 1.0)
    t += 300 * MS
    out = sup.step(fresh(t, pose_t_ns=t - 300 * MS), Command(1.0, 0.0), t)
    assert out.state is State.STOPPING
    t += PERIOD
    out = sup.step(fresh(t), Command(1.0, 0.0), t)
    assert out.state is State.ARMED


def test_lost_localization_stops() -> None:
    sup = make()
    t = drive_up(sup, 2.0) + PERIOD
    out = sup.step(fresh(t, localization_lost=True), Command(2.0, 0.0), t)
    assert out.reasons == (Reason.LOCALIZATION_LOST,)
    assert out.state is State.STOPPING


def test_vesc_fault_stops() -> None:
    sup = make()
    t = drive_up(sup, 2.0) + PERIOD
    out = sup.step(fresh(t, vesc_fault=2), Command(2.0, 0.0), t)
    assert out.reasons == (Reason.VESC_FAULT,)


def test_inputs_from_the_step() -> None:
    imu = ImuSample(t_host_ns=1, t_sensor_ns=None, accel=(0, 0, -9.81), gyro=(0, 0, 0))
    pose = Pose(t_host_ns=2, stamp=0.0, x=0, y=0, theta=0)
    scan = Scan(
        t_host_ns=3,
        t_sensor_ms=0,
        ranges_m=np.zeros(3, np.float32),
        angles=np.zeros(3, np.float32),
    )
    odom = Odometry(t_host_ns=4, speed=0.0, erpm=180.0, v_in=12.0, fault=3)
    js = joystick()
    inputs = SupervisorInputs.from_step(
        StepInputs(imu=imu, pose=pose, scan=scan, odometry=odom, joystick=js, shutdown=True)
    )
    assert inputs == SupervisorInputs(1, 2, 3, 4, js, vesc_fault=3, shutdown=True)
    assert SupervisorInputs.from_step(StepInputs()) == SupervisorInputs()


# --- deadman --------------------------------------------------------------------------------


def test_releasing_the_deadman_stops_and_pressing_it_again_rearms() -> None:
    sup = make()
    t = drive_up(sup, 2.0) + PERIOD
    out = sup.step(fresh(t, joystick=joystick(deadman=False)), Command(2.0, 0.0), t)
    assert out.reasons == (Reason.DEADMAN_RELEASED,)
    assert out.state is State.STOPPING
    t += PERIOD
    out = sup.step(fresh(t), Command(2.0, 0.0), t)
    assert out.state is State.ARMED


def test_no_joystick_means_no_deadman() -> None:
    sup = make()
    out = sup.step(fresh(0, joystick=None), Command(1.0, 0.0), 0)
    assert out.reasons == (Reason.DEADMAN_RELEASED,)


def test_bench_mode_drives_without_a_deadman() -> None:
    sup = make(require_deadman=False)
    out = sup.step(fresh(0, joystick=None), Command(1.0, 0.0), 0)
    assert out.state is State.ARMED
    assert out.reasons == ()


# --- e-stop ---------------------------------------------------------------------------------


def test_estop_latches_and_brakes_at_max_decel() -> None:
    sup = make()
    t = drive_up(sup, 3.0) + PERIOD
    out = sup.step(fresh(t, joystick=joystick(estop=True)), Command(3.0, 0.5), t)
    assert out.state is State.ESTOP
    assert Reason.ESTOP in out.reasons
    assert out.command.speed == pytest.approx(3.0 - CAR.max_decel * PERIOD / 1e9)
    # The button released, the deadman still held: stays latched.
    for _ in range(40):
        t += PERIOD
        out = sup.step(fresh(t), Command(3.0, 0.5), t)
        assert out.state is State.ESTOP
    assert out.stopped
    assert out.brake
    assert sup.counters.estops == 1
    assert sup.estop_latched


def test_estop_is_released_by_a_fresh_deadman_press() -> None:
    sup = make()
    t = PERIOD
    sup.step(fresh(t, joystick=joystick(estop=True)), Command(1.0, 0.0), t)
    t += PERIOD
    # Releasing the deadman while the e-stop is still held does not count.
    out = sup.step(fresh(t, joystick=joystick(deadman=False, estop=True)), Command(1.0, 0.0), t)
    assert out.state is State.ESTOP
    t += PERIOD
    out = sup.step(fresh(t, joystick=joystick(deadman=True)), Command(1.0, 0.0), t)
    assert out.state is State.ESTOP
    t += PERIOD
    out = sup.step(fresh(t, joystick=joystick(deadman=False)), Command(1.0, 0.0), t)
    assert out.state is State.ESTOP  # both released: ready
    t += PERIOD
    out = sup.step(fresh(t, joystick=joystick(deadman=True)), Command(1.0, 0.0), t)
    assert out.state is State.ARMED
    assert not sup.estop_latched


def test_estop_pressed_again_before_the_deadman_press_needs_a_new_release() -> None:
    sup = make()
    sup.step(fresh(0, joystick=joystick(estop=True)), None, 0)
    sup.step(fresh(1, joystick=joystick(deadman=False)), None, 1)
    sup.step(fresh(2, joystick=joystick(deadman=True, estop=True)), None, 2)
    out = sup.step(fresh(3, joystick=joystick(deadman=True)), None, 3)
    assert out.state is State.ESTOP
    assert sup.counters.estops == 1  # still the same latch


def test_estop_reset_releases_without_a_joystick() -> None:
    sup = make(require_deadman=False)
    sup.step(fresh(0, joystick=joystick(estop=True)), Command(1.0, 0.0), 0)
    out = sup.step(fresh(PERIOD, joystick=None), Command(1.0, 0.0), PERIOD)
    assert out.state is State.ESTOP
    sup.reset()
    out = sup.step(fresh(2 * PERIOD, joystick=None), Command(1.0, 0.0), 2 * PERIOD)
    assert out.state is State.ARMED


# --- shutdown -------------------------------------------------------------------------------


def test_shutdown_brakes_to_zero_and_latches() -> None:
    sup = make()
    t = drive_up(sup, 3.0)
    out = sup.step(fresh(t + PERIOD, shutdown=True), Command(3.0, 0.0), t + PERIOD)
    t += PERIOD
    assert out.reasons == (Reason.SHUTDOWN,)
    assert out.state is State.STOPPING
    for _ in range(30):
        t += PERIOD
        out = sup.step(fresh(t), Command(3.0, 0.0), t)  # the flag is not repeated
    assert out.reasons == (Reason.SHUTDOWN,)
    assert out.state is State.DISARMED
    assert out.brake
    sup.reset()  # an e-stop reset does not undo a shutdown
    out = sup.step(fresh(t + PERIOD), Command(3.0, 0.0), t + PERIOD)
    assert out.reasons == (Reason.SHUTDOWN,)


def test_counts_steps_and_stops() -> None:
    sup = make()
    t = drive_up(sup, 1.0, steps=10)
    sup.step(fresh(t + PERIOD, joystick=None), Command(1.0, 0.0), t + PERIOD)
    counters = sup.counters
    assert counters.steps == 12  # with the released step of make()
    assert counters.stops == 1


def test_monitored_inputs_by_mode_and_required_devices() -> None:
    cfg = config.from_dict({})
    assert monitored_inputs(cfg, "run") == frozenset(Input)
    assert monitored_inputs(cfg, "collect") == {Input.IMU, Input.VESC}
    no_lidar = config.from_dict({"lidar": {"required": False}, "imu": {"required": False}})
    assert monitored_inputs(no_lidar, "run") == {Input.LOCALIZATION, Input.VESC}
    assert monitored_inputs(no_lidar, "collect") == {Input.VESC}


def test_unplugging_and_replugging_the_gamepad_does_not_release_the_estop() -> None:
    sup = make()
    sup.step(fresh(0, joystick=joystick(estop=True)), None, 0)
    # Lost: the driver publishes an all-released state with no buttons at all.
    sup.step(fresh(1, joystick=JoystickState(1, (), ())), None, 1)
    # Replugged with the deadman held (the kernel's initial state): still latched.
    out = sup.step(fresh(2, joystick=joystick(deadman=True)), Command(1.0, 0.0), 2)
    assert out.state is State.ESTOP
    assert sup.estop_latched
