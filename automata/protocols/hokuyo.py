"""The Hokuyo UST-10LX session (SCIP 2.0) as sans-IO machines: bytes and the time in,
scans, faults and the bytes to send out.

``HokuyoSession`` is one TCP connection: QT (stop whatever a previous client left
streaming), PP (steps, angles and range limits), BM (laser on), MD of
``first_step..last_step`` grouped by ``cluster``, unlimited scans; each request waits
``REPLY_TIMEOUT_S`` for its reply, the first scan ``FIRST_SCAN_TIMEOUT_S`` and every later
one ``SCAN_STALL_PERIODS`` scan periods and one of slack; any of them passing, or a reply
the configuration cannot use, ends the session (``Lost``). ``stop()`` is what to send when
the driver gives the connection up (QT: laser and stream off).

The sensor is taken to serve one TCP client at a time (unconfirmed by its vendor's papers;
firmware_protocol/PROTOCOLS-scip.md says what is known). A sensor another client holds, such
as ENML's urg_node, either closes our connection before any reply or never answers: so a
missing reply to the session's first request (QT) names that likely cause (``BUSY_HINT``),
and ``answered`` tells the driver whether the sensor has replied at all, for a connection
that ends before it did.

``RelaySession`` is the UDP relay's stream, one SCIP block per datagram, through the same
scan acceptance. No PP reaches us, so the geometry is the UST-10LX's (``UDP_PARAMS``); the
relay must stream the configured step range. A silent relay is reported once per silence
(a ``DeviceTimeout`` fault and ``Silent``), never ends the session: the socket stays bound
and the stream is picked up the moment it resumes.

Both share a ``ScanStream`` (one per driver, so it outlives a session): the sensor's 24-bit
ms counter made monotone (``TimestampUnwrapper``), the angle table of the session, ranges
in m as float32 with NaN for the sensor's error codes (below DMIN) and anything beyond
DMAX, and the scan rate by the sensor's own clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from automata.messages import Scan
from automata.protocols.machine import (
    DecoderWatch,
    Fault,
    Handshake,
    Lost,
    LostReason,
    Output,
    Phase,
    Streaming,
    s_to_ns,
)
from firmware_protocol import scip
from firmware_protocol.errors import ChecksumError, FramingError, ProtocolError

__all__ = [
    "BAD_BLOCK",
    "BAD_CHECK",
    "BUSY_HINT",
    "FIRST_SCAN_TIMEOUT_S",
    "OUT_OF_ORDER",
    "RELAY_SILENT",
    "REORDER_WINDOW_MS",
    "REPLY_TIMEOUT_S",
    "SCAN_STALL_PERIODS",
    "UDP_PARAMS",
    "UNEXPECTED_REPLY",
    "UNEXPECTED_SCAN",
    "UNSTABLE_SCAN",
    "Geometry",
    "HokuyoEvent",
    "HokuyoSession",
    "RelaySession",
    "ScanStream",
    "SensorRate",
    "Silent",
    "TimestampUnwrapper",
    "ranges_to_m",
]

# QT/PP/BM/MD are answered within milliseconds; BM lights the laser, which the UST-10LX
# acknowledges at once. A second is slack for a loaded host, short enough to retry quickly.
REPLY_TIMEOUT_S: Final = 1.0
# After the MD ack the first scan waits for a full revolution and, just after BM, for the
# laser to settle: allow far more than the two periods we allow between scans.
FIRST_SCAN_TIMEOUT_S: Final = 1.0
# The rule: reconnect once two scans in a row have failed to arrive. One more
# period is waited as slack for jitter, so a single lost (corrupted) scan, which leaves a gap
# of exactly two periods, never causes a reconnect.
SCAN_STALL_PERIODS: Final = 2
# The UDP relay may reorder datagrams: a timestamp at most this far behind the newest is a
# late scan (dropped); further behind is the 24-bit counter wrapping (or the sensor reset).
REORDER_WINDOW_MS: Final = 1000
# Without PP over UDP we assume the sensor this driver is for.
UDP_PARAMS: Final = scip.UST_10LX

_COUNTER_MODULUS: Final = scip.MAX_TIMESTAMP + 1

# Said where the sensor gave no answer to our first request: the likeliest cause.
BUSY_HINT: Final = (
    "a Hokuyo is taken to serve one client at a time: is urg_node or another reader connected?"
)

# Health error kinds of the session (the driver's keep_connected adds the exception names).
UNSTABLE_SCAN: Final = "unstable_scan"
BAD_CHECK: Final = scip.BAD_CHECK
BAD_BLOCK: Final = scip.BAD_BLOCK
UNEXPECTED_REPLY: Final = "unexpected_reply"
UNEXPECTED_SCAN: Final = "unexpected_scan"
OUT_OF_ORDER: Final = "out_of_order"
# A silent relay: the kind a lost TCP session gets from keep_connected (DeviceTimeout), so
# both transports' silences count alike.
RELAY_SILENT: Final = "DeviceTimeout"


class TimestampUnwrapper:
    """Makes the sensor's 24-bit ms counter (wrapping every ~4.66 h) strictly increasing.

    ``unwrap(raw)`` returns the monotone count, or None for a scan that is a duplicate or
    at most ``reorder_window_ms`` behind the newest (a late datagram). A step further back
    is read as the counter wrapping; after a sensor reset this makes the count jump forward
    rather than back, so time seen downstream never decreases. ``resync()`` starts a new
    stream (a new TCP connection), in which nothing can arrive late: any step back is then
    the counter having restarted.
    """

    __slots__ = ("_last_raw", "_resync", "_total", "reorder_window_ms")

    def __init__(self, reorder_window_ms: int = REORDER_WINDOW_MS) -> None:
        self.reorder_window_ms = reorder_window_ms
        self._last_raw: int | None = None
        self._total = 0
        self._resync = False

    def resync(self) -> None:
        self._resync = True

    def unwrap(self, raw: int) -> int | None:
        if not 0 <= raw < _COUNTER_MODULUS:
            raise ValueError(f"sensor timestamp {raw} is not a 24-bit count")
        if self._last_raw is None:
            self._last_raw = self._total = raw
            self._resync = False
            return raw
        step = (raw - self._last_raw) % _COUNTER_MODULUS
        if step == 0 or _COUNTER_MODULUS - step <= self.reorder_window_ms:
            if not self._resync:
                return None
            step = raw + 1  # restarted from 0 just after the last count we saw
        self._resync = False
        self._last_raw = raw
        self._total += step
        return self._total


def ranges_to_m(
    ranges_mm: npt.NDArray[np.uint32], dmin_mm: int, dmax_mm: int
) -> npt.NDArray[np.float32]:
    """Distances in m, NaN for error codes (below ``dmin_mm``) and beyond ``dmax_mm``."""
    out: npt.NDArray[np.float32] = ranges_mm.astype(np.float32) / np.float32(1000.0)
    out[(ranges_mm < dmin_mm) | (ranges_mm > dmax_mm)] = np.nan
    out.flags.writeable = False
    return out


# ---------------------------------------------------------------------------- events


@dataclass(frozen=True, slots=True)
class Geometry:
    """The session's sensor, checked against the configured steps: scans follow it."""

    params: scip.SensorParams
    values: int  # ranges per scan


