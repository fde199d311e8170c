"""VescDriver against FakeVesc over a real pty: what only the wire shows (connect, stream,
health detail, brake on stop and on cancel, reconnect after an unplug). The session's rules
(retries, timeouts, the schedule, stale commands, decoder faults) are tested on virtual time
in tests/protocols/test_vesc_machine.py."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator, Callable

import pytest

from automata.ackermann import Ackermann
from automata.bench.wire.devices.fake_vesc import (
    RELEASED,
    FakeVesc,
    MotorCommand,
    MotorState,
)
from automata.config import CarConfig, VescConfig
from automata.drivers.vesc import UNKNOWN, VescDriver
from automata.messages import Odometry
from automata.protocols.vesc import BRAKE_REPEATS, COMMAND_TIMEOUT_S, MotorTarget, SentCommand
from firmware_protocol import vesc

CAR = CarConfig()
ACK = Ackermann(CAR)
STATE = MotorState(
    erpm=5536.0, v_in=11.1, motor_current=2.5, duty=0.1, tachometer=77, temp_fet=41.5
)
WAIT = 5.0  # generous: the machine is shared


def constant(now_ns: int, command: MotorCommand) -> MotorState:
    return STATE


@contextlib.asynccontextmanager
async def powered(tmp_path, firmware=(6, 2), **settings: float) -> AsyncIterator[FakeVesc]:
    # Not a fixture: the lingering-task check runs before fixtures are torn down.
    device = FakeVesc(tmp_path / "vesc", firmware, constant, **settings)
    await device.start()
    try:
        yield device
    finally:
        await device.close()


def driver_for(fake: FakeVesc, **kwargs: object) -> VescDriver:
    return VescDriver(VescConfig(port=str(fake.path)), CAR, **kwargs)  # type: ignore[arg-type]


@contextlib.asynccontextmanager
async def running(driver: VescDriver) -> AsyncIterator[asyncio.Task[None]]:
    task = asyncio.create_task(driver.run())
    try:
        yield task
    finally:
        await driver.stop()
        await asyncio.wait_for(task, WAIT)  # returns: never raises out of its task


async def eventually(predicate: Callable[[], bool], timeout: float = WAIT) -> None:
    async def poll() -> None:
        # Health has no change event to wait on: poll it, under a generous deadline.
        while not predicate():  # noqa: ASYNC110
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout)


async def odometry(driver: VescDriver, predicate: Callable[[Odometry], bool] = lambda o: True):
    async def first() -> Odometry:
        async for odom in driver.topic.subscribe():
            if predicate(odom):
                return odom
        raise AssertionError("unreachable")

    return await asyncio.wait_for(first(), WAIT)


@contextlib.asynccontextmanager
async def commanding(driver: VescDriver, speed: float, curvature: float) -> AsyncIterator[None]:
    """Call set_command at 40 Hz, as the runtime's control loop does."""

    async def loop() -> None:
        while True:
            driver.set_command(speed, curvature)
            await asyncio.sleep(0.025)

    task = asyncio.create_task(loop())
    try:
        yield
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def motor_frames(fake: FakeVesc) -> list[vesc.Message]:
    return [
        r.message
        for r in fake.received
        if isinstance(r.message, vesc.SetRpm | vesc.SetCurrentBrake)
    ]


# --- connect --------------------------------------------------------------------------------


@pytest.mark.parametrize(("firmware", "text"), [((6, 2), "6.02"), ((2, 18), "2.18")])
async def test_handshake_picks_ids_and_layout_of_the_firmware(tmp_path, firmware, text) -> None:
    async with powered(tmp_path, firmware) as fake:
        driver = driver_for(fake)
        async with running(driver), commanding(driver, 1.0, 0.5):
            odom = await odometry(driver)
            await fake.wait_until(lambda: fake.servo is not None and fake.rpm is not None)
            assert driver.health.connected
        assert driver.firmware == fake.firmware
        assert driver.health.detail["firmware"] == text
        if fake.firmware >= (3, 0):
            assert driver.health.detail["hardware"] == "60"
        # Values parsed in the firmware's layout: every field where the fake put it.
        assert (odom.erpm, odom.speed, odom.v_in, odom.fault) == (5536.0, 1.0, 11.1, 0)
        assert (odom.duty, odom.motor_current, odom.tachometer, odom.temp_fet) == (
            0.1,
            2.5,
            77,
            41.5,
        )
        # Commands under the firmware's ids: the servo was heard as a servo, nothing unknown.
        assert fake.servo == pytest.approx(ACK.to_servo(0.5), abs=1e-3)
        assert fake.rpm == 5536
        assert not [name for name in fake.counts if name.startswith("Packet")]
        assert driver.health.error_kinds == {}


