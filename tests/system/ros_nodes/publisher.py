"""A publisher of some message type on a topic, default-valued, at 10 Hz: what a bridge must
refuse when the type or its layout is not the one it reads.

    python3 publisher.py TOPIC MODULE CLASS    (e.g. localization geometry_msgs.msg Pose2D)
"""

from __future__ import annotations

import importlib
import sys

import rospy

topic, module, name = sys.argv[1:4]
msg_type = getattr(importlib.import_module(module), name)
rospy.init_node("other_publisher", anonymous=True)
pub = rospy.Publisher(topic, msg_type, queue_size=1)
print(f"publisher: {msg_type._type} on {topic}", flush=True)
rate = rospy.Rate(10)
while not rospy.is_shutdown():
    pub.publish(msg_type())
    rate.sleep()
