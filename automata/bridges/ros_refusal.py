"""A publisher of another message type or layout, said once and clearly by the bridge.

In ROS 1 a subscriber and a publisher of one topic agree on the message by its type name and
the MD5 of its definition when they connect; the publisher refuses a subscriber whose pair
differs with an ``error`` field in the handshake, which rospy reports only to its own log
file, as "unable to create subscriber transport", and retries with backoff. Nothing reaches
the bridge's callback, so the bridge forwards nothing (the runtime then sees a stale input
and the car stops), but the one person who can fix it would not know why.

``RefusalLog`` is a logging handler on rospy's internal logger: it reads the refusal out of
that report (``parse``) and logs it on the bridge's own log once per publisher version,
naming the topic, both types and both MD5s.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from typing import Final

__all__ = ["ROSPY_INTERNAL", "Refusal", "RefusalLog", "parse"]

log = logging.getLogger(__name__)

ROSPY_INTERNAL: Final = "rospy.internal"  # the logger rospy reports connection failures on

# The publisher's handshake errors, as rospy's topic manager words them (rospy/impl/
# tcpros_pubsub): another type name, and the same name with another MD5.
_OTHER_TYPE: Final = re.compile(
    r"topic types do not match: \[(?P<want>[^\]]+)\] vs\. \[(?P<have>[^\]]+)\]"
)
_OTHER_LAYOUT: Final = re.compile(
    r"wants topic \[(?P<topic>[^\]]+)\] to have datatype/md5sum \[(?P<want>[^\]]+)\], "
    r"but our version has \[(?P<have>[^\]]+)\]"
)


@dataclass(frozen=True, slots=True)
class Refusal:
    """A publisher's refusal of this node's subscription (MD5s: only when the names agree)."""

    topic: str
    want_type: str
    have_type: str
    want_md5: str = ""
    have_md5: str = ""

    @property
    def reason(self) -> str:
        if self.want_type != self.have_type:
            return "another message type"
        return "the same type name with another definition (a different .msg layout)"

    def __str__(self) -> str:
        have = f"{self.have_type} (md5 {self.have_md5})" if self.have_md5 else self.have_type
        want = f"{self.want_type} (md5 {self.want_md5})" if self.want_md5 else self.want_type
        return (
            f"refusing {self.topic}: its publisher sends {have}, this bridge reads {want}: "
            f"{self.reason}; nothing from that publisher is forwarded (the bridge keeps "
            "running and takes a matching publisher when one appears)"
        )


def _split(pair: str) -> tuple[str, str]:
    name, _, md5 = pair.rpartition("/")
    return name, md5


def parse(text: str, topic: str) -> Refusal | None:
    """The refusal a rospy connection report on ``topic`` carries (the type mismatch's
    report does not name the topic), or None for any other report."""
    match = _OTHER_LAYOUT.search(text)
    if match is not None:
        want_type, want_md5 = _split(match["want"])
        have_type, have_md5 = _split(match["have"])
        return Refusal(match["topic"], want_type, have_type, want_md5, have_md5)
    match = _OTHER_TYPE.search(text)
    if match is not None:
        return Refusal(topic, match["want"], match["have"])
    return None


class RefusalLog(logging.Handler):
    """Logs each distinct refusal once as an error on ``automata.bridges.ros_refusal``."""

    def __init__(self, topic: str) -> None:
        super().__init__(logging.ERROR)
        self.topic = topic
        self.seen: set[Refusal] = set()

    def emit(self, record: logging.LogRecord) -> None:
        refusal = parse(record.getMessage(), self.topic)
        if refusal is None or refusal in self.seen:
            return
        self.seen.add(refusal)
        log.error("%s", refusal)

    @classmethod
    def install(cls, topic: str) -> RefusalLog:
        """On rospy's logger, for the subscription to ``topic`` (resolved: ``/scan``)."""
        handler = cls(topic)
        logging.getLogger(ROSPY_INTERNAL).addHandler(handler)
        return handler