async def test_handshake_reads_the_firmware_timeout_and_warns_about_the_defaults(
    tmp_path, caplog
) -> None:
    # The firmware's defaults: 1000 ms, then 0 A (the car coasts on after a SIGKILL).
    caplog.set_level(logging.WARNING, logger="automata.drivers.vesc")
    async with powered(tmp_path, timeout_s=1.0, timeout_brake_current=0.0) as fake:
        driver = driver_for(fake)
        async with running(driver):
            await odometry(driver)
        assert fake.counts["GetAppConf"] == 1
        assert driver.app_conf is not None
        assert (driver.app_conf.timeout_ms, driver.app_conf.timeout_brake_current) == (1000, 0.0)
        detail = driver.health.detail
        assert (detail["timeout_ms"], detail["timeout_brake_current_a"]) == (1000, 0.0)
        warning = detail["timeout_warning"]
        assert isinstance(warning, str)
        assert "1000 ms > 250 ms" in warning
        assert "0 A" in warning
        assert "VESC Tool" in warning
        assert any("1000 ms > 250 ms" in r.getMessage() for r in caplog.records)
        assert driver.health.error_kinds == {}  # a warning, not a device error


async def test_a_short_timeout_with_a_brake_current_raises_no_warning(tmp_path, caplog) -> None:
    caplog.set_level(logging.WARNING, logger="automata.drivers.vesc")
    async with powered(tmp_path, timeout_s=0.2, timeout_brake_current=10.0) as fake:
        driver = driver_for(fake)
        async with running(driver):
            await odometry(driver)
        detail = driver.health.detail
        assert (detail["timeout_ms"], detail["timeout_brake_current_a"]) == (200, 10.0)
        assert "timeout_warning" not in detail
        assert not [r for r in caplog.records if "timeout" in r.getMessage()]


async def test_an_unconfirmed_firmware_is_not_asked_and_says_unknown(tmp_path) -> None:
    async with powered(tmp_path, (3, 6)) as fake:  # no release numbered 3.6: layout unknown
        driver = driver_for(fake)
        async with running(driver), commanding(driver, 1.0, 0.0):
            await odometry(driver)
            await fake.wait_until(lambda: fake.rpm == 5536)  # it drives all the same
        assert fake.counts["GetAppConf"] == 0
        assert not [name for name in fake.counts if name.startswith("Packet")]
        detail = driver.health.detail
        assert (detail["timeout_ms"], detail["timeout_brake_current_a"]) == (UNKNOWN, UNKNOWN)
        assert "3.06 is not confirmed" in str(detail["timeout_warning"])
        assert driver.app_conf is None


async def test_missing_port_is_reported_not_raised(tmp_path) -> None:
    driver = VescDriver(VescConfig(port=str(tmp_path / "absent")), CAR)
    async with running(driver):
        await eventually(lambda: driver.health.error_kinds.get("DeviceNotFound", 0) >= 1)
    assert not driver.health.connected


# --- stream ---------------------------------------------------------------------------------


