"""urg_node's side of the graph, in its place: a UST-10LX's ``sensor_msgs/LaserScan`` on
``scan`` at 40 Hz, as urg_node fills it (frame ``laser``, 1081 ranges from -135 to +135
degrees in quarter degrees, stamped with ROS time), every range ``--range`` metres (the
mocked car's open field).

    python3 urg_node.py [--range 30.0] [--rate 40]
"""

from __future__ import annotations

import argparse
import math

import rospy
from sensor_msgs.msg import LaserScan

parser = argparse.ArgumentParser()
parser.add_argument("--range", type=float, default=30.0)
parser.add_argument("--rate", type=float, default=40.0)
args = parser.parse_args()

BEAMS = 1081
INCREMENT = math.radians(0.25)
rospy.init_node("urg_node")
pub = rospy.Publisher("scan", LaserScan, queue_size=1)
rate = rospy.Rate(args.rate)
published = 0
while not rospy.is_shutdown():
    msg = LaserScan()
    msg.header.seq = published
    msg.header.stamp = rospy.Time.now()
    msg.header.frame_id = "laser"
    msg.angle_min = -math.radians(135.0)
    msg.angle_max = math.radians(135.0)
    msg.angle_increment = INCREMENT
    msg.scan_time = 1.0 / args.rate
    msg.time_increment = msg.scan_time / 1440
    msg.range_min = 0.02
    msg.range_max = 30.0
    msg.ranges = [args.range] * BEAMS
    pub.publish(msg)
    published += 1
    if published == 1:
        print("urg_node: publishing", flush=True)
    rate.sleep()
