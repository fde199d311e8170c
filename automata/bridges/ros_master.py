"""A ROS 1 bridge's hold on its master: wait for it, notice when it goes, come back with it.

rospy cannot start without a master (``init_node`` fails to initialise time), and a node
does not register again with a master that was restarted: its topics would be silently gone
from the graph. So a bridge first waits here for the master (``wait``), and once its node
runs, a thread (``watch``) asks the master for its pid every ``POLL_S``: a master that went
away is logged, and one that is back (or was replaced between two polls, a new pid) makes the
bridge start itself anew with the same arguments (``os.execv``: the same pid, so a service
manager sees one process), whose node then registers with the new master.

``MasterWatch`` is the state machine, fed what each poll saw; it imports nothing of ROS.
The master is asked over its XML-RPC API (``getPid``), the same call ``rosnode`` makes.
"""

from __future__ import annotations

import enum
import http.client
import logging
import os
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Callable
from typing import Any, Final

__all__ = [
    "DEFAULT_MASTER_URI",
    "POLL_S",
    "Change",
    "MasterWatch",
    "master_pid",
    "master_uri",
    "wait",
    "watch",
]

log = logging.getLogger(__name__)

DEFAULT_MASTER_URI: Final = "http://localhost:11311"  # ROS 1's own default
# How often the master is asked: a lost master is noticed within this, and a bridge that
# waits for one starts this long after it at most. Each poll is one small loopback request.
POLL_S: Final = 0.5
# One getPid answer from a master on the same machine or LAN takes milliseconds; a master
# that has not answered in this long is as good as gone for this poll.
REQUEST_TIMEOUT_S: Final = 2.0
CALLER_ID: Final = "/automata_bridge_watch"


class Change(enum.Enum):
    """What one poll changed; the ones that need action are ``REJOIN``."""

    WAITING = "waiting"  # no master yet, never seen one
    CONNECTED = "connected"  # the first master seen
    LOST = "lost"  # the master this node registered with stopped answering
    REJOIN = "rejoin"  # a master answers that this node never registered with


class MasterWatch:
    """Fed the pid each poll saw (None: no answer); says what changed, or None."""

    def __init__(self) -> None:
        self.pid: int | None = None  # the master this node registered with
        self._polled = False
        self._down = False

    def observe(self, pid: int | None) -> Change | None:
        first = not self._polled
        self._polled = True
        if pid is None:
            if self.pid is None:
                return Change.WAITING if first else None
            if self._down:
                return None
            self._down = True
            return Change.LOST
        if self.pid is None:
            self.pid = pid
            return Change.CONNECTED
        if self._down or pid != self.pid:
            self.pid, self._down = pid, False
            return Change.REJOIN
        return None


def master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI") or DEFAULT_MASTER_URI


class _TimeoutTransport(xmlrpc.client.Transport):
    def make_connection(self, host: tuple[str, dict[str, str]] | str) -> http.client.HTTPConnection:
        conn = super().make_connection(host)
        conn.timeout = REQUEST_TIMEOUT_S
        return conn


def master_pid(uri: str) -> int | None:
    """The pid of the master at ``uri``, or None when none answers."""
    proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport())
    try:
        answer: Any = proxy.getPid(CALLER_ID)
        code, _, pid = answer  # the master API's [code, status message, value]
    except (OSError, xmlrpc.client.Error, ValueError, TypeError):
        return None
    finally:
        proxy("close")()
    return int(pid) if code == 1 else None


def wait(
    node: str,
    uri: str,
    stopping: Callable[[], bool] = lambda: False,
    poll: Callable[[str], int | None] = master_pid,
) -> MasterWatch | None:
    """Block until the master at ``uri`` answers (saying so once while it does not); the
    watch that saw it, or None when ``stopping()`` said to give up first."""
    machine = MasterWatch()
    while not stopping():
        change = machine.observe(poll(uri))
        if change is Change.WAITING:
            log.warning("%s: no ROS master at %s yet: waiting for it", node, uri)
        elif change is Change.CONNECTED:
            log.info("%s: ROS master at %s (pid %s): starting the node", node, uri, machine.pid)
            return machine
        time.sleep(POLL_S)
    return None


def restart_self() -> None:
    """This process anew with the same interpreter and arguments (never returns)."""
    for handler in logging.getLogger().handlers:
        handler.flush()
    os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])


def watch(
    node: str,
    uri: str,
    machine: MasterWatch,
    rejoin: Callable[[], None] = restart_self,
    poll: Callable[[str], int | None] = master_pid,
) -> threading.Thread:
    """A daemon thread that polls the master for as long as the process lives: logs a lost
    master, and calls ``rejoin`` when one answers that this node never registered with."""

    def loop() -> None:
        while True:
            time.sleep(POLL_S)
            change = machine.observe(poll(uri))
            if change is Change.LOST:
                log.warning(
                    "%s: lost the ROS master at %s: nothing flows until it is back; waiting",
                    node,
                    uri,
                )
            elif change is Change.REJOIN:
                log.warning(
                    "%s: a ROS master is back at %s (pid %s): restarting the node to register "
                    "with it",
                    node,
                    uri,
                    machine.pid,
                )
                rejoin()

    thread = threading.Thread(target=loop, name="ros-master-watch", daemon=True)
    thread.start()
    return thread
