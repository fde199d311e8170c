"""The safety supervisor: the only path from any controller to the motor.

Pure: the caller passes the time and the newest inputs; no clocks, no I/O. Each control step
the runtime calls ``supervisor.step(inputs, proposed, now_ns)`` and sends the returned
``command`` (always finite and within the car's limits) to the VESC.

Rules, in the order they are applied:

- Limits: |v| <= ``car.max_speed`` (and within ``car.erpm_limit``), c within what the servo
  clamp can steer (and |c| <= ``car.max_command_curvature`` when set); speed changes at most
  ``car.max_accel`` when its magnitude grows and ``car.max_decel`` when it shrinks, against the
  last output, over the time since the last step (capped at `MAX_STEP_DT`). A reversal stops at
  zero first.
- Speed cap: a forward speed above the step's ``speed_cap`` (the chosen arc's stoppable
  speed, `BaselineDecision.speed_cap`) is lowered to it, for the proposed command and the
  fallback alike, and recorded as ``Limit.FREE_PATH``: no controller's correction may drive
  faster than the free path lets the car stop. Lowering it is a deceleration like any other,
  at most ``car.max_decel``.
- A blind LiDAR (``inputs.lidar_blind``: its newest scan mostly failed ahead) is a stop
  reason of its own, ``LIDAR_BLIND``, while the LiDAR is monitored; like staleness it clears
  with the next scan that sees.
- A non-finite proposed command is a fault for that step, counted: the ``fallback`` (the
  baseline) drives instead when it is finite, otherwise the car stops.
- Stop reasons: any monitored input stale (older than its ``supervisor.*_max_age``, or never
  received), localization lost, a VESC fault code, the deadman not held (when required), a
  latched e-stop, a shutdown request, no command. Any of them: decelerate to zero at
  ``car.max_decel`` holding the last curvature, and report the reasons. Staleness and the
  deadman do not latch: the car re-arms when they clear, ramping up at ``car.max_accel``.
- Operator links: the gamepad (`JoystickState`) and the UDP heartbeat (`OperatorHeartbeat`).
  ``supervisor.deadman_link`` names the one whose deadman arms the car; e-stops latch from
  both. A link is *alive* while it is there and has proven itself recently: the heartbeat
  while its newest datagram is younger than ``supervisor.joystick_max_age``; the gamepad
  while it is connected (it reports changes only and cannot prove more: check-config warns).
  A deadman that is held counts only on a live link and only for a hold that began with a
  *fresh press*: a press edge seen while the link is alive, after the deadman and every
  e-stop were seen released on that live link. The start of the process, an e-stop and any
  loss of the link (absent, lost, stale, reconnected, or a sender restart) void the hold:
  the first arming of a process and every re-arming after a loss need a fresh press.
  A press edge is either a released -> held change between two steps, or the link's press
  count advancing between two clean steps on the live link (a release and press quicker
  than one period, which sampling alone would merge).
- E-stop: a held e-stop button, or an e-stop press count that advanced since the last step
  (a tap shorter than one control period), latches ``ESTOP``; so does a press count that went
  backwards (presses may have been lost). It is released only by a fresh press of the
  deadman on its live link (so a lost gamepad, replugged with the deadman held, stays
  latched), or by `Supervisor.reset`. Without a joystick (the bench) only `reset` releases it.
- Shutdown (SIGINT/SIGTERM): latches for good; the car brakes to zero and ``brake`` is set,
  after which the runtime may release the motor and exit.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, Literal

from automata.ackermann import Ackermann
from automata.car_inputs import (
    CAR_INPUTS,
    WATCHED,
    CarInput,
    Sample,
    StepInputs,
    TableMismatch,
    match_fields,
    watch_of,
)
from automata.car_inputs import Input as Input  # what it watches, declared with the inputs
from automata.config import CarConfig, Config, SupervisorConfig, geofenced
from automata.messages import Command, JoystickState, OperatorHeartbeat

# A late step must not license a speed jump: while no command was sent the car did not
# accelerate, so the ramp is computed over at most this long (four periods at 40 Hz).
MAX_STEP_DT = 0.1  # s

_NS_PER_S = 1_000_000_000


ALL_INPUTS = frozenset(Input)


def monitored_inputs(cfg: Config, mode: Literal["run", "collect"]) -> frozenset[Input]:
    """The inputs whose staleness stops the car in a mode.

    ``run`` watches all four. ``collect`` watches the IMU and the VESC that the training labels
    come from, and what its drive's checks read: ``route`` follows the route like ``run``
    (all four); ``random`` checks its arc against the LiDAR, and its geofence on the pose;
    ``joystick`` (teleop) needs neither. A device configured ``required: false`` is not
    watched: the operator said the car runs without it.
    """
    wanted = ALL_INPUTS if mode == "run" else _collect_inputs(cfg)
    required = {watch_of(row).input: row.required(cfg) for row in WATCHED}
    return frozenset(i for i in wanted if required[i])


def _collect_inputs(cfg: Config) -> frozenset[Input]:
    drive = cfg.collect.drive
    if drive == "route":
        return ALL_INPUTS
    if drive == "random":
        with_pose = {Input.LOCALIZATION} if geofenced(cfg) else set()
        return frozenset({Input.IMU, Input.VESC, Input.LIDAR, *with_pose})
    return frozenset({Input.IMU, Input.VESC})


class State(str, Enum):
    """What the supervisor is letting the car do."""

    DISARMED = "disarmed"  # not driving, at rest
    ARMED = "armed"  # the proposed command (or the fallback) drives, within limits
    STOPPING = "stopping"  # a stop reason holds: decelerating to zero
    ESTOP = "estop"  # the e-stop latched: decelerating to zero or at rest


class Reason(str, Enum):
    """Why the output is not the proposed command (besides limits)."""

    IMU_STALE = "imu_stale"
    LOCALIZATION_STALE = "localization_stale"
    LOCALIZATION_LOST = "localization_lost"
    LIDAR_STALE = "lidar_stale"
    # Fresh scans that mostly fail ahead (mud, tape, a wet window): not free space.
    LIDAR_BLIND = "lidar_blind"
    VESC_STALE = "vesc_stale"
    VESC_FAULT = "vesc_fault"
    DEADMAN_RELEASED = "deadman_released"
    # Held, but the hold did not begin with a fresh press on a live link since the process
    # started, the e-stop latched or the link was lost: release the deadman and press it.
    DEADMAN_PRESS_NEEDED = "deadman_press_needed"
    # The deadman's link (the heartbeat) has not proven itself within joystick_max_age.
    OPERATOR_STALE = "operator_stale"
    ESTOP = "estop"
    SHUTDOWN = "shutdown"
    NO_COMMAND = "no_command"
    # A non-finite proposed command; with a finite fallback the car keeps driving on it.
    NONFINITE_COMMAND = "nonfinite_command"


_REASON_ORDER = {r: i for i, r in enumerate(Reason)}


class Limit(str, Enum):
    """A limit that changed the command this step."""

    SPEED = "speed"
    CURVATURE = "curvature"
    ACCEL = "accel"
    DECEL = "decel"
    FREE_PATH = "free_path"  # the speed cap: faster would not stop within the free path


def _stamp_field(row: CarInput) -> str:
    """The ``SupervisorInputs`` field of a watched input: its newest sample's host time."""
    return f"{row.field}_t_ns"


