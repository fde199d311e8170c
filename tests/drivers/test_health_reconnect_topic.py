from __future__ import annotations

import asyncio
import logging

import pytest

from automata.drivers.errors import LinkLost
from automata.drivers.health import Health
from automata.drivers.reconnect import Backoff, keep_connected
from automata.drivers.topic import Topic


def test_rate_counts_only_the_last_second() -> None:
    h = Health("imu")
    for i in range(300):
        h.record_message(i * 5_000_000)  # 200 Hz for 1.5 s
    now = 299 * 5_000_000
    assert h.rate_hz(now) == pytest.approx(201, abs=1)
    assert h.age_s(now + 10_000_000) == pytest.approx(0.010)
    snap = h.snapshot(now)
    assert snap.messages == 300
    assert "imu" in snap.line()


def test_reconnect_is_counted_only_after_data() -> None:
    h = Health("vesc")
    h.set_connected(True)
    h.set_connected(False)
    h.set_connected(True)
    assert h.reconnects == 0
    h.record_message(1)
    h.set_connected(False)
    h.set_connected(True)
    assert h.reconnects == 1


def test_backoff_doubles_up_to_the_cap_and_resets() -> None:
    b = Backoff(initial=0.1, maximum=0.5)
    assert [b.next_delay() for _ in range(5)] == [0.1, 0.2, 0.4, 0.5, 0.5]
    b.reset()
    assert b.next_delay() == 0.1


async def test_keep_connected_retries_and_records_errors() -> None:
    h = Health("dev")
    attempts = 0
    third = asyncio.Event()

    async def session() -> None:
        nonlocal attempts
        attempts += 1
        if attempts == 3:
            third.set()
        raise LinkLost("gone")

    task = asyncio.create_task(
        keep_connected(session, h, logging.getLogger("t"), Backoff(0.001, 0.002))
    )
    await asyncio.wait_for(third.wait(), 5)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert h.error_kinds["LinkLost"] >= 2
    assert not h.connected


async def test_topic_fans_out_and_drops_oldest_for_slow_subscribers() -> None:
    t: Topic[int] = Topic("x")
    seen: list[int] = []
    t.add_listener(seen.append)
    it = t.subscribe(maxsize=2)
    first = asyncio.ensure_future(it.__anext__())
    await asyncio.sleep(0)  # let the subscriber register its queue
    for i in range(5):
        t.publish(i)
    # The queue holds the newest two; the oldest three were dropped for this subscriber.
    assert await first == 3
    assert await it.__anext__() == 4
    await it.aclose()
    assert seen == [0, 1, 2, 3, 4]
    assert t.latest == 4
    assert t.subscriber_drops == 3
