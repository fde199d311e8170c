"""The LiDAR's two topologies over the fakes: from the sensor sending a scan to the scan being
the control step's (the runtime's LiDAR topic), in the same run, p50/p99.

    .venv/bin/python benchmarks/lidar_hop.py [--seconds N] [--json]

One FakeHokuyo (two clients allowed, so both topologies read the same revolutions) on one
event loop with:
- tcp (the runtime owns the sensor): the runtime's Hokuyo driver over TCP;
- udp (ROS owns the sensor): a second TCP client standing in for urg_node (the runtime's own
  driver: urg_node's own parsing cost is not measured), each of its scans made into a
  LaserScan as a ROS message holds it (``to_laser_scan`` + ``udp_scan.fill_message``), handed
  to the real ``urg_udp.ScanForwarder`` (``from_ros`` + ``to_relay_datagram`` + sendto), and
  read by a second runtime driver with ``transport: udp``. The ROS topic between urg_node and
  the bridge is not in it (no ROS here): on one computer that adds a local pub/sub delivery;
- share (the runtime owns it and republishes, ``lidar.republish``): the tcp driver's scans
  through the runtime's ``ScanRepublisher`` to ``udp_scan.ScanReceiver`` (what ENML's /scan
  would get, before ROS's own delivery); and the republisher's cost in the runtime, per scan.

A scan's latency: from the fake's send (its revolution, ``time.monotonic_ns``) to the driver
publishing it, parsed, into the topic the step reads (the same clock, taken by the topic's
first listener), matched by the sensor's ms stamp. The
udp - tcp column is the hop's cost per scan (both paths, one revolution). Everything shares
one loop and core, so the figures include each other's scheduling: compare them, do not
read them as the car's. The control step then reads the newest scan at its next period,
0..25 ms later in either topology. Figures, not a test; --json: one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import time
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np
import numpy.typing as npt

from automata.bench.wire.devices.fake_hokuyo import FakeHokuyo
from automata.bridges.scan_relay import to_laser_scan
from automata.bridges.udp_scan import ScanReceiver, fill_message
from automata.bridges.urg_udp import ScanForwarder
from automata.config import LidarConfig
from automata.drivers.hokuyo import HokuyoDriver
from automata.messages import Scan
from automata.runtime.scan_share import ScanRepublisher

PERIOD_MS = 25.0  # the control period at 40 Hz
WARMUP_S = 1.0
STEPS = 1081
_MODULUS = 1 << 24


class TimedFake(FakeHokuyo):
    """The fake, remembering when (monotonic ns) it sent the scan of each sensor ms stamp."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.sent_at: dict[int, int] = {}

    def _revolution(self, timestamp_ms: int) -> None:
        self.sent_at[timestamp_ms] = time.monotonic_ns()
        super()._revolution(timestamp_ms)


class Inbox(asyncio.DatagramProtocol):
    """The share path's far end: the bridge's receiver, timing each decoded scan."""

    def __init__(self, receiver: ScanReceiver, arrived: dict[int, int]) -> None:
        self.receiver = receiver
        self.arrived = arrived

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        now = time.monotonic_ns()
        laser = self.receiver.receive(data, time.time_ns(), str(addr[0]))
        if laser is not None:
            ms = (laser.stamp_ns - (self.receiver.offset_ns or 0)) // 1_000_000
            self.arrived[ms % _MODULUS] = now


def arrived(into: dict[int, int], scan: Scan) -> None:
    into[scan.t_sensor_ms % _MODULUS] = time.monotonic_ns()


def as_ros_message(scan: Scan, params: Any) -> SimpleNamespace:
    """A scan as urg_node would publish it (ROS 2 stamp spelling), stamped by sensor ms."""
    laser = to_laser_scan(scan, frame_id="laser", params=params, cluster=1)
    msg = SimpleNamespace(header=SimpleNamespace(stamp=None, frame_id=""))
    fill_message(msg, laser, lambda s, n: SimpleNamespace(sec=s, nanosec=n))
    return msg


