"""The OPHB heartbeat driver, its fake sender and the laptop sender, over real loopback UDP."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

from automata.bench.wire.devices.fake_heartbeat import FakeHeartbeat
from automata.bridges import heartbeat as bridge
from automata.config import HeartbeatConfig
from automata.drivers.heartbeat import HeartbeatDriver
from automata.messages import OperatorHeartbeat
from firmware_protocol import heartbeat as ophb

LOCAL = "127.0.0.1"


def beat(seq: int, session: int = 5, **kw: object) -> bytes:
    return ophb.encode(ophb.Heartbeat(session, seq, 1.0, **{"deadman": True, **kw}))  # type: ignore[arg-type]


def test_publishes_a_good_datagram_with_its_arrival_time() -> None:
    d = HeartbeatDriver(HeartbeatConfig(), clock=lambda: 42)
    d.handle_datagram(beat(3, estop=True, deadman_presses=2, estop_presses=1), LOCAL)
    assert d.topic.latest == OperatorHeartbeat(42, 5, 3, 1.0, True, True, 2, 1, LOCAL)
    assert d.health.messages == 1
    assert d.health.detail["sessions"] == 1


def test_drops_and_counts_every_bad_datagram() -> None:
    d = HeartbeatDriver(HeartbeatConfig(allow_sources=(LOCAL,)))
    good = beat(1)
    d.handle_datagram(good, "10.0.0.9")  # not an allowed sender
    d.handle_datagram(b"", LOCAL)
    d.handle_datagram(b"LOC2" + good[4:], LOCAL)
    d.handle_datagram(good[:-1], LOCAL)
    d.handle_datagram(good[:-4] + b"\0\0\0\0", LOCAL)
    d.handle_datagram(bytes(range(200)), LOCAL)
    assert d.topic.published == 0
    assert d.health.error_kinds == {
        "source_not_allowed": 1,
        "BadLength": 2,
        "BadMagic": 2,
        "BadCrc": 1,
    }


def test_out_of_order_within_a_session_is_dropped_and_a_new_session_is_taken_at_once() -> None:
    d = HeartbeatDriver(HeartbeatConfig())
    for seq in (0, 1, 2, 100):
        d.handle_datagram(beat(seq), LOCAL)
    d.handle_datagram(beat(99), LOCAL)  # late
    d.handle_datagram(beat(100), LOCAL)  # duplicated
    assert d.topic.published == 4
    assert d.health.error_kinds == {"out_of_order": 2}
    d.handle_datagram(beat(0, session=6), LOCAL)  # the sender restarted
    assert d.topic.latest is not None
    assert (d.topic.latest.session, d.topic.latest.seq) == (6, 0)
    assert d.beats.sessions == 2


@contextlib.asynccontextmanager
async def running(cfg: HeartbeatConfig):
    driver = HeartbeatDriver(cfg)
    task = asyncio.create_task(driver.run())
    try:
        for _ in range(500):
            if driver.bound_port is not None:
                break
            await asyncio.sleep(0.01)
        assert driver.bound_port is not None
        yield driver
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def until(driver: HeartbeatDriver, pred: Callable[[OperatorHeartbeat], bool]):
    async def wait() -> OperatorHeartbeat:
        latest = driver.topic.latest
        if latest is not None and pred(latest):
            return latest
        async for b in driver.topic.subscribe():
            if pred(b):
                return b
        raise AssertionError("unreachable")

    return await asyncio.wait_for(wait(), 5)


async def test_the_fake_sender_over_loopback_with_its_faults() -> None:
    async with running(HeartbeatConfig(port=0)) as driver:
        fake = FakeHeartbeat((LOCAL, driver.bound_port), rate_hz=100.0)
        await fake.start()
        try:
            first = await until(driver, lambda b: not b.deadman)
            fake.deadman = True
            b = await until(driver, lambda b: b.deadman)
            assert (b.session, b.deadman_presses) == (first.session, 1)
            fake.estop = True
            fake.estop = False  # between two datagrams: only the count shows it
            b = await until(driver, lambda b: b.estop_presses == 1)
            assert not b.estop
            fake.stall()
            await asyncio.sleep(0.05)
            published = driver.topic.published
            await asyncio.sleep(0.05)
            assert driver.topic.published == published  # silent: the age grows
            fake.send_garbage(2)
            fake.send_out_of_order(2)
            fake.resume()
            await until(driver, lambda b: b.seq > 10)
            fake.restart()
            b = await until(driver, lambda b: b.session != first.session)
            assert b.deadman  # the buttons as they were, the counts from zero
            assert b.deadman_presses == 1
            assert b.estop_presses == 0
            assert driver.health.error_kinds.get("out_of_order", 0) >= 1
            assert sum(driver.health.error_kinds.values()) >= 3
        finally:
            await fake.close()


async def test_the_laptop_sender_releases_then_presses_and_releases_at_the_end() -> None:
    async with running(HeartbeatConfig(port=0)) as driver:
        seen: list[OperatorHeartbeat] = []
        driver.topic.add_listener(seen.append)
        link = bridge.HeartbeatLink((LOCAL, driver.bound_port), session=0xABCD)
        stop, estop = asyncio.Event(), asyncio.Event()
        try:
            why = await bridge.hold(link, 50.0, stop, estop, duration_s=bridge.PRESS_AFTER_S + 0.2)
        finally:
            link.close()
        await until(driver, lambda b: b.seq == link.sender.seq - 1)
        assert why == "duration"
        assert {b.session for b in seen} == {0xABCD}
        held = [b.deadman for b in seen]
        assert not held[0]
        assert True in held
        first_held = held.index(True)
        assert not any(held[:first_held])
        assert seen[first_held].deadman_presses == 1
        assert not any(b.deadman for b in seen[-bridge.RELEASE_DATAGRAMS :])
        assert not any(b.estop for b in seen)


async def test_the_laptop_sender_estop_latches_a_count_and_a_flag() -> None:
    async with running(HeartbeatConfig(port=0)) as driver:
        link = bridge.HeartbeatLink((LOCAL, driver.bound_port))
        stop, estop = asyncio.Event(), asyncio.Event()
        task = asyncio.create_task(bridge.hold(link, 50.0, stop, estop))
        try:
            await until(driver, lambda b: b.deadman)
            estop.set()
            assert await asyncio.wait_for(task, 5) == "e-stop"
        finally:
            link.close()
        b = await until(driver, lambda b: b.estop)
        assert b.estop_presses == 1
        assert not b.deadman


def test_target_parsing() -> None:
    assert bridge.parse_target("car.local") == ("car.local", 5006)
    assert bridge.parse_target("10.0.0.2:6000") == ("10.0.0.2", 6000)
