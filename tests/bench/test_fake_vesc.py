"""FakeVesc over a real pty, spoken to with the codec: replies, ids, the command timeout, faults."""

from __future__ import annotations

import asyncio
import contextlib
import os
import tty
from collections.abc import AsyncIterator
from pathlib import Path

import pytest

from automata.bench.wire.devices.fake_vesc import (
    RELEASED,
    FakeVesc,
    FirstOrderMotor,
    MotorCommand,
    MotorState,
)
from automata.messages import Odometry
from firmware_protocol import vesc

STATE = MotorState(
    erpm=5536.0,
    v_in=11.1,
    motor_current=3.25,
    input_current=1.5,
    duty=0.25,
    tachometer=1234,
    tachometer_abs=2345,
    fault=0,
    temp_fet=41.5,
    temp_motor=52.5,
)


def constant(now_ns: int, command: MotorCommand) -> MotorState:
    return STATE


class ManualClock:
    """A virtual clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 1_000_000_000

    def __call__(self) -> int:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += round(seconds * 1e9)


class Host:
    """The driver's side of the pty, kept minimal: raw mode (VMIN=1), non-blocking reads."""

    def __init__(self, path: Path, firmware: vesc.Firmware) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.firmware = firmware
        self.decoder = vesc.Decoder("host", firmware)
        self.pending: list[vesc.Message] = []

    def close(self) -> None:
        os.close(self.fd)

    def send(self, *msgs: vesc.Message, firmware: vesc.Firmware | None = None) -> None:
        fw = self.firmware if firmware is None else firmware
        os.write(self.fd, b"".join(vesc.encode(m, fw) for m in msgs))

    async def reply(self, timeout: float = 5.0) -> vesc.Message:
        async def wait() -> vesc.Message:
            loop = asyncio.get_running_loop()
            while not self.pending:
                fut: asyncio.Future[None] = loop.create_future()
                loop.add_reader(self.fd, _wake, fut)
                try:
                    await fut
                finally:
                    loop.remove_reader(self.fd)
                with contextlib.suppress(BlockingIOError):
                    self.pending += self.decoder.feed(os.read(self.fd, 4096))
            return self.pending.pop(0)

        return await asyncio.wait_for(wait(), timeout)

    async def values(self) -> vesc.Values:
        self.send(vesc.GetValues())
        msg = await self.reply()
        assert isinstance(msg, vesc.Values)
        return msg


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


@contextlib.asynccontextmanager
async def running(fake: FakeVesc) -> AsyncIterator[Host]:
    await fake.start()
    host = Host(fake.path, fake.firmware)
    try:
        yield host
    finally:
        host.close()
        await fake.close()


@pytest.mark.parametrize("firmware", [(6, 2), (5, 3), (5, 2), (3, 40), (3, 6), (2, 18)])
async def test_answers_in_the_layout_of_its_firmware(tmp_path, firmware) -> None:
    fake = FakeVesc(tmp_path / "vesc", firmware, constant, hardware_name="410")
    async with running(fake) as host:
        host.send(vesc.GetFwVersion())
        fw = await host.reply()
        assert isinstance(fw, vesc.FwVersion)
        assert fw.version == firmware
        assert fw.hardware_name == (None if firmware < (3, 0) else "410")

        values = await host.values()
        assert (values.rpm, values.v_in, values.duty) == (5536, 11.1, 0.25)
        assert (values.tachometer, values.tachometer_abs, values.fault) == (1234, 2345, 0)
        assert values.avg_motor_current == 3.25
        if firmware < (3, 7):
            assert values.temp_fet is None
            assert values.temp_mos == (41.5,) * 6
        else:
            assert (values.temp_fet, values.temp_motor) == (41.5, 52.5)
        # The status byte exists from 5.03; the timer has not fired (just booted).
        assert values.status == (0 if firmware >= (5, 3) else None)
    assert fake.counts["GetFwVersion"] == 1
    assert fake.counts["GetValues"] == 1
    assert fake.replies == 2


