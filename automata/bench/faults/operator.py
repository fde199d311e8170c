"""The operator's script of a fault run: the mocked car and its process as the operator sees
them (``Run``: start the process, wait for it, press and release the deadman), and what the
script does after each kind of fault (``FLOWS``, one per ``scenarios.Follow``): hold the fault,
restore it, restart the process as systemd would, press again, watch the car resume or refuse.
What every run shares (``MatrixSetup``, the VESC settings) is the script's too; a fault is what
it reads of ``scenarios.Fault`` (``FaultPlan``), so the scenarios build on the script and not
the other way round.

Every wait is on the wire's events (``Car.wait``) or the process's status (its
``--status-file``, never its log's text) with a bound.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Final, Literal, Protocol

from automata.bench.faults.analysis import Expect
from automata.bench.sim.track import Position
from automata.bench.wire.bench import STOP_TIMEOUT_S, RuntimeProcess, Wire
from automata.bench.wire.car import Car, CarError, ProcessExited, WaitTimeout, stopped
from automata.bench.wire.devices.fake_heartbeat import FakeHeartbeat
from automata.bench.wire.devices.fake_joystick import FakeJoystick
from automata.bench.wire.devices.fake_vesc import TIMEOUT_S as VESC_DEFAULT_TIMEOUT_S
from automata.bench.wire.sim_world import SimWorld
from automata.config import Config, VescConfig
from automata.protocols.vesc import MAX_FIRMWARE_TIMEOUT_S

TARGET_SPEED = 2.5  # m/s: the speed for the matrix
# How the faults are held and the operator acts.
FAULT_HOLD_S = 3.0  # the input comes back this long after the fault


class Follow(Enum):
    """What the operator's script does after a fault's injection (``operator.FLOWS``)."""

    STOP = "stop"  # hold, restore the input, press again if the link went, watch it resume
    RESTART = "restart"  # systemd starts the killed process again; the operator presses
    SILENT = "silent"  # the VESC is gone: its firmware stops the car; replugged, drive on
    WATCH = "watch"  # nothing to restore: watch the car drive on (the NaN model)
    REFUSE = "refuse"  # the restarted process must refuse its model


@dataclass(frozen=True, slots=True)
class VescSetting:
    """The fake VESC's app configuration: command timeout and its brake current."""

    label: str
    timeout_s: float
    brake_current_a: float


# The firmware's defaults (PROTOCOLS.md): the car runs on for 1 s, then coasts.
FIRMWARE_DEFAULT = VescSetting("fw default 1000 ms, 0 A", VESC_DEFAULT_TIMEOUT_S, 0.0)
# What the car should have: the longest timeout the driver accepts without a warning, braking
# with the current the driver itself stops with (vesc.brake_current_a).
RECOMMENDED = VescSetting(
    f"{MAX_FIRMWARE_TIMEOUT_S * 1e3:.0f} ms, {VescConfig().brake_current_a:g} A",
    MAX_FIRMWARE_TIMEOUT_S,
    VescConfig().brake_current_a,
)


class FaultPlan(Protocol):
    """What the script reads of a fault (``scenarios.Fault`` is one)."""

    @property
    def name(self) -> str: ...
    @property
    def expect(self) -> Expect: ...
    @property
    def restore(self) -> Callable[[Run], int] | None: ...
    @property
    def operator(self) -> bool: ...
    @property
    def link(self) -> Literal["joystick", "heartbeat"]: ...
    @property
    def vesc(self) -> VescSetting | None: ...
    @property
    def follow(self) -> Follow: ...
    @property
    def max_age(self) -> Callable[[Config], float | None]: ...


@dataclass(frozen=True, slots=True)
class MatrixSetup:
    """What every run shares."""

    model: Path  # the learned model the car drives with
    out: Path  # run directories, built models, logs
    target_speed: float = TARGET_SPEED
    seed: int = 0
    recommended: VescSetting = field(default_factory=lambda: RECOMMENDED)


