"""Vn100Driver against FakeVn100 over a real pty: what only the wire shows (the configure
sequence the fake accepts, the stream, ASCII mode, garbage, stall and unplug reconnects,
cancel). The session's logic (each step's timeout and refusal, stamps, gaps, the rate, the
faults) is tested on virtual time in tests/protocols/test_vn100_machine.py."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import struct
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import pytest

from automata.bench.wire.devices.fake_vn100 import FakeVn100, HeldReading
from automata.config import ImuConfig
from automata.drivers.session_loop import emit
from automata.drivers.vn100 import Vn100Driver
from automata.messages import ImuSample
from automata.protocols.vn100 import Vn100Session
from firmware_protocol import vn100 as vn

TIMEOUT = 5.0
PERIOD_NS = 5_000_000  # 200 Hz
HANDSHAKE = [
    b"$VNASY,0*4F\r\n",
    b"$VNWRG,06,0*6C\r\n",
    b"$VNRRG,01*72\r\n",
    b"$VNWRG,75,1,4,01,0121*72\r\n",  # the golden 200 Hz configuration of PROTOCOLS.md
    b"$VNRRG,75*71\r\n",
    b"$VNASY,1*4E\r\n",
]
Vec3 = tuple[float, float, float]


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def wave(t_ns: int) -> tuple[Vec3, Vec3]:
    """A source whose every value depends on the sample time: a stale or mixed-up sample shows."""
    s = t_ns * 1e-9
    return (
        (0.3 * math.sin(5 * s), 0.2 * math.cos(3 * s), -9.81 + 0.1 * math.sin(7 * s)),
        (0.01 * math.cos(2 * s), -0.02, 0.5 * math.sin(s)),
    )


def matches_source(fake: FakeVn100, s: ImuSample) -> bool:
    assert s.t_sensor_ns is not None
    accel, gyro = wave(fake.host_time_ns(s.t_sensor_ns))
    return s.accel == tuple(map(f32, accel)) and s.gyro == tuple(map(f32, gyro))


@contextlib.asynccontextmanager
async def running(
    tmp_path: Path, fake_kw: dict[str, object] | None = None, **cfg_kw: object
) -> AsyncIterator[tuple[FakeVn100, Vn100Driver]]:
    fake = FakeVn100(tmp_path / "vn100", **(fake_kw or {}))  # type: ignore[arg-type]
    await fake.start()
    driver = Vn100Driver(ImuConfig(port=str(fake.path), **cfg_kw))  # type: ignore[arg-type]
    task = asyncio.create_task(driver.run())
    try:
        yield fake, driver
        assert not task.done()  # run() never returns or raises on its own
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await fake.close()


async def until(cond: Callable[[], bool], timeout: float = TIMEOUT) -> None:
    async def go() -> None:
        # Health has no change event to wait on: poll it, under a generous deadline.
        while not cond():  # noqa: ASYNC110
            await asyncio.sleep(0.005)

    await asyncio.wait_for(go(), timeout)


async def take(
    driver: Vn100Driver,
    n: int,
    pred: Callable[[ImuSample], bool] = lambda s: True,
    timeout: float = TIMEOUT,
) -> list[ImuSample]:
    """The next ``n`` samples published that satisfy ``pred``."""

    async def go() -> list[ImuSample]:
        out: list[ImuSample] = []
        async for s in driver.topic.subscribe():
            if pred(s):
                out.append(s)
                if len(out) == n:
                    break
        return out

    return await asyncio.wait_for(go(), timeout)


def contains(seq: list[bytes], sub: list[bytes]) -> int:
    """How many times ``sub`` occurs in ``seq`` as a contiguous run."""
    return sum(seq[i : i + len(sub)] == sub for i in range(len(seq) - len(sub) + 1))


# --- over the pty ---------------------------------------------------------------------------


async def test_handshake_then_steady_200hz_stream_of_the_source_values(tmp_path: Path) -> None:
    async with running(tmp_path, {"source": wave}) as (fake, driver):
        await until(lambda: driver.health.connected)
        assert list(fake.received)[:6] == HANDSHAKE
        assert driver.health.detail["model"] == "VN-100T-CR"
        assert fake.settings.binary[0] == driver.output
        samples = await take(driver, 40)
        assert all(matches_source(fake, s) for s in samples)
        hosts = [s.t_host_ns for s in samples]
        assert all(b > a for a, b in itertools.pairwise(hosts))
        sensor = [s.t_sensor_ns or 0 for s in samples]
        assert all(b - a == PERIOD_NS for a, b in itertools.pairwise(sensor))
        assert "gap" not in driver.health.error_kinds
        # Host stamps are receipt times: never in the future, never far behind.
        assert samples[-1].t_host_ns <= time.monotonic_ns()
        snap = driver.health.snapshot(time.monotonic_ns())
        assert snap.connected
        assert snap.detail["rate_low"] is False
        assert snap.detail["output"] == "1,4,01,0121"


async def test_at_rest_the_body_frame_reads_gravity_as_minus_z(tmp_path: Path) -> None:
    async with running(tmp_path) as (_, driver):
        samples = await take(driver, 40)
        n = len(samples)
        mean_a = [sum(s.accel[i] for s in samples) / n for i in range(3)]
        mean_g = [sum(s.gyro[i] for s in samples) / n for i in range(3)]
        assert mean_a[2] == pytest.approx(-9.81, abs=0.05)
        assert mean_a[0] == pytest.approx(0.0, abs=0.05)
        assert mean_a[1] == pytest.approx(0.0, abs=0.05)
        assert max(map(abs, mean_g)) < 0.005


async def test_ascii_mode_reads_the_booted_sensor_without_configuring_it(tmp_path: Path) -> None:
    held = HeldReading((0.125, -0.25, -9.81), (0.001234, -0.5, 0.25))
    async with running(tmp_path, {"source": held}, mode="ascii", rate_hz=40) as (fake, driver):
        samples = await take(driver, 4)
        assert list(fake.received) == []  # nothing was sent to the sensor
        assert driver.health.connected
        assert all(s.t_sensor_ns is None for s in samples)
        assert all(s.accel == (0.125, -0.25, -9.81) for s in samples)
        assert all(s.gyro == (0.001234, -0.5, 0.25) for s in samples)
        held.set((1.5, 0.0, -9.0), (0.0, 0.0, -0.75))  # the mocked car turns
        turned = await take(driver, 2, lambda s: s.gyro[2] == -0.75)
        assert turned[0].accel == (1.5, 0.0, -9.0)
        hosts = [s.t_host_ns for s in [*samples, *turned]]
        assert all(b > a for a, b in itertools.pairwise(hosts))
        assert fake.settings.ascii_rate_hz == 40
        assert fake.settings.binary[0] is None


async def test_stall_reconnects_and_reconfigures(tmp_path: Path) -> None:
    async with running(tmp_path, {"source": wave}) as (fake, driver):
        await take(driver, 5)
        fake.stall()
        await until(lambda: driver.health.error_kinds["DeviceTimeout"] >= 1)
        assert not driver.health.connected
        fake.resume()
        after = await take(driver, 20)
        assert all(matches_source(fake, s) for s in after)
        assert driver.health.connected
        assert driver.health.reconnects >= 1
        # The whole handshake ran again after the stall.
        assert contains(list(fake.received), HANDSHAKE) >= 2


async def test_garbage_and_bit_flips_are_counted_and_never_yielded(tmp_path: Path) -> None:
    async with running(tmp_path, {"source": wave}) as (fake, driver):
        await take(driver, 5)
        got: list[ImuSample] = []
        driver.topic.add_listener(got.append)
        fake.garbage(300)
        fake.flip_bits(5)
        await until(lambda: fake.bits_flipped == 5)
        after = await take(driver, 20)
        assert got
        assert all(matches_source(fake, s) for s in got)
        kinds = driver.health.error_kinds
        assert kinds["garbage"] + kinds["bad_crc"] >= 1
        assert kinds["gap"] >= 1  # the damaged packets are missing, and that is reported
        assert driver.health.connected
        assert after


async def test_unplug_then_replug_recovers_and_reconfigures(tmp_path: Path) -> None:
    async with running(tmp_path) as (fake, driver):
        before = await take(driver, 5)
        await fake.unplug()
        await until(lambda: driver.health.error_kinds["LinkLost"] >= 1)
        assert not driver.health.connected
        await until(lambda: driver.health.error_kinds["DeviceNotFound"] >= 1)  # still gone
        replugging = time.monotonic_ns()
        await fake.replug()  # boots again with factory defaults: VNYMR, no binary output
        replugged = time.monotonic_ns()
        fresh = await take(driver, 5, lambda s: s.t_host_ns > replugged)
        assert fake.boots == 2
        assert fake.settings.binary[0] == driver.output
        # Configured from scratch on each boot: the whole handshake twice.
        assert contains(list(fake.received), HANDSHAKE) == 2
        assert driver.health.connected
        assert driver.health.reconnects >= 1
        # The sensor clock restarted with the boot (the driver does not mind).
        # TimeStartup counts from the new boot, so it is no more than the time since the
        # replug began (the first boot's clock would be ahead by the whole first session).
        assert fresh[0].t_sensor_ns is not None
        assert fresh[0].t_sensor_ns <= time.monotonic_ns() - replugging
        assert fresh[0].t_host_ns > before[-1].t_host_ns


async def test_cancel_always_stops_the_driver(tmp_path: Path) -> None:
    fake = FakeVn100(tmp_path / "vn100")
    await fake.start()
    try:
        for _ in range(10):
            driver = Vn100Driver(ImuConfig(port=str(fake.path)))
            task = asyncio.create_task(driver.run())
            await take(driver, 3)
            task.cancel()
            done, _ = await asyncio.wait({task}, timeout=TIMEOUT)
            assert task in done
            assert task.cancelled()
    finally:
        await fake.close()


async def test_vnerr_in_the_handshake_is_a_handshake_error_with_its_meaning(
    tmp_path: Path,
) -> None:
    fake_kw: dict[str, object] = {}
    async with running(tmp_path, fake_kw) as (fake, driver):
        fake.refuse(75, 7)
        await until(lambda: driver.health.error_kinds["HandshakeError"] >= 1)
        assert "invalid parameter" in (driver.health.last_error or "")
        assert "configure binary output 1" in (driver.health.last_error or "")
        assert not driver.health.connected
        assert driver.topic.published == 0
        fake.refuse(75, None)
        await take(driver, 5)
        assert driver.health.connected


# --- the machine's events into health and the topic (no pty) --------------------------------


class Written:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> None:
        self.data += data

    async def read(self) -> bytes:
        raise AssertionError("not read")

    async def read_within(self, timeout_s: float) -> bytes | None:
        raise AssertionError("not read")


def packet(t_sensor_ns: int) -> bytes:
    return vn.encode_binary(
        Vn100Driver(ImuConfig()).output or [],
        {
            vn.CommonField.TIME_STARTUP: t_sensor_ns,
            vn.CommonField.ACCEL: (0.0, 0.0, -9.81),
            vn.CommonField.ANGULAR_RATE: (0.0, 0.0, 0.0),
        },
    )


def configured(driver: Vn100Driver, machine: Vn100Session, link: Written, t: int) -> None:
    """Run ``machine`` through the configure sequence with the sensor's replies at ``t``."""
    out = driver.output
    assert out is not None
    replies = [
        vn.pause_async(),  # VNASY and VNWRG are echoed as sent
        vn.write_ascii_output_type(vn.AsciiOutput.OFF),
        vn.encode_register_reply(vn.RegisterReply("RRG", 1, ("VN-100T-CR",))),
        vn.write_binary_output(1, out),
        vn.encode_register_reply(vn.RegisterReply("RRG", 75, out.register_values())),
        vn.resume_async(),
    ]
    emit(machine.start(t), link, driver.health, driver.handle, t)
    emit(machine.receive(b"".join(replies), t), link, driver.health, driver.handle, t)


