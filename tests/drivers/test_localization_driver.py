from __future__ import annotations

import asyncio
import contextlib
import math
import struct
import time

import pytest

from automata.bench.wire.devices.pose_publisher import PosePublisher
from automata.config import CarConfig, LocalizationConfig, SupervisorConfig
from automata.control.supervisor import Reason, Supervisor, SupervisorInputs
from automata.drivers.localization import LocalizationDriver
from automata.messages import Command, Pose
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


# --- pose age by stamp, restarts (issue 11, hole 8) ------------------------------------------

MS = 1_000_000
MONO_NOW = 50_000 * MS  # the host's monotonic clock, ns
WALL_NOW = 1_700_000_000.0  # UNIX s, as the bridge stamps poses


def pose(seq: int, stamp: float) -> bytes:
    return loc2.encode(loc2.Pose2D(seq, stamp, 1.0, 2.0, 0.5, "backyard"))


def exact_driver(**cfg: object) -> LocalizationDriver:
    """A driver on fixed clocks: MONO_NOW and WALL_NOW, whenever it asks."""
    return LocalizationDriver(
        LocalizationConfig(**cfg),  # type: ignore[arg-type]
        clock=lambda: MONO_NOW,
        wall_clock=lambda: round(WALL_NOW * 1e9),
    )


def test_a_lagging_pose_is_as_old_as_its_stamp_on_a_loopback_bind() -> None:
    d = exact_driver()  # bind 127.0.0.1, age_from auto: by stamp
    d.handle_datagram(pose(1, WALL_NOW - 0.300), "127.0.0.1")
    p = d.topic.latest
    assert p is not None
    assert p.t_host_ns == MONO_NOW - 300 * MS  # taken 300 ms ago, on the host's clock
    assert p.stamp == WALL_NOW - 0.300
    assert d.health.detail["lag_ms"] == 300.0
    assert d.health.last_message_ns == MONO_NOW  # the rate and arrival are still by arrival


@pytest.mark.parametrize(
    ("cfg", "by_stamp"),
    [
        ({}, True),
        ({"age_from": "stamp"}, True),
        ({"age_from": "arrival"}, False),
        ({"bind_host": "0.0.0.0"}, False),  # auto off loopback: the sender's clock is not ours
        ({"bind_host": "0.0.0.0", "age_from": "stamp"}, True),
        ({"bind_host": "::1"}, True),
        ({"bind_host": "localhost"}, True),
    ],
)
def test_age_from_picks_the_clock(cfg: dict[str, object], by_stamp: bool) -> None:
    d = exact_driver(**cfg)
    d.handle_datagram(pose(1, WALL_NOW - 0.300), "127.0.0.1")
    p = d.topic.latest
    assert p is not None
    assert p.t_host_ns == (MONO_NOW - 300 * MS if by_stamp else MONO_NOW)
    assert d.health.detail["age_from"] == ("stamp" if by_stamp else "arrival")


def test_a_stamp_from_the_future_is_a_clock_problem_not_a_fresh_pose() -> None:
    d = exact_driver()
    d.handle_datagram(pose(1, WALL_NOW + 0.100), "127.0.0.1")
    assert d.topic.published == 0
    assert d.health.error_kinds["stamp_in_future"] == 1
    # Within the tolerance (rounding, a well-synchronised sender): fresh, never younger than now.
    d.handle_datagram(pose(2, WALL_NOW + 0.001), "127.0.0.1")
    p = d.topic.latest
    assert p is not None
    assert p.t_host_ns == MONO_NOW
    assert d.health.errors == 1


def test_a_restarted_bridge_is_accepted_at_once() -> None:
    # Real clocks (as on main, where the driver has no wall clock): stamps are time.time(),
    # from a second ago so that none of them is from the future.
    d = LocalizationDriver(LocalizationConfig())
    t = time.time() - 1.0
    for seq in range(498, 501):
        d.handle_datagram(pose(seq, t + (seq - 500) * 0.025), "127.0.0.1")
    d.handle_datagram(pose(0, t + 0.025), "127.0.0.1")  # restarted: seq 0, stamps go on
    assert d.topic.published == 4
    latest = d.topic.latest
    assert latest is not None
    assert latest.seq == 0
    d.handle_datagram(pose(1, t + 0.050), "127.0.0.1")
    assert d.topic.published == 5
    assert d.health.errors == 0


