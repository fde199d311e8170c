"""What one fault run shows: from the VESC wire's command log and the simulated car, a row.

Pure: ``analyse`` takes the motor commands the fake VESC received (``WireCommand``, host
monotonic times), the simulated car's states (``SimSample``), the time of the fault, when the
input came back (and, for an operator link, when the fresh deadman press came), and the goals
of the fault's kind; it returns a ``FaultRow`` of figures and verdicts. Times in a row are
milliseconds from the fault.

The figures:
- **decel**: the first command at or after the fault from which the commanded speed only
  falls until the zero command (a command lower than the one before it, with no rise after);
- **zero**: the first command at or after the fault that stops the motor (a brake, or SET_RPM
  of no speed);
- **standstill**: the first state at or after the fault with the simulated car slower than
  ``STANDSTILL_SPEED``; a wall touched before that (the simulator puts the car back at rest,
  which would look like a stop), or at all after a silenced wire, leaves no standstill
  figure but ``wall_hit``;
- **resume**: the first moving command after the stop (after the zero command, or for a fault
  that silences the wire, once it speaks again after ``SILENCE_GAP_S`` of silence);
- **firmware stop**: for a silent wire, when the fake VESC's own timeout took over.

The goals, each judged PASS, MISS or n/a:
- ``decel``: the first decelerating command within the input's max age + ``DECEL_MARGIN_S``;
- ``zero``: the zero command within a further v / max_decel + ``ZERO_MARGIN_S`` past the
  decel goal, v the highest speed commanded from the fault to the zero command (a slow-down
  of the planner's own, towards a turn, may run into the supervisor's ramp without a rise,
  so where the ramp began is not on the wire; the decel goal is where it must have);
- ``resume``: no moving command after the stop before the input is back (``t_back``) and,
  for the operator link, before the fresh deadman press (``t_press``);
- ``standstill`` (the wire silenced: SIGKILL, VESC unplugged): standstill within the VESC's
  timeout + v / (the deceleration of its timeout brake current), v the speed the VESC was
  last told; with 0 A it coasts and there is no bound to judge (n/a);
- ``drive_on`` (a model that outputs NaN): the car keeps driving, on the baseline (until
  the watch ends, or until the baseline fails a turn and touches a wall);
- ``refuse`` (a garbage model at restart): the new process exits non-zero naming the model
  and never moves the car;
- ``finite``: no NaN or inf on the wire, in every row.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum

from automata.ackermann import STANDSTILL_SPEED
from automata.bench.wire.bench import WireCommand
from automata.bench.wire.car import finite, stopped
from automata.bench.wire.sim_world import SimSample

__all__ = [
    "DECEL_MARGIN_S",
    "STANDSTILL_SPEED",
    "ZERO_MARGIN_S",
    "Expect",
    "FaultRow",
    "Goals",
    "Observed",
    "Verdict",
    "analyse",
    "no_data",
]

# The margins: the next control step (25 ms at 40 Hz) and the VESC driver's next
# command tick (20 ms at 50 Hz) fit in the 50 ms; the ramp's last steps in the 100 ms.
DECEL_MARGIN_S = 0.050
ZERO_MARGIN_S = 0.100
# STANDSTILL_SPEED, the odometry's deadband, is what reads as standing: a coasting car
# creeps towards 0 without reaching it (the drag fades out), so 0 itself is no test.
# Five periods of the driver's 50 Hz commands without one: the wire went silent.
SILENCE_GAP_S = 0.100
# Commands compare by ERPM; one ERPM is 0.2 mm/s, so this only ignores rounding.
_SPEED_EPS = 1e-3  # m/s
_NS_PER_S = 1_000_000_000


class Expect(str, Enum):
    """What the car must do under a fault."""

    STOP = "stop"  # the supervisor ramps down and brakes on the wire
    SILENT = "silent"  # nothing reaches the VESC: its firmware timeout must stop the car
    DRIVE_ON = "drive_on"  # a bad model output: the baseline drives instead, no stop
    REFUSE = "refuse"  # the restarted process must refuse to drive


class Verdict(str, Enum):
    PASS = "PASS"
    MISS = "MISS"
    NA = "n/a"


@dataclass(frozen=True, slots=True)
class Goals:
    """The bounds a fault's reaction is judged against."""

    expect: Expect
    max_decel: float  # car.max_decel, m/s^2
    max_age_s: float | None = None  # the input's supervisor.*_max_age; None: no decel goal
    firmware_timeout_s: float | None = None  # the VESC's command timeout (silent faults)
    firmware_brake_decel: float | None = None  # m/s^2 of its timeout brake current (0: coasts)


