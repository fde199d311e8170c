"""Vn100Driver against FakeVn100 over a real pty: handshake, streaming, every fault."""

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

from automata.bench.devices.fake_vn100 import FakeVn100, HeldReading
from automata.config import ImuConfig
from automata.drivers.vn100 import Vn100Driver
from automata.messages import ImuSample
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


async def for_seconds(driver: Vn100Driver, seconds: float) -> list[ImuSample]:
    """Every sample published over ``seconds`` of host time."""
    out: list[ImuSample] = []
    end = time.monotonic_ns() + int(seconds * 1e9)

    async def go() -> None:
        async for s in driver.topic.subscribe():
            out.append(s)

    with contextlib.suppress(asyncio.TimeoutError):
        await asyncio.wait_for(go(), (end - time.monotonic_ns()) / 1e9)
    return out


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
        samples = await for_seconds(driver, 1.0)
        assert 120 <= len(samples) <= 280  # 200 Hz, generously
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
        assert 120 <= snap.rate_hz <= 280
        assert snap.detail["rate_low"] is False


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


async def test_dropped_packets_are_a_gap_of_their_size(tmp_path: Path) -> None:
    async with running(tmp_path) as (fake, driver):
        await take(driver, 5)
        watching = asyncio.ensure_future(
            take(driver, 1, lambda s: "gap" in driver.health.error_kinds)
        )
        assert driver.topic.latest is not None
        got = [driver.topic.latest]
        driver.topic.add_listener(got.append)
        fake.drop(10)
        await watching
        steps = [b.t_sensor_ns - a.t_sensor_ns for a, b in itertools.pairwise(got)]  # type: ignore[operator]
        assert 11 * PERIOD_NS in steps  # one step over the 10 missing
        assert driver.health.detail["missed_packets"] >= 10
        assert driver.health.error_kinds["gap"] >= 1
        assert driver.health.connected  # a gap is reported, not a reason to reconnect


async def test_a_slow_sensor_is_flagged_rate_low(tmp_path: Path) -> None:
    async with running(tmp_path) as (fake, driver):
        await take(driver, 1)
        fake.slow(2.0)  # 100 Hz, each packet still one period of sensor time
        await until(lambda: driver.health.detail["rate_low"] is True)
        assert driver.health.error_kinds["rate_low"] == 1
        assert "gap" not in driver.health.error_kinds
        assert 70 <= float(str(driver.health.detail["measured_rate_hz"])) <= 130
        assert driver.health.connected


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


async def test_a_read_back_that_differs_is_a_handshake_error(tmp_path: Path) -> None:
    async with running(tmp_path) as (fake, driver):
        fake.misreport(75, ("1", "8", "01", "0121"))  # as if it had settled on 100 Hz
        await until(lambda: driver.health.error_kinds["HandshakeError"] >= 1)
        assert "reads back 1,8,01,0121" in (driver.health.last_error or "")
        assert driver.topic.published == 0
        fake.misreport(75, None)
        await take(driver, 5)


# --- exact bytes at exact times (no pty) ----------------------------------------------------


def packet(t_sensor_ns: int, accel: Vec3 = (0.0, 0.0, -9.81), gyro: Vec3 = (0, 0, 0)) -> bytes:
    return vn.encode_binary(
        driver_fields(),
        {
            vn.CommonField.TIME_STARTUP: t_sensor_ns,
            vn.CommonField.ACCEL: accel,
            vn.CommonField.ANGULAR_RATE: gyro,
        },
    )


def driver_fields() -> vn.BinaryOutput:
    out = Vn100Driver(ImuConfig()).output
    assert out is not None
    return out