_STAMP_FIELD = {watch_of(row).input: _stamp_field(row) for row in WATCHED}
_STAMPED = tuple((_stamp_field(row), row.field) for row in WATCHED)  # (stamp, StepInputs field)
# The operator links' samples, whole: their deadman and e-stops.
_LINK_FIELDS = tuple(row.field for row in CAR_INPUTS if row.operator_link)


@dataclass(frozen=True, slots=True)
class SupervisorInputs:
    """The newest input of each kind, as host receive times (None: never received).

    One field per input of the car's table (``automata.car_inputs``): a watched input's host
    time (``<field>_t_ns``), an operator link's whole sample; then what the step found.
    """

    imu_t_ns: int | None = None
    pose_t_ns: int | None = None
    scan_t_ns: int | None = None
    odometry_t_ns: int | None = None
    joystick: JoystickState | None = None  # None: no joystick connected (deadman not held)
    heartbeat: OperatorHeartbeat | None = None  # the newest OPHB datagram (None: never)
    vesc_fault: int = 0  # the VESC's fault code from the newest telemetry, 0 = none
    localization_lost: bool = False  # the localizer or the planner says the pose is unusable
    lidar_blind: bool = False  # the newest scan mostly failed ahead (planning.lidar_blind)
    shutdown: bool = False  # SIGINT/SIGTERM arrived

    @classmethod
    def from_step(
        cls,
        inputs: StepInputs,
        *,
        localization_lost: bool = False,
        lidar_blind: bool = False,
    ) -> SupervisorInputs:
        """The inputs from the step's newest samples and what the step found in them."""
        per_input: dict[str, Any] = {
            stamp: _stamp(getattr(inputs, field)) for stamp, field in _STAMPED
        }
        per_input |= {field: getattr(inputs, field) for field in _LINK_FIELDS}
        odometry = inputs.odometry
        return cls(
            **per_input,
            vesc_fault=0 if odometry is None else odometry.fault,
            localization_lost=localization_lost,
            lidar_blind=lidar_blind,
            shutdown=inputs.shutdown,
        )