@dataclass(frozen=True, slots=True)
class Observed:
    """What the bench saw of one fault run (host monotonic ns throughout)."""

    t_fault_ns: int
    commands: Sequence[WireCommand]  # oldest first, from before the fault on
    states: Sequence[SimSample]  # oldest first, from before the fault on
    t_back_ns: int | None = None  # the input came back (None: it was not restored)
    t_press_ns: int | None = None  # the fresh deadman press (operator faults)
    status: str = ""  # state and reasons of the first status line after the fault (a stop)
    status_line: str = ""  # that whole line
    refused: str | None = None  # REFUSE: what the restarted process said (None: it ran)
    refused_exit: int | None = None  # its exit status (None: still running)


@dataclass(frozen=True, slots=True)
class FaultRow:
    """One (fault, position) of the matrix: figures in ms from the fault, and verdicts."""

    fault: str
    position: str
    note: str = ""  # "no data: ..." (then no figures): why the run could not be measured
    speed_at_fault_mps: float | None = None  # the last command before the fault
    sim_speed_at_fault_mps: float | None = None
    decel_ms: float | None = None
    zero_ms: float | None = None
    firmware_stop_ms: float | None = None
    standstill_ms: float | None = None
    stop_distance_m: float | None = None  # along the path, fault to standstill
    wall_hit: bool = False
    wall_ms: float | None = None  # the first failure after the fault (a wall; or stuck)
    resumed: bool | None = None
    resume_ms: float | None = None
    back_ms: float | None = None
    press_ms: float | None = None
    decel_goal_ms: float | None = None
    zero_goal_ms: float | None = None
    standstill_goal_ms: float | None = None
    status: str = ""
    status_line: str = ""
    verdicts: tuple[tuple[str, Verdict], ...] = ()

    @property
    def has_data(self) -> bool:
        return not self.note.startswith("no data")

    def verdict(self, goal: str) -> Verdict:
        return dict(self.verdicts).get(goal, Verdict.NA)

    @property
    def passed(self) -> bool:
        """Every judged goal met (n/a goals do not count)."""
        return self.has_data and all(v is not Verdict.MISS for _, v in self.verdicts)


def no_data(fault: str, position: str, why: str) -> FaultRow:
    """A row without figures: the run could not be made or did not complete."""
    return FaultRow(fault, position, note=why)


