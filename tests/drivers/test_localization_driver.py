from __future__ import annotations

import asyncio
import contextlib
import math
import struct

import pytest

from automata.bench.devices.pose_publisher import PosePublisher
from automata.config import LocalizationConfig
from automata.drivers.localization import LocalizationDriver
from automata.messages import Pose
from firmware_protocol import localization as loc2


@contextlib.asynccontextmanager
async def running(cfg: LocalizationConfig):
    driver = LocalizationDriver(cfg)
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


async def next_pose(driver: LocalizationDriver, where=lambda p: True) -> Pose:
    async def wait() -> Pose:
        async for p in driver.topic.subscribe():
            if where(p):
                return p
        raise AssertionError("unreachable")

    return await asyncio.wait_for(wait(), 5)


async def test_receives_poses_from_the_publisher() -> None:
    async with running(LocalizationConfig(port=0)) as driver:
        pub = PosePublisher(lambda: (1.5, -2.0, 0.25), ("127.0.0.1", driver.bound_port))
        await pub.start()
        try:
            p = await next_pose(driver)
            assert (p.x, p.y) == (1.5, -2.0)
            assert p.theta == pytest.approx(0.25)
            assert p.map_name == "backyard"
            await next_pose(driver, lambda p: p.seq >= 10)
            assert driver.health.connected
        finally:
            await pub.close()


def test_drops_and_counts_every_bad_datagram() -> None:
    d = LocalizationDriver(LocalizationConfig(allow_sources=("127.0.0.1",)))
    good = loc2.encode(loc2.Pose2D(5, 1.0, 1.0, 2.0, 0.5))
    d.handle_datagram(good, "127.0.0.1")
    d.handle_datagram(good, "127.0.0.1")  # same seq again: out of order
    d.handle_datagram(loc2.encode(loc2.Pose2D(6, 1.0, 1.0, 2.0, 0.5)), "10.1.2.3")
    d.handle_datagram(b"LOC2" + bytes(200), "127.0.0.1")
    d.handle_datagram(b"garbage", "127.0.0.1")
    nan_x = bytearray(loc2.encode(loc2.Pose2D(7, 1.0, 1.0, 2.0, 0.5)))
    nan_x[20:24] = struct.pack("<f", math.nan)
    d.handle_datagram(bytes(nan_x), "127.0.0.1")
    kinds = d.health.error_kinds
    assert d.topic.published == 1
    assert kinds["out_of_order"] == 1
    assert kinds["source_not_allowed"] == 1
    assert kinds["oversize"] == 1
    assert kinds["NonFiniteValue"] == 1
    assert sum(kinds.values()) == 5


def test_a_restarted_bridge_is_accepted() -> None:
    d = LocalizationDriver(LocalizationConfig())
    d.handle_datagram(loc2.encode(loc2.Pose2D(50_000, 1.0, 0, 0, 0)), "127.0.0.1")
    d.handle_datagram(loc2.encode(loc2.Pose2D(0, 2.0, 0, 0, 0)), "127.0.0.1")
    assert d.topic.published == 2


async def test_stall_shows_in_the_age_and_the_stream_resumes() -> None:
    async with running(LocalizationConfig(port=0)) as driver:
        pub = PosePublisher(lambda: (0.0, 0.0, 0.0), ("127.0.0.1", driver.bound_port))
        await pub.start()
        try:
            await next_pose(driver)
            pub.stall()
            await asyncio.sleep(0.3)
            snap = driver.health.snapshot(driver.clock())
            assert snap.age_s is not None
            assert snap.age_s > 0.1
            pub.resume()
            seen = driver.topic.published
            await next_pose(driver)
            assert driver.topic.published > seen
            pub.send_garbage(3)
            target = pub.seq + 6
            await next_pose(driver, lambda p: p.seq >= target)
            pub.send_out_of_order(2)
            target = pub.seq + 6
            await next_pose(driver, lambda p: p.seq >= target)
            kinds = driver.health.error_kinds
            assert kinds["out_of_order"] == 2
            assert kinds["BadMagic"] + kinds["BadLength"] + kinds["oversize"] == 3
        finally:
            await pub.close()