@dataclass(frozen=True, slots=True)
class Silent:
    """The relay went silent (UDP): no longer connected until its next scan."""


@dataclass(frozen=True, slots=True)
class SensorRate:
    """The scan rate by the sensor's own clock (health's rate is what the host received)."""

    hz: float


HokuyoEvent = Scan | Geometry | Streaming | Silent | SensorRate
_Events = list[HokuyoEvent | Fault | Lost]


# ---------------------------------------------------------------------------- scans


class ScanStream:
    """Scan acceptance for both transports: scans of steps ``first_step..last_step`` grouped
    by ``cluster`` (the configured ones). One per driver, as the sensor clock outlives a
    connection (``begin`` resyncs it) and the sensor rate is a running mean."""

    def __init__(
        self,
        first_step: int,
        last_step: int,
        cluster: int,
        reorder_window_ms: int = REORDER_WINDOW_MS,
    ) -> None:
        self.steps = (first_step, last_step, cluster)
        self.unwrapper = TimestampUnwrapper(reorder_window_ms)
        self._params: scip.SensorParams | None = None
        self._angles: npt.NDArray[np.float32] | None = None
        self._last_sensor_ms: int | None = None
        self._sensor_period_ms: float | None = None

    def begin(self, params: scip.SensorParams) -> Geometry | Lost:
        """Check the geometry and compute the angles for a new session."""
        first, last, cluster = self.steps
        if not params.amin <= first <= last <= params.amax:
            return Lost(
                LostReason.HANDSHAKE,
                f"{params.model} measures steps {params.amin}..{params.amax}; "
                f"configured {first}..{last}",
            )
        if params.scan_rpm <= 0:
            return Lost(
                LostReason.HANDSHAKE,
                f"{params.model} reports a scan speed of {params.scan_rpm} rpm",
            )
        self._params = params
        self.unwrapper.resync()
        angles = params.angles(first, last, cluster).astype(np.float32)
        angles.flags.writeable = False
        self._angles = angles
        self._last_sensor_ms = None
        return Geometry(params, int(angles.size))

    def accept(self, item: scip.Scan, now: int, events: _Events) -> bool:
        """Add ``item`` to ``events`` as a ``Scan`` if it is a stable scan of our stream, else
        its fault. True for any scan of our stream (stable or not): the sensor is alive."""
        params, angles = self._params, self._angles
        if params is None or angles is None:
            return False
        steps = (item.first_step, item.last_step, max(item.cluster, 1))
        if item.command != "MD" or steps != self.steps:
            events.append(Fault(UNEXPECTED_SCAN, item.echo))
            return False
        if not item.stable:
            events.append(Fault(UNSTABLE_SCAN))
            return True
        if item.status != "99":
            meaning = scip.status_meaning("MD", item.status)
            events.append(Fault(UNEXPECTED_SCAN, f"status {item.status}: {meaning}"))
            return True
        t_sensor_ms = self.unwrapper.unwrap(item.timestamp_ms)
        if t_sensor_ms is None:
            events.append(Fault(OUT_OF_ORDER, f"sensor time {item.timestamp_ms} ms"))
            return True
        rate = self._note_sensor_rate(t_sensor_ms)
        if rate is not None:
            events.append(rate)
        ranges = ranges_to_m(item.ranges_mm, params.dmin_mm, params.dmax_mm)
        events.append(Scan(t_host_ns=now, t_sensor_ms=t_sensor_ms, ranges_m=ranges, angles=angles))
        return True

    def stall_s(self) -> float:
        """No scan for this long means the stream has stopped."""
        assert self._params is not None, "stall_s before begin"
        return (SCAN_STALL_PERIODS + 1) * 60.0 / self._params.scan_rpm

    def _note_sensor_rate(self, t_sensor_ms: int) -> SensorRate | None:
        last, self._last_sensor_ms = self._last_sensor_ms, t_sensor_ms
        if last is None:
            return None
        dt = float(t_sensor_ms - last)
        mean = self._sensor_period_ms
        self._sensor_period_ms = dt if mean is None else 0.9 * mean + 0.1 * dt
        return SensorRate(round(1000.0 / self._sensor_period_ms, 2))


