"""Run one ROS subscription until the node is shut down, on ROS 2 (rclpy) or ROS 1 (rospy).

The bridges that feed the runtime from ROS (ENML's poses, urg_node's scans) differ only in the
message they take and what they send on; how a node subscribes and spins is written here once.
ROS is imported only when ``spin`` runs, so the bridges' conversions import and test without it.

On ROS 1 the node waits for its master and rejoins a restarted one (``ros1_node``), and a
publisher of another type or layout is named in the bridge's log (``ros_refusal``).
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
from collections.abc import Callable
from typing import Any

from automata import exit_codes
from automata.bridges import ros1_node
from automata.bridges.ros_refusal import RefusalLog

log = logging.getLogger(__name__)


def spin(node: str, message: tuple[str, str], topic: str, callback: Callable[[Any], None]) -> int:
    """Subscribe ``callback`` to ``topic`` (``message``: module and class, e.g.
    ``("sensor_msgs.msg", "LaserScan")``) as ``node`` until shutdown; an exit code."""
    if importlib.util.find_spec("rclpy") is not None:
        _spin_ros2(node, message, topic, callback)
    elif importlib.util.find_spec("rospy") is not None:
        _spin_ros1(node, message, topic, callback)
    else:
        log.error("neither rospy (ROS 1) nor rclpy (ROS 2) is importable: source ROS first")
        return exit_codes.USAGE
    return exit_codes.OK


def _message_type(message: tuple[str, str]) -> Any:
    module, name = message
    return getattr(importlib.import_module(module), name)


def _spin_ros1(
    node: str, message: tuple[str, str], topic: str, callback: Callable[[Any], None]
) -> None:
    rospy = ros1_node.start(node)
    if rospy is None:
        return
    RefusalLog.install(rospy.resolve_name(topic))
    # queue_size 1: only the newest message matters to a controller; older ones are stale.
    rospy.Subscriber(topic, _message_type(message), callback, queue_size=1, tcp_nodelay=True)
    rospy.spin()


def _spin_ros2(
    node: str, message: tuple[str, str], topic: str, callback: Callable[[Any], None]
) -> None:
    rclpy = importlib.import_module("rclpy")
    rclpy.init()
    ros_node = rclpy.create_node(node)
    ros_node.create_subscription(_message_type(message), topic, callback, 1)
    try:
        rclpy.spin(ros_node)
    finally:
        ros_node.destroy_node()
        rclpy.shutdown()