async def measure(seconds: float) -> dict[str, float | int]:
    source: npt.NDArray[np.int64] = 500 + (np.arange(STEPS, dtype=np.int64) * 37) % 29000
    fake = TimedFake(lambda: source, max_clients=2)
    await fake.start()
    loop = asyncio.get_running_loop()
    tcp_at: dict[int, int] = {}
    udp_at: dict[int, int] = {}
    share_at: dict[int, int] = {}
    republish_ns: list[int] = []

    tcp_cfg = LidarConfig(host="127.0.0.1", port=fake.port)
    runtime_tcp = HokuyoDriver(tcp_cfg)
    runtime_udp = HokuyoDriver(replace(tcp_cfg, transport="udp", port=0))
    urg_node = HokuyoDriver(tcp_cfg)
    # First listeners: the time the scan is in the topic (parsed), which the step reads.
    runtime_tcp.topic.add_listener(lambda s: arrived(tcp_at, s))
    runtime_udp.topic.add_listener(lambda s: arrived(udp_at, s))

    receiver = ScanReceiver()
    transport, _ = await loop.create_datagram_endpoint(
        lambda: Inbox(receiver, share_at), local_addr=("127.0.0.1", 0)
    )
    share = ScanRepublisher(
        transport.get_extra_info("sockname"), tcp_cfg, lambda: runtime_tcp.params
    )

    def republish(scan: Scan) -> None:
        t0 = time.perf_counter_ns()
        share.publish(scan)
        republish_ns.append(time.perf_counter_ns() - t0)

    runtime_tcp.topic.add_listener(republish)
    tasks = [asyncio.create_task(runtime_tcp.run()), asyncio.create_task(runtime_udp.run())]
    forwarder: ScanForwarder | None = None
    try:
        # The driver signals no "bound" event; this polls once, before anything is measured.
        while runtime_udp.bound_port is None:  # noqa: ASYNC110
            await asyncio.sleep(0.01)
        forwarder = ScanForwarder(("127.0.0.1", runtime_udp.bound_port))
        fwd = forwarder
        urg_node.topic.add_listener(
            lambda s: fwd.forward(as_ros_message(s, urg_node.params or fake.params))
        )
        tasks.append(asyncio.create_task(urg_node.run()))
        await asyncio.sleep(WARMUP_S)
        start = max(fake.sent_at)
        republish_ns.clear()
        await asyncio.sleep(seconds)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if forwarder is not None:
            forwarder.close()
        share.close()
        transport.close()
        await fake.close()

    sent = {ms: t for ms, t in fake.sent_at.items() if ms > start}
    both = sorted(ms for ms in sent if ms in tcp_at and ms in udp_at)
    tcp = np.array([(tcp_at[ms] - sent[ms]) / 1e6 for ms in both])
    udp = np.array([(udp_at[ms] - sent[ms]) / 1e6 for ms in both])
    shared = np.array([(share_at[ms] - sent[ms]) / 1e6 for ms in both if ms in share_at])
    cost = np.array(republish_ns) / 1e6
    out: dict[str, float | int] = {"scans_sent": len(sent), "scans_in_both": len(both)}
    for name, values in (
        ("tcp", tcp),
        ("udp", udp),
        ("udp_minus_tcp", udp - tcp),
        ("share", shared),
        ("republish_cost", cost),
    ):
        out[f"{name}_p50_ms"] = float(np.percentile(values, 50))
        out[f"{name}_p99_ms"] = float(np.percentile(values, 99))
    out["share_scans"] = len(shared)
    out["udp_lost"] = sum(1 for ms in sent if ms in tcp_at and ms not in udp_at)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    figures = asyncio.run(measure(args.seconds))
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"scans sent {figures['scans_sent']}, read by both topologies {figures['scans_in_both']}")
    print(f"{'sensor -> runtime topic':<34} {'p50 ms':>8} {'p99 ms':>8} {'p99 / 25 ms':>12}")
    for name, what in (
        ("tcp", "tcp (runtime owns)"),
        ("udp", "udp (ROS owns, via urg_udp)"),
        ("udp_minus_tcp", "the UDP hop's cost (udp - tcp)"),
        ("share", "share: sensor -> bridge (runtime owns)"),
        ("republish_cost", "republish cost in the runtime"),
    ):
        p50, p99 = figures[f"{name}_p50_ms"], figures[f"{name}_p99_ms"]
        print(f"{what:<34} {p50:8.3f} {p99:8.3f} {p99 / PERIOD_MS:11.1%}")
    print(
        f"udp p50 / tcp p50: {figures['udp_p50_ms'] / figures['tcp_p50_ms']:.2f}x; "
        f"udp p99 / tcp p99: {figures['udp_p99_ms'] / figures['tcp_p99_ms']:.2f}x"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