async def test_commands_are_heard_under_the_ids_of_its_firmware(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (2, 18), constant)
    async with running(fake) as host:
        host.send(vesc.SetServoPos(0.75), firmware=(6, 0))  # id 12: not a 2.x servo command
        host.send(vesc.SetRpm(-4614), vesc.SetServoPos(0.25))
        await fake.wait_until(lambda: fake.servo is not None and fake.rpm is not None)
    assert fake.servo == 0.25
    assert fake.rpm == -4614
    assert fake.command == MotorCommand("rpm", -4614)
    assert fake.counts["Packet(12)"] == 1
    assert [type(r.message).__name__ for r in fake.received] == ["Packet", "SetRpm", "SetServoPos"]
    assert fake.rpm_t_ns is not None
    assert fake.servo_t_ns is not None
    assert fake.rpm_t_ns <= fake.servo_t_ns


async def test_listener_sees_every_frame(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", motor=constant)
    heard: list[str] = []
    fake.add_listener(lambda r: heard.append(type(r.message).__name__))
    async with running(fake) as host:
        host.send(vesc.Alive(), vesc.SetCurrentBrake(20.0), vesc.GetValues())
        await fake.wait_until(lambda: len(heard) == 3)
    assert heard == ["Alive", "SetCurrentBrake", "GetValues"]


# --- the command timeout, on a virtual clock: exact boundaries ------------------------------


async def test_servo_and_get_values_do_not_reset_the_timeout(tmp_path) -> None:
    clock = ManualClock()
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant, clock=clock)
    async with running(fake) as host:
        host.send(vesc.SetRpm(3000))
        await fake.wait_until(lambda: fake.rpm == 3000)
        for _ in range(9):
            clock.advance(0.111)  # 0.999 s in all
            host.send(vesc.SetServoPos(0.4), vesc.GetFwVersion())
            assert isinstance(await host.reply(), vesc.FwVersion)
            assert (await host.values()).status == 0
        assert not fake.timed_out
        assert fake.command == MotorCommand("rpm", 3000)

        clock.advance(0.001)  # 1000 ms after the last SET_RPM
        assert fake.timed_out
        assert fake.command == RELEASED  # timeout_brake_current 0: the motor coasts
        values = await host.values()
        assert values.status == 1
        assert values.timeout_active is True
        await fake.wait_until(lambda: fake.timeouts == 1)


FEEDERS = [
    vesc.Alive(),
    vesc.SetRpm(0),
    vesc.SetCurrentBrake(5.0),
    vesc.SetDuty(0.1),
    vesc.SetCurrent(1.0),
    vesc.SetPos(10.0),
    vesc.Packet(10, b"\x00\x00\x13\x88"),  # SET_HANDBRAKE 5 A
    vesc.Packet(84, b"\x00\x00\xc3\x50"),  # SET_CURRENT_REL 0.5
]


@pytest.mark.parametrize("feeder", FEEDERS, ids=lambda m: type(m).__name__)
async def test_setters_and_alive_reset_the_timeout(tmp_path, feeder) -> None:
    clock = ManualClock()
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant, clock=clock)
    async with running(fake) as host:
        host.send(vesc.SetRpm(3000))
        await fake.wait_until(lambda: fake.rpm == 3000)
        clock.advance(0.9)
        host.send(feeder)
        await fake.wait_until(lambda: len(fake.received) == 2)
        clock.advance(0.999)  # 1.899 s after SET_RPM, 0.999 s after the feeder
        assert not fake.timed_out
        assert (await host.values()).status == 0
        clock.advance(0.001)
        assert fake.timed_out
        assert (await host.values()).status == 1
    assert fake.timeouts == 1


async def test_commands_of_each_kind(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant)
    async with running(fake) as host:
        for msg, expected in [
            (vesc.SetDuty(0.1), MotorCommand("duty", 0.1)),
            (vesc.SetCurrent(2.0), MotorCommand("current", 2.0)),
            (vesc.SetPos(10.0), MotorCommand("pos", 10.0)),
            (FEEDERS[6], MotorCommand("handbrake", 5.0)),
            (FEEDERS[7], MotorCommand("current_rel", 0.5)),
            (vesc.SetCurrentBrake(20.0), MotorCommand("brake", 20.0)),
        ]:
            host.send(msg)
            await fake.wait_until(lambda expected=expected: fake.command == expected)