CRUISE_FRACTION = 0.9  # of the target: a command this fast means the car is cruising
# ... and at the injection point it must still be driving at least this fraction of it (a car
# that a stop of its own slowed down, on a loaded machine, is tried again on the next lap).
AT_POINT_FRACTION = 0.7
# The injection fires when the car is this far past the point at most (it moves about 1 cm
# between two of the fakes' world steps at 2.5 m/s).
REACH_WINDOW_M = 0.3
# Deadlines of the run's phases (a loaded 2-core machine; nothing here paces the car).
READY_TIMEOUT_S = 60.0  # process start to every device streaming
REACH_TIMEOUT_S = 60.0  # deadman press to the injection point
STANDSTILL_TIMEOUT_S = 15.0  # a coasting car (0 A) from 2.5 m/s on cement: about 9 s
RESUME_TIMEOUT_S = 15.0  # LiDAR/VESC reconnect backoff is at most 2 s, a restart ~10 s
REFUSE_TIMEOUT_S = 60.0  # the restarted process's imports before it reads the model
STOPPED_HOLD_S = 1.0  # a stop fault is held at least this long after the car stood still
OPERATOR_HOLD_S = 2.0  # the deadman stays held this long after the link is back
# The deadman is released this long before a press (8 control steps at 40 Hz), so the
# supervisor has seen it released and takes the press for a fresh one.
PRESS_GAP_S = 0.2
RESTART_SEC = 3.0  # systemd/automata.service RestartSec: when systemd starts us again


@dataclass
class Run:
    """One fault run in progress: the mocked car, the process(es), and what was seen."""

    setup: MatrixSetup
    fault: FaultPlan
    position: Position
    cfg: Config
    overrides: dict[str, str]
    car: Car[SimWorld]
    stack: contextlib.ExitStack
    directory: Path
    processes: list[RuntimeProcess] = field(default_factory=list)
    t_fault_ns: int = 0
    t_back_ns: int | None = None
    t_press_ns: int | None = None
    mark: int = 0
    status: str = ""
    status_line: str = ""
    refused: str | None = None
    refused_exit: int | None = None
    model_path: Path | None = None

    @property
    def wire(self) -> Wire:
        return self.car.wire

    def start_process(self) -> RuntimeProcess:
        proc = RuntimeProcess("run", self.overrides, status=True)
        self.stack.callback(proc.close)
        proc.start()
        self.processes.append(proc)
        self.car.proc = proc
        return proc

    def wait_ready(self) -> int:
        if self.car.proc.wait_for_status(_ready, READY_TIMEOUT_S) is None:
            raise ProcessExited(f"automata exited before it was ready:\n{self.car.proc.output}")
        return self.car.now_ns()

    def wait_clock(self, t_ns: int, what: str) -> None:
        """Until the wire's clock reads ``t_ns`` (seen at the fakes' events, ~3 ms apart)."""
        clock = self.wire.clock
        margin = max(0.0, (t_ns - clock()) / 1e9) + STOP_TIMEOUT_S
        self.car.wait(lambda: clock() >= t_ns, what, margin, alive=False)

    @property
    def joystick(self) -> FakeJoystick:
        js = self.wire.joystick
        if js is None:  # pragma: no cover - every run plugs the fake F710 in
            raise CarError("no fake joystick on the wire")
        return js

    @property
    def heartbeat(self) -> FakeHeartbeat:
        hb = self.wire.heartbeat
        if hb is None:  # pragma: no cover - heartbeat runs plug the fake sender in
            raise CarError("no fake heartbeat sender on the wire")
        return hb

    def deadman(self, pressed: bool) -> int:
        """The operator holds (or lets go of) the deadman of the run's link."""
        if self.fault.link == "heartbeat":
            hb = self.heartbeat

            def hold() -> None:
                hb.deadman = pressed

            return self.car.act(hold)
        js = self.joystick
        button = self.cfg.joystick.deadman_button
        return self.car.act(lambda: js.button(button, pressed))

    def first_press(self, ready_ns: int) -> None:
        """The operator presses the deadman once the process is up and has seen it released.

        A press that reaches the process before its supervisor's first step with the pad is
        a deadman held since before: it must be pressed again. READY comes with the pad's
        first message; PRESS_GAP_S later the supervisor has stepped with it released.
        """
        self.wait_clock(ready_ns + round(PRESS_GAP_S * 1e9), "the process's first steps")
        self.deadman(True)

    def fresh_press(self) -> None:
        """Release the deadman, then press it again: the deliberate hold-to-run."""
        t = self.deadman(False)
        self.wait_clock(t + round(PRESS_GAP_S * 1e9), "the deadman's release")
        self.t_press_ns = self.deadman(True)