@pytest.mark.parametrize("last", [5, 500, 50_000])
def test_a_single_late_datagram_is_still_rejected(last: int) -> None:
    # Late: a lower seq with an older stamp, early in a stream too (seq 3 after 5).
    d = LocalizationDriver(LocalizationConfig())
    t = time.time() - 1.0
    d.handle_datagram(pose(last - 2, t - 0.050), "127.0.0.1")
    d.handle_datagram(pose(last, t), "127.0.0.1")
    d.handle_datagram(pose(last - 2, t - 0.050), "127.0.0.1")  # delivered again, late
    d.handle_datagram(pose(last - 1, t - 0.025), "127.0.0.1")  # the one that went missing
    assert d.topic.published == 2
    assert d.health.error_kinds["out_of_order"] == 2
    latest = d.topic.latest
    assert latest is not None
    assert latest.seq == last


def test_the_supervisor_stops_on_a_pose_that_lags_300_ms() -> None:
    # The real wall clock against the pose's stamp, the host clock fixed: a pose 300 ms old
    # when it arrives is stale for the supervisor (250 ms), though it arrived just now.
    d = LocalizationDriver(LocalizationConfig(), clock=lambda: MONO_NOW)
    sup = Supervisor(SupervisorConfig(require_deadman=False), CarConfig())

    def reasons() -> tuple[Reason, ...]:
        p = d.topic.latest
        assert p is not None
        inputs = SupervisorInputs(
            imu_t_ns=MONO_NOW, pose_t_ns=p.t_host_ns, scan_t_ns=MONO_NOW, odometry_t_ns=MONO_NOW
        )
        return sup.step(inputs, Command(1.0, 0.0), MONO_NOW).reasons

    d.handle_datagram(pose(1, time.time()), "127.0.0.1")
    assert Reason.LOCALIZATION_STALE not in reasons()
    d.handle_datagram(pose(2, time.time() - 0.300), "127.0.0.1")
    assert Reason.LOCALIZATION_STALE in reasons()


async def test_the_publisher_lags_and_the_driver_sees_it() -> None:
    async with running(LocalizationConfig(port=0)) as driver:
        pub = PosePublisher(lambda: (0.0, 0.0, 0.0), ("127.0.0.1", driver.bound_port))
        await pub.start()
        try:
            await next_pose(driver)
            pub.lag(0.3)
            target = pub.seq + 1
            await next_pose(driver, lambda p: p.seq >= target)
            lag_ms = driver.health.detail["lag_ms"]
            assert isinstance(lag_ms, float)
            assert 300.0 <= lag_ms < 1000.0
            pub.lag(0)
            target = pub.seq + 1
            await next_pose(driver, lambda p: p.seq >= target)
            lag_ms = driver.health.detail["lag_ms"]
            assert isinstance(lag_ms, float)
            assert lag_ms < 250.0
        finally:
            await pub.close()


def test_publisher_lag_reports_the_pose_of_then_with_its_stamp() -> None:
    # 40 Hz on a wall clock of exact binary fractions (1/40 s is not one: 1/32 s is), the car
    # moving 0.1 m per datagram.
    k = [0]
    pub = PosePublisher(
        lambda: (0.1 * k[0], 0.0, 0.0), ("127.0.0.1", 9), wall_clock=lambda: 1000 + k[0] / 32
    )
    sent = []
    for k[0] in range(20):
        sent.append(loc2.decode(pub.datagram()))
    k[0] = 20
    pub.lag(0.3)
    lagged = loc2.decode(pub.datagram())
    assert lagged.seq == sent[-1].seq + 1  # on time, in sequence ...
    # ... but the pose of 0.3 s ago (the newest at or before it: 10/32 s) with its stamp.
    assert lagged.stamp == 1000 + 10 / 32
    assert lagged.x == pytest.approx(0.1 * 10)
    pub.lag(0)
    assert loc2.decode(pub.datagram()).stamp == 1000 + 20 / 32
    with pytest.raises(ValueError, match="lag"):
        pub.lag(-0.1)
