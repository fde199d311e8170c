"""Publish the runtime's scans on ROS: a ROS node that turns each datagram the runtime
republishes (``lidar.republish``) into a ``sensor_msgs/LaserScan`` on ``scan``.

The topology where the runtime owns the Hokuyo (``lidar.transport: tcp``; the sensor is taken
to serve one client at a time: firmware_protocol/PROTOCOLS-scip.md): ENML reads the runtime's
scans from here and needs no urg_node. Each datagram is the SCIP MD block the sensor sent
(``scan_relay.to_relay_datagram``), read with the runtime driver's own checks (``RelaySession``:
steps, checksums, order, the 24-bit clock's wrap); one that fails them is dropped and counted
(``ScanReceiver.rejected``), as is one from a sender not in ``--allow`` (empty: any, which the
loopback bind makes this computer only). ``--first-step``, ``--last-step`` and ``--cluster``
must be the runtime's ``lidar`` settings.

Stamps: ``header.stamp`` is the sensor's own time of the scan on the ROS clock: its ms counter
(unwrapped) plus an offset, the smallest ``ROS time at receipt - sensor time`` over the last
``OFFSET_WINDOW`` scans (the least-delayed scan bounds the offset from above; a window, not
all time, so the two clocks' drift cannot build up). ``header.frame_id`` is ``--frame``.

Run it beside ENML (ROS 1: ``python3 -m automata.bridges.udp_scan``; ROS 2 is detected when
``rclpy`` is importable). ROS is imported only when the node runs, so the conversion is
testable anywhere and the runtime never depends on ROS.
"""

from __future__ import annotations

import argparse
import array
import importlib
import importlib.util
import logging
import socket
from collections import Counter, deque
from collections.abc import Callable, Sequence
from typing import Any, Final

from automata import exit_codes
from automata.bridges import ros1_node
from automata.bridges.scan_relay import LaserScanFields, to_laser_scan
from automata.messages import Scan
from automata.protocols.hokuyo import RelaySession, ScanStream
from automata.protocols.machine import Fault
from automata.udp_sources import SOURCE_NOT_ALLOWED, SourceFilter
from firmware_protocol import scip

__all__ = [
    "DEFAULT_BIND",
    "DEFAULT_FRAME",
    "DEFAULT_TOPIC",
    "OFFSET_WINDOW",
    "ScanReceiver",
    "fill_message",
    "main",
]

log = logging.getLogger(__name__)

DEFAULT_TOPIC: Final = "scan"
DEFAULT_FRAME: Final = "laser"  # ENML's and urg_node's default
DEFAULT_BIND: Final = ("127.0.0.1", 10941)  # ut_automata.yaml's lidar.republish
# The sensor the datagrams are read as (as the runtime's UDP input: no PP arrives over UDP).
PARAMS: Final = scip.UST_10LX
# Scans over which the clock offset is the minimum: 10 s at 40 Hz. Long enough that some scan
# in it went through unqueued; short enough that 100 ppm of drift moves the offset 1 ms.
OFFSET_WINDOW: Final = 400
# How long a receive waits before the node checks whether ROS is shutting down.
POLL_S: Final = 0.5
_NS_PER_MS: Final = 1_000_000
_MAX_DATAGRAM: Final = 65535


class ScanReceiver:
    """The runtime's datagrams to LaserScan fields; ``receive`` one at a time, with the ROS
    time it arrived at. Pure: no socket, no clock."""

    def __init__(
        self,
        steps: tuple[int, int, int] = (PARAMS.amin, PARAMS.amax, 1),
        *,
        frame_id: str = DEFAULT_FRAME,
        allow_sources: tuple[str, ...] = (),
        window: int = OFFSET_WINDOW,
    ) -> None:
        self.frame_id = frame_id
        self.cluster = steps[2]
        self.published = 0
        self.rejected: Counter[str] = Counter()
        self.last_scan: Scan | None = None  # the newest scan published, as the driver read it
        self._sources = SourceFilter(allow_sources)
        self._session = RelaySession(ScanStream(*steps))
        self._session.start(0)
        # (index, offset) candidates, increasing offset: the window's minimum is the first.
        self._offsets: deque[tuple[int, int]] = deque()
        self._window = window

    @property
    def offset_ns(self) -> int | None:
        """ROS time minus sensor time, as estimated (None before the first scan)."""
        return self._offsets[0][1] if self._offsets else None

    def receive(
        self, data: bytes, ros_now_ns: int, source: str = "127.0.0.1"
    ) -> LaserScanFields | None:
        """The LaserScan of one datagram, or None (rejected: counted by kind)."""
        if not self._sources.allows(source):
            self.rejected[SOURCE_NOT_ALLOWED] += 1
            return None
        scan: Scan | None = None
        for event in self._session.receive(data, ros_now_ns).events:
            if isinstance(event, Fault):
                self.rejected[event.kind] += 1
            elif isinstance(event, Scan):
                scan = event
        if scan is None:
            return None
        epoch = self._offset(ros_now_ns - scan.t_sensor_ms * _NS_PER_MS)
        self.published += 1
        self.last_scan = scan
        return to_laser_scan(
            scan, frame_id=self.frame_id, params=PARAMS, cluster=self.cluster, epoch_ns=epoch
        )

    def _offset(self, candidate: int) -> int:
        """The sliding window's minimum with ``candidate`` added (a monotone deque)."""
        offsets = self._offsets
        index = self.published
        while offsets and offsets[-1][1] >= candidate:
            offsets.pop()
        offsets.append((index, candidate))
        while offsets[0][0] <= index - self._window:
            offsets.popleft()
        return offsets[0][1]


