"""The VN-100 session as a machine: configure binary output 1, then stream ``ImuSample``.

Binary mode (``output`` given) configures the sensor on every connect, since a power cycle
restores its saved settings: pause async output, ASCII output off, read the model, binary
output 1 = ``output``, read it back, resume. Each step waits for its own reply within
``REPLY_TIMEOUT_S`` and ignores the async data still streaming meanwhile; a ``$VNERR`` or a
read-back that differs is ``Lost(HANDSHAKE)``. ASCII mode (``output`` None) configures
nothing and reads the VNYMR (or VNQMR) sentences the sensor streams; they carry no sensor
time.

Timestamps: one read often holds several packets (the loop was busy, or the adapter batched
them). Every sample is stamped with the read's receipt time, back-dated by how much earlier
the sensor says it was taken than the read's last packet (its TimeStartup difference; in
ASCII mode the nominal period per sentence), at most ``BACKDATE_CAP_NS``, and never to or
before the previous stamp (``last_stamp`` carries it over from the previous session). So
stamps stay strictly increasing and spaced as the sensor spaced them, while no sample is
dated far from when the host actually had it.

Faults: ``gap`` for a sensor-time step over ``GAP_PERIODS`` periods (``PacketsMissed`` says
how many), ``sensor_time`` for one that went backwards, ``rate_low`` at each onset of a rate
over the last second below ``RATE_LOW_FRACTION`` of the configured one (``RateMeasured``
reports it once a second of stream has passed), ``vnerr``, ``unexpected_packet``,
``non_finite``, and the decoder's rejects (``bad_crc``, ``bad_checksum``) and dropped bytes
(``garbage``), every one counted. No bytes, or bytes but no valid packet, for the stall
timeout is ``Lost(TIMEOUT)``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

from automata.messages import ImuSample, Vec3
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
from firmware_protocol import ProtocolError
from firmware_protocol import vn100 as vn
from firmware_protocol.vn100 import (
    AsciiOutput,
    AsyncMode,
    BinaryOutput,
    BinaryPacket,
    CommonField,
    Message,
    Qmr,
    RegisterReply,
    Sentence,
    VnError,
    Ymr,
)

__all__ = [
    "BACKDATE_CAP_NS",
    "BINARY_FIELDS",
    "BINARY_OUTPUT_INDEX",
    "GAP_PERIODS",
    "RATE_LOW_FRACTION",
    "RATE_WINDOW_NS",
    "REPLY_TIMEOUT_S",
    "STALL_PERIODS",
    "STALL_TIMEOUT_S",
    "ModelRead",
    "PacketsMissed",
    "RateMeasured",
    "Vn100Event",
    "Vn100Session",
    "binary_output",
    "stall_timeout_s",
]

# The sensor answers a command within a few ms; at 115200 baud up to one 40 Hz VNYMR frame
# (~13 ms) may be ahead of the reply. 0.5 s also covers a loaded host and still notices a
# silent sensor quickly enough to retry within the reconnect backoff.
REPLY_TIMEOUT_S = 0.5
# No packet for 0.1 s = 20 periods at 200 Hz: the sensor hung or the link died without an
# error. The IMU window the controller uses goes stale after a few periods anyway, so waiting
# longer only delays the recovery. At low rates the floor is STALL_PERIODS periods.
STALL_TIMEOUT_S = 0.1
STALL_PERIODS = 20
# A sensor-time step longer than 1.5 periods means at least one packet was lost.
GAP_PERIODS = 1.5
# Below 90% of the configured rate over a second is not jitter: it is a misconfigured or
# overloaded link (a dropped packet here and there stays well above it).
RATE_LOW_FRACTION = 0.9
RATE_WINDOW_NS = 1_000_000_000  # the rate is over the last second, judged once one is full
# Health keeps at most this many stamps for its rate; the rate judged here counts the same.
_MAX_RATE_STAMPS = 4096
# Back-dating a sample by more than this would claim the host had it long before it read it.
BACKDATE_CAP_NS = 50_000_000

# What health calls the decoder's dropped bytes here (the name it has always had).
GARBAGE = "garbage"

BINARY_OUTPUT_INDEX = 1
BINARY_FIELDS = frozenset({CommonField.TIME_STARTUP, CommonField.ANGULAR_RATE, CommonField.ACCEL})


def binary_output(rate_hz: float) -> BinaryOutput:
    """Binary output 1 as the session configures it: TimeStartup + AngularRate + Accel.

    Raises ValueError for a rate the sensor's 800 Hz cannot be divided into."""
    return BinaryOutput.at_rate(rate_hz, AsyncMode.PORT1, common=BINARY_FIELDS)