# What is not one per input: the VESC's fault code, the step's findings, the shutdown request.
_OWN_FIELDS = ("vesc_fault", "localization_lost", "lidar_blind", "shutdown")


def check_table(table: Sequence[CarInput]) -> None:
    """Raise ``TableMismatch`` unless ``SupervisorInputs`` has one field per input of
    ``table`` (and its own) and each watched input's stale reason is a ``Reason``."""
    watched = [row for row in table if row.watch is not None]
    reasons = {r.value for r in Reason}
    for row in watched:
        if watch_of(row).stale not in reasons:
            raise TableMismatch(f"{row.name}'s stale reason {watch_of(row).stale} is no Reason")
    match_fields(
        SupervisorInputs,
        [_stamp_field(row) for row in watched]
        + [row.field for row in table if row.operator_link]
        + list(_OWN_FIELDS),
    )


check_table(CAR_INPUTS)
_STALE_REASON = {watch_of(row).input: Reason(watch_of(row).stale) for row in WATCHED}


def _stamp(sample: Sample | None) -> int | None:
    """A sample's host receive time (None: no sample yet)."""
    return None if sample is None else sample.t_host_ns


@dataclass(frozen=True, slots=True)
class _LinkView:
    """One operator link as one step sees it (pure bookkeeping, see `_PressCounts`)."""

    alive: bool = False  # there, and proven recently (as far as the link can prove)
    continuous: bool = False  # no loss, reconnect or sender restart since the last step
    deadman: bool = False  # held now
    estop: bool = False  # held now
    estop_pressed: bool = False  # an e-stop press (or a count reset) since the last step
    deadman_pressed: bool = False  # the deadman press count advanced since the last step

    @property
    def ok(self) -> bool:
        return self.alive and self.continuous


_ABSENT = _LinkView()


@dataclass(frozen=True, slots=True)
class _PressCounts:
    """A link's session and press counts at the previous step that saw it."""

    session: int
    deadman_presses: int
    estop_presses: int


@dataclass(frozen=True, slots=True)
class SupervisorOutput:
    """One step's decision. ``command`` is always finite and within the car's limits."""

    command: Command
    state: State
    reasons: tuple[Reason, ...] = ()  # in `Reason` order; empty when driving as proposed
    limits: tuple[Limit, ...] = ()  # the limits that changed the command this step
    autonomous: bool = False  # the proposed command (or the fallback) is driving the car
    brake: bool = False  # stopped for a reason: hold the motor with the brake current

    @property
    def stopped(self) -> bool:
        """The commanded speed is zero."""
        return self.command.speed == 0.0