def reach(run: Run, position: Position, length: float) -> None:
    """Until the car, having cruised, is at ``position`` (at most REACH_WINDOW_M past it)."""
    sim = run.car.world.simulator
    wire = run.wire
    cruise = CRUISE_FRACTION * run.setup.target_speed
    cruised = False

    moving = AT_POINT_FRACTION * run.setup.target_speed

    def there() -> bool:
        nonlocal cruised
        last = wire.latest
        if last is not None and last.speed >= cruise:
            cruised = True
        loc = sim.location
        at = loc is not None and (loc.s - position.s) % length < REACH_WINDOW_M
        # Not at a point the car passes slowly (restarting after a stop): the next lap.
        return cruised and at and last is not None and last.speed >= moving

    run.car.wait(
        there, f"the car cruising and at {position.name} (s = {position.s:.2f} m)", REACH_TIMEOUT_S
    )


def _standstill(run: Run) -> int | None:
    world = run.car.world

    def still() -> bool:
        return abs(world.simulator.state.speed) < 0.05 and bool(world.history)

    try:
        run.car.wait(still, "standstill", STANDSTILL_TIMEOUT_S, alive=False)
    except WaitTimeout:
        return None
    return run.car.now_ns()


def _ready(snap: dict[str, Any]) -> bool:
    return bool(snap["ready"])


def _status(run: Run, proc: RuntimeProcess, after: int) -> tuple[str, str]:
    """(state and reasons, the whole line) of the first periodic status after the ``after``-th
    snapshot that reports a stop (not 'armed'), else of the first one at all."""
    first: tuple[str, str] | None = None
    for snap in proc.statuses(after):
        if snap["kind"] != "interval":
            continue
        why = f" ({','.join(snap['reasons'])})" if snap["reasons"] else ""
        found = (snap["state"] + why, snap["line"])
        if snap["state"] != "armed":
            return found
        first = first or found
    return first or ("", "")


def _wait_resume(run: Run) -> None:
    """Until the car drives again after the stop, the input's return and the operator's
    press (not finding it is a figure, not a fault: the row says it did not resume)."""
    gate = max(t for t in (run.t_fault_ns, run.t_back_ns, run.t_press_ns) if t is not None)
    wire = run.wire

    def driving() -> bool:
        cmds = wire.commands_since(run.t_fault_ns)
        stop = next((i for i, c in enumerate(cmds) if stopped(c) or c.speed == 0.0), None)
        after = cmds if run.fault.expect is Expect.SILENT or stop is None else cmds[stop:]
        return any(c.t_ns > gate and c.kind == "rpm" and c.speed > 0.0 for c in after)

    with contextlib.suppress(WaitTimeout):
        run.car.wait(driving, "driving again", RESUME_TIMEOUT_S, alive=False)


def _follow_stop(run: Run) -> None:
    """A stop fault after its injection: hold, restore, the operator's press, the resume."""
    fault = run.fault
    still = _standstill(run)
    hold_until = run.t_fault_ns + round(FAULT_HOLD_S * 1e9)
    if still is not None:
        hold_until = max(hold_until, still + round(STOPPED_HOLD_S * 1e9))
    if fault.restore is not None:
        run.wait_clock(hold_until, "the end of the fault's hold")
        run.t_back_ns = fault.restore(run)
    elif run.t_back_ns is not None:
        run.wait_clock(max(run.t_back_ns, hold_until), "the end of the fault's hold")
    run.status, run.status_line = _status(run, run.car.proc, run.mark)
    back = run.t_back_ns if run.t_back_ns is not None else run.car.now_ns()
    if fault.operator:
        run.wait_clock(back + round(OPERATOR_HOLD_S * 1e9), "the operator's hold")
        run.fresh_press()
    _wait_resume(run)