def stall_timeout_s(rate_hz: float) -> float:
    return max(STALL_TIMEOUT_S, STALL_PERIODS / rate_hz)


@dataclass(frozen=True, slots=True)
class ModelRead:
    """The model register's value (``VN-100T-CR``), read during the configure sequence."""

    model: str


@dataclass(frozen=True, slots=True)
class PacketsMissed:
    """A sensor-time gap of ``count`` packets (reported as a ``gap`` fault beside it)."""

    count: int


@dataclass(frozen=True, slots=True)
class RateMeasured:
    """The sample rate over the last second, and whether it is below the low mark."""

    rate_hz: float
    low: bool


Vn100Event: TypeAlias = ImuSample | ModelRead | Streaming | PacketsMissed | RateMeasured
_Events: TypeAlias = list[Vn100Event | Fault | Lost]
# What the reply to one configure step means: what to report, or the Lost it ends with.
_Answer: TypeAlias = tuple[ModelRead | Lost, ...]
_Expect: TypeAlias = Callable[[Message], _Answer | None]
_Step: TypeAlias = Phase[Message, _Answer]
_Reading: TypeAlias = tuple[int | None, Vec3, Vec3]
_NOTHING: Output[Vn100Event] = Output()


class Vn100Session:
    """One connection to the VN-100: a ``Machine[Vn100Event]``.

    ``output`` is binary output 1 to configure (binary mode) or None (ASCII mode);
    ``rate_hz`` the configured rate; ``last_stamp`` the previous session's last host stamp.
    """

    def __init__(
        self, rate_hz: float, output: BinaryOutput | None, last_stamp: int | None = None
    ) -> None:
        self.rate_hz = rate_hz
        self.output = output
        self.period_ns = round(1e9 / rate_hz)
        self.stall_timeout_s = stall_timeout_s(rate_hz)
        self._stall_ns = s_to_ns(self.stall_timeout_s)
        self._decoder = vn.Decoder()
        self._rejects = DecoderWatch(self._decoder.stats, dropped=GARBAGE)
        self._handshake = Handshake(() if output is None else _configure_steps(output))
        self._streaming = False
        self._lost = False
        self._last_stamp = last_stamp
        self._last_sensor: int | None = None
        self._last_bytes = 0
        self._last_packet = 0
        self._stream_start: int | None = None
        self._stamps: deque[int] = deque(maxlen=_MAX_RATE_STAMPS)
        self._rate_low = False

    # --- the Machine interface --------------------------------------------------------------

    def start(self, now: int) -> Output[Vn100Event]:
        send = self._handshake.start(now)
        if self._handshake.phase is None:  # ASCII mode: nothing to configure
            return Output(events=(self._begin_stream(now),))
        return Output(send=send)

    def receive(self, data: bytes, now: int) -> Output[Vn100Event]:
        if self._lost:
            return _NOTHING
        messages = self._decoder.feed(data)
        events: _Events = list(self._rejects.faults(self._decoder.stats))
        send = b""
        i = 0
        handshake = self._handshake
        while (step := handshake.phase) is not None and i < len(messages):
            msg = messages[i]
            i += 1
            if isinstance(msg, VnError):
                events.append(handshake.refuse(f"{step.name}: $VNERR {msg.code} ({msg.meaning})"))
                return self._end(send, events)
            answer = handshake.answer(msg)
            if answer is None:
                continue  # async data still streaming, or not this step's reply
            events.extend(answer)
            if any(isinstance(e, Lost) for e in answer):
                handshake.end()
                return self._end(send, events)
            send += handshake.next(now)
            if handshake.phase is None:
                events.append(self._begin_stream(now))
        if self._streaming:
            self._last_bytes = now
            self._stream(messages[i:], now, events)
            if now - self._last_packet > self._stall_ns:
                events.append(
                    Lost(
                        LostReason.TIMEOUT,
                        f"bytes but no valid packet for {self.stall_timeout_s} s",
                    )
                )
                return self._end(send, events)
        return Output(send, tuple(events))

    def tick(self, now: int) -> Output[Vn100Event]:
        if self._lost:
            return _NOTHING
        if not self._streaming:
            due = self._handshake.tick(now)
            if isinstance(due, Lost):
                return self._end(b"", [due])
            send = due if isinstance(due, bytes) else due.send
            return Output(send=send) if send else _NOTHING
        if now < self._last_bytes + self._stall_ns:
            return _NOTHING
        return self._end(b"", [Lost(LostReason.TIMEOUT, f"no data for {self.stall_timeout_s} s")])

    def next_deadline(self) -> int | None:
        if self._lost:
            return None
        if self._streaming:
            return self._last_bytes + self._stall_ns
        return self._handshake.next_deadline()

    # --- the configure sequence -------------------------------------------------------------

    def _begin_stream(self, now: int) -> Streaming:
        self._streaming = True
        self._last_bytes = self._last_packet = now
        return Streaming()

    def _end(self, send: bytes, events: _Events) -> Output[Vn100Event]:
        self._lost = True
        return Output(send, tuple(events))

    # --- streaming --------------------------------------------------------------------------

    def _stream(self, messages: list[Message], now: int, events: _Events) -> None:
        readings = self._readings(messages, events)
        if not readings:
            return
        samples = self._stamp(readings, now)
        self._last_packet = now
        for sample in samples:
            self._check_sensor_time(sample.t_sensor_ns, events)
            self._stamps.append(sample.t_host_ns)
            events.append(sample)
        self._check_rate(now, events)

    def _readings(self, messages: list[Message], events: _Events) -> list[_Reading]:
        """The IMU readings of the configured mode; faults for what cannot be one."""
        binary = self.output is not None
        readings: list[_Reading] = []
        for msg in messages:
            if isinstance(msg, BinaryPacket):
                if not binary:
                    continue
                t_sensor, accel, gyro = msg.time_startup_ns, msg.accel, msg.angular_rate
                if t_sensor is None or accel is None or gyro is None:
                    events.append(Fault("unexpected_packet", "not the configured fields"))
                    continue
            elif isinstance(msg, (Ymr, Qmr)):
                if binary:
                    continue
                t_sensor, accel, gyro = None, msg.accel, msg.gyro
            else:
                if isinstance(msg, VnError):
                    events.append(Fault("vnerr", f"{msg.code} ({msg.meaning})"))
                continue
            # The CRC makes a corrupted float all but impossible, but a NaN would poison the
            # IMU window for half a second: never hand one on.
            if not all(map(math.isfinite, (*accel, *gyro))):
                events.append(Fault("non_finite", f"accel {accel}, gyro {gyro}"))
                continue
            readings.append((t_sensor, accel, gyro))
        return readings

    def _stamp(self, readings: list[_Reading], t_receipt_ns: int) -> list[ImuSample]:
        last_sensor = readings[-1][0]
        n = len(readings)
        samples = []
        prev = self._last_stamp
        for i, (t_sensor, accel, gyro) in enumerate(readings):
            if t_sensor is not None and last_sensor is not None:
                back = last_sensor - t_sensor
            else:
                back = (n - 1 - i) * self.period_ns
            t = t_receipt_ns - min(max(back, 0), BACKDATE_CAP_NS)
            if prev is not None and t <= prev:
                t = prev + 1
            prev = t
            samples.append(ImuSample(t, t_sensor, accel, gyro))
        self._last_stamp = prev
        return samples

    def _check_sensor_time(self, t_sensor: int | None, events: _Events) -> None:
        if t_sensor is None:
            return
        last = self._last_sensor
        self._last_sensor = t_sensor
        if last is None:
            return
        step = t_sensor - last
        if step <= 0:
            events.append(Fault("sensor_time", f"TimeStartup went from {last} to {t_sensor}"))
        elif step > GAP_PERIODS * self.period_ns:
            missed = max(1, round(step / self.period_ns) - 1)
            events.append(PacketsMissed(missed))
            events.append(Fault("gap", f"{missed} packet(s), {step / 1e6:.1f} ms"))

    def _check_rate(self, now: int, events: _Events) -> None:
        if self._stream_start is None:
            self._stream_start = now
            return
        if now - self._stream_start < RATE_WINDOW_NS:
            return
        stamps = self._stamps
        while stamps and now - stamps[0] > RATE_WINDOW_NS:
            stamps.popleft()
        rate = len(stamps) * 1e9 / RATE_WINDOW_NS
        low = rate < RATE_LOW_FRACTION * self.rate_hz
        if low and not self._rate_low:
            events.append(Fault("rate_low", f"{rate:.0f} Hz < {self.rate_hz} Hz"))
        self._rate_low = low
        events.append(RateMeasured(rate, low))


