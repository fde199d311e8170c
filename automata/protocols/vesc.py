"""The VESC session as a sans-IO machine: handshake, timeout read-back, command schedule, telemetry.

One ``VescSession`` per connection (``automata.drivers.vesc`` runs it over the serial port):

1. ask FW_VERSION, up to ``FW_VERSION_ATTEMPTS`` times ``FW_VERSION_TIMEOUT_S``; none answered
   ends the session (``Lost(TIMEOUT)``). The reply fixes the command ids (``encode`` takes the
   version) and the GET_VALUES layout (the host Decoder switches on the reply itself);
2. read the firmware's own command timeout with GET_APPCONF (up to ``APPCONF_ATTEMPTS`` times
   ``APPCONF_TIMEOUT_S``, on a firmware whose layout is confirmed) and warn if it would let the
   car run on after this process dies (``firmware_timeout_warning``); no answer leaves it
   unknown, with a warning, and the session goes on: driving never waits for it longer;
3. stream: a command goes out the moment it is given (``command_now``: the driver writes its
   frames in the same loop iteration as ``set_command``); the command schedule is only a
   keepalive that resends the newest command when none went out for one command period (the
   firmware's own timeout stays fed when the control loop is late or gone), and each command
   written restarts it one period later. GET_VALUES keeps its own absolute schedule at the
   poll rate (tick k at start + k * period; ticks the caller was too late for are skipped and
   counted in ``overruns``, as are the keepalive's). Every GET_VALUES reply is a ``Values``
   event; none for the telemetry timeout ends the session (``Lost(TIMEOUT)``).

The newest command lives in ``Commands``, which outlives the sessions: a reconnect resumes it,
or brakes if it went stale meanwhile. A moving command older than the command timeout (the
control loop stopped calling) is replaced by a brake and counted (``stale_command``): the
firmware's own timeout would never fire while the keepalive keeps the stream alive.

Replies that come late (a FW_VERSION answering an earlier attempt, a GET_APPCONF after the
read gave up) are events all the same; the decoder's rejects are ``Fault`` events.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, TypeAlias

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
from firmware_protocol import vesc as codec

__all__ = [
    "APPCONF_ATTEMPTS",
    "APPCONF_TIMEOUT_S",
    "BRAKE_REPEATS",
    "COMMAND_TIMEOUT_S",
    "FW_VERSION_ATTEMPTS",
    "FW_VERSION_TIMEOUT_S",
    "MAX_FIRMWARE_TIMEOUT_S",
    "TELEMETRY_TIMEOUT_PERIODS",
    "TELEMETRY_TIMEOUT_S",
    "Commands",
    "MotorTarget",
    "Schedule",
    "SentCommand",
    "SessionSettings",
    "TimeoutSettings",
    "VescEvent",
    "VescSession",
    "firmware_timeout_warning",
]

# A VESC answers FW_VERSION within a few ms; 200 ms covers a busy USB hub and the host's
# scheduling on a loaded Jetson.
FW_VERSION_TIMEOUT_S: Final = 0.2
# Frames written in the first moments after the port opens can be lost while the device's
# USB stack settles (and one can be corrupted): ask again before giving up on the session.
FW_VERSION_ATTEMPTS: Final = 5
# The GET_APPCONF reply is the whole app configuration, up to a 498-byte payload (43 ms at
# 115200 baud on a UART, less over USB); 200 ms is FW_VERSION's margin on top of that.
APPCONF_TIMEOUT_S: Final = 0.2
# The link has just answered FW_VERSION, so only a lost or corrupted reply needs a second ask;
# three bound the wait before driving starts at 0.6 s on a VESC that never answers.
APPCONF_ATTEMPTS: Final = 3
# No telemetry for this long (or for TELEMETRY_TIMEOUT_PERIODS poll periods, if longer) means
# the VESC or its link is gone: reconnect. Twice the supervisor's default vesc_max_age, so the
# supervisor has already stopped trusting the odometry before we tear the link down.
TELEMETRY_TIMEOUT_S: Final = 0.5
TELEMETRY_TIMEOUT_PERIODS: Final = 5
# The runtime calls set_command at the control rate (40 Hz). A command this old means the
# control loop is gone; 0.5 s is the command timeout the car's original stack used.
COMMAND_TIMEOUT_S: Final = 0.5
# The final brake is sent this many times back to back: one corrupted frame must not leave
# the motor on its last RPM command until the firmware timeout.
BRAKE_REPEATS: Final = 3
# After a SIGKILL the car runs on its last command for the firmware's timeout. Above 250 ms
# (the supervisor's default vesc_max_age) that is over 0.75 m at 3 m/s before braking starts.
MAX_FIRMWARE_TIMEOUT_S: Final = 0.25

# The health kind of the bytes the decoder had to drop (the driver's name for them since day one).
DROPPED_BYTES: Final = "dropped_bytes"

_CHECK_IN_VESC_TOOL = "check Timeout and Timeout Brake Current in VESC Tool (docs/SAFETY.md)"


def firmware_timeout_warning(conf: codec.AppConfTimeout) -> str | None:
    """What is unsafe in the firmware's command timeout for this car, or None if nothing is."""
    problems = []
    if not conf.timeout_enabled:
        problems.append("timeout 0 ms: disabled, the motor keeps its last command")
    elif conf.timeout_s > MAX_FIRMWARE_TIMEOUT_S:
        problems.append(
            f"timeout {conf.timeout_ms} ms > {MAX_FIRMWARE_TIMEOUT_S * 1000:.0f} ms: "
            "the car runs on that long after the process dies"
        )
    if not conf.timeout_brake_current > 0:
        problems.append(
            f"timeout brake current {conf.timeout_brake_current:g} A: then the car coasts"
        )
    if not problems:
        return None
    return (
        "; ".join(problems)
        + ". Set App Settings > General > Timeout and Timeout Brake Current in VESC Tool"
        + " (docs/SAFETY.md)"
    )