@dataclass(frozen=True, slots=True)
class SupervisorCounters:
    """Event counts since the supervisor was made (for the status line and the record)."""

    steps: int = 0
    nonfinite_commands: int = 0  # proposed commands with NaN or inf
    fallbacks: int = 0  # steps driven on the fallback instead
    stops: int = 0  # ARMED -> not armed transitions
    estops: int = 0  # e-stop latches


class Supervisor:
    """Limits, staleness, deadman, e-stop and shutdown between the controller and the VESC."""

    def __init__(
        self,
        config: SupervisorConfig,
        car: CarConfig,
        monitored: Iterable[Input] = ALL_INPUTS,
    ) -> None:
        self.config = config
        self.car = car
        self.monitored = frozenset(monitored)
        self._max_age_ns = {
            w.input: round(w.max_age(config) * _NS_PER_S) for w in map(watch_of, WATCHED)
        }
        self.speed_range = _speed_range(car)
        # The servo's, not the plan's max_curvature: the IKD model may steer more than the plan
        # asks where the ground understeers (car.max_command_curvature holds it lower).
        self.curvature_range = Ackermann(car).command_curvature_range()
        self._last = SupervisorOutput(Command(0.0, 0.0), State.DISARMED, brake=True)
        self._last_now_ns: int | None = None
        self._estop = False
        self._shutdown = False
        self._max_link_age_ns = round(config.joystick_max_age * _NS_PER_S)
        # The deadman's hold counts only once it began with a fresh press (module docstring).
        self._hold_valid = False
        self._released_seen = False  # deadman and e-stops released on the live link
        self._prev_clean_ok = False  # the last step: deadman link ok, no e-stop held/pressed
        self._link: _LinkView = _ABSENT  # the deadman link as the latest step saw it
        self._js_counts: _PressCounts | None = None
        self._hb_counts: _PressCounts | None = None
        self._counts = dict.fromkeys(SupervisorCounters.__dataclass_fields__, 0)

    @property
    def last_output(self) -> SupervisorOutput:
        """The output of the latest step (at rest and disarmed before the first)."""
        return self._last

    @property
    def counters(self) -> SupervisorCounters:
        return SupervisorCounters(**self._counts)

    @property
    def estop_latched(self) -> bool:
        return self._estop

    def reset(self) -> None:
        """Release a latched e-stop (an operator's explicit action). Shutdown stays latched.

        The deadman's rules still hold afterwards: arming needs a fresh press as before.
        """
        self._estop = False

    def step(
        self,
        inputs: SupervisorInputs,
        proposed: Command | None,
        now_ns: int,
        fallback: Command | None = None,
        speed_cap: float | None = None,
    ) -> SupervisorOutput:
        """Decide this step's command from the proposed one; ``now_ns`` is host monotonic.

        ``speed_cap`` (m/s, None: none) bounds the forward speed of whatever drives this step;
        a NaN or negative cap allows no forward speed.
        """
        dt = self._advance_clock(now_ns)
        self._update_latches(inputs, now_ns)
        counts = self._counts
        counts["steps"] += 1
        reasons = self._stop_reasons(inputs, now_ns)

        target: Command | None = None
        used_fallback = False
        if proposed is None:
            reasons.add(Reason.NO_COMMAND)
        elif _finite(proposed):
            target = proposed
        else:
            reasons.add(Reason.NONFINITE_COMMAND)
            counts["nonfinite_commands"] += 1
            if fallback is not None and _finite(fallback):
                target, used_fallback = fallback, True
            else:
                reasons.add(Reason.NO_COMMAND)

        stopping = target is None or any(r is not Reason.NONFINITE_COMMAND for r in reasons)
        last = self._last.command
        limits: list[Limit] = []
        if stopping or target is None:
            goal_speed, curvature = 0.0, last.curvature
        else:
            goal_speed = _clip(target.speed, self.speed_range, Limit.SPEED, limits)
            goal_speed = _cap(goal_speed, speed_cap, limits)
            curvature = _clip(target.curvature, self.curvature_range, Limit.CURVATURE, limits)
            counts["fallbacks"] += used_fallback
        speed = _ramp(last.speed, goal_speed, dt, self.car.max_accel, self.car.max_decel, limits)

        if self._estop:
            state = State.ESTOP
        elif stopping:
            state = State.DISARMED if speed == 0.0 else State.STOPPING
        else:
            state = State.ARMED
        if self._last.state is State.ARMED and state is not State.ARMED:
            counts["stops"] += 1
        self._last = SupervisorOutput(
            command=Command(speed, curvature),
            state=state,
            reasons=tuple(sorted(reasons, key=_REASON_ORDER.__getitem__)),
            limits=tuple(limits),
            autonomous=state is State.ARMED,
            brake=state is not State.ARMED and speed == 0.0,
        )
        return self._last

    def _advance_clock(self, now_ns: int) -> float:
        last = self._last_now_ns
        if last is None or now_ns <= last:
            self._last_now_ns = now_ns if last is None else last
            return 0.0  # first step, or a clock that did not move forward: no ramp room
        self._last_now_ns = now_ns
        dt = (now_ns - last) / _NS_PER_S
        return min(dt, MAX_STEP_DT) if math.isfinite(dt) else 0.0

    def _update_latches(self, inputs: SupervisorInputs, now_ns: int) -> None:
        if inputs.shutdown:
            self._shutdown = True
        js = self._joystick_view(inputs.joystick)
        hb = self._heartbeat_view(inputs.heartbeat, now_ns)
        link = hb if self.config.deadman_link == "heartbeat" else js
        estop_held = js.estop or hb.estop
        estop_pressed = js.estop_pressed or hb.estop_pressed
        if estop_held or estop_pressed:
            if not self._estop:
                self._counts["estops"] += 1
            self._estop = True
        clean = not (estop_held or estop_pressed)
        if not (link.ok and clean):
            # Lost, stale, reconnected or an e-stop: whatever the deadman does now began
            # before this moment and is not a deliberate press.
            self._hold_valid = False
            self._released_seen = False
        elif not link.deadman:
            self._hold_valid = False
            self._released_seen = True
        elif self._released_seen or (link.deadman_pressed and self._prev_clean_ok):
            self._hold_valid = True  # a fresh press on the live link
            self._released_seen = False
            self._estop = False
        self._prev_clean_ok = link.ok and clean
        self._link = link

    def _joystick_view(self, js: JoystickState | None) -> _LinkView:
        if js is None:
            return _ABSENT  # no sample yet: the counts' baseline stays as it was
        prev = self._js_counts
        self._js_counts = _PressCounts(js.session, js.deadman_presses, js.estop_presses)
        # The driver keeps its counts across reconnects: only a new driver restarts them.
        base = prev or _PressCounts(js.session, 0, 0)
        backwards = js.estop_presses < base.estop_presses or (
            js.deadman_presses < base.deadman_presses
        )
        return _LinkView(
            # Connected is all a js gamepad can show (module docstring).
            alive=js.present,
            # The first sample is its own start; after it, a new session is a reconnect.
            continuous=(prev is None or js.session == prev.session) and not backwards,
            deadman=js.present and js.deadman,
            estop=js.estop,
            estop_pressed=js.estop_presses > base.estop_presses or backwards,
            deadman_pressed=js.deadman_presses > base.deadman_presses,
        )

    def _heartbeat_view(self, hb: OperatorHeartbeat | None, now_ns: int) -> _LinkView:
        if hb is None:
            return _ABSENT
        prev = self._hb_counts
        self._hb_counts = _PressCounts(hb.session, hb.deadman_presses, hb.estop_presses)
        same_session = prev is None or hb.session == prev.session
        # A restarted sender counts from zero again: its presses are new ones.
        base = prev if prev is not None and same_session else _PressCounts(hb.session, 0, 0)
        backwards = hb.estop_presses < base.estop_presses or (
            hb.deadman_presses < base.deadman_presses
        )
        age = now_ns - hb.t_host_ns
        alive = -self._max_link_age_ns <= age <= self._max_link_age_ns
        return _LinkView(
            alive=alive,
            continuous=same_session and not backwards,
            deadman=alive and hb.deadman,
            # A silent sender's last flag is old news; its counts still report presses.
            estop=alive and hb.estop,
            estop_pressed=hb.estop_presses > base.estop_presses or backwards,
            deadman_pressed=hb.deadman_presses > base.deadman_presses,
        )

    def _stop_reasons(self, inputs: SupervisorInputs, now_ns: int) -> set[Reason]:
        reasons: set[Reason] = set()
        if self._shutdown:
            reasons.add(Reason.SHUTDOWN)
        if self._estop:
            reasons.add(Reason.ESTOP)
        for which in self.monitored:
            t: int | None = getattr(inputs, _STAMP_FIELD[which])
            limit = self._max_age_ns[which]
            # A stamp from the future by more than the age is a clock bug, not freshness.
            if t is None or not -limit <= now_ns - t <= limit:
                reasons.add(_STALE_REASON[which])
        if Input.LOCALIZATION in self.monitored and inputs.localization_lost:
            reasons.add(Reason.LOCALIZATION_LOST)
        if Input.LIDAR in self.monitored and inputs.lidar_blind:
            reasons.add(Reason.LIDAR_BLIND)
        if Input.VESC in self.monitored and inputs.vesc_fault != 0:
            reasons.add(Reason.VESC_FAULT)
        if self.config.require_deadman:
            link = self._link
            if not link.alive and self.config.deadman_link == "heartbeat":
                reasons.add(Reason.OPERATOR_STALE)
            elif not link.deadman:
                reasons.add(Reason.DEADMAN_RELEASED)  # a lost gamepad reads as released
            elif not (link.ok and self._hold_valid) and not self._estop:
                reasons.add(Reason.DEADMAN_PRESS_NEEDED)
        return reasons