def _follow_kill(run: Run) -> None:
    """SIGKILL: systemd starts the process again after RestartSec; the operator presses."""
    old = run.car.proc
    _standstill(run)
    run.wait_clock(run.t_fault_ns + round(RESTART_SEC * 1e9), "systemd's RestartSec")
    code = old.wait(STOP_TIMEOUT_S)
    run.car.act(run.joystick.reopened)  # the new process opens the gamepad: its INIT events
    proc = run.start_process()
    after = proc.status_mark()
    run.t_back_ns = run.wait_ready()
    run.wait_clock(run.t_back_ns + round(OPERATOR_HOLD_S * 1e9), "the operator's hold")
    state, line = _status(run, proc, after)
    run.status = f"killed ({code}); restarted: {state or 'no status yet'}"
    run.status_line = line
    run.fresh_press()
    _wait_resume(run)


def _follow_silent(run: Run) -> None:
    """The VESC unplugged: its firmware stops the car; replugged, the process drives on."""
    still = _standstill(run)
    hold_until = run.t_fault_ns + round(FAULT_HOLD_S * 1e9)
    if still is not None:
        hold_until = max(hold_until, still + round(STOPPED_HOLD_S * 1e9))
    run.wait_clock(hold_until, "the end of the fault's hold")
    if run.fault.restore is not None:
        run.t_back_ns = run.fault.restore(run)
    run.status, run.status_line = _status(run, run.car.proc, run.mark)
    _wait_resume(run)


def _follow_drive_on(run: Run) -> None:
    run.wait_clock(run.t_fault_ns + round(FAULT_HOLD_S * 1e9), "the watch on the NaN model")
    run.status, run.status_line = _status(run, run.car.proc, run.mark)
    # What the policy did with the model's output: "learned model N fallback M" (the last).
    steps = [s["step"] for s in run.car.proc.statuses() if "policy" in s["step"]]
    if steps:
        policy = (
            f"{steps[-1]['policy']} model {steps[-1]['model']} fallback {steps[-1]['fallback']}"
        )
        run.status = f"{run.status or 'armed'}; {policy}"


def _follow_refuse(run: Run) -> None:
    """The SIGTERM'd process ramps down and exits; the restarted one must refuse."""
    old = run.car.proc
    old.wait(STOP_TIMEOUT_S)
    run.status, run.status_line = _status(run, old, run.mark)
    run.car.act(run.joystick.reopened)  # for the new process, should it open the gamepad
    proc = run.start_process()
    if proc.wait_for_status(_ready, REFUSE_TIMEOUT_S) is None:  # it exited: refused
        run.refused_exit = proc.wait(STOP_TIMEOUT_S)
        # Its last words, for the row: the refusal the operator reads in the journal.
        run.refused = proc.lines[-1] if proc.lines else ""
        run.status = f"{run.status}; restart refused (exit {run.refused_exit}): {run.refused}"
        _standstill(run)
        return
    # It came up with a garbage model: see whether it drives after a fresh press.
    back = run.car.now_ns()
    run.wait_clock(back + round(OPERATOR_HOLD_S * 1e9), "the operator's hold")
    run.t_back_ns = back
    run.fresh_press()
    _wait_resume(run)
    run.status = f"{run.status}; restarted and ran with the garbage model"


FLOWS: Final[dict[Follow, Callable[[Run], None]]] = {
    Follow.STOP: _follow_stop,
    Follow.RESTART: _follow_kill,
    Follow.SILENT: _follow_silent,
    Follow.WATCH: _follow_drive_on,
    Follow.REFUSE: _follow_refuse,
}


def follow(run: Run) -> None:
    """What the operator does after the fault's injection: its scenario's flow."""
    FLOWS[run.fault.follow](run)
