"""The LiDAR's two topologies with the real process (issue 16). The runtime owns it and shares
it (``lidar.republish``): `automata run` reads FakeHokuyo over TCP and sends every scan on,
the bridge's receiver reads each datagram as the scan the fake sent, and with the bridge gone
the car drives on. ROS owns it (``lidar.transport: udp``): the car drives on the scans
urg_node's bridge forwards, and stops once they end."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from wire_scenarios import (
    BENCH,
    CRUISE_SPEED,
    EVENT_TIMEOUT_S,
    READY_TIMEOUT_S,
    car,
    stop_deadline,
)

from automata.bench.wire.bench import READY_LINE, free_udp_port
from automata.bridges.scan_relay import to_laser_scan
from automata.bridges.udp_scan import ScanReceiver, fill_message
from automata.bridges.urg_udp import ScanForwarder
from automata.config import LidarConfig
from automata.drivers.hokuyo import HokuyoDriver
from automata.messages import Scan
from firmware_protocol import scip

pytestmark = pytest.mark.system

SCANS = 40  # 1 s at 40 Hz
STEPS = 1081


def test_every_scan_reaches_the_bridge_and_a_missing_bridge_changes_nothing(
    tmp_path: Path,
) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(EVENT_TIMEOUT_S)
        port = rx.getsockname()[1]
        with car(tmp_path, overrides={"lidar.republish": f"127.0.0.1:{port}"}) as c:
            c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
            receiver = ScanReceiver()
            sensor_ms = []
            for _ in range(SCANS):
                data, addr = rx.recvfrom(65535)
                laser = receiver.receive(data, time.time_ns(), str(addr[0]))
                assert laser is not None, receiver.rejected
                assert laser.ranges.size == STEPS
                assert receiver.last_scan is not None
                sensor_ms.append(receiver.last_scan.t_sensor_ms)
            # Each one the fake sent, in order, and none lost on the way: a revolution missing
            # between the first and the last received is one the fake itself dropped because
            # the runtime read too slowly (a loaded host), as the sensor does, never the
            # republish's (judged by what the fake sent, not by its pacing).
            fake = c.wire.lidar
            sent = [s.timestamp_ms for s in list(fake.history)]
            got = [t % (1 << 24) for t in sensor_ms]
            assert set(got) <= set(sent)
            at = [sent.index(t) for t in got]
            assert at == sorted(set(at))  # in order, none twice
            assert (at[-1] - at[0] + 1) - len(got) <= fake.scans_dropped
            status = c.proc.wait_for_line(
                rf"republish 127\.0\.0\.1:{port} sent (\d+) failed 0", 5.0, after=c.proc.mark()
            )
            assert int(status[1]) >= SCANS
            rx.close()  # the bridge stops: nothing comes back to the runtime, it drives on
            mark = c.proc.mark()
            d0 = c.world.distance
            c.wait(lambda: c.world.distance >= d0 + 2.0, "2 m driven with the bridge gone")
            c.proc.wait_for_line(r"run armed .*republish .* failed 0", 5.0, after=mark)


class UrgNodeStandIn:
    """ROS owning the sensor, on the wire's loop: a SCIP client of the fake in urg_node's
    place (the runtime's own driver: no ROS here), each scan made a LaserScan as ROS holds it
    and handed to the real bridge (``urg_udp.ScanForwarder``) aimed at the runtime."""

    def __init__(self, fake_port: int, runtime_port: int) -> None:
        self.client = HokuyoDriver(LidarConfig(host="127.0.0.1", port=fake_port))
        self.forwarder = ScanForwarder(("127.0.0.1", runtime_port))
        self.client.topic.add_listener(self._forward)
        self.task: asyncio.Task[None] | None = None

    def _forward(self, scan: Scan) -> None:
        params = self.client.params or scip.UST_10LX
        laser = to_laser_scan(scan, frame_id="laser", params=params, cluster=1)
        msg = SimpleNamespace(header=SimpleNamespace(stamp=None, frame_id=""))
        fill_message(msg, laser, lambda s, n: SimpleNamespace(sec=s, nanosec=n))
        self.forwarder.forward(msg)

    def start(self) -> None:
        self.task = asyncio.get_running_loop().create_task(self.client.run())

    async def stop(self) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self.task
        self.forwarder.close()


def test_ros_owning_the_lidar_drives_on_urg_nodes_scans_and_stops_when_they_end(
    tmp_path: Path,
) -> None:
    port = free_udp_port()
    settings = {"lidar.transport": "udp", "lidar.port": str(port)}
    with car(tmp_path, overrides=settings) as c:
        urg = UrgNodeStandIn(c.wire.lidar.port, port)
        c.bench.call(urg.start)
        try:
            c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
            c.wait_cruising(CRUISE_SPEED)
            assert urg.forwarder.sent > 0
            assert urg.forwarder.rejected == 0
            mark = c.proc.mark()
            t_stop = c.act_async(urg.stop)  # urg_node (or its bridge) ends: no more scans
            first = c.wait_stopped_after(t_stop, "a brake after the scans ended")
            peak = max(x.speed for x in c.wire.commands_since(t_stop) if x.t_ns <= first.t_ns)
            took = (first.t_ns - t_stop) / 1e9
            assert took <= stop_deadline(BENCH.supervisor.lidar_max_age, peak), took
            c.proc.wait_for_line(r"lidar_stale", 5.0, after=mark)
        finally:
            c.bench.run(urg.stop)
