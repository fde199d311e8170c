"""A copy of every scan the runtime reads, for ROS: the topology where the runtime owns the
Hokuyo (``lidar.transport: tcp``) and ENML gets its scans through the bridge
(``lidar.republish: ip:port``; ``automata.bridges.udp_scan`` publishes them on ``/scan``).

Each scan goes out as one datagram, the SCIP MD block the sensor itself would send
(``scan_relay.to_relay_datagram``: the same format as the ``transport: udp`` input, so the
bridge reads it with the driver's own checks), stamped with the sensor's 24-bit ms counter.

It must never stall or break the control loop, which reads the same scans: the socket is
non-blocking and the target an IP (no resolver), so a send either goes at once or fails; a
failure (a full socket buffer, a network that is down, a scan that cannot be encoded) is
counted by kind and logged the first time, never raised; the scan itself is already in the
topic the step reads (``Topic.publish`` sets ``latest`` before it calls listeners). Nothing
comes back on this socket: the bridge answers nothing, and the car's safety never depends
on it (the bridge or ENML dying changes nothing here).
"""

from __future__ import annotations

import errno
import logging
import socket
from collections import Counter
from collections.abc import Callable
from typing import Final

from automata.bridges.scan_relay import to_laser_scan, to_relay_datagram
from automata.config import LidarConfig
from automata.messages import Scan
from firmware_protocol import EncodeError, scip

__all__ = ["ENCODE_FAILED", "ScanRepublisher"]

log = logging.getLogger("automata.runtime")

# The failure kind of a scan that could not be made into a datagram (a bug or a sensor
# that answered other steps than configured); a send's failures are named by their errno.
ENCODE_FAILED: Final = "encode"
# What the block's PP-derived checks assume before the sensor has answered PP (never used
# in practice: the driver publishes no scan before its geometry).
_DEFAULT_PARAMS: Final = scip.UST_10LX


class ScanRepublisher:
    """A listener on the LiDAR topic: ``publish(scan)`` sends its datagram to ``target``."""

    def __init__(
        self,
        target: tuple[str, int],
        lidar: LidarConfig,
        params: Callable[[], scip.SensorParams | None] = lambda: None,
    ) -> None:
        self.target = target
        self.sent = 0
        self.failed: Counter[str] = Counter()
        self._steps = (lidar.first_step, lidar.last_step, lidar.cluster)
        self._params = params
        family = socket.AF_INET6 if ":" in target[0] else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    def publish(self, scan: Scan) -> None:
        params = self._params() or _DEFAULT_PARAMS
        try:
            laser = to_laser_scan(scan, frame_id="", params=params, cluster=self._steps[2])
            data = to_relay_datagram(laser, steps=self._steps, params=params)
        except EncodeError as e:
            self._count(ENCODE_FAILED, str(e))
            return
        try:
            self._sock.sendto(data, self.target)
        except OSError as e:  # BlockingIOError included: a full buffer drops this scan
            self._count(errno.errorcode.get(e.errno or 0, "OSError"), str(e))
            return
        self.sent += 1

    def figures(self) -> dict[str, object]:
        """For the status as data: the target, sent, and the failures by kind."""
        return {"target": list(self.target), "sent": self.sent, "failed": dict(self.failed)}

    def line(self) -> str:
        """For the status line: sent, and the failures by kind."""
        failed = ",".join(f"{k}:{n}" for k, n in sorted(self.failed.items())) or "0"
        return f"republish {self.target[0]}:{self.target[1]} sent {self.sent} failed {failed}"

    def close(self) -> None:
        self._sock.close()

    def _count(self, kind: str, detail: str) -> None:
        self.failed[kind] += 1
        if self.failed[kind] == 1:  # the first of its kind; the rest are in the status line
            log.warning("lidar republish to %s:%d failed (%s): %s", *self.target, kind, detail)