async def test_alive_after_a_timeout_does_not_bring_the_command_back(tmp_path) -> None:
    clock = ManualClock()
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant, clock=clock)
    async with running(fake) as host:
        host.send(vesc.SetRpm(3000))
        await fake.wait_until(lambda: fake.rpm == 3000)
        clock.advance(1.5)
        host.send(vesc.Alive())
        await fake.wait_until(lambda: fake.counts["Alive"] == 1)
        assert not fake.timed_out
        assert fake.command == RELEASED
        assert fake.timeouts == 1
        host.send(vesc.SetRpm(2000))
        await fake.wait_until(lambda: fake.command == MotorCommand("rpm", 2000))


async def test_timeout_brake_current_and_boot(tmp_path) -> None:
    clock = ManualClock()
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant, clock=clock, timeout_brake_current=3.0)
    async with running(fake) as host:
        assert not fake.timed_out
        clock.advance(1.0)  # nothing commanded since boot: the timer runs from start()
        assert fake.timed_out
        assert fake.command == MotorCommand("brake", 3.0)
        await fake.wait_until(lambda: fake.timeouts == 1)
        host.send(vesc.SetRpm(100))
        await fake.wait_until(lambda: fake.command == MotorCommand("rpm", 100))


@pytest.mark.parametrize(
    ("firmware", "length", "signature"),
    [((6, 2), 494, 486_554_156), ((3, 40), 166, None), ((3, 7), 126, None), ((2, 18), 126, None)],
)
async def test_get_appconf_reports_the_timeout_it_enforces(
    tmp_path, firmware, length, signature
) -> None:
    clock = ManualClock()
    fake = FakeVesc(
        tmp_path / "vesc",
        firmware,
        constant,
        timeout_s=0.2,
        timeout_brake_current=12.5,
        clock=clock,
    )
    async with running(fake) as host:
        host.send(vesc.GetAppConf())
        reply = await host.reply()
        # The prefix (14 bytes with a signature, else 10), then zeros to the real length.
        rest = bytes(length - (14 if signature is not None else 10))
        assert reply == vesc.AppConfTimeout(200, 12.5, 0, signature, rest)
        host.send(vesc.SetRpm(100))
        await fake.wait_until(lambda: fake.rpm == 100)
        clock.advance(0.2)  # what it reported is what it does
        assert fake.command == MotorCommand("brake", 12.5)
        assert fake.timed_out
    assert fake.counts["GetAppConf"] == 1


async def test_get_appconf_goes_unanswered_where_the_layout_is_unconfirmed(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (3, 6), constant)
    async with running(fake) as host:
        host.send(vesc.GetAppConf(), firmware=(3, 7))  # id 17: 3.6 is no confirmed release
        host.send(vesc.GetFwVersion())
        assert isinstance(await host.reply(), vesc.FwVersion)
    assert fake.counts["Packet(17)"] == 1
    assert fake.replies == 1


async def test_old_firmware_does_not_take_84_or_10_for_setters(tmp_path) -> None:
    clock = ManualClock()
    fake = FakeVesc(tmp_path / "vesc", (3, 6), constant, clock=clock)
    async with running(fake) as host:
        host.send(vesc.SetRpm(3000))
        await fake.wait_until(lambda: fake.rpm == 3000)
        clock.advance(0.9)
        host.send(FEEDERS[6], FEEDERS[7])
        await fake.wait_until(lambda: len(fake.received) == 3)
        clock.advance(0.1)
        assert fake.timed_out


async def test_real_time_timeout_fires_by_itself(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant, timeout_s=0.2)
    async with running(fake) as host:
        host.send(vesc.SetRpm(3000))
        await fake.wait_until(lambda: fake.timeouts == 1, timeout=5)
        assert fake.command == RELEASED


# --- faults --------------------------------------------------------------------------------