def _unexpected_reply(item: scip.Reply) -> Fault:
    return Fault(UNEXPECTED_REPLY, f"{item.echo} {item.status}: {item.status_meaning}")


def _output(send: bytes, events: _Events) -> Output[HokuyoEvent]:
    return Output(send, tuple(events))


# ---------------------------------------------------------------------------- TCP

_Block = scip.Reply | scip.Scan
_Request = Phase[_Block, scip.Reply]


def _request(command: bytes) -> _Request:
    """A handshake request, answered by the reply that echoes it within ``REPLY_TIMEOUT_S``
    (blocks before it, such as a stream a previous client left running, are not)."""
    echo = command.decode("ascii").rstrip("\n")

    def answer(item: _Block) -> scip.Reply | None:
        return item if isinstance(item, scip.Reply) and item.echo == echo else None

    unanswered = f"no reply to {echo} within {REPLY_TIMEOUT_S:.3f} s"
    return Phase(echo, command, answer, REPLY_TIMEOUT_S, unanswered)


def _requests(steps: tuple[int, int, int]) -> tuple[_Request, ...]:
    """QT (stop a previous client's stream), PP (the geometry), BM (laser on), MD (stream)."""
    return (
        _request(scip.qt()),
        _request(scip.pp()),
        _request(scip.bm()),
        _request(scip.md(*steps)),
    )