def _finite(cmd: Command) -> bool:
    return math.isfinite(cmd.speed) and math.isfinite(cmd.curvature)


def _clip(value: float, bounds: tuple[float, float], limit: Limit, limits: list[Limit]) -> float:
    lo, hi = bounds
    if value < lo or value > hi:
        limits.append(limit)
        return min(max(value, lo), hi)
    return value


def _cap(speed: float, cap: float | None, limits: list[Limit]) -> float:
    """``speed`` with its forward part at most ``cap`` (a NaN or negative cap allows none)."""
    if cap is None:
        return speed
    cap = cap if cap >= 0.0 else 0.0  # NaN compares false: no cap known, no room
    if speed > cap:
        limits.append(Limit.FREE_PATH)
        return cap
    return speed


def _ramp(
    v0: float, v1: float, dt: float, accel: float, decel: float, limits: list[Limit]
) -> float:
    """v1 reached from v0 within ``dt`` at the given magnitude rates; reversals stop at 0."""
    if (v0 > 0.0 and v1 < 0.0) or (v0 < 0.0 and v1 > 0.0):
        v1 = 0.0
    if abs(v1) > abs(v0):
        room = accel * dt
        if abs(v1) - abs(v0) > room:
            limits.append(Limit.ACCEL)
            return v0 + math.copysign(room, v1)
        return v1
    room = decel * dt
    if abs(v0) - abs(v1) > room:
        limits.append(Limit.DECEL)
        return v0 - math.copysign(room, v0)
    return v1


def _speed_range(car: CarConfig) -> tuple[float, float]:
    """Speeds allowed by ``max_speed`` and by what the VESC's ERPM limit can express."""
    lo, hi = Ackermann(car).speed_range()
    return max(-car.max_speed, min(lo, 0.0)), min(car.max_speed, max(hi, 0.0))