# --- settings and the newest command -------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SessionSettings:
    """What a session needs of the VESC's configuration (whose bounds `automata.config`
    checks: ``vesc.command_rate_hz`` >= ``MIN_COMMAND_RATE_HZ``, a positive poll rate)."""

    port: str  # names the device in what a Lost says
    command_rate_hz: float
    poll_rate_hz: float
    brake_current_a: float

    @property
    def telemetry_timeout_s(self) -> float:
        return max(TELEMETRY_TIMEOUT_S, TELEMETRY_TIMEOUT_PERIODS / self.poll_rate_hz)


@dataclass(frozen=True, slots=True)
class MotorTarget:
    """The newest command as it goes on the wire: SET_RPM ``erpm`` or the brake, and the servo."""

    erpm: int
    servo: float
    brake: bool  # SET_CURRENT_BRAKE instead of SET_RPM
    stale_at: int | None = None  # after this (ns) a moving command is stale; a brake never is


class Commands:
    """The newest command of the control loop, kept across sessions."""

    __slots__ = ("target", "timeout_ns", "timeout_s")

    def __init__(self, centre_servo: float, timeout_s: float = COMMAND_TIMEOUT_S) -> None:
        if not timeout_s > 0:
            raise ValueError(f"command_timeout_s must be positive, got {timeout_s}")
        self.timeout_s = timeout_s
        self.timeout_ns = s_to_ns(timeout_s)
        self.target = MotorTarget(0, centre_servo, brake=True)  # nothing commanded yet

    def drive(self, erpm: int, servo: float, now: int) -> None:
        """A moving command given at ``now``: stale unless renewed within the timeout."""
        self.target = MotorTarget(erpm, servo, brake=False, stale_at=now + self.timeout_ns)

    def stop(self, servo: float) -> None:
        """Speed exactly 0: the brake, with the steering still obeyed."""
        self.target = MotorTarget(0, servo, brake=True)

    def brake(self) -> None:
        """An unusable command (not finite): the brake, the steering where it was."""
        self.target = MotorTarget(0, self.target.servo, brake=True)

    def judge(self, now: int) -> Fault | None:
        """A moving command past its time becomes the brake here (counted once)."""
        stale_at = self.target.stale_at
        if stale_at is None or now <= stale_at:
            return None
        self.brake()
        return Fault("stale_command", f"no set_command for {self.timeout_s:g} s: braking")


class Schedule:
    """Tick k at ``start + k * period``; ticks already past when served are skipped, counted.

    The period is whole ns (50 Hz: 20 ms exactly; any other rate is off by under 1 ns a tick).
    """

    __slots__ = ("due", "period")

    def __init__(self, rate_hz: float, start: int = 0) -> None:
        self.period = round(1e9 / rate_hz)
        self.due = start

    def restart(self, start: int) -> None:
        self.due = start

    def advance(self, now: int) -> int:
        """Serve the tick due at or before ``now``; return how many were skipped."""
        ticks = (now - self.due) // self.period + 1
        self.due += ticks * self.period
        return ticks - 1


