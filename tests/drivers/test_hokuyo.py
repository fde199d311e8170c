"""HokuyoDriver against FakeHokuyo over loopback: what only the wire shows (the handshake on
the wire, reconnects, QT on cancel, the UDP relay and its sources). The protocol's rules are
tested on virtual time in tests/protocols/test_hokuyo_machine.py."""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from automata.bench.wire.devices.fake_hokuyo import Busy, FakeHokuyo
from automata.config import LidarConfig
from automata.drivers.hokuyo import BUSY_HINT, UDP_PARAMS, HokuyoDriver
from automata.drivers.reconnect import Backoff
from automata.messages import Scan
from firmware_protocol import scip

STEPS = 1081
WAIT_S = 5.0  # generous: these wait for events that take tens of milliseconds


def pattern() -> npt.NDArray[np.int64]:
    """Distances that exercise every case: valid, error codes, DMIN/DMAX edges, beyond."""
    r = 500 + (np.arange(STEPS, dtype=np.int64) * 37) % 29000
    r[::97] = 3  # an error code
    r[50], r[51], r[52], r[53] = 30001, 30000, 20, 19
    return r


SOURCE = pattern()


def expected_m(mm: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    return np.where((mm >= 20) & (mm <= 30000), mm / 1000.0, np.nan)


def assert_ranges(scan: Scan, mm: npt.NDArray[np.int64]) -> None:
    assert scan.ranges_m.dtype == np.float32
    np.testing.assert_allclose(scan.ranges_m, expected_m(mm), rtol=1e-6, equal_nan=True)


@contextlib.asynccontextmanager
async def running(
    fake_kw: dict[str, Any] | None = None, **cfg_kw: Any
) -> AsyncIterator[tuple[FakeHokuyo, HokuyoDriver, list[Scan]]]:
    """A started fake and a running driver; every published scan lands in the list."""
    fake = FakeHokuyo(lambda: SOURCE, **(fake_kw or {}))
    await fake.start()
    published: list[Scan] = []
    try:
        cfg_kw.setdefault("port", fake.port)
        driver = HokuyoDriver(
            LidarConfig(host="127.0.0.1", **cfg_kw), backoff=Backoff(initial=0.01, maximum=0.1)
        )
        driver.topic.add_listener(published.append)
        task = asyncio.create_task(driver.run())
        try:
            yield fake, driver, published
            assert not task.done(), "the driver task ended by itself"
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        assert task.cancelled()
    finally:
        await fake.close()


async def next_scans(driver: HokuyoDriver, n: int) -> list[Scan]:
    """The next ``n`` scans the driver publishes."""

    async def take() -> list[Scan]:
        got: list[Scan] = []
        async for scan in driver.topic.subscribe():
            got.append(scan)
            if len(got) == n:
                break
        return got

    return await asyncio.wait_for(take(), WAIT_S)


async def until(condition: Callable[[], bool]) -> None:
    """Wait for a state change that has no event of its own (health counters)."""
    for _ in range(int(WAIT_S / 0.005)):
        if condition():
            return
        await asyncio.sleep(0.005)
    raise AssertionError("condition not reached within the timeout")


def rejected(driver: HokuyoDriver) -> int:
    kinds = driver.health.error_kinds
    return kinds["bad_check"] + kinds["bad_block"]


# ---------------------------------------------------------------------------- streaming


async def test_handshake_then_streaming_over_the_socket() -> None:
    async with running() as (fake, driver, _):
        before = time.monotonic_ns()
        scans = await next_scans(driver, 3)
        assert before <= scans[0].t_host_ns <= time.monotonic_ns()
        assert list(fake.commands)[:4] == ["QT", "PP", "BM", "MD0000108001000"]
        assert driver.params == scip.UST_10LX
        assert driver.health.connected
        assert driver.health.detail["model"] == "UST-10LX"
        assert driver.health.detail["transport"] == "tcp"
        assert driver.health.detail["scan_hz"] == 40.0
        assert driver.health.detail["values"] == STEPS
        assert "sensor_scan_hz" in driver.health.detail
        assert np.all(np.diff([s.t_sensor_ms for s in scans]) > 0)
        for scan in scans:
            assert_ranges(scan, SOURCE)
        assert driver.health.errors == 0


async def test_host_stamp_comes_from_the_injected_clock() -> None:
    fake = FakeHokuyo(lambda: SOURCE)
    await fake.start()
    driver = HokuyoDriver(
        LidarConfig(host="127.0.0.1", port=fake.port), clock=lambda: time.monotonic_ns() + 10**15
    )
    task = asyncio.create_task(driver.run())
    try:
        (scan,) = await next_scans(driver, 1)
        assert scan.t_host_ns > 10**15
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await fake.close()


# ---------------------------------------------------------------------------- faults


async def test_stall_reconnects_and_recovers() -> None:
    async with running() as (fake, driver, _):
        await next_scans(driver, 2)
        fake.stall()
        await asyncio.wait_for(fake.wait_connections(2), WAIT_S)
        assert driver.health.error_kinds["DeviceTimeout"] >= 1
        fake.resume()
        scans = await next_scans(driver, 3)
        assert_ranges(scans[-1], SOURCE)
        assert driver.health.connected
        assert driver.health.reconnects >= 1


async def test_garbage_is_counted_and_streaming_continues() -> None:
    async with running() as (fake, driver, published):
        await next_scans(driver, 2)
        fake.inject_garbage(512)
        await next_scans(driver, 5)
        assert rejected(driver) >= 1
        for scan in published:
            assert_ranges(scan, SOURCE)


@pytest.mark.parametrize("reset", [False, True], ids=["fin", "rst"])
async def test_dropped_connection_reconnects_by_itself(reset: bool) -> None:
    async with running() as (fake, driver, _):
        await next_scans(driver, 2)
        fake.drop_connection(reset=reset)
        await asyncio.wait_for(fake.wait_connections(2), WAIT_S)
        await next_scans(driver, 3)
        assert driver.health.error_kinds["LinkLost"] == 1
        assert driver.health.reconnects >= 1
        assert list(fake.commands)[-4:] == ["QT", "PP", "BM", "MD0000108001000"]


async def test_unplug_then_replug_recovers() -> None:
    async with running() as (fake, driver, _):
        await next_scans(driver, 2)
        await fake.unplug()
        await until(lambda: driver.health.error_kinds["DeviceNotFound"] >= 2)
        assert not driver.health.connected
        assert "refused" in (driver.health.last_error or "")
        await fake.replug()
        scans = await next_scans(driver, 3)
        assert_ranges(scans[-1], SOURCE)
        assert driver.health.connected
        assert fake.connections >= 2


async def test_cancel_sends_qt() -> None:
    fake = FakeHokuyo(lambda: SOURCE)
    await fake.start()
    driver = HokuyoDriver(LidarConfig(host="127.0.0.1", port=fake.port))
    task = asyncio.create_task(driver.run())
    try:
        await next_scans(driver, 1)
        assert fake.laser_on
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        assert task.cancelled()
        await until(lambda: list(fake.commands)[-1] == "QT")
        assert not fake.laser_on
        assert not driver.health.connected
    finally:
        task.cancel()
        await fake.close()


# ------------------------------------------- another client holds the sensor (issue 16)


@pytest.mark.parametrize(
    ("busy", "kind"), [("close", "LinkLost"), ("silent", "DeviceTimeout")], ids=["close", "silent"]
)
async def test_a_sensor_held_by_urg_node_is_named_and_taken_once_it_lets_go(
    busy: Busy, kind: str
) -> None:
    fake = FakeHokuyo(lambda: SOURCE, busy=busy)
    await fake.start()
    try:
        # ENML's urg_node got there first: connected and answered, it holds the sensor.
        reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
        try:
            writer.write(b"QT\n")
            await asyncio.wait_for(reader.readuntil(b"\n\n"), WAIT_S)
            async with running_on(fake) as driver:
                await until(lambda: driver.health.error_kinds[kind] >= 1)
                assert fake.refused >= 1
                assert BUSY_HINT in (driver.health.last_error or "")
                assert "is urg_node or another reader connected?" in BUSY_HINT
                assert not driver.health.connected
                assert driver.health.messages == 0
                writer.close()  # urg_node stops: the driver's next try gets the sensor
                await writer.wait_closed()
                scans = await next_scans(driver, 2)
                assert_ranges(scans[-1], SOURCE)
                assert driver.health.connected
        finally:
            writer.close()
    finally:
        await fake.close()


async def test_a_connection_the_sensor_drops_after_answering_names_no_other_client() -> None:
    async with running() as (fake, driver, _):
        await next_scans(driver, 1)
        fake.drop_connection()
        await until(lambda: driver.health.error_kinds["LinkLost"] >= 1)
        assert BUSY_HINT not in (driver.health.last_error or "")


@contextlib.asynccontextmanager
async def running_on(fake: FakeHokuyo) -> AsyncIterator[HokuyoDriver]:
    driver = HokuyoDriver(
        LidarConfig(host="127.0.0.1", port=fake.port), backoff=Backoff(initial=0.01, maximum=0.1)
    )
    task = asyncio.create_task(driver.run())
    try:
        yield driver
        assert not task.done(), "the driver task ended by itself"
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


# ---------------------------------------------------------------------------- UDP relay


@contextlib.asynccontextmanager
async def udp_driver(fake: FakeHokuyo, **cfg_kw: Any) -> AsyncIterator[HokuyoDriver]:
    driver = HokuyoDriver(LidarConfig(transport="udp", host="127.0.0.1", port=0, **cfg_kw))
    task = asyncio.create_task(driver.run())
    try:
        await until(lambda: driver.bound_port is not None)
        yield driver
        assert not task.done(), "the driver task ended by itself"
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_udp_relay_scans_stall_and_garbage() -> None:
    fake = FakeHokuyo(lambda: SOURCE, clock_start_ms=(1 << 24) - 100)
    await fake.start()
    try:
        async with udp_driver(fake) as driver:
            assert driver.bound_port is not None
            await fake.relay_udp(("127.0.0.1", driver.bound_port))
            scans = await next_scans(driver, 10)
            assert driver.params == UDP_PARAMS
            assert driver.health.connected
            for scan in scans:
                assert_ranges(scan, SOURCE)
            assert np.all(np.diff([s.t_sensor_ms for s in scans]) > 0)
            assert scans[-1].t_sensor_ms > 1 << 24
            np.testing.assert_allclose(
                scans[0].angles, 2 * math.pi * (np.arange(STEPS) - 540) / 1440, atol=1e-6
            )
            fake.inject_garbage(300)
            fake.flip_bits(1)
            await next_scans(driver, 3)
            assert rejected(driver) == 2
            fake.stall()
            await until(lambda: not driver.health.connected)
            assert driver.health.error_kinds["DeviceTimeout"] >= 1
            fake.resume()
            await next_scans(driver, 2)
            assert driver.health.connected
            assert driver.health.reconnects >= 1
    finally:
        await fake.close()


@pytest.mark.parametrize("transport", ["tcp", "udp"])
async def test_cancel_as_a_scan_arrives_always_stops(transport: str) -> None:
    # The worst moment to be cancelled: by a task woken by the very scan that completes the
    # driver's own wait (asyncio.wait_for on 3.10/3.11 loses such a cancel: the driver would
    # run on forever).
    fake = FakeHokuyo(lambda: SOURCE)
    await fake.start()

    async def cancel_on_first_scan(driver: HokuyoDriver, task: asyncio.Task[None]) -> None:
        async for _ in driver.topic.subscribe():
            task.cancel()
            return

    try:
        for _ in range(5):
            port = fake.port if transport == "tcp" else 0
            driver = HokuyoDriver(LidarConfig(transport=transport, host="127.0.0.1", port=port))
            task = asyncio.create_task(driver.run())
            canceller = asyncio.create_task(cancel_on_first_scan(driver, task))
            if transport == "udp":
                await until(lambda driver=driver: driver.bound_port is not None)
                assert driver.bound_port is not None
                await fake.relay_udp(("127.0.0.1", driver.bound_port))
            done, _ = await asyncio.wait({task}, timeout=WAIT_S)
            canceller.cancel()
            task.cancel()
            for t in (canceller, task):
                with contextlib.suppress(asyncio.CancelledError):
                    await t
            assert done == {task}, "the driver ignored its cancellation"
            assert driver.health.messages >= 1
            fake.stop_relay()
    finally:
        await fake.close()


# ------------------------------------------------ UDP relay: who may send (issue 11, hole 9b)


@contextlib.asynccontextmanager
async def bare_udp_driver(**cfg_kw: Any) -> AsyncIterator[HokuyoDriver]:
    """A UDP driver as the config makes it (no host given), bound and running."""
    driver = HokuyoDriver(
        LidarConfig(transport="udp", port=0, **cfg_kw), backoff=Backoff(initial=0.01, maximum=0.1)
    )
    task = asyncio.create_task(driver.run())
    try:
        await until(lambda: driver.bound_port is not None)
        yield driver
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_udp_relay_binds_loopback_by_default() -> None:
    async with bare_udp_driver() as driver:
        assert driver.health.detail["bind"] == f"127.0.0.1:{driver.bound_port}"


async def test_udp_relay_accepts_only_its_allowed_sources() -> None:
    async with bare_udp_driver(first_step=540, last_step=542, allow_sources=("127.0.0.2",)) as d:
        target = ("127.0.0.1", d.bound_port)
        with (
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as foreign,
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as relay,
        ):
            foreign.bind(("127.0.0.1", 0))
            relay.bind(("127.0.0.2", 0))  # any 127/8 address is this computer's
            foreign.sendto(scip.encode_scan("MD0540054201000", 1000, [1000, 1001, 30000]), target)
            foreign.sendto(b"\x00garbage\n\n", target)
            relay.sendto(scip.encode_scan("MD0540054201000", 1025, [1000, 1001, 30000]), target)
            relay.sendto(b"", target)  # empty: malformed too
            relay.sendto(b"\x00garbage\n\n", target)  # the relay's own garbage: malformed
            await until(lambda: d.health.messages + d.health.errors >= 5)
        assert d.health.messages == 1
        assert d.health.error_kinds == {"source_not_allowed": 2, "bad_block": 2}
        assert d.health.last_error == "bad_block"