async def test_stall_and_resume(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant)
    async with running(fake) as host:
        fake.stall()
        host.send(vesc.GetValues(), vesc.SetRpm(7))
        await fake.wait_until(lambda: fake.rpm == 7)  # still obeys
        with pytest.raises(asyncio.TimeoutError):
            await host.reply(timeout=0.3)
        fake.resume()
        assert (await host.values()).rpm == 5536


async def test_bit_flips_are_caught_by_the_crc_and_replies_recover(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant)
    async with running(fake) as host:
        fake.flip_bits(3)
        host.send(vesc.GetValues(), vesc.GetValues(), vesc.GetValues())
        await fake.wait_until(lambda: fake.replies == 3)
        values = await host.values()
        assert values.rpm == 5536
        assert host.pending == []  # none of the three corrupted replies was decoded
        stats = host.decoder.stats
        assert stats.rejects["bad_crc"] + stats.rejects["bad_frame"] >= 3
        assert stats.messages == 1


async def test_garbage_then_a_good_reply(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant)
    async with running(fake) as host:
        garbage = fake.inject_garbage(300)
        assert len(garbage) == 300
        values = await host.values()
        assert values.v_in == 11.1
        assert host.decoder.stats.dropped_bytes > 0


async def test_set_fault(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant)
    async with running(fake) as host:
        fake.set_fault(vesc.FaultCode.ABS_OVER_CURRENT)
        assert (await host.values()).fault_name == "ABS_OVER_CURRENT"
        fake.set_fault(None)
        assert (await host.values()).fault == 0


async def test_unplug_and_replug_at_the_same_path(tmp_path) -> None:
    fake = FakeVesc(tmp_path / "vesc", (6, 2), constant)
    async with running(fake) as host:
        host.send(vesc.SetServoPos(0.3))
        await fake.wait_until(lambda: fake.servo == 0.3)
        await fake.unplug()
        assert not fake.path.exists()
        assert not fake.plugged
        assert fake.stats is None
        try:  # the other end is gone: EIO, or end of file once the tty is hung up
            gone = os.read(host.fd, 100) == b""
        except OSError:
            gone = True
        assert gone
        await fake.replug()
        assert fake.path.exists()
        again = Host(fake.path, (6, 2))
        try:
            assert (await again.values()).rpm == 5536
        finally:
            again.close()
        assert fake.servo == 0.3  # the device kept running


# --- the motor models ----------------------------------------------------------------------


def test_first_order_motor_follows_and_coasts() -> None:
    motor = FirstOrderMotor(tau_s=0.1, coast_tau_s=1.0)
    t = 0
    motor(t, MotorCommand("rpm", 10_000))
    for _ in range(100):  # 1 s = 10 time constants
        t += 10_000_000
        s = motor(t, MotorCommand("rpm", 10_000))
    assert s.erpm == pytest.approx(10_000, rel=1e-3)
    assert s.duty == pytest.approx(10_000 / 60_000, rel=1e-3)
    # ~ integral of ERPM over 1 s, 6 steps per electrical revolution
    assert 0.8 * 10_000 / 60 * 6 < s.tachometer < 10_000 / 60 * 6
    t += 100_000_000
    coasting = motor(t, RELEASED)
    assert coasting.erpm == pytest.approx(10_000 * 0.905, rel=1e-2)  # exp(-0.1 / 1.0)
    braked = FirstOrderMotor(erpm=10_000.0, _last_ns=0)(100_000_000, MotorCommand("brake", 20))
    assert braked.erpm == pytest.approx(10_000 * 0.368, rel=1e-2)  # exp(-0.1 / 0.1)
    assert braked.motor_current < 0


def test_motor_state_from_odometry() -> None:
    odom = Odometry(
        1, 1.0, 5536.0, 11.1, 4, duty=0.1, motor_current=2.0, tachometer=-50, temp_fet=40.0
    )
    s = MotorState.from_odometry(odom)
    assert (s.erpm, s.v_in, s.fault, s.duty, s.motor_current) == (5536.0, 11.1, 4, 0.1, 2.0)
    assert (s.tachometer, s.tachometer_abs, s.temp_fet) == (-50, 50, 40.0)