# --- events ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SentCommand:
    """A motor command as it was written: the time, ERPM (0 for a brake), servo."""

    t_ns: int
    erpm: int
    servo: float
    brake: bool  # SET_CURRENT_BRAKE was sent instead of SET_RPM


@dataclass(frozen=True, slots=True)
class TimeoutSettings:
    """What is known of the firmware's command timeout: ``conf`` None while it is being read
    or if it cannot be; ``warning`` says what is unsafe or why it is unknown."""

    conf: codec.AppConfTimeout | None
    warning: str | None


VescEvent: TypeAlias = codec.FwVersion | codec.Values | TimeoutSettings | Streaming | SentCommand


# --- the session ----------------------------------------------------------------------------


def _reply(kind: type[object]) -> Callable[[codec.Message], codec.Message | None]:
    """A phase's answer: the message itself if it is of ``kind``."""
    return lambda msg: msg if isinstance(msg, kind) else None


# The handshake's phases: FW_VERSION (id 0 on every firmware) fixes the firmware the session
# then speaks; GET_APPCONF is encoded for it, and, unanswered, leaves the timeout unknown.
_FW_VERSION: Final[Phase[codec.Message, codec.Message]] = Phase(
    "FW_VERSION",
    codec.encode(codec.GetFwVersion()),
    _reply(codec.FwVersion),
    FW_VERSION_TIMEOUT_S,
    f"no FW_VERSION reply in {FW_VERSION_ATTEMPTS} attempts of {FW_VERSION_TIMEOUT_S:g} s",
    attempts=FW_VERSION_ATTEMPTS,
)


def _app_conf(request: Callable[[], bytes]) -> Phase[codec.Message, codec.Message]:
    return Phase(
        "GET_APPCONF",
        request,
        _reply(codec.AppConfTimeout),
        APPCONF_TIMEOUT_S,
        f"no GET_APPCONF reply in {APPCONF_ATTEMPTS} attempts of {APPCONF_TIMEOUT_S:g} s",
        attempts=APPCONF_ATTEMPTS,
        optional=True,
    )