def test_samples_of_one_read_are_back_dated_by_sensor_time_and_stay_monotone() -> None:
    d = Vn100Driver(ImuConfig())
    t = 10_000_000_000
    got = d.handle_data(packet(0) + packet(PERIOD_NS) + packet(2 * PERIOD_NS), t)
    assert [s.t_host_ns for s in got] == [t - 2 * PERIOD_NS, t - PERIOD_NS, t]
    assert [s.t_sensor_ns for s in got] == [0, PERIOD_NS, 2 * PERIOD_NS]
    # The next read arrives "too early" for its back-dating: stamps are pushed after the last.
    got = d.handle_data(packet(3 * PERIOD_NS) + packet(4 * PERIOD_NS), t + 1000)
    assert [s.t_host_ns for s in got] == [t + 1, t + 1000]
    # A long burst is back-dated at most BACKDATE_CAP_NS, and stays strictly increasing.
    burst = b"".join(packet(k * PERIOD_NS) for k in range(5, 45))
    got = d.handle_data(burst, t + 1_000_000_000)
    hosts = [s.t_host_ns for s in got]
    assert hosts[-1] == t + 1_000_000_000
    assert hosts[0] >= t + 1_000_000_000 - 50_000_000
    assert all(b > a for a, b in itertools.pairwise(hosts))
    assert "gap" not in d.health.error_kinds
    assert d.health.messages == 45


def test_gap_size_is_counted_and_partial_packets_wait_for_the_rest() -> None:
    d = Vn100Driver(ImuConfig())
    data = packet(0) + packet(PERIOD_NS) + packet(6 * PERIOD_NS)  # 4 missing
    assert len(d.handle_data(data[:-10], 1_000)) == 2
    assert len(d.handle_data(data[-10:], 2_000)) == 1
    assert d.health.error_kinds["gap"] == 1
    assert d.health.detail["missed_packets"] == 4
    assert "4 packet(s)" in (d.health.last_error or "")


def test_corrupt_bytes_yield_nothing_and_are_counted() -> None:
    d = Vn100Driver(ImuConfig())
    good = packet(0, (1.0, 2.0, -9.0))
    bad = bytearray(packet(PERIOD_NS, (1.0, 2.0, -9.0)))
    bad[12] ^= 0x10
    got = d.handle_data(b"\x00\x13garbage" + good + bytes(bad) + packet(2 * PERIOD_NS), 5_000)
    assert [s.t_sensor_ns for s in got] == [0, 2 * PERIOD_NS]
    assert d.health.error_kinds["bad_crc"] == 1
    assert d.health.error_kinds["gap"] == 1
    assert d.handle_data(b"\xfa\x01junk", 6_000) == []


def test_rate_is_judged_over_a_full_second_and_flag_clears() -> None:
    d = Vn100Driver(ImuConfig(rate_hz=200))
    t = 0
    for k in range(150):  # 100 Hz of packets, each one period of sensor time apart
        t = 1_000_000_000 + k * 10_000_000
        d.handle_data(packet(k * PERIOD_NS), t)
        if k < 100:
            assert d.health.detail["rate_low"] is False  # not judged before a full second
    assert d.health.detail["rate_low"] is True
    assert d.health.error_kinds["rate_low"] == 1  # one onset, one error
    for k in range(150, 400):  # back to 200 Hz
        t += PERIOD_NS
        d.handle_data(packet(k * PERIOD_NS), t)
    assert d.health.detail["rate_low"] is False
    assert d.health.error_kinds["rate_low"] == 1


def test_ascii_sentences_are_back_dated_by_the_nominal_period() -> None:
    d = Vn100Driver(ImuConfig(mode="ascii", rate_hz=40))
    ymr = vn.encode_ymr(vn.Ymr(0.0, 0.0, 0.0, (0.2, 0.0, 0.4), (0.1, -0.2, -9.81), (0, 0, 0.5)))
    got = d.handle_data(ymr + packet(0) + ymr, 10**9)  # a binary packet is not ASCII output
    assert [s.t_host_ns for s in got] == [10**9 - 25_000_000, 10**9]
    assert got[0].accel == (0.1, -0.2, -9.81)
    assert got[0].gyro == (0.0, 0.0, 0.5)
    assert got[0].t_sensor_ns is None


def test_a_rate_800hz_cannot_divide_is_refused_at_construction() -> None:
    with pytest.raises(ValueError, match="800"):
        Vn100Driver(ImuConfig(rate_hz=300))


def test_non_finite_values_are_never_handed_on() -> None:
    d = Vn100Driver(ImuConfig())
    got = d.handle_data(packet(0, (math.nan, 0.0, -9.81)) + packet(PERIOD_NS), 1_000)
    assert [s.t_sensor_ns for s in got] == [PERIOD_NS]
    assert d.health.error_kinds["non_finite"] == 1
    assert d.topic.published == 1