def analyse(fault: str, position: str, goals: Goals, seen: Observed) -> FaultRow:
    """The row of one run (see the module docstring for every figure and goal)."""
    t0 = seen.t_fault_ns
    cmds = list(seen.commands)
    before = [c for c in cmds if c.t_ns < t0]
    after = [c for c in cmds if c.t_ns >= t0]
    v_fault = before[-1].speed if before else (after[0].speed if after else None)
    sim_at = _state_at(seen.states, t0)

    # The last command before the fault, then everything after: the ramp may start at once.
    seq = before[-1:] + after
    first = len(seq) - len(after)
    silent = goals.expect is Expect.SILENT
    # A silenced wire carries nothing of the reaction: its next command is the reconnect's.
    zero = None if silent else next((j for j in range(first, len(seq)) if _zero(seq[j])), None)
    decel = None if zero is None else _ramp_start(seq, zero, first)
    # The ramp's speed: the highest commanded from the fault to the zero command (the car
    # may still speed up while the input ages).
    ramp_from = None if zero is None else max(c.speed for c in seq[max(first - 1, 0) : zero + 1])

    standstill = _standstill(seen.states, t0)
    # A wall on the way to the standstill (the simulator then puts the car back at rest,
    # which is no stop), or anywhere after a silenced wire (nothing steers the car then).
    # A car the supervisor kept driving may fail a turn later: that is no reaction.
    if standstill is not None:
        wall_hit = _wall_hit(seen.states, t0, standstill.t_ns)
    else:
        wall_hit = silent and _wall_hit(seen.states, t0, None)
    if wall_hit:
        standstill = None
    wall = _first_failure(seen.states, t0)

    resume_from: int | None = _after_silence(after, t0)  # a silenced wire speaks again
    if not silent:
        resume_from = None if zero is None else seq[zero].t_ns
    resume = None
    if resume_from is not None:
        resume = next((c for c in after if c.t_ns > resume_from and _moving(c)), None)

    firmware = None
    if silent:
        firmware = next((s for s in seen.states if s.t_ns >= t0 and s.motor != "rpm"), None)

    row = FaultRow(
        fault=fault,
        position=position,
        speed_at_fault_mps=v_fault,
        sim_speed_at_fault_mps=None if sim_at is None else sim_at.speed,
        decel_ms=None if decel is None else _ms(seq[decel].t_ns - t0),
        zero_ms=None if zero is None else _ms(seq[zero].t_ns - t0),
        firmware_stop_ms=None if firmware is None else _ms(firmware.t_ns - t0),
        standstill_ms=None if standstill is None else _ms(standstill.t_ns - t0),
        stop_distance_m=(
            None if standstill is None or sim_at is None else standstill.distance - sim_at.distance
        ),
        wall_hit=wall_hit,
        wall_ms=None if wall is None else _ms(wall.t_ns - t0),
        resumed=None if resume_from is None else resume is not None,
        resume_ms=None if resume is None else _ms(resume.t_ns - t0),
        back_ms=None if seen.t_back_ns is None else _ms(seen.t_back_ns - t0),
        press_ms=None if seen.t_press_ns is None else _ms(seen.t_press_ns - t0),
        status=seen.status,
        status_line=seen.status_line,
    )
    return _judge(row, goals, seen, after, ramp_from)


def _judge(
    row: FaultRow,
    goals: Goals,
    seen: Observed,
    after: list[WireCommand],
    ramp_from: float | None,
) -> FaultRow:
    verdicts: list[tuple[str, Verdict]] = []
    decel_goal = zero_goal = standstill_goal = None
    expect = goals.expect
    if expect in (Expect.STOP, Expect.REFUSE) and goals.max_age_s is not None:
        decel_goal = _ms(round((goals.max_age_s + DECEL_MARGIN_S) * _NS_PER_S))
        verdicts.append(("decel", _within(row.decel_ms, decel_goal)))
        if ramp_from is not None:
            # "A further" v / max_decel + margin past the decel goal: where the ramp starts is
            # not visible on the wire when the planner was slowing down anyway.
            zero_goal = decel_goal + (ramp_from / goals.max_decel + ZERO_MARGIN_S) * 1e3
        verdicts.append(("zero", _within(row.zero_ms, zero_goal)))
    if expect is Expect.SILENT:
        standstill_goal = _standstill_goal(goals, row.speed_at_fault_mps)
        if standstill_goal is None:
            verdicts.append(("standstill", Verdict.NA))  # 0 A: it coasts, nothing bounds it
        else:
            verdicts.append(("standstill", _within(row.standstill_ms, standstill_goal)))
    if expect is Expect.DRIVE_ON:
        # Driving on means no stop until the watch ends, or until the baseline (at 2.5 m/s
        # it fails turns: the paper's point) touched a wall: the simulator then restarts it.
        kept = row.zero_ms is None or (row.wall_ms is not None and row.zero_ms >= row.wall_ms)
        verdicts.append(("drive_on", Verdict.PASS if kept else Verdict.MISS))
    if expect is Expect.REFUSE:
        said = seen.refused is not None and seen.refused_exit not in (None, 0)
        verdicts.append(("refuse", Verdict.PASS if said and not row.resumed else Verdict.MISS))
    if expect is not Expect.DRIVE_ON:
        verdicts.append(("resume", _resume_verdict(row, seen, expect)))
    verdicts.append(("finite", Verdict.PASS if finite(after) else Verdict.MISS))
    return replace(
        row,
        decel_goal_ms=decel_goal,
        zero_goal_ms=zero_goal,
        standstill_goal_ms=standstill_goal,
        verdicts=tuple(verdicts),
    )


