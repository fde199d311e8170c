"""The pure conversions of the two LiDAR topologies (docs/lidar.md).

The Hokuyo is taken to serve one client at a time (unconfirmed: firmware_protocol/
PROTOCOLS-scip.md), so one process owns it and the other gets its scans:

- *the runtime owns the sensor*: each ``Scan`` it reads becomes a ``LaserScanFields``
  (``to_laser_scan``), the fields of a ``sensor_msgs/LaserScan`` for ENML's ``/scan``, stamped
  by the sensor's own clock and in the configured frame;
- *ROS owns the sensor* (urg_node): each ``LaserScan`` (read by ``from_ros``, duck-typed, ROS 1
  or 2) becomes one datagram for the runtime's ``transport: udp`` input (``to_relay_datagram``):
  the SCIP MD block the sensor itself would send, so the driver's checks (steps, checksums,
  order, the 24-bit clock's wrap) apply unchanged.

A ``Scan`` through both (``to_laser_scan`` then ``to_relay_datagram``, read by the driver's
``RelaySession``) comes back with the same ranges and sensor time. ``automata.bridges.urg_udp``
runs the second direction as a ROS node; in the first the runtime sends the same datagram
(``automata.runtime.scan_share``, ``lidar.republish``) and ``automata.bridges.udp_scan``
publishes it. Nothing here imports ROS.

Stamps: ``to_laser_scan`` stamps ``epoch_ns + t_sensor_ms`` (ms as ns): the sensor's clock,
which the node would offset onto ROS time with ``epoch_ns`` (how it estimates that offset is
the node's to decide). ``to_relay_datagram`` sends the stamp's ms modulo 2**24, as the
sensor's counter does; the driver unwraps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from automata.messages import Scan
from firmware_protocol import EncodeError, scip

__all__ = [
    "NO_RETURN_MM",
    "LaserScanFields",
    "from_ros",
    "to_laser_scan",
    "to_relay_datagram",
]

_NS_PER_MS: Final = 1_000_000
_NS_PER_S: Final = 1_000_000_000
_COUNTER_MODULUS: Final = scip.MAX_TIMESTAMP + 1
# What a range with no valid return is sent as: an error code (below every sensor's DMIN),
# which the driver turns back into NaN.
NO_RETURN_MM: Final = 0


@dataclass(frozen=True, slots=True)
class LaserScanFields:
    """The fields of one ``sensor_msgs/LaserScan`` (intensities left out)."""

    frame_id: str
    stamp_ns: int  # header.stamp, in ns on the clock it is stamped by
    angle_min: float  # rad, of the first range
    angle_max: float  # rad, of the last range
    angle_increment: float  # rad between ranges
    time_increment: float  # s between ranges
    scan_time: float  # s between scans
    range_min: float  # m
    range_max: float  # m
    ranges: npt.NDArray[np.float32]  # m; NaN: no valid return

    @property
    def stamp_sec(self) -> int:
        return self.stamp_ns // _NS_PER_S

    @property
    def stamp_nanosec(self) -> int:
        return self.stamp_ns % _NS_PER_S


def to_laser_scan(
    scan: Scan,
    *,
    frame_id: str,
    params: scip.SensorParams,
    cluster: int,
    epoch_ns: int = 0,
) -> LaserScanFields:
    """``scan`` (of steps grouped by ``cluster``, read from a sensor of ``params``) as the
    fields of a LaserScan in ``frame_id``, stamped ``epoch_ns`` plus its sensor time.

    Angles are the clusters' centres, as the driver's; with a last cluster shorter than the
    others (the step range not a multiple of ``cluster``) its centre is up to half a cluster
    short of ``angle_min + (n - 1) * angle_increment``, which a LaserScan cannot say.
    """
    if scan.ranges_m.size == 0:
        raise EncodeError("a scan without ranges has no LaserScan")
    group = max(cluster, 1)
    period_s = 60.0 / params.scan_rpm
    ranges = np.array(scan.ranges_m, dtype=np.float32)
    ranges.flags.writeable = False
    return LaserScanFields(
        frame_id=frame_id,
        stamp_ns=epoch_ns + scan.t_sensor_ms * _NS_PER_MS,
        angle_min=float(scan.angles[0]),
        angle_max=float(scan.angles[-1]),
        angle_increment=2.0 * math.pi * group / params.ares,
        time_increment=period_s * group / params.ares,
        scan_time=period_s,
        range_min=params.dmin_mm / 1000.0,
        range_max=params.dmax_mm / 1000.0,
        ranges=ranges,
    )


def to_relay_datagram(
    laser: LaserScanFields, *, steps: tuple[int, int, int], params: scip.SensorParams
) -> bytes:
    """The datagram for the runtime's UDP input: an MD scan block of ``steps`` (first, last,
    cluster: the runtime's ``lidar`` config) stamped with ``laser``'s ms modulo 2**24.

    EncodeError when ``laser`` is not a scan of those steps of a sensor of ``params`` (the
    driver would count it as ``unexpected_scan``): the wrong number of ranges, or a first
    angle or an increment more than a quarter of a step off.
    """
    first, last, cluster = steps
    group = max(cluster, 1)
    count = (last - first) // group + 1 if last >= first else 0
    if laser.ranges.size != count:
        raise EncodeError(
            f"steps {first}..{last} by {group} are {count} ranges; the scan has {laser.ranges.size}"
        )
    step_rad = 2.0 * math.pi / params.ares
    want_min = float(params.angles(first, last, group)[0])
    if not math.isclose(laser.angle_min, want_min, abs_tol=step_rad / 4):
        raise EncodeError(
            f"the scan starts at {laser.angle_min:.5f} rad; steps {first}.. start at "
            f"{want_min:.5f} rad"
        )
    if count > 1 and not math.isclose(
        laser.angle_increment, group * step_rad, abs_tol=step_rad / 4
    ):
        raise EncodeError(
            f"the scan's increment is {laser.angle_increment:.6f} rad; cluster {group} of "
            f"{params.model} is {group * step_rad:.6f} rad"
        )
    metres = np.asarray(laser.ranges, dtype=np.float64)
    finite = np.isfinite(metres)
    # Compared in whole mm: float32 metres sit a hair either side of the limits they equal.
    mm = np.rint(np.where(finite, metres, 0.0) * 1000.0)
    lo, hi = round(laser.range_min * 1000.0), round(laser.range_max * 1000.0)
    valid = finite & (mm >= lo) & (mm <= hi)
    values = np.clip(np.where(valid, mm, NO_RETURN_MM), 0, scip.MAX_DISTANCE).astype(np.uint32)
    timestamp_ms = (laser.stamp_ns // _NS_PER_MS) % _COUNTER_MODULUS
    echo = scip.md(first, last, cluster).decode("ascii").rstrip("\n")
    return scip.encode_scan(echo, timestamp_ms, values)


def from_ros(msg: Any) -> LaserScanFields:
    """A ``sensor_msgs/LaserScan`` (ROS 1: ``stamp.secs/nsecs``; ROS 2: ``sec/nanosec``)."""
    stamp = msg.header.stamp
    if hasattr(stamp, "secs"):
        stamp_ns = int(stamp.secs) * _NS_PER_S + int(stamp.nsecs)
    else:
        stamp_ns = int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)
    ranges = np.array(msg.ranges, dtype=np.float32)
    ranges.flags.writeable = False
    return LaserScanFields(
        frame_id=str(msg.header.frame_id),
        stamp_ns=stamp_ns,
        angle_min=float(msg.angle_min),
        angle_max=float(msg.angle_max),
        angle_increment=float(msg.angle_increment),
        time_increment=float(msg.time_increment),
        scan_time=float(msg.scan_time),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
        ranges=ranges,
    )