def _step(name: str, request: bytes, expect: _Expect) -> _Step:
    """A configure step: one ask, answered within ``REPLY_TIMEOUT_S``."""
    return Phase(
        name, request, expect, REPLY_TIMEOUT_S, f"{name}: no reply within {REPLY_TIMEOUT_S} s"
    )


def _configure_steps(output: BinaryOutput) -> tuple[_Step, ...]:
    wrote = ",".join(output.register_values())

    def ascii_off(reply: RegisterReply) -> tuple[Lost, ...]:
        if reply.values == (str(int(AsciiOutput.OFF)),):
            return ()
        detail = f"ASCII output off echoed as {','.join(reply.values)}"
        return (Lost(LostReason.HANDSHAKE, detail),)

    return (
        _step("pause async output", vn.pause_async(), _asy_echo("0")),
        _step(
            "ASCII output off",
            vn.write_ascii_output_type(AsciiOutput.OFF),
            _register(vn.REG_ASCII_OUTPUT_TYPE, "WRG", ascii_off),
        ),
        _step(
            "read model",
            vn.read_register(vn.REG_MODEL_NUMBER),
            _register(vn.REG_MODEL_NUMBER, "RRG", lambda r: (ModelRead(",".join(r.values)),)),
        ),
        _step(
            "configure binary output 1",
            vn.write_binary_output(BINARY_OUTPUT_INDEX, output),
            _register(
                vn.REG_BINARY_OUTPUT_1,
                "WRG",
                lambda r: _check_output(r, output, f"write of {wrote} echoed as"),
            ),
        ),
        _step(
            "read back binary output 1",
            vn.read_register(vn.REG_BINARY_OUTPUT_1),
            _register(
                vn.REG_BINARY_OUTPUT_1,
                "RRG",
                lambda r: _check_output(r, output, f"wrote {wrote}, register 75 reads back"),
            ),
        ),
        _step("resume async output", vn.resume_async(), _asy_echo("1")),
    )


def _asy_echo(state: str) -> _Expect:
    def expect(msg: Message) -> _Answer | None:
        if isinstance(msg, Sentence) and msg.header == "VNASY" and msg.fields == (state,):
            return ()
        return None

    return expect


def _register(register: int, kind: str, then: Callable[[RegisterReply], _Answer]) -> _Expect:
    def expect(msg: Message) -> _Answer | None:
        if isinstance(msg, RegisterReply) and msg.kind == kind and msg.register == register:
            return then(msg)
        return None

    return expect


def _check_output(reply: RegisterReply, output: BinaryOutput, what: str) -> tuple[Lost, ...]:
    values = ",".join(reply.values)
    try:
        got = reply.binary_output()
    except ProtocolError as e:
        return (Lost(LostReason.HANDSHAKE, f"{what} {values}: {e}"),)
    if got != output:
        return (Lost(LostReason.HANDSHAKE, f"{what} {values}"),)
    return ()