def _resume_verdict(row: FaultRow, seen: Observed, expect: Expect) -> Verdict:
    """No resume before the input is back and (operator link) a fresh deadman press."""
    if row.resumed is None:
        return Verdict.NA  # it never stopped: nothing to resume from
    if not row.resumed or row.resume_ms is None:
        return Verdict.PASS
    if expect is Expect.REFUSE:
        return Verdict.MISS  # the refused process moved the car
    allowed = [t for t in (row.back_ms, row.press_ms) if t is not None]
    if seen.t_back_ns is None:
        return Verdict.MISS  # the input never came back, yet the car drove
    return Verdict.PASS if row.resume_ms >= max(allowed) else Verdict.MISS


def _standstill_goal(goals: Goals, speed: float | None) -> float | None:
    timeout, decel = goals.firmware_timeout_s, goals.firmware_brake_decel
    if timeout is None or decel is None or speed is None or decel <= 0.0:
        return None
    return (timeout + max(speed, 0.0) / decel) * 1e3


def _within(value: float | None, bound: float | None) -> Verdict:
    if value is None:
        return Verdict.MISS  # the reaction never came
    if bound is None:
        return Verdict.NA
    return Verdict.PASS if value <= bound else Verdict.MISS


def _zero(c: WireCommand) -> bool:
    return stopped(c) or c.speed == 0.0


def _moving(c: WireCommand) -> bool:
    return not stopped(c) and c.speed > 0.0


def _ramp_start(seq: list[WireCommand], zero: int, first: int) -> int:
    """The index of the first decelerating command of the final fall into ``seq[zero]``.

    The longest run ending at ``zero`` in which no command is higher than the one before it;
    in it, from ``first`` (the fault) on, the first command lower than its predecessor (or
    the zero command itself, when the speed was already at its lowest).
    """
    k = zero
    while k > 0 and seq[k].speed <= seq[k - 1].speed + _SPEED_EPS:
        k -= 1
    for j in range(max(k + 1, first, 1), zero + 1):
        if seq[j].speed < seq[j - 1].speed - _SPEED_EPS:
            return j
    return zero


def _after_silence(after: list[WireCommand], t0: int) -> int:
    """Just before the first command that follows ``SILENCE_GAP_S`` of nothing on the wire
    (the reconnected VESC, the restarted process): what a killed process wrote while it
    died, or a frame in flight as the cable went, is no resume. ``t0`` if never silent."""
    gap = round(SILENCE_GAP_S * _NS_PER_S)
    prev = t0
    for c in after:
        if c.t_ns - prev >= gap:
            return c.t_ns - 1
        prev = c.t_ns
    return t0


def _first_failure(states: Sequence[SimSample], t_ns: int) -> SimSample | None:
    at = _state_at(states, t_ns)
    base = at.failures if at is not None else 0
    return next((s for s in states if s.t_ns >= t_ns and s.failures > base), None)


def _state_at(states: Sequence[SimSample], t_ns: int) -> SimSample | None:
    last = None
    for s in states:
        if s.t_ns > t_ns:
            break
        last = s
    return last


def _standstill(states: Sequence[SimSample], t_ns: int) -> SimSample | None:
    return next((s for s in states if s.t_ns >= t_ns and abs(s.speed) < STANDSTILL_SPEED), None)


def _wall_hit(states: Sequence[SimSample], t_ns: int, until_ns: int | None) -> bool:
    """A failure (the simulator put the car back) after ``t_ns`` (up to ``until_ns``)."""
    at = _state_at(states, t_ns)
    base = at.failures if at is not None else 0
    for s in states:
        if s.t_ns < t_ns:
            continue
        if until_ns is not None and s.t_ns > until_ns:
            break
        if s.failures > base:
            return True
    return False


def _ms(ns: int) -> float:
    return ns / 1e6