def test_session_events_become_health_and_samples_as_before() -> None:
    driver = Vn100Driver(ImuConfig())
    got: list[ImuSample] = []
    driver.topic.add_listener(got.append)
    link = Written()
    machine = driver.session()
    configured(driver, machine, link, 0)
    assert link.data == b"".join(HANDSHAKE)
    assert driver.health.connected
    assert driver.health.detail["model"] == "VN-100T-CR"
    bad = bytearray(packet(PERIOD_NS))
    bad[12] ^= 0x10
    data = b"\x00" + packet(0) + bytes(bad) + packet(6 * PERIOD_NS)
    emit(machine.receive(data, 1_000), link, driver.health, driver.handle, 1_000)
    assert [s.t_sensor_ns for s in got] == [0, 6 * PERIOD_NS]
    kinds = driver.health.error_kinds
    assert kinds["bad_crc"] == 1
    assert kinds["garbage"] == 1
    assert kinds["gap"] == 1
    assert driver.health.detail["missed_packets"] == 5
    assert driver.health.messages == 2
    # A reconnect at once: the second session counts its gaps on top, and its back-dated
    # samples still stamp after the first one's.
    machine = driver.session()
    configured(driver, machine, link, 1_000)
    out = machine.receive(packet(0) + packet(3 * PERIOD_NS), 1_000)
    emit(out, link, driver.health, driver.handle, 1_000)
    assert driver.health.detail["missed_packets"] == 7
    assert [s.t_host_ns for s in got[2:]] == [1_001, 1_002]


def test_the_rate_and_its_flag_reach_health() -> None:
    driver = Vn100Driver(ImuConfig(rate_hz=200))
    link = Written()
    machine = driver.session()
    configured(driver, machine, link, 0)
    for k in range(150):  # 100 Hz
        t = 1_000_000_000 + k * 10_000_000
        emit(machine.receive(packet(k * PERIOD_NS), t), link, driver.health, driver.handle, t)
    assert driver.health.detail["rate_low"] is True
    assert driver.health.detail["measured_rate_hz"] == 101.0  # the second holds both ends
    assert driver.health.error_kinds["rate_low"] == 1


def test_a_rate_800hz_cannot_divide_is_refused_at_construction() -> None:
    with pytest.raises(ValueError, match="800"):
        Vn100Driver(ImuConfig(rate_hz=300))
