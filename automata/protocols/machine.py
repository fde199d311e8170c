"""The one shape of a device protocol: ``start``, ``receive``, ``tick``, ``next_deadline``.

Time is an ``int`` of nanoseconds from the one clock the driver was given (the car's
``time.monotonic_ns``, a virtual clock in tests); a machine never reads a clock itself.
Every call returns an ``Output``: the bytes to write now and the events that happened, which
are the device's messages, ``Streaming`` (the session is up: health says connected),
``Fault`` (an error of a kind, counted in the driver's health) and ``Lost`` (the session is
over: the driver closes the link and reconnects).

A handshake is written the one way, as a declared table: a ``Handshake`` of ``Phase`` rows,
each its request, which reply answers it, its named timeout and attempts, and what a Lost
says when it goes unanswered. The machine acts on each answer (checks it, reports it) and
moves the handshake on; the ``Handshake`` keeps the phase in flight, the asks made and the
deadline, so retries and timeouts are the same in every machine.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Generic, Protocol, TypeVar

from firmware_protocol.stream import DecoderStats

__all__ = [
    "NOTHING",
    "DecoderWatch",
    "Fault",
    "Handshake",
    "Lost",
    "LostReason",
    "Machine",
    "Output",
    "Phase",
    "Skipped",
    "Streaming",
    "decoder_faults",
    "s_to_ns",
]

E = TypeVar("E", covariant=True)
M = TypeVar("M")  # a device's decoded message
A = TypeVar("A")  # what a phase's reply means to its machine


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


# --- the handshake ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Phase(Generic[M, A]):
    """One ask of a handshake: sent, then sent again at each timeout until ``attempts`` asks
    went unanswered.

    ``request`` is the bytes, or how to encode them when the phase begins (from what an
    earlier reply said, such as the firmware version). ``answer`` is None for a message that
    is not this phase's reply (async data still streaming, a late answer to an earlier ask),
    else what the reply means to the machine. ``timeout_s`` is one of the module's named
    timeouts, its reason beside it. ``unanswered`` is what the Lost says (after the
    handshake's device) when the last ask times out: it names the phase and the timeout. An
    ``optional`` phase unanswered is ``Skipped`` instead: the handshake goes on without it.
    """

    name: str
    request: bytes | Callable[[], bytes]
    answer: Callable[[M], A | None]
    timeout_s: float
    unanswered: str
    attempts: int = 1
    optional: bool = False

    def __post_init__(self) -> None:
        if self.attempts < 1:
            raise ValueError(f"{self.name}: attempts must be at least 1, got {self.attempts}")
        if not self.timeout_s > 0:
            raise ValueError(f"{self.name}: timeout_s must be positive, got {self.timeout_s}")


@dataclass(frozen=True, slots=True)
class Skipped(Generic[M, A]):
    """An optional phase went unanswered: the handshake went on, ``send`` is the next
    phase's first ask (nothing if it was the last phase: the handshake is over)."""

    phase: Phase[M, A]
    send: bytes


class Handshake(Generic[M, A]):
    """The phases of a session's handshake, in order, and where it stands: the phase in
    flight, its asks so far and their deadline. ``device`` heads what its Lost events say.

    The machine calls ``start`` as the session starts, offers every decoded message to
    ``answer`` while ``phase`` is not None, calls ``next`` once it has accepted an answer
    (``end`` when an answer leaves nothing more to ask, ``refuse`` when it cannot be used),
    and ``tick`` at ``next_deadline``.
    """

    __slots__ = ("_asks", "_deadline", "_device", "_index", "_phases", "_request", "phase")

    def __init__(self, phases: Sequence[Phase[M, A]], device: str | None = None) -> None:
        self._phases = tuple(phases)
        self._device = device
        self._index = 0
        self.phase: Phase[M, A] | None = self._phases[0] if self._phases else None
        self._request = b""
        self._asks = 0
        self._deadline = 0

    @property
    def asks(self) -> int:
        """How many times the phase in flight has been asked."""
        return self._asks

    def start(self, now: int) -> bytes:
        """The first phase's first ask (nothing for a handshake of no phases)."""
        return self._begin(now)

    def answer(self, msg: M) -> A | None:
        """What ``msg`` means as the reply to the phase in flight; None if it is not one."""
        phase = self.phase
        return None if phase is None else phase.answer(msg)

    def next(self, now: int) -> bytes:
        """The phase in flight was answered: the next one's first ask, or nothing if that was
        the last (``phase`` is then None)."""
        self._index += 1
        return self._begin(now)

    def end(self) -> None:
        """Over here: the phases left are not asked."""
        self._index = len(self._phases)
        self.phase = None

    def refuse(self, detail: str) -> Lost:
        """A reply the session cannot use: the handshake is over, lost as ``detail`` says."""
        self.end()
        return Lost(LostReason.HANDSHAKE, self._said(detail))

    def tick(self, now: int) -> bytes | Skipped[M, A] | Lost:
        """Nothing (``b""``) before the deadline; at it, the ask again while attempts are
        left, then ``Lost(TIMEOUT)`` (an optional phase: ``Skipped``, the next one asked)."""
        phase = self.phase
        if phase is None or now < self._deadline:
            return b""
        if self._asks < phase.attempts:
            return self._ask(phase, now)
        if phase.optional:
            return Skipped(phase, self.next(now))
        self.end()
        return Lost(LostReason.TIMEOUT, self._said(phase.unanswered))

    def next_deadline(self) -> int | None:
        """When the phase in flight times out; None once the handshake is over."""
        return None if self.phase is None else self._deadline

    def _begin(self, now: int) -> bytes:
        if self._index >= len(self._phases):
            self.phase = None
            return b""
        phase = self.phase = self._phases[self._index]
        request = phase.request
        self._request = request if isinstance(request, bytes) else request()
        self._asks = 0
        return self._ask(phase, now)

    def _ask(self, phase: Phase[M, A], now: int) -> bytes:
        self._asks += 1
        self._deadline = now + s_to_ns(phase.timeout_s)
        return self._request

    def _said(self, detail: str) -> str:
        return detail if self._device is None else f"{self._device}: {detail}"
