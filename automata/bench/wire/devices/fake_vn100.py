"""A fake VN-100 IMU on a pseudo-terminal that speaks the sensor's real bytes.

It behaves like the sensor as PROTOCOLS.md describes it: it boots with its saved settings
(factory defaults unless ``$VNWNV`` saved others: VNYMR at 40 Hz, no binary output), answers
register reads and writes with echo replies, rejects what the sensor rejects with ``$VNERR``,
honours ``$VNASY,0/1`` (echoed like a register write; the echo is assumed, not confirmed),
and streams the ASCII output of registers 6/7 and binary outputs 1..3 (registers 75..77) on
an absolute schedule of its own clock, so a late event loop sends the overdue frames back to
back, as a UART drains a backlog, instead of stretching the period.

The readings come from ``source``: a callable ``(t_ns) -> (accel xyz, gyro xyz)`` called with
the host-clock time at which the sample is due (``host_time_ns(t_sensor_ns)`` maps the
sensor's TimeStartup back to it). ``HeldReading`` is the object form the mocked car drives.
The default is a sensor at rest: accel (0, 0, -9.81) m/s^2 (body frame z down), gyro 0, plus
small Gaussian noise from a seeded RNG.

Faults: ``stall()``/``resume()`` (the sensor hangs: no output, no replies), ``garbage(n)``,
``flip_bits(n)`` (one bit of each of the next n output frames), ``drop(n)`` (the next n
output frames are never sent: a gap in sensor time), ``slow(factor)`` (frames come
``factor`` times less often while TimeStartup still steps one period: a clock running slow;
it outlasts reboots until ``slow(1.0)``),
``refuse(register, code)``, ``misreport(register, values)``, and ``unplug()``/``replug()``
(the pty closes and comes back at the same symlink; the sensor boots again).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TypeAlias

from automata.bench.wire.devices.pty_port import PtyPort
from firmware_protocol import ProtocolError
from firmware_protocol import vn100 as vn
from firmware_protocol.vn100 import (
    ASCII_OUTPUT_RATES_HZ,
    BAUD_RATES,
    BINARY_BASE_RATE_HZ,
    AsciiOutput,
    AsyncMode,
    BinaryOutput,
    CommonField,
    FieldValue,
    ImuField,
    RegisterReply,
    Sentence,
)

Vec3: TypeAlias = tuple[float, float, float]
Reading: TypeAlias = tuple[Vec3, Vec3]  # (accel m/s^2, gyro rad/s), body frame
Source: TypeAlias = Callable[[int], Reading]

DEFAULT_MODEL = "VN-100T-CR"
GRAVITY = 9.81
ACCEL_NOISE = 0.02  # m/s^2, sd of the default source's white noise
GYRO_NOISE = 0.002  # rad/s
MAG_FIELD: Vec3 = (0.22, 0.0, 0.42)  # Gauss: a mid-latitude field, pointing north and down

# The sensor's base tick: binary output periods are multiples of it (800 Hz = 1.25 ms).
TICK_NS = 1_000_000_000 // BINARY_BASE_RATE_HZ
# A backlog longer than this (the event loop was blocked) is skipped rather than sent in one
# burst: no UART holds half a second of frames.
CATCH_UP_LIMIT_NS = 500_000_000
# A command line longer than this without a line end overflows the sensor's input buffer.
MAX_COMMAND = 256
# Command lines kept for inspection (a driver retrying forever must not grow memory).
RECEIVED_KEPT = 1000

REG_MODEL = 1
REG_BAUD = 5
REG_ASCII_TYPE = 6
REG_ASCII_RATE = 7
BINARY_REGISTERS = (75, 76, 77)

ERR_SERIAL_OVERFLOW = 2
ERR_CHECKSUM = 3
ERR_COMMAND = 4
ERR_TOO_FEW = 5
ERR_TOO_MANY = 6
ERR_PARAMETER = 7
ERR_REGISTER = 8
ERR_UNAUTHORIZED = 9

# What the fake can put in a binary packet; an output selecting anything else is refused
# with "invalid parameter" at write time rather than failing while streaming.
OFFERED_FIELDS: frozenset[CommonField | ImuField] = frozenset(
    {
        CommonField.TIME_STARTUP,
        CommonField.YAW_PITCH_ROLL,
        CommonField.QUATERNION,
        CommonField.ANGULAR_RATE,
        CommonField.ACCEL,
        CommonField.IMU,
        CommonField.MAG_PRES,
        ImuField.IMU_STATUS,
        ImuField.UNCOMP_MAG,
        ImuField.UNCOMP_ACCEL,
        ImuField.UNCOMP_GYRO,
        ImuField.TEMP,
        ImuField.PRES,
        ImuField.MAG,
        ImuField.ACCEL,
        ImuField.ANGULAR_RATE,
    }
)
TEMPERATURE_C = 25.0
PRESSURE_KPA = 101.325


class HeldReading:
    """A source the mocked car drives: it sets the current reading, the fake samples it."""

    def __init__(self, accel: Vec3 = (0.0, 0.0, -GRAVITY), gyro: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self.accel = accel
        self.gyro = gyro

    def set(self, accel: Vec3, gyro: Vec3) -> None:
        self.accel = accel
        self.gyro = gyro

    def __call__(self, t_ns: int) -> Reading:
        return self.accel, self.gyro


class RestingSource:
    """The default source: a sensor lying still, with seeded white noise."""

    def __init__(self, seed: int = 0) -> None:
        self._rng = random.Random(seed)

    def __call__(self, t_ns: int) -> Reading:
        g = self._rng.gauss
        accel = (g(0.0, ACCEL_NOISE), g(0.0, ACCEL_NOISE), -GRAVITY + g(0.0, ACCEL_NOISE))
        gyro = (g(0.0, GYRO_NOISE), g(0.0, GYRO_NOISE), g(0.0, GYRO_NOISE))
        return accel, gyro


@dataclass(frozen=True, slots=True)
class Settings:
    """The sensor's configurable state (what VNWNV saves and a boot loads)."""

    baud: int = 115200
    ascii_type: AsciiOutput = AsciiOutput.YMR
    ascii_rate_hz: int = 40
    binary: tuple[BinaryOutput | None, BinaryOutput | None, BinaryOutput | None] = (
        None,
        None,
        None,
    )