async def test_commands_and_odometry_stream(tmp_path) -> None:
    async with powered(tmp_path) as fake:
        sent: list[tuple[int, int, float]] = []
        got: list[Odometry] = []
        driver = driver_for(
            fake, on_command_sent=lambda t, erpm, servo: sent.append((t, erpm, servo))
        )
        driver.topic.add_listener(got.append)
        async with running(driver), commanding(driver, 2.0, -0.5):
            await fake.wait_until(lambda: fake.rpm == ACK.to_erpm(2.0))
            await eventually(lambda: len(got) >= 5 and len(sent) >= 5)
            last = driver.last_sent
        assert isinstance(last, SentCommand)
        assert (last.erpm, last.brake) == (ACK.to_erpm(2.0), False)
        assert last.servo == ACK.to_servo(-0.5)
        assert fake.servo == pytest.approx(ACK.to_servo(-0.5), abs=1e-3)
        assert (ACK.to_erpm(2.0), ACK.to_servo(-0.5)) in [(e, s) for _, e, s in sent]
        assert [t for t, _, _ in sent] == sorted(t for t, _, _ in sent)
        assert all(o.speed == 1.0 and o.v_in == 11.1 for o in got)
        stamps = [o.t_host_ns for o in got]
        assert stamps == sorted(stamps)
        assert driver.health.messages >= len(got)
        assert driver.commands_sent == len(sent)


async def test_a_command_reaches_the_pty_in_the_same_loop_iteration(tmp_path) -> None:
    async with powered(tmp_path) as fake:
        # A keepalive at the floor rate (50 ms): a frame that came from it could not be
        # mistaken for the command written at once.
        driver = VescDriver(VescConfig(port=str(fake.path), command_rate_hz=20.0), CAR)
        async with running(driver):
            await eventually(lambda: driver.health.connected)
            sent_before = driver.commands_sent
            t0 = driver.clock()
            driver.set_command(2.0, -0.5)  # no await until the asserts: one loop iteration
            # Written before set_command returned: SentCommand comes only after the write.
            assert driver.commands_sent == sent_before + 1
            last = driver.last_sent
            assert last is not None
            assert last.t_ns >= t0
            assert (last.erpm, last.servo, last.brake) == (
                ACK.to_erpm(2.0),
                ACK.to_servo(-0.5),
                False,
            )
            await fake.wait_until(lambda: fake.rpm == ACK.to_erpm(2.0))
        heard = [r.message for r in fake.received if isinstance(r.message, vesc.SetRpm)]
        assert heard[0] == vesc.SetRpm(ACK.to_erpm(2.0))


async def test_the_keepalive_feeds_the_firmware_when_the_controller_stops_calling(
    tmp_path,
) -> None:
    # The fake's firmware timeout at 200 ms: a keepalive that failed would let it fire.
    async with powered(tmp_path, timeout_s=0.2) as fake:
        driver = driver_for(fake)  # 50 Hz keepalive, stale after COMMAND_TIMEOUT_S
        async with running(driver):
            await eventually(lambda: driver.health.connected)
            await fake.wait_until(lambda: fake.counts["SetCurrentBrake"] > 0)
            timeouts = fake.timeouts
            driver.set_command(1.0, 0.0)  # once: then the controller is gone
            await fake.wait_until(lambda: fake.rpm == 5536)
            rpm_frames = fake.counts["SetRpm"]
            # Stale after COMMAND_TIMEOUT_S: the keepalive then resends the brake.
            await fake.wait_until(lambda: fake.command == MotorCommand("brake", 20.0), timeout=WAIT)
            brakes = fake.counts["SetCurrentBrake"]
            await fake.wait_until(lambda: fake.counts["SetCurrentBrake"] >= brakes + 3)
            assert fake.timeouts == timeouts  # fed all along: never timed out
            assert fake.command == MotorCommand("brake", 20.0)
        # One command given, the keepalive repeated it until it went stale.
        assert fake.counts["SetRpm"] > rpm_frames + 5
        assert driver.health.error_kinds["stale_command"] == 1


async def test_fault_code_is_surfaced(tmp_path) -> None:
    async with powered(tmp_path) as fake:
        driver = driver_for(fake)
        async with running(driver):
            await odometry(driver)
            fake.set_fault(vesc.FaultCode.ABS_OVER_CURRENT)
            odom = await odometry(driver, lambda o: o.fault != 0)
            await odometry(driver)
            await odometry(driver)
            assert odom.fault == 4
            assert driver.health.detail["fault"] == "ABS_OVER_CURRENT"
            assert driver.health.error_kinds["fault_ABS_OVER_CURRENT"] == 1  # once, not per reply
            fake.set_fault(None)
            await odometry(driver, lambda o: o.fault == 0)
            assert driver.health.detail["fault"] == "NONE"


# --- commands, without a port ---------------------------------------------------------------


