"""ENML's side of the graph, in its place: each pose the mocked car's localization sends
(LOC2, from the wire's PosePublisher at 40 Hz) is published as ENML publishes it, an
``amrl_msgs/Localization2DMsg`` on ``localization`` in the ``map`` frame, stamped with the
time of the pose, and the map's name in ``map``.

    python3 enml.py --listen PORT
"""

from __future__ import annotations

import argparse
import socket

import rospy
from amrl_msgs.msg import Localization2DMsg

from firmware_protocol import localization as loc2

parser = argparse.ArgumentParser()
parser.add_argument("--listen", type=int, required=True)
parser.add_argument("--map", default="GDC1")
args = parser.parse_args()

rospy.init_node("enml")
pub = rospy.Publisher("localization", Localization2DMsg, queue_size=1)
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", args.listen))
sock.settimeout(0.5)
published = 0
while not rospy.is_shutdown():
    try:
        data = sock.recv(65535)
    except TimeoutError:
        continue
    pose = loc2.decode(data)
    msg = Localization2DMsg()
    msg.header.seq = published
    msg.header.stamp = rospy.Time.from_sec(pose.stamp)
    msg.header.frame_id = "map"
    msg.pose.x, msg.pose.y, msg.pose.theta = pose.x, pose.y, pose.theta
    msg.map = args.map
    pub.publish(msg)
    published += 1
    if published == 1:
        print("enml: publishing", flush=True)