def fill_message(msg: Any, laser: LaserScanFields, make_stamp: Callable[[int, int], Any]) -> Any:
    """``msg`` (a fresh ``sensor_msgs/LaserScan``, ROS 1 or 2) with ``laser``'s fields;
    ``make_stamp(sec, nanosec)`` builds the ROS version's time. Returns ``msg``."""
    msg.header.stamp = make_stamp(laser.stamp_sec, laser.stamp_nanosec)
    msg.header.frame_id = laser.frame_id
    msg.angle_min = laser.angle_min
    msg.angle_max = laser.angle_max
    msg.angle_increment = laser.angle_increment
    msg.time_increment = laser.time_increment
    msg.scan_time = laser.scan_time
    msg.range_min = laser.range_min
    msg.range_max = laser.range_max
    # array('f'): what both ROS versions serialise float32[] from without a per-value check.
    msg.ranges = array.array("f", laser.ranges.tobytes())
    return msg


def _serve(
    sock: socket.socket,
    receiver: ScanReceiver,
    publish: Callable[[LaserScanFields], None],
    now_ns: Callable[[], int],
    running: Callable[[], bool],
) -> None:
    sock.settimeout(POLL_S)
    while running():
        try:
            data, addr = sock.recvfrom(_MAX_DATAGRAM)
        except TimeoutError:
            continue
        laser = receiver.receive(data, now_ns(), str(addr[0]))
        if laser is not None:
            publish(laser)


def _run_ros1(topic: str, sock: socket.socket, receiver: ScanReceiver) -> None:
    rospy = ros1_node.start("udp_scan_bridge")
    if rospy is None:
        return
    msg_type = importlib.import_module("sensor_msgs.msg").LaserScan
    pub = rospy.Publisher(topic, msg_type, queue_size=1, tcp_nodelay=True)
    _serve(
        sock,
        receiver,
        lambda laser: pub.publish(fill_message(msg_type(), laser, rospy.Time)),
        lambda: int(rospy.Time.now().to_nsec()),
        lambda: not rospy.is_shutdown(),
    )


def _run_ros2(topic: str, sock: socket.socket, receiver: ScanReceiver) -> None:
    rclpy = importlib.import_module("rclpy")
    msg_type = importlib.import_module("sensor_msgs.msg").LaserScan
    time_type = importlib.import_module("builtin_interfaces.msg").Time
    rclpy.init()
    node = rclpy.create_node("udp_scan_bridge")
    qos = importlib.import_module("rclpy.qos").qos_profile_sensor_data
    pub = node.create_publisher(msg_type, topic, qos)
    clock = node.get_clock()

    def stamp(sec: int, nanosec: int) -> Any:
        return time_type(sec=sec, nanosec=nanosec)

    try:
        _serve(
            sock,
            receiver,
            lambda laser: pub.publish(fill_message(msg_type(), laser, stamp)),
            lambda: int(clock.now().nanoseconds),
            rclpy.ok,
        )
    finally:
        node.destroy_node()
        rclpy.shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--topic", default=DEFAULT_TOPIC)
    parser.add_argument("--frame", default=DEFAULT_FRAME, help="header.frame_id of each scan")
    parser.add_argument("--bind", default=DEFAULT_BIND[0], help="address to receive on")
    parser.add_argument("--port", type=int, default=DEFAULT_BIND[1])
    parser.add_argument("--allow", action="append", default=[], help="a sender's IP (repeat)")
    parser.add_argument("--first-step", type=int, default=PARAMS.amin)
    parser.add_argument("--last-step", type=int, default=PARAMS.amax)
    parser.add_argument("--cluster", type=int, default=1)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    if importlib.util.find_spec("rclpy") is not None:
        run = _run_ros2
    elif importlib.util.find_spec("rospy") is not None:
        run = _run_ros1
    else:
        log.error("neither rospy (ROS 1) nor rclpy (ROS 2) is importable: source ROS first")
        return exit_codes.USAGE
    receiver = ScanReceiver(
        (args.first_step, args.last_step, args.cluster),
        frame_id=args.frame,
        allow_sources=tuple(args.allow),
    )
    family = socket.AF_INET6 if ":" in args.bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        sock.bind((args.bind, args.port))
        try:
            run(args.topic, sock, receiver)
        finally:
            log.info("published %d scans; rejected %s", receiver.published, dict(receiver.rejected))
    return exit_codes.OK


if __name__ == "__main__":
    raise SystemExit(main())
