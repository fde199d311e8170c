"""The one shape of a device protocol: ``start``, ``receive``, ``tick``, ``next_deadline``.

Time is an ``int`` of nanoseconds from the one clock the driver was given (the car's
``time.monotonic_ns``, a virtual clock in tests); a machine never reads a clock itself.
Every call returns an ``Output``: the bytes to write now and the events that happened, which
are the device's messages, ``Streaming`` (the session is up: health says connected),
``Fault`` (an error of a kind, counted in the driver's health) and ``Lost`` (the session is
over: the driver closes the link and reconnects).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Generic, Protocol, TypeVar

from firmware_protocol.stream import DecoderStats

__all__ = [
    "NOTHING",
    "DecoderWatch",
    "Fault",
    "Lost",
    "LostReason",
    "Machine",
    "Output",
    "Streaming",
    "decoder_faults",
    "s_to_ns",
]

E = TypeVar("E", covariant=True)


def s_to_ns(seconds: float) -> int:
    """A named timeout in s as the machines' clock unit."""
    return round(seconds * 1e9)


@dataclass(frozen=True, slots=True)
class Fault:
    """Something went wrong that the session survives: counted as ``kind`` in health."""

    kind: str
    detail: str | None = None


class LostReason(Enum):
    TIMEOUT = "timeout"  # the device stopped answering within a named timeout
    HANDSHAKE = "handshake"  # it answered, but not as configured


@dataclass(frozen=True, slots=True)
class Lost:
    """The session cannot go on; ``detail`` says why, naming the timeout or the reply."""

    reason: LostReason
    detail: str


@dataclass(frozen=True, slots=True)
class Streaming:
    """The handshake is over and the device streams: the driver's health says connected."""


@dataclass(frozen=True, slots=True)
class Output(Generic[E]):
    send: bytes = b""
    events: tuple[E | Fault | Lost, ...] = ()


NOTHING: Output[object] = Output()


class Machine(Protocol[E]):
    """A device's session state: one instance per connection."""

    def start(self, now: int) -> Output[E]:
        """The connection is open: what to send first (a handshake's opening request)."""
        ...

    def receive(self, data: bytes, now: int) -> Output[E]:
        """Bytes (a chunk of a stream, or one datagram) that arrived at ``now``."""
        ...

    def tick(self, now: int) -> Output[E]:
        """The time is ``now``: fire what is due (retries, timeouts, schedules)."""
        ...

    def next_deadline(self) -> int | None:
        """When ``tick`` must next be called, or None if only bytes can change anything."""
        ...


class DecoderWatch:
    """A decoder's rejects since the last look, as faults (``decoder_faults``), read after
    every ``feed``. The counts are compared first and the stats copied only when they moved:
    a machine looks at every chunk (the VN-100's 200 a second), nearly all of them clean."""

    __slots__ = ("_dropped", "_rejected", "_seen")

    def __init__(self, stats: DecoderStats, *, dropped: str | None) -> None:
        """``stats``: the decoder's, as the session starts; ``dropped``: as ``decoder_faults``."""
        self._dropped = dropped
        self._seen = stats.copy()
        self._rejected = stats.rejects.total()

    def faults(self, stats: DecoderStats) -> list[Fault]:
        """What ``stats`` rejected and dropped since the last call (or the start)."""
        rejected = stats.rejects.total()
        if rejected == self._rejected and stats.dropped_bytes == self._seen.dropped_bytes:
            return []
        faults = decoder_faults(self._seen, stats, dropped=self._dropped)
        self._seen, self._rejected = stats.copy(), rejected
        return faults


def decoder_faults(
    before: DecoderStats, after: DecoderStats, *, dropped: str | None
) -> list[Fault]:
    """The decoder's rejects since ``before`` as faults: one per rejected frame, of its kind,
    and, under the health kind ``dropped`` (None: dropped bytes are normal on this link, like
    SCIP's stray blank lines), one for the bytes dropped with their count. No kind hides
    another."""
    faults = [
        Fault(kind)
        for kind, count in sorted(after.rejects.items())
        for _ in range(count - before.rejects.get(kind, 0))
    ]
    lost_bytes = after.dropped_bytes - before.dropped_bytes
    if dropped is not None and lost_bytes:
        faults.append(Fault(dropped, f"{lost_bytes} bytes dropped"))
    return faults