class HokuyoSession:
    """One TCP connection to the sensor; see the module docstring. ``address`` heads the
    details of its Lost events, as it heads the link's errors."""

    def __init__(self, stream: ScanStream, address: str) -> None:
        self._stream = stream
        self._address = address
        self._decoder = scip.Decoder()
        # Stray blank lines are dropped bytes too: only rejected blocks are errors.
        self._rejects = DecoderWatch(self._decoder.stats, dropped=None)
        self._handshake = Handshake(_requests(stream.steps), device=address)
        self._deadline: int | None = None  # of the stream's next scan, once streaming
        self._waiting_for = ""  # what that deadline is for, as Lost says it
        self._stall_s = 0.0
        self._over = False
        self._answered = False

    @property
    def answered(self) -> bool:
        """Whether the sensor has replied to one of our requests in this session."""
        return self._answered

    def start(self, now: int) -> Output[HokuyoEvent]:
        return Output(self._handshake.start(now))

    def stop(self) -> bytes:
        """The bytes to send when the driver gives the connection up: the sensor would
        otherwise keep its laser on and stream to a client that is gone."""
        return scip.qt()

    def next_deadline(self) -> int | None:
        if self._over:
            return None
        if self._handshake.phase is not None:
            return self._handshake.next_deadline()
        return self._deadline

    def tick(self, now: int) -> Output[HokuyoEvent]:
        if self._over:
            return Output()
        if self._handshake.phase is not None:
            due = self._handshake.tick(now)
            if isinstance(due, Lost):
                self._over = True
                if not self._answered:
                    due = Lost(due.reason, f"{due.detail}; {BUSY_HINT}")
                return _output(b"", [due])
            return Output(due if isinstance(due, bytes) else due.send)
        if self._deadline is None or now < self._deadline:
            return Output()
        detail = f"{self._address}: no {self._waiting_for}"
        return _output(b"", [self._lose(LostReason.TIMEOUT, detail)])

    def receive(self, data: bytes, now: int) -> Output[HokuyoEvent]:
        if self._over:
            return Output()
        items = self._decoder.feed(data)
        events: _Events = list(self._rejects.faults(self._decoder.stats))
        send = b""
        for item in items:
            if self._handshake.phase is None:
                self._streamed(item, now, events)
            elif (reply := self._handshake.answer(item)) is not None:
                self._answered = True
                send += self._on_reply(reply, now, events)
            # else: before our reply, the stream a previous client left running: skipped
            if self._over:
                break
        return _output(send, events)

    def _arm(self, now: int, timeout_s: float, what: str) -> None:
        self._deadline = now + s_to_ns(timeout_s)
        self._waiting_for = f"{what} within {timeout_s:.3f} s"

    def _lose(self, reason: LostReason, detail: str) -> Lost:
        self._over = True
        return Lost(reason, detail)

    def _refused(self, detail: str) -> Lost:
        self._over = True
        return self._handshake.refuse(detail)

    def _on_reply(self, reply: scip.Reply, now: int, events: _Events) -> bytes:
        """The reply to the request in flight: the next request, or the stream begins."""
        handshake = self._handshake
        command = reply.command
        if command == "QT":
            return handshake.next(now)
        if command == "PP":
            try:
                params = scip.SensorParams.from_reply(reply)
            except ProtocolError as e:
                events.append(self._refused(f"unusable PP reply: {e}"))
                return b""
            geometry = self._stream.begin(params)
            if isinstance(geometry, Lost):
                handshake.end()
                events.append(self._lose(geometry.reason, geometry.detail))
                return b""
            events.append(geometry)
            self._stall_s = self._stream.stall_s()
            return handshake.next(now)
        if command == "BM":
            if reply.status not in ("00", "02"):  # 02: the laser was already on
                events.append(self._refused(f"BM status {reply.status}: {reply.status_meaning}"))
                return b""
            return handshake.next(now)
        if reply.status != "00":  # MD
            events.append(self._refused(f"MD status {reply.status}: {reply.status_meaning}"))
            return b""
        handshake.next(now)  # MD was the last: the stream begins
        events.append(Streaming())
        self._arm(now, FIRST_SCAN_TIMEOUT_S, "first scan")
        return b""

    def _streamed(self, item: scip.Reply | scip.Scan, now: int, events: _Events) -> None:
        if isinstance(item, scip.Reply):
            if item.command == "MD" and item.status == "0M":
                events.append(Fault(UNSTABLE_SCAN))  # a data-less 0M: alive, not stable
            else:
                events.append(_unexpected_reply(item))
                return
        elif not self._stream.accept(item, now, events):
            return
        self._arm(now, self._stall_s, f"scan ({SCAN_STALL_PERIODS} scan periods and one of slack)")