class VescSession:
    """One connection's session (a ``Machine[VescEvent]``)."""

    def __init__(self, settings: SessionSettings, commands: Commands) -> None:
        self.settings = settings
        self.commands = commands
        self.decoder = codec.Decoder("host")
        self._rejects = DecoderWatch(self.decoder.stats, dropped=DROPPED_BYTES)
        self.firmware = codec.DEFAULT_FIRMWARE  # what commands are encoded for, until FW_VERSION
        self.overruns = 0  # schedule ticks skipped because tick() came late
        self._telemetry_timeout_ns = s_to_ns(settings.telemetry_timeout_s)
        app_conf = _app_conf(lambda: codec.encode(codec.GetAppConf(), self.firmware))
        self._handshake = Handshake((_FW_VERSION, app_conf), device=settings.port)
        self._streaming = False
        self._deadline = 0  # of the telemetry, once streaming
        self._command = Schedule(settings.command_rate_hz)  # both start with the streaming
        self._poll = Schedule(settings.poll_rate_hz)
        self._get_values = b""

    # --- the Machine protocol ----------------------------------------------------------------

    def start(self, now: int) -> Output[VescEvent]:
        return Output(send=self._handshake.start(now))

    def receive(self, data: bytes, now: int) -> Output[VescEvent]:
        events: list[VescEvent | Fault | Lost] = []
        send = b""
        for msg in self.decoder.feed(data):
            send += self._on_message(msg, now, events)
        events += self._rejects.faults(self.decoder.stats)
        return Output(send, tuple(events))

    def tick(self, now: int) -> Output[VescEvent]:
        if self._streaming:
            return self._stream(now)
        due = self._handshake.tick(now)
        if isinstance(due, bytes):
            return Output(send=due)  # nothing yet, or the ask again
        if isinstance(due, Lost):
            return Output(events=(due,))
        # GET_APPCONF went unanswered: driving does not wait for it longer.
        events: list[VescEvent | Fault | Lost] = [
            TimeoutSettings(
                None,
                f"VESC timeout settings unknown: {due.phase.unanswered}; {_CHECK_IN_VESC_TOOL}",
            )
        ]
        self._begin_streaming(now, events)
        return Output(due.send, tuple(events))

    def next_deadline(self) -> int | None:
        if not self._streaming:
            return self._handshake.next_deadline()
        return min(self._command.due, self._poll.due, self._deadline)

    # --- a command given now -----------------------------------------------------------------

    def command_now(self, now: int) -> Output[VescEvent]:
        """The newest command's frames to write at once (nothing before the handshake is over:
        streaming starts with it); the keepalive then waits a whole period from ``now``."""
        if not self._streaming:
            return Output()
        events: list[VescEvent | Fault | Lost] = []
        send = self._command_frames(now, events)
        self._command.restart(now + self._command.period)
        return Output(send, tuple(events))

    # --- the end of a session ----------------------------------------------------------------

    def close(self, now: int) -> Output[VescEvent]:
        """The last words of a session: the brake, ``BRAKE_REPEATS`` times, then nothing, so
        the firmware's own timeout releases the motor."""
        brake = codec.encode(codec.SetCurrentBrake(self.settings.brake_current_a), self.firmware)
        sent = SentCommand(now, 0, self.commands.target.servo, brake=True)
        return Output(send=brake * BRAKE_REPEATS, events=(sent,))

    # --- the steps ---------------------------------------------------------------------------

    def _on_message(
        self, msg: codec.Message, now: int, events: list[VescEvent | Fault | Lost]
    ) -> bytes:
        """Act on one decoded reply; return what to send in answer."""
        handshake = self._handshake
        if isinstance(msg, codec.FwVersion):
            events.append(msg)  # in the handshake, or a late answer to an earlier attempt
            if handshake.answer(msg) is not None:
                self.firmware = msg.version
                return self._read_app_conf(now, events)
        elif isinstance(msg, codec.AppConfTimeout):
            if handshake.phase is _FW_VERSION:
                return b""  # not asked yet in this session
            warning = firmware_timeout_warning(msg)
            events.append(TimeoutSettings(msg, None if warning is None else f"VESC {warning}"))
            if handshake.answer(msg) is not None:
                send = handshake.next(now)
                if handshake.phase is None:
                    self._begin_streaming(now, events)
                return send
        elif isinstance(msg, codec.Values) and self._streaming:
            self._deadline = now + self._telemetry_timeout_ns
            events.append(msg)
        return b""

    def _read_app_conf(self, now: int, events: list[VescEvent | Fault | Lost]) -> bytes:
        if codec.app_conf_layout(self.firmware) is None:
            major, minor = self.firmware
            events.append(
                TimeoutSettings(
                    None,
                    f"VESC timeout settings unknown: the GET_APPCONF layout of firmware "
                    f"{major}.{minor:02d} is not confirmed; {_CHECK_IN_VESC_TOOL}",
                )
            )
            self._handshake.end()
            self._begin_streaming(now, events)
            return b""
        events.append(TimeoutSettings(None, None))  # being read: unknown until it answers
        return self._handshake.next(now)

    def _begin_streaming(self, now: int, events: list[VescEvent | Fault | Lost]) -> None:
        """Both schedules start at ``now``: their first tick is due at once."""
        self._streaming = True
        self._command.restart(now)
        self._poll.restart(now)
        self._get_values = codec.encode(codec.GetValues(), self.firmware)
        self._deadline = now + self._telemetry_timeout_ns
        events.append(Streaming())

    def _stream(self, now: int) -> Output[VescEvent]:
        if now >= self._deadline:
            return self._lost(f"no telemetry for {self.settings.telemetry_timeout_s:g} s")
        send = b""
        events: list[VescEvent | Fault | Lost] = []
        if now >= self._command.due:
            send += self._command_frames(now, events)
            self.overruns += self._command.advance(now)
        if now >= self._poll.due:
            send += self._get_values
            self.overruns += self._poll.advance(now)
        return Output(send, tuple(events))

    def _lost(self, why: str) -> Output[VescEvent]:
        return Output(events=(Lost(LostReason.TIMEOUT, f"{self.settings.port}: {why}"),))

    def _command_frames(self, now: int, events: list[VescEvent | Fault | Lost]) -> bytes:
        """The newest command's motor and servo frames (the brake if it went stale)."""
        fault = self.commands.judge(now)
        if fault is not None:
            events.append(fault)
        target = self.commands.target
        motor: codec.Command = (
            codec.SetCurrentBrake(self.settings.brake_current_a)
            if target.brake
            else codec.SetRpm(target.erpm)
        )
        events.append(SentCommand(now, target.erpm, target.servo, target.brake))
        return codec.encode(motor, self.firmware) + codec.encode(
            codec.SetServoPos(target.servo), self.firmware
        )