def test_set_command_is_judged_on_the_injected_clock() -> None:
    now = 123_000_000_000
    driver = VescDriver(VescConfig(), CAR, clock=lambda: now)
    driver.set_command(1.0, 0.5)
    timeout_ns = round(COMMAND_TIMEOUT_S * 1e9)
    assert driver.commands.target == MotorTarget(
        ACK.to_erpm(1.0), ACK.to_servo(0.5), brake=False, stale_at=now + timeout_ns
    )
    driver.set_command(0.0, 0.8)  # a stop: the brake, steering obeyed, never stale
    assert driver.commands.target == MotorTarget(0, ACK.to_servo(0.8), brake=True)


def test_non_finite_command_brakes_and_is_counted() -> None:
    driver = VescDriver(VescConfig(), CAR, clock=lambda: 0)
    driver.set_command(1.0, 0.5)
    driver.set_command(math.nan, 0.0)
    assert driver.commands.target == MotorTarget(0, ACK.to_servo(0.5), brake=True)
    driver.set_command(1.0, math.inf)
    assert driver.health.error_kinds["non_finite_command"] == 2
    assert driver.commands.target.brake


# --- brake on stop --------------------------------------------------------------------------


async def test_stop_brakes_then_goes_silent_and_the_firmware_releases(tmp_path) -> None:
    async with powered(tmp_path, timeout_s=0.2) as fake:  # a short firmware timeout: less wait
        driver = driver_for(fake)
        task = asyncio.create_task(driver.run())
        async with commanding(driver, 1.0, 0.0):
            await fake.wait_until(lambda: fake.rpm == 5536)
            await driver.stop()
        await asyncio.wait_for(task, WAIT)
        await fake.wait_until(lambda: fake.command == MotorCommand("brake", 20.0))
        heard = len(fake.received)
        motor = motor_frames(fake)
        # The last scheduled command, then the brake BRAKE_REPEATS times back to back.
        assert motor[-BRAKE_REPEATS:] == [vesc.SetCurrentBrake(20.0)] * BRAKE_REPEATS
        assert motor[-BRAKE_REPEATS - 1] == vesc.SetRpm(5536)
        assert driver.last_sent is not None
        assert driver.last_sent.brake
        await fake.wait_until(lambda: fake.timed_out, timeout=WAIT)
        assert fake.command == RELEASED
        assert len(fake.received) == heard  # nothing was sent after the brake


async def test_cancelling_run_also_brakes(tmp_path) -> None:
    async with powered(tmp_path) as fake:
        driver = driver_for(fake)
        task = asyncio.create_task(driver.run())
        async with commanding(driver, 1.0, 0.0):
            await fake.wait_until(lambda: fake.rpm == 5536)
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
        await fake.wait_until(lambda: fake.command == MotorCommand("brake", 20.0))
        assert motor_frames(fake)[-BRAKE_REPEATS:] == [vesc.SetCurrentBrake(20.0)] * BRAKE_REPEATS


async def test_stop_before_run_and_run_after_stop_return_at_once() -> None:
    driver = VescDriver(VescConfig(port="/nonexistent/vesc"), CAR)
    await driver.stop()
    await asyncio.wait_for(driver.run(), WAIT)


# --- reconnect ------------------------------------------------------------------------------


async def test_unplug_then_replug_recovers_by_itself(tmp_path) -> None:
    async with powered(tmp_path) as fake:
        driver = driver_for(fake)
        async with running(driver) as task, commanding(driver, 1.0, 0.0):
            await odometry(driver)
            await fake.unplug()
            await eventually(lambda: not driver.health.connected)
            await asyncio.sleep(0.2)  # the driver retries against a missing path meanwhile
            await fake.replug()
            unplugged_at = fake.clock()
            odom = await odometry(driver, lambda o: o.t_host_ns > unplugged_at)
            await fake.wait_until(
                lambda: fake.rpm_t_ns is not None and fake.rpm_t_ns > unplugged_at
            )
            assert odom.speed == 1.0
            assert not task.done()
        kinds = driver.health.error_kinds
        assert kinds.get("LinkLost", 0) >= 1
        assert driver.health.reconnects >= 1
        assert fake.counts["GetFwVersion"] >= 2  # a new session: a new handshake
