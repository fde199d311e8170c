"""ENML's subscription to ``scan``, in its place: one JSON line per LaserScan received
(header, geometry, and the ranges in whole millimetres, -1 for no return).

    python3 scan_listener.py
"""

from __future__ import annotations

import json
import math

import rospy
from sensor_msgs.msg import LaserScan


def received(msg: LaserScan) -> None:
    line = {
        "frame_id": msg.header.frame_id,
        "stamp_ns": msg.header.stamp.to_nsec(),
        "angle_min": msg.angle_min,
        "angle_max": msg.angle_max,
        "angle_increment": msg.angle_increment,
        "time_increment": msg.time_increment,
        "scan_time": msg.scan_time,
        "range_min": msg.range_min,
        "range_max": msg.range_max,
        "ranges_mm": [round(r * 1000) if math.isfinite(r) else -1 for r in msg.ranges],
    }
    print("scan " + json.dumps(line), flush=True)


rospy.init_node("enml_scan_listener")
rospy.Subscriber("scan", LaserScan, received, queue_size=10)
print("listener: subscribed", flush=True)
rospy.spin()