# ---------------------------------------------------------------------------- UDP


class RelaySession:
    """The UDP relay's datagrams (one SCIP block each, from an allowed source: the driver
    filters senders); see the module docstring."""

    def __init__(self, stream: ScanStream) -> None:
        self._stream = stream
        self._deadline: int | None = None
        self._timeout_s = FIRST_SCAN_TIMEOUT_S
        self._scans = 0  # scans of our stream, stable or not
        self._published = False  # a scan was published since the last silence

    def start(self, now: int) -> Output[HokuyoEvent]:
        geometry = self._stream.begin(UDP_PARAMS)
        self._deadline = now + s_to_ns(FIRST_SCAN_TIMEOUT_S)
        return _output(b"", [geometry])

    def next_deadline(self) -> int | None:
        return self._deadline

    def receive(self, data: bytes, now: int) -> Output[HokuyoEvent]:
        """One datagram."""
        try:
            item = scip.decode_block(data)
        except ChecksumError:
            return _output(b"", [Fault(BAD_CHECK)])
        except FramingError:
            return _output(b"", [Fault(BAD_BLOCK)])
        if isinstance(item, scip.Reply):
            return _output(b"", [_unexpected_reply(item)])
        events: _Events = []
        if self._stream.accept(item, now, events):
            self._scans += 1
            self._published = self._published or isinstance(events[-1], Scan)
            self._timeout_s = self._stream.stall_s()
            self._deadline = now + s_to_ns(self._timeout_s)
        return _output(b"", events)

    def tick(self, now: int) -> Output[HokuyoEvent]:
        if self._deadline is None or now < self._deadline:
            return Output()
        # Reported once per silence: the next scan of our stream sets a deadline again.
        self._deadline = None
        events: _Events = []
        if self._published or self._scans == 0:
            what = "first scan" if self._scans == 0 else "scan"
            events.append(Fault(RELAY_SILENT, f"no {what} relayed within {self._timeout_s:.3f} s"))
        self._published = False
        events.append(Silent())
        return _output(b"", events)