FACTORY = Settings()


@dataclass(slots=True)
class _Stream:
    period_ns: int  # in sensor time
    next_s: int  # sensor time of the next frame
    emit: Callable[[int], bytes] = field(repr=False)


class FakeVn100:
    """The sensor's side of a pty behind ``path`` (a stable symlink, like udev's /dev/vn100)."""

    def __init__(
        self,
        path: str | Path,
        source: Source | None = None,
        model: str = DEFAULT_MODEL,
        *,
        start_offset_ns: int = 0,
        seed: int = 0,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.port = PtyPort(path)
        self.path = self.port.path
        self.model = model
        self.source: Source = source if source is not None else RestingSource(seed)
        self.start_offset_ns = start_offset_ns
        self.clock = clock
        self.received: deque[bytes] = deque(maxlen=RECEIVED_KEPT)
        self.errors_sent: list[int] = []
        self.frames_sent = 0
        self.frames_dropped = 0
        self.bits_flipped = 0
        self.schedule_slips = 0
        self.boots = 0
        self.settings = FACTORY
        self.saved = FACTORY
        self.async_enabled = True
        self.stalled = False
        self._rng = random.Random(seed + 1)
        self._flips = 0
        self._drops = 0
        self._refused: dict[int, int] = {}
        self._misreported: dict[int, tuple[str, ...]] = {}
        self._s_anchor = 0
        self._h_anchor = 0
        self._scale = 1.0
        self._streams: dict[str, _Stream] = {}
        self._line = bytearray()
        self._decoder = vn.Decoder()
        self._reader: asyncio.Task[None] | None = None
        self._ticker: asyncio.Task[None] | None = None
        self._wakeup: asyncio.Future[None] | None = None

    # --- lifecycle --------------------------------------------------------------------------

    async def start(self) -> None:
        """Plug in and boot."""
        self.port.open()
        self._boot()
        self._reader = asyncio.create_task(self._read_commands(), name="fake-vn100-reader")
        self._ticker = asyncio.create_task(self._stream_output(), name="fake-vn100-output")

    async def close(self) -> None:
        """Stop for good: cancel the tasks, close the pty, remove the link."""
        for task in (self._reader, self._ticker):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        self._reader = self._ticker = None
        self.port.close()

    async def unplug(self) -> None:
        """Pull the cable: the pty closes (the driver reads EIO) and the link disappears."""
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
            self._reader = None
        self.port.unplug()
        self._poke()

    async def replug(self) -> None:
        """Plug back in at the same path; the sensor boots again (saved = factory settings)."""
        if self.port.plugged:
            await self.unplug()
        self.port.open()
        self._boot()
        self._reader = asyncio.create_task(self._read_commands(), name="fake-vn100-reader")

    # --- faults -----------------------------------------------------------------------------

    def stall(self) -> None:
        """Hang: no output, commands are read but never answered."""
        self.stalled = True
        self._poke()

    def resume(self) -> None:
        """Come back from a stall with the same settings; output resumes on the next ticks."""
        self.stalled = False
        self._align_streams()
        self._poke()

    def garbage(self, n: int = 64) -> None:
        """Send ``n`` random bytes now, between two frames."""
        self.port.write(self._rng.randbytes(n))

    def flip_bits(self, frames: int) -> None:
        """Flip one random bit in each of the next ``frames`` output frames."""
        self._flips += frames

    def drop(self, frames: int) -> None:
        """Never send the next ``frames`` output frames (their sensor time passes anyway)."""
        self._drops += frames

    def slow(self, factor: float) -> None:
        """Send frames ``factor`` times less often (1.0 restores), TimeStartup per period."""
        if not math.isfinite(factor) or factor < 1.0:
            raise ValueError(f"slow factor must be >= 1, got {factor!r}")
        now = self.clock()
        self._s_anchor = self.sensor_time_ns(now)
        self._h_anchor = now
        self._scale = 1.0 / factor
        self._poke()

    def refuse(self, register: int, code: int | None) -> None:
        """Answer every read/write of ``register`` with ``$VNERR,code`` (None: stop)."""
        if code is None:
            self._refused.pop(register, None)
        else:
            self._refused[register] = code

    def misreport(self, register: int, values: tuple[str, ...] | None) -> None:
        """Read ``register`` back as ``values`` whatever was written (None: stop)."""
        if values is None:
            self._misreported.pop(register, None)
        else:
            self._misreported[register] = values

    # --- clock ------------------------------------------------------------------------------

    def sensor_time_ns(self, host_ns: int) -> int:
        """TimeStartup at host-clock time ``host_ns``."""
        return self._s_anchor + int((host_ns - self._h_anchor) * self._scale)

    def host_time_ns(self, sensor_ns: int) -> int:
        """The host-clock time at which the sensor's clock reads ``sensor_ns``."""
        return self._h_anchor + int((sensor_ns - self._s_anchor) / self._scale)

    def _boot(self) -> None:
        self.boots += 1
        self._s_anchor = self.start_offset_ns
        self._h_anchor = self.clock()
        self.settings = self.saved
        self.async_enabled = True
        self._line.clear()
        self._decoder = vn.Decoder()
        self._align_streams()
        self._poke()

    # --- output -----------------------------------------------------------------------------

    def _align_streams(self) -> None:
        """Rebuild the output streams from the settings, each starting at its next tick."""
        now_s = self.sensor_time_ns(self.clock())
        streams: dict[str, _Stream] = {}
        st = self.settings
        if st.ascii_type != AsciiOutput.OFF:
            period = 1_000_000_000 // st.ascii_rate_hz
            streams["ascii"] = _Stream(period, _next_tick(now_s, period), self._ascii_frame)
        for index, output in enumerate(st.binary, start=1):
            if output is not None and output.async_mode in (AsyncMode.PORT1, AsyncMode.BOTH):
                period = TICK_NS * output.rate_divisor
                streams[f"binary{index}"] = _Stream(
                    period, _next_tick(now_s, period), _binary_emitter(self, output)
                )
        self._streams = streams

    def _outputting(self) -> bool:
        return self.port.plugged and self.async_enabled and not self.stalled

    async def _stream_output(self) -> None:
        while True:
            now = self.clock()
            next_due: int | None = None
            if self._outputting():
                out = bytearray()
                for stream in self._streams.values():
                    due = self.host_time_ns(stream.next_s)
                    if now - due > CATCH_UP_LIMIT_NS:
                        self.schedule_slips += 1
                        stream.next_s = _next_tick(self.sensor_time_ns(now), stream.period_ns)
                        due = self.host_time_ns(stream.next_s)
                    while due <= now:
                        out += self._frame(stream.emit(stream.next_s))
                        stream.next_s += stream.period_ns
                        due = self.host_time_ns(stream.next_s)
                    next_due = due if next_due is None else min(next_due, due)
                if out:
                    self.port.write(bytes(out))
            await self._sleep_until(next_due)

    def _frame(self, frame: bytes) -> bytes:
        if self._drops:
            self._drops -= 1
            self.frames_dropped += 1
            return b""
        if self._flips:
            self._flips -= 1
            self.bits_flipped += 1
            damaged = bytearray(frame)
            damaged[self._rng.randrange(len(damaged))] ^= 1 << self._rng.randrange(8)
            frame = bytes(damaged)
        self.frames_sent += 1
        return frame

    async def _sleep_until(self, host_ns: int | None) -> None:
        """Sleep until ``host_ns`` (None: until poked); a settings change wakes it early."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        self._wakeup = fut
        handle = None
        if host_ns is not None:
            handle = loop.call_later(max(0.0, (host_ns - self.clock()) / 1e9), _wake, fut)
        try:
            await fut
        finally:
            if handle is not None:
                handle.cancel()
            self._wakeup = None

    def _poke(self) -> None:
        if self._wakeup is not None:
            _wake(self._wakeup)

    def _reading(self, sensor_ns: int) -> Reading:
        return self.source(self.host_time_ns(sensor_ns))

    def _ascii_frame(self, sensor_ns: int) -> bytes:
        accel, gyro = self._reading(sensor_ns)
        kind = self.settings.ascii_type
        if kind == AsciiOutput.IMU:
            return vn.encode_imu(vn.Imu(MAG_FIELD, accel, gyro, TEMPERATURE_C, PRESSURE_KPA))
        yaw, pitch, roll = _attitude(accel)
        if kind == AsciiOutput.QMR:
            return vn.encode_qmr(vn.Qmr(_quaternion(yaw, pitch, roll), MAG_FIELD, accel, gyro))
        return vn.encode_ymr(vn.Ymr(yaw, pitch, roll, MAG_FIELD, accel, gyro))

    def binary_values(self, sensor_ns: int) -> dict[CommonField | ImuField, FieldValue]:
        """Every field the fake offers, for the sample due at ``sensor_ns``."""
        accel, gyro = self._reading(sensor_ns)
        ypr = _attitude(accel)
        return {
            CommonField.TIME_STARTUP: sensor_ns,
            CommonField.YAW_PITCH_ROLL: ypr,
            CommonField.QUATERNION: _quaternion(*ypr),
            CommonField.ANGULAR_RATE: gyro,
            CommonField.ACCEL: accel,
            CommonField.IMU: (*accel, *gyro),
            CommonField.MAG_PRES: (*MAG_FIELD, TEMPERATURE_C, PRESSURE_KPA),
            ImuField.IMU_STATUS: 0,
            ImuField.UNCOMP_MAG: MAG_FIELD,
            ImuField.UNCOMP_ACCEL: accel,
            ImuField.UNCOMP_GYRO: gyro,
            ImuField.TEMP: TEMPERATURE_C,
            ImuField.PRES: PRESSURE_KPA,
            ImuField.MAG: MAG_FIELD,
            ImuField.ACCEL: accel,
            ImuField.ANGULAR_RATE: gyro,
        }

    # --- commands ---------------------------------------------------------------------------

    async def _read_commands(self) -> None:
        while True:
            data = await self.port.read()
            if not data:
                return  # unplugged; replug() starts a new reader
            self._line += data
            while True:
                end = self._line.find(b"\n")
                if end < 0:
                    break
                line = bytes(self._line[: end + 1])
                del self._line[: end + 1]
                self.received.append(line)
                if not self.stalled:
                    self._handle_line(line)
            if len(self._line) > MAX_COMMAND:
                self._line.clear()
                if not self.stalled:
                    self._error(ERR_SERIAL_OVERFLOW)

    def _handle_line(self, line: bytes) -> None:
        stats = self._decoder.stats
        bad_before = stats.rejects["bad_checksum"]
        messages = self._decoder.feed(line)
        # A line is one command: whatever the decoder could not finish belongs to no command.
        self._decoder.reset()
        if not messages:
            if stats.rejects["bad_checksum"] > bad_before:
                self._error(ERR_CHECKSUM)
            elif b"$" in line:
                self._error(ERR_COMMAND)
            return
        for msg in messages:
            if isinstance(msg, RegisterReply):
                self._register_command(msg)
            elif isinstance(msg, Sentence):
                self._sentence_command(msg)
            else:
                self._error(ERR_COMMAND)  # an output sentence is not a command

    def _reply(self, data: bytes) -> None:
        self.port.write(data)

    def _error(self, code: int) -> None:
        self.errors_sent.append(code)
        self._reply(vn.encode_error(code))

    def _sentence_command(self, msg: Sentence) -> None:
        head, fields = msg.header, msg.fields
        if head == "VNASY":
            if not fields:
                self._error(ERR_TOO_FEW)
            elif len(fields) > 1:
                self._error(ERR_TOO_MANY)
            elif fields[0] not in ("0", "1"):
                self._error(ERR_PARAMETER)
            else:
                self.async_enabled = fields[0] == "1"
                if self.async_enabled:
                    self._align_streams()
                self._reply(vn.encode_sentence(msg))
                self._poke()
        elif head in ("VNWNV", "VNRFS", "VNRST"):
            if fields:
                self._error(ERR_TOO_MANY)
                return
            self._reply(vn.encode_sentence(msg))
            if head == "VNWNV":
                self.saved = self.settings
            elif head == "VNRFS":
                self.saved = FACTORY
                self._boot()
            else:
                self._boot()
        else:
            self._error(ERR_COMMAND)

    def _register_command(self, msg: RegisterReply) -> None:
        reg = msg.register
        if reg in self._refused:
            self._error(self._refused[reg])
            return
        if msg.kind == "RRG":
            if msg.values:
                self._error(ERR_TOO_MANY)
                return
            values = self._misreported.get(reg) or self._read(reg)
            if values is None:
                self._error(ERR_REGISTER)
            else:
                self._reply(vn.encode_register_reply(RegisterReply("RRG", reg, values)))
            return
        code = self._write(reg, msg)
        if code:
            self._error(code)
        else:
            self._reply(vn.encode_register_reply(msg))
            self._align_streams()
            self._poke()

    def _read(self, reg: int) -> tuple[str, ...] | None:
        st = self.settings
        if reg == REG_MODEL:
            return (self.model,)
        if reg == REG_BAUD:
            return (str(st.baud),)
        if reg == REG_ASCII_TYPE:
            return (f"{int(st.ascii_type):02d}",)
        if reg == REG_ASCII_RATE:
            return (f"{st.ascii_rate_hz:02d}",)
        if reg in BINARY_REGISTERS:
            output = st.binary[reg - BINARY_REGISTERS[0]]
            return ("0", "0", "00") if output is None else output.register_values()
        return None

    def _write(self, reg: int, msg: RegisterReply) -> int:
        """Apply a write; the error code, or 0 when accepted."""
        st = self.settings
        values = msg.values
        if reg == REG_MODEL:
            return ERR_UNAUTHORIZED  # read-only
        if reg in (REG_BAUD, REG_ASCII_TYPE, REG_ASCII_RATE):
            if not values:
                return ERR_TOO_FEW
            if len(values) > 1:
                return ERR_TOO_MANY
            if not values[0].isdigit():
                return ERR_PARAMETER
            value = int(values[0])
            if reg == REG_BAUD:
                if value not in BAUD_RATES:
                    return ERR_PARAMETER
                self.settings = replace(st, baud=value)  # a pty has no baud rate to change
            elif reg == REG_ASCII_TYPE:
                if value not in set(AsciiOutput):
                    return ERR_PARAMETER
                self.settings = replace(st, ascii_type=AsciiOutput(value))
            else:
                if value not in ASCII_OUTPUT_RATES_HZ:
                    return ERR_PARAMETER
                self.settings = replace(st, ascii_rate_hz=value)
            return 0
        if reg in BINARY_REGISTERS:
            if len(values) < 3:
                return ERR_TOO_FEW
            output: BinaryOutput | None
            if values[0] == "0" and values[1] == "0":
                output = None  # "0,0,..." switches the output off
            else:
                try:
                    output = msg.binary_output()
                except ProtocolError:
                    return ERR_PARAMETER
                if not output.fields <= OFFERED_FIELDS:
                    return ERR_PARAMETER
            binary = list(st.binary)
            binary[reg - BINARY_REGISTERS[0]] = output
            self.settings = replace(st, binary=(binary[0], binary[1], binary[2]))
            return 0
        return ERR_REGISTER


def _binary_emitter(fake: FakeVn100, output: BinaryOutput) -> Callable[[int], bytes]:
    def emit(sensor_ns: int) -> bytes:
        return vn.encode_binary(output, fake.binary_values(sensor_ns))

    return emit


def _next_tick(now_s: int, period: int) -> int:
    return (now_s // period + 1) * period


def _attitude(accel: Vec3) -> Vec3:
    """Yaw, pitch, roll (deg) a still sensor would report for this specific force (yaw 0)."""
    ax, ay, az = accel
    roll = math.degrees(math.atan2(-ay, -az))
    pitch = math.degrees(math.atan2(ax, math.hypot(ay, az)))
    return 0.0, pitch, roll


def _quaternion(yaw: float, pitch: float, roll: float) -> tuple[float, float, float, float]:
    """The (x, y, z, w) quaternion of a 3-2-1 yaw, pitch, roll in degrees."""
    cy, sy = math.cos(math.radians(yaw) / 2), math.sin(math.radians(yaw) / 2)
    cp, sp = math.cos(math.radians(pitch) / 2), math.sin(math.radians(pitch) / 2)
    cr, sr = math.cos(math.radians(roll) / 2), math.sin(math.radians(roll) / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
