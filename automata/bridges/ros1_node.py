"""Start a bridge's ROS 1 node: once its master answers, with its log still on stderr, and
watched for a master that goes away or is replaced (``ros_master``).

``rospy.init_node`` fails without a master, and configures Python's logging from ROS's own
file, which sends the root logger to ``$ROS_LOG_DIR`` only: a bridge's own messages (a scan
refused, a lost master) would reach neither the terminal nor journald. So the ``automata``
logger gets back the stderr handler the bridge set up (they still reach the ROS log too).
"""

from __future__ import annotations

import importlib
import logging
from types import ModuleType

from automata.bridges import ros_master

__all__ = ["start"]

log = logging.getLogger(__name__)


def start(node: str) -> ModuleType | None:
    """rospy with ``node`` initialised and watched; None when the wait was given up."""
    uri = ros_master.master_uri()
    stderr = [h for h in logging.getLogger().handlers if isinstance(h, logging.StreamHandler)]
    try:
        machine = ros_master.wait(node, uri)
    except KeyboardInterrupt:  # Ctrl-C before any master came: nothing started, nothing to undo
        log.info("%s: stopped while waiting for the ROS master at %s", node, uri)
        return None
    if machine is None:
        return None
    rospy = importlib.import_module("rospy")
    rospy.init_node(node)
    ours = logging.getLogger("automata")
    for handler in stderr:
        if handler not in logging.getLogger().handlers and handler not in ours.handlers:
            ours.addHandler(handler)
    ros_master.watch(node, uri, machine)
    return rospy
