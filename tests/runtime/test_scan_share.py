"""The runtime owns the LiDAR and shares it (issue 16): over the fakes, the runtime's own driver
reads FakeHokuyo over TCP, the assembly republishes every scan, and the bridge's receiver
decodes the datagrams back to the same ranges and sensor time. A send that fails is counted,
never raised into the driver that published the scan."""

from __future__ import annotations

import asyncio
import contextlib
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from automata.bench.wire.devices.fake_hokuyo import FakeHokuyo
from automata.bridges.udp_scan import ScanReceiver
from automata.config import Config, LidarConfig, load, shipped
from automata.messages import Scan
from automata.runtime.assembly import onboard
from automata.runtime.scan_share import ENCODE_FAILED, ScanRepublisher
from firmware_protocol import scip

STEPS = 1081
SCANS = 5
WAIT_S = 5.0  # generous: each scan takes 25 ms
SOURCE = 500 + (np.arange(STEPS, dtype=np.int64) * 37) % 29000
SOURCE[::97] = 3  # no return


class Inbox(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.got: asyncio.Queue[tuple[bytes, str]] = asyncio.Queue()

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        self.got.put_nowait((data, str(addr[0])))


@pytest.fixture
def cfg(tmp_path: Path) -> Config:
    cfg = load(shipped("bench"))
    return replace(cfg, record=replace(cfg.record, directory=tmp_path, enabled=False))


async def test_every_scan_the_runtime_reads_reaches_the_bridge_unchanged(cfg: Config) -> None:
    fake = FakeHokuyo(lambda: SOURCE, clock_start_ms=(1 << 24) - 60)  # wraps during the test
    await fake.start()
    loop = asyncio.get_running_loop()
    transport, inbox = await loop.create_datagram_endpoint(Inbox, local_addr=("127.0.0.1", 0))
    port = transport.get_extra_info("sockname")[1]
    lidar = replace(cfg.lidar, host="127.0.0.1", port=fake.port, republish=f"127.0.0.1:{port}")
    devices, assembly = onboard(
        replace(cfg, lidar=lidar), "collect", seed=1, clock=time.monotonic_ns
    )
    read: list[Scan] = []
    devices.lidar.topic.add_listener(read.append)
    task = asyncio.create_task(devices.lidar.run())
    receiver = ScanReceiver(frame_id="laser")
    try:
        bridged = []
        for _ in range(SCANS):
            data, source = await asyncio.wait_for(inbox.got.get(), WAIT_S)
            laser = receiver.receive(data, time.time_ns(), source)
            assert laser is not None, receiver.rejected
            bridged.append(laser)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        transport.close()
        assembly.close_republisher()
        await fake.close()
    share = assembly.republisher
    assert share is not None
    assert not share.failed
    assert share.sent >= SCANS
    offset = receiver.offset_ns
    assert offset is not None
    # In order and none lost on loopback: the i-th datagram is the i-th scan read.
    offsets = []
    for scan, laser in zip(read, bridged, strict=False):
        np.testing.assert_array_equal(laser.ranges, scan.ranges_m)
        offsets.append(laser.stamp_ns - scan.t_sensor_ms * 1_000_000)
    # Each stamp is the sensor's own (unwrapped) time plus the offset so far, which can only
    # fall as less-delayed scans come: the last is the receiver's estimate.
    assert offsets == sorted(offsets, reverse=True)
    assert offsets[-1] == offset
    assert [s.t_sensor_ms for s in read[:SCANS]][-1] > 1 << 24  # across the counter's wrap


def test_republishing_is_off_by_default(cfg: Config) -> None:
    _, assembly = onboard(cfg, "collect", seed=1, clock=time.monotonic_ns)
    assert assembly.republisher is None
    assembly.close_republisher()  # nothing to close: fine


def scan(n: int = STEPS) -> Scan:
    angles = scip.UST_10LX.angles(0, n - 1, 1).astype(np.float32)
    return Scan(0, 1000, np.full(n, 1.5, dtype=np.float32), angles)


def test_a_send_that_fails_is_counted_and_logged_once_never_raised(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # The broadcast address without SO_BROADCAST: the kernel refuses every send (EACCES).
    share = ScanRepublisher(("255.255.255.255", 9), LidarConfig())
    try:
        for _ in range(3):
            share.publish(scan())
        share.publish(scan(STEPS - 1))  # not the configured steps: cannot be encoded
    finally:
        share.close()
    assert share.sent == 0
    assert share.failed == {"EACCES": 3, ENCODE_FAILED: 1}
    assert caplog.text.count("lidar republish to 255.255.255.255:9 failed") == 2
    assert share.line() == "republish 255.255.255.255:9 sent 0 failed EACCES:3,encode:1"
