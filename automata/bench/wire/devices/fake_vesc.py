"""A fake VESC on a pseudo-terminal: the real frames, the firmware's command timeout, faults.

The driver opens ``path`` (a stable symlink to the pty, like udev's /dev/vesc). Commands are
decoded with ``firmware_protocol.vesc.Decoder("device", firmware)``, so the ids of the fake's
firmware version apply: a driver sending SET_SERVO_POS under the wrong id is heard as an
unknown Packet, not as a servo command. FW_VERSION and GET_VALUES are answered, the latter
in the GET_VALUES layout of ``firmware``, from a motor-state source: ``motor(now_ns,
command) -> MotorState``; the default is ``FirstOrderMotor``, ERPM following the command.
GET_APPCONF is answered with ``timeout_s`` and ``timeout_brake_current`` in the layout of
``firmware`` where that layout is confirmed (else, like any unknown id, it goes unanswered);
the rest of the app configuration is zeros, as long as the real reply of that generation.

The firmware's command timeout (timeout.c, PROTOCOLS.md) is applied exactly: only SET_DUTY,
SET_CURRENT, SET_CURRENT_BRAKE, SET_RPM, SET_POS, SET_HANDBRAKE, SET_CURRENT_REL and ALIVE
reset it; SET_SERVO_POS, GET_VALUES and FW_VERSION do not. ``timeout_s`` (default 1000 ms)
after the last reset, the motor command becomes a brake at ``timeout_brake_current`` (0 A by
default: released, the motor coasts) until the next motor command; ALIVE alone resets the
timer but does not bring the old command back. As on the firmware, the timer starts at boot
(``start``). The status byte of a firmware >= 5.03 reply has bit 0 set while timed out.

Times come from ``clock`` (``time.monotonic_ns`` unless the mocked car passes its virtual
one): the timeout and the receive stamps follow it exactly, whatever the event loop does.

Faults: ``stall``/``resume`` (the device stops answering; it still obeys commands, as a
VESC whose TX line failed), ``inject_garbage``, ``flip_bits`` (one bit of each of the next
replies), ``set_fault`` (the fault code replies carry), ``unplug``/``replug`` (the pty goes
away and comes back at the same path; the device keeps running, so its timeout fires).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
import struct
import time
from collections import Counter, deque
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final, Literal, Protocol

from automata.bench.wire.devices.pty_port import PtyPort
from automata.messages import Odometry
from firmware_protocol import vesc
from firmware_protocol.errors import EncodeError
from firmware_protocol.stream import DecoderStats

__all__ = [
    "APPCONF_PAYLOAD_FLOAT32_AUTO",
    "APPCONF_PAYLOAD_I32",
    "APPCONF_PAYLOAD_SIGNED",
    "APPCONF_SIGNATURE",
    "RELEASED",
    "TIMEOUT_S",
    "FakeVesc",
    "FirstOrderMotor",
    "MotorCommand",
    "MotorSource",
    "MotorState",
    "Received",
]

log = logging.getLogger(__name__)

TIMEOUT_S: Final = 1.0  # the firmware's default app_conf timeout_msec
# The timeout task cannot sleep on a virtual clock: it looks again at least this often.
WATCHDOG_POLL_S: Final = 0.05
RECEIVED_KEPT: Final = 20_000  # ~2 minutes of a 50 Hz driver's frames in ``received``
# GET_APPCONF payload lengths (id byte included) of a release of each layout generation
# (PROTOCOLS-vesc.md), so the driver must take a reply as long as the real one: 2.18's for the
# i32 layouts, 3.48's for float32_auto without a signature, 6.02's (a long frame) after.
APPCONF_PAYLOAD_I32: Final = 126
APPCONF_PAYLOAD_FLOAT32_AUTO: Final = 166
APPCONF_PAYLOAD_SIGNED: Final = 494
# 6.02's app config signature, sent on every layout that has one (the host does not check it).
APPCONF_SIGNATURE: Final = 486_554_156
# Not decoded by the codec (yielded as Packet), but they feed the timeout on firmware >= 3.7.
SET_HANDBRAKE_ID: Final = 10
SET_CURRENT_REL_ID: Final = 84
_I32 = struct.Struct(">i")

CommandKind = Literal[
    "release", "duty", "current", "current_rel", "brake", "handbrake", "rpm", "pos"
]


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """What the motor controller is doing: a mode and its set point (SI units, ERPM)."""

    kind: CommandKind
    value: float = 0.0


RELEASED: Final = MotorCommand("release")


@dataclass(frozen=True, slots=True)
class MotorState:
    """The telemetry a GET_VALUES reply reports."""

    erpm: float = 0.0
    v_in: float = 12.0
    motor_current: float = 0.0
    input_current: float = 0.0
    duty: float = 0.0
    tachometer: int = 0
    tachometer_abs: int = 0
    fault: int = 0
    temp_fet: float = 30.0
    temp_motor: float = 30.0

    @classmethod
    def from_odometry(cls, odom: Odometry) -> MotorState:
        """The state behind an Odometry (how the mocked car hands the simulator's motor over)."""
        return cls(
            erpm=odom.erpm,
            v_in=odom.v_in,
            motor_current=odom.motor_current,
            duty=odom.duty,
            tachometer=odom.tachometer,
            tachometer_abs=abs(odom.tachometer),
            fault=odom.fault,
            temp_fet=odom.temp_fet,
        )


class MotorSource(Protocol):
    def __call__(self, now_ns: int, command: MotorCommand) -> MotorState: ...


@dataclass
class FirstOrderMotor:
    """ERPM follows an RPM command with a first-order lag; a duty command scales full speed.

    A brake slows it with ``tau_s``, a released motor coasts with ``coast_tau_s``; current
    commands are treated as released (this model has no torque). The tachometer counts 6
    steps per electrical revolution, as the firmware's does.
    """

    tau_s: float = 0.1
    coast_tau_s: float = 1.0
    v_in: float = 12.0
    erpm_full_duty: float = 60_000.0
    amps_per_erpm_s: float = 0.002  # motor current per ERPM/s of acceleration
    erpm: float = 0.0
    _tacho: float = 0.0
    _tacho_abs: float = 0.0
    _last_ns: int | None = None

    def __call__(self, now_ns: int, command: MotorCommand) -> MotorState:
        dt = 0.0 if self._last_ns is None else max(0.0, (now_ns - self._last_ns) / 1e9)
        self._last_ns = now_ns
        if command.kind == "rpm":
            target, tau = command.value, self.tau_s
        elif command.kind == "duty":
            target, tau = command.value * self.erpm_full_duty, self.tau_s
        elif command.kind in ("brake", "handbrake") and command.value > 0:
            target, tau = 0.0, self.tau_s
        else:
            target, tau = 0.0, self.coast_tau_s
        before = self.erpm
        self.erpm = target + (before - target) * math.exp(-dt / tau)
        steps = (before + self.erpm) / 2 * dt / 60.0 * 6.0
        self._tacho += steps
        self._tacho_abs += abs(steps)
        accel = (self.erpm - before) / dt if dt > 0 else 0.0
        current = self.amps_per_erpm_s * accel
        return MotorState(
            erpm=self.erpm,
            v_in=self.v_in,
            motor_current=current,
            input_current=current * abs(self.erpm) / self.erpm_full_duty,
            duty=max(-1.0, min(1.0, self.erpm / self.erpm_full_duty)),
            tachometer=round(self._tacho),
            tachometer_abs=round(self._tacho_abs),
        )


@dataclass(frozen=True, slots=True)
class Received:
    """One frame the fake decoded, stamped with the fake's clock at receipt."""

    t_ns: int
    message: vesc.Message


def _name(msg: vesc.Message) -> str:
    return f"Packet({msg.command_id})" if isinstance(msg, vesc.Packet) else type(msg).__name__


@dataclass
class _Plug:
    """One plugged-in period: its decoder and the task serving the pty."""

    decoder: vesc.Decoder
    task: asyncio.Task[None] | None = None


class FakeVesc:
    def __init__(
        self,
        path: str | Path,
        firmware: vesc.Firmware = (6, 2),
        motor: MotorSource | None = None,
        *,
        hardware_name: str = "60",
        timeout_s: float = TIMEOUT_S,
        timeout_brake_current: float = 0.0,
        clock: Callable[[], int] = time.monotonic_ns,
        seed: int = 0,
    ) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self.firmware = firmware
        self.motor: MotorSource = motor if motor is not None else FirstOrderMotor()
        self.hardware_name = hardware_name
        self.timeout_s = timeout_s  # what GET_APPCONF reports, in whole ms as the firmware has it
        self.timeout_brake_current = timeout_brake_current
        self.clock = clock
        self.received: deque[Received] = deque(maxlen=RECEIVED_KEPT)
        self.counts: Counter[str] = Counter()  # frames received, by message name
        self.rpm: int | None = None  # the newest SET_RPM and when it arrived
        self.rpm_t_ns: int | None = None
        self.servo: float | None = None  # the newest SET_SERVO_POS and when it arrived
        self.servo_t_ns: int | None = None
        self.command_t_ns: int | None = None  # when the newest motor command arrived
        self.replies = 0
        self.timeouts = 0  # times the command timeout fired
        self.reply_errors = 0  # motor states a reply could not carry (out of wire range)
        self.last_state: MotorState | None = None
        self._port = PtyPort(path)
        self._rng = random.Random(seed)
        self._timeout_ns = round(timeout_s * 1e9)
        self._command: MotorCommand = RELEASED
        self._fed_ns = 0
        self._timeout_noticed = False
        self._stalled = False
        self._flips = 0
        self._fault: int | None = None
        self._listeners: list[Callable[[Received], None]] = []
        self._changed = asyncio.Event()
        self._plug: _Plug | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._uuid = bytes(self._rng.randrange(256) for _ in range(12))

    # --- lifetime ----------------------------------------------------------------------

    @property
    def path(self) -> Path:
        return self._port.path

    @property
    def plugged(self) -> bool:
        return self._port.plugged

    async def start(self) -> None:
        """Boot: create the pty at ``path``, start the timeout timer and serve."""
        self._fed_ns = self.clock()
        self._plug_in()
        self._spawn(self._watch(), "fake-vesc-timeout")

    async def close(self) -> None:
        """Power off: stop serving and remove the pty and its link."""
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._port.close()
        self._plug = None

    async def unplug(self) -> None:
        """The USB cable is pulled: the driver's port fails with EIO and the link vanishes."""
        plug, self._plug = self._plug, None
        if plug is not None and plug.task is not None:
            plug.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await plug.task
        self._port.unplug()

    async def replug(self) -> None:
        """The cable is back: a new pty behind the same path, a fresh receive buffer."""
        if self._plug is None:
            self._plug_in()

    def _plug_in(self) -> None:
        self._port.open()
        plug = _Plug(vesc.Decoder("device", self.firmware))
        plug.task = self._spawn(self._serve(plug), "fake-vesc-serve")
        self._plug = plug

    def _spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    # --- what tests and the mocked car look at -----------------------------------------

    @property
    def stats(self) -> DecoderStats | None:
        """The command decoder's counts for the current plug (None while unplugged)."""
        return None if self._plug is None else self._plug.decoder.stats

    @property
    def timed_out(self) -> bool:
        """The command timeout has fired and no motor command or ALIVE came since."""
        return self.clock() - self._fed_ns >= self._timeout_ns

    @property
    def command(self) -> MotorCommand:
        """What the motor is doing now (the timeout's brake once it has fired)."""
        return self._timeout_command() if self.timed_out else self._command

    def add_listener(self, listener: Callable[[Received], None]) -> None:
        """Call ``listener`` with every frame received, in the fake's task (keep it quick)."""
        self._listeners.append(listener)

    async def wait_until(self, predicate: Callable[[], bool], timeout: float = 5.0) -> None:
        """Return once ``predicate()`` holds; checked at each frame and timeout change.

        Raises asyncio.TimeoutError after ``timeout`` seconds.
        """

        async def until() -> None:
            while not predicate():
                self._changed.clear()
                await self._changed.wait()

        await asyncio.wait_for(until(), timeout)

    # --- faults ------------------------------------------------------------------------

    def stall(self) -> None:
        """Stop answering (commands are still obeyed)."""
        self._stalled = True

    def resume(self) -> None:
        self._stalled = False

    def inject_garbage(self, nbytes: int = 256) -> bytes:
        """Send ``nbytes`` of random bytes now; returns them."""
        data = bytes(self._rng.randrange(256) for _ in range(nbytes))
        self._port.write(data)
        return data

    def flip_bits(self, replies: int = 1) -> None:
        """Flip one random bit in each of the next ``replies`` replies."""
        self._flips += replies

    def set_fault(self, code: int | None) -> None:
        """Report ``code`` in every reply (None: the motor source's own fault)."""
        self._fault = code

    # --- the device --------------------------------------------------------------------

    async def _serve(self, plug: _Plug) -> None:
        while True:
            data = await self._port.read()
            if not data:
                return  # unplugged
            for msg in plug.decoder.feed(data):
                self._receive(msg)

    def _receive(self, msg: vesc.Message) -> None:
        now = self.clock()
        self._check_timeout(now)
        record = Received(now, msg)
        self.received.append(record)
        self.counts[_name(msg)] += 1
        if isinstance(msg, vesc.GetValues):
            self._reply(self._values(now))
        elif isinstance(msg, vesc.GetFwVersion):
            self._reply(self._fw_version())
        elif isinstance(msg, vesc.GetAppConf):
            app_conf = self._app_conf()
            if app_conf is not None:
                self._reply(app_conf)
        elif isinstance(msg, vesc.SetServoPos):
            self.servo, self.servo_t_ns = msg.position, now
        else:
            command = self._motor_command(msg)
            if command is not None or isinstance(msg, vesc.Alive):
                self._feed(now)
                if command is not None:
                    self._command, self.command_t_ns = command, now
                if isinstance(msg, vesc.SetRpm):
                    self.rpm, self.rpm_t_ns = msg.erpm, now
        for listener in self._listeners:
            listener(record)
        self._changed.set()

    def _motor_command(self, msg: vesc.Message) -> MotorCommand | None:
        if isinstance(msg, vesc.SetRpm):
            return MotorCommand("rpm", msg.erpm)
        if isinstance(msg, vesc.SetCurrentBrake):
            return MotorCommand("brake", msg.current)
        if isinstance(msg, vesc.SetDuty):
            return MotorCommand("duty", msg.duty)
        if isinstance(msg, vesc.SetCurrent):
            return MotorCommand("current", msg.current)
        if isinstance(msg, vesc.SetPos):
            return MotorCommand("pos", msg.degrees)
        # SET_HANDBRAKE and SET_CURRENT_REL carry one i32 (A*1000, relative*1e5); older
        # firmware numbers other commands 10 and 84, so only >= 3.7 hears them as these.
        if isinstance(msg, vesc.Packet) and self.firmware >= (3, 7) and len(msg.payload) == 4:
            (raw,) = _I32.unpack(msg.payload)
            if msg.command_id == SET_HANDBRAKE_ID:
                return MotorCommand("handbrake", raw / 1000)
            if msg.command_id == SET_CURRENT_REL_ID:
                return MotorCommand("current_rel", raw / 100_000)
        return None

    def _timeout_command(self) -> MotorCommand:
        if self.timeout_brake_current > 0:
            return MotorCommand("brake", self.timeout_brake_current)
        return RELEASED

    def _check_timeout(self, now: int) -> None:
        if not self._timeout_noticed and now - self._fed_ns >= self._timeout_ns:
            self._timeout_noticed = True
            self.timeouts += 1
            self._command = self._timeout_command()
            log.debug("fake VESC %s: command timeout, motor %s", self.path, self._command.kind)
            self._changed.set()

    def _feed(self, now: int) -> None:
        self._check_timeout(now)  # a command after a timeout finds the motor released
        self._fed_ns = now
        self._timeout_noticed = False

    async def _watch(self) -> None:
        while True:
            now = self.clock()
            self._check_timeout(now)
            remaining = (self._fed_ns + self._timeout_ns - now) / 1e9
            await asyncio.sleep(min(WATCHDOG_POLL_S, max(remaining, 0.001)))

    def _reply(self, msg: vesc.Message) -> None:
        if self._stalled:
            return
        try:
            data = vesc.encode(msg, self.firmware)
        except EncodeError as e:
            self.reply_errors += 1
            log.warning("fake VESC %s: cannot encode reply: %s", self.path, e)
            return
        if self._flips:
            self._flips -= 1
            flipped = bytearray(data)
            bit = self._rng.randrange(len(data) * 8)
            flipped[bit // 8] ^= 1 << (bit % 8)
            data = bytes(flipped)
        self.replies += 1
        self._port.write(data)

    def _fw_version(self) -> vesc.FwVersion:
        major, minor = self.firmware
        if major < 3:
            return vesc.FwVersion(major, minor)  # 2.x sends the version alone
        extra = b"\x00\x00" if major >= 5 else b""  # pairing and test-build flags
        return vesc.FwVersion(major, minor, self.hardware_name, self._uuid, extra)

    def _app_conf(self) -> vesc.AppConfTimeout | None:
        layout = vesc.app_conf_layout(self.firmware)
        if layout is None:  # not reached: the decoder yields GetAppConf only on a known layout
            return None
        if layout.signature:
            size = APPCONF_PAYLOAD_SIGNED
        elif layout.brake == "float32_auto":
            size = APPCONF_PAYLOAD_FLOAT32_AUTO
        else:
            size = APPCONF_PAYLOAD_I32
        return vesc.AppConfTimeout(
            timeout_ms=round(self.timeout_s * 1000),
            timeout_brake_current=self.timeout_brake_current,
            signature=APPCONF_SIGNATURE if layout.signature else None,
            rest=bytes(size - layout.size),
        )

    def _values(self, now: int) -> vesc.Values:
        s = self.motor(now, self.command)
        self.last_state = s
        fw = self.firmware
        fault = s.fault if self._fault is None else self._fault
        common = vesc.Values(
            avg_motor_current=s.motor_current,
            avg_input_current=s.input_current,
            duty=s.duty,
            rpm=round(s.erpm),
            v_in=s.v_in,
            tachometer=s.tachometer,
            tachometer_abs=s.tachometer_abs,
            fault=fault,
        )
        if fw < (3, 7):
            return replace(common, temp_mos=(s.temp_fet,) * 6, temp_pcb=s.temp_fet)
        return replace(
            common,
            temp_fet=s.temp_fet,
            temp_motor=s.temp_motor,
            avg_id=0.0,
            avg_iq=s.motor_current,
            pid_pos=0.0 if fw >= (3, 34) else None,
            controller_id=0 if fw >= (3, 40) else None,
            temp_mos=(s.temp_fet,) * 3 if fw >= (3, 48) else None,
            avg_vd=0.0 if fw >= (3, 60) else None,
            avg_vq=0.0 if fw >= (3, 60) else None,
            status=int(self.timed_out) if fw >= (5, 3) else None,
        )
