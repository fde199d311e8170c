"""The fault matrix: the real `automata run` on the wire-mode mocked car, one fault per run.

Each run starts a fresh mocked car (the terrain simulator behind every fake device, the
wire harness of ``automata.bench.wire``) and a fresh ``automata run`` process: learned mode
with the shipped model, ``TARGET_SPEED`` m/s, the deadman required and held on a fake F710
(or, for the heartbeat's row, on a fake OPHB sender), pressed once the process is up and
has seen it released, so the process sees the press. The car starts at rest
``LEAD_M`` before the route's longest straight; once it has cruised (a command of at least
``CRUISE_FRACTION`` of the target) and reaches the injection point (``positions``: the
middle of the straight, or the sharpest point of the turn that ends it), the fault is
injected. Then:

- a stop fault is restored ``FAULT_HOLD_S`` after the injection (at least
  ``STOPPED_HOLD_S`` after the car stood still); for the operator link the deadman stays
  held ``OPERATOR_HOLD_S`` more (a resume then is too early), is released and pressed again;
- SIGKILL: the process is started again ``RESTART_SEC`` after it died (systemd's
  RestartSec), with the deadman still held, then released and pressed again;
- the NaN model is in place from the start (the process loads its model once): the run
  watches what the car does from the injection point on;
- the garbage model: the model file is overwritten with garbage and the process restarted
  (SIGTERM, as `systemctl restart` does); the new process must refuse to drive, saying why.

Every wait is on the wire's events (``Car.wait``) with a bound; a run that cannot complete
gives a 'no data' row naming what it waited for, and everything is closed whatever happens.
``fault_analysis.analyse`` turns the wire's command log and the simulator's states into the
row.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
from collections.abc import Awaitable, Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np

from automata import config as config_mod
from automata.bench.devices.fake_heartbeat import FakeHeartbeat
from automata.bench.devices.fake_joystick import FakeJoystick
from automata.bench.devices.fake_vesc import TIMEOUT_S as VESC_DEFAULT_TIMEOUT_S
from automata.bench.experiment import CARROT_DISTANCE
from automata.bench.fault_analysis import Expect, FaultRow, Goals, Observed, analyse, no_data
from automata.bench.fault_models import garbage_model, nan_model
from automata.bench.sim_world import SimWorld
from automata.bench.simulator import SimConfig, Simulator
from automata.bench.terrain import backyard
from automata.bench.track import TRACKS_DIR, Track, load_track
from automata.bench.wire import STOP_TIMEOUT_S, RuntimeProcess, Wire, WireThread
from automata.bench.wire_car import Car, CarError, ProcessExited, WaitTimeout, stopped
from automata.config import Config, VescConfig
from automata.planning.route import Route, load_route
from automata.protocols.vesc import MAX_FIRMWARE_TIMEOUT_S

__all__ = [
    "FAULTS",
    "TARGET_SPEED",
    "Fault",
    "MatrixSetup",
    "Position",
    "VescSetting",
    "matrix_header",
    "positions",
    "run_fault",
    "run_matrix",
]

TARGET_SPEED = 2.5  # m/s: the speed for the matrix
CRUISE_FRACTION = 0.9  # of the target: a command this fast means the car is cruising
# ... and at the injection point it must still be driving at least this fraction of it (a car
# that a stop of its own slowed down, on a loaded machine, is tried again on the next lap).
AT_POINT_FRACTION = 0.7
# The planner drives the bench's corridor with its carrot 1.3 m ahead (bench.experiment's
# CARROT_DISTANCE), on the backyard track as `make bench` does.
TRACK_FILE = TRACKS_DIR / "backyard_8turn.yaml"

# Where the faults go, from the route's geometry (``positions``): its curvature smoothed over
# the 0.5 m a car cuts corners by (the track's own SMOOTHING), a straight where it stays
# under STRAIGHT_CURVATURE, a turn where it exceeds TURN_CURVATURE.
CURVATURE_STEP_M = 0.05
CURVATURE_SMOOTHING_M = 0.5
STRAIGHT_CURVATURE = 0.15  # 1/m: a radius over 6.7 m, straight for a 1/10 car
TURN_CURVATURE = 0.5  # 1/m: a radius under 2 m
# The car starts at rest this far before the straight's middle: enough to reach 2.5 m/s
# (0.5 m at 6 m/s^2, plus the motor's lag) and to fill the 0.5 s IMU window on the way.
LEAD_M = 3.0
# The injection fires when the car is this far past the point at most (it moves about 1 cm
# between two of the fakes' world steps at 2.5 m/s).
REACH_WINDOW_M = 0.3

# Deadlines of the run's phases (a loaded 2-core machine; nothing here paces the car).
READY_TIMEOUT_S = 60.0  # process start to every device streaming
REACH_TIMEOUT_S = 60.0  # deadman press to the injection point
STANDSTILL_TIMEOUT_S = 15.0  # a coasting car (0 A) from 2.5 m/s on cement: about 9 s
RESUME_TIMEOUT_S = 15.0  # LiDAR/VESC reconnect backoff is at most 2 s, a restart ~10 s
REFUSE_TIMEOUT_S = 60.0  # the restarted process's imports before it reads the model
# How the faults are held and the operator acts.
FAULT_HOLD_S = 3.0  # the input comes back this long after the fault
STOPPED_HOLD_S = 1.0  # ... and at least this long after the car stood still
OPERATOR_HOLD_S = 2.0  # the deadman stays held this long after the link is back
# The deadman is released this long before a press (8 control steps at 40 Hz), so the
# supervisor has seen it released and takes the press for a fresh one.
PRESS_GAP_S = 0.2
ESTOP_TAP_S = 0.010  # the e-stop tap
POSE_LAG_S = 0.300  # the lagging localizer
IMU_GARBAGE_BYTES = 256  # random bytes at the start of the IMU garbage, then corrupt frames
RESTART_SEC = 3.0  # systemd/automata.service RestartSec: when systemd starts us again
PRE_FAULT_S = 1.0  # of the wire's log kept before the fault (the speed it had)
# The simulator's stuck rule (2 s under 0.1 m/s: a failure, the car put back after the
# nearest turn) is for laps; here the car stands on purpose, while the process starts and
# while a fault holds. Walls touched are still failures.
STUCK_OFF_S = 3600.0


@dataclass(frozen=True, slots=True)
class Position:
    """Where a fault is injected: ``s`` m along the route's path."""

    name: str
    s: float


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


def positions(route: Route) -> tuple[Position, Position]:
    """The middle of the route's longest straight and the sharpest point of the next turn."""
    kappa = smoothed_curvature(route)
    n = kappa.size
    straight = np.abs(kappa) < STRAIGHT_CURVATURE
    if straight.all() or not straight.any():
        raise ValueError(f"route {route.name!r} has no straight between turns")
    # Runs of straight samples around the closed path, starting just after a turn.
    first_turn = int(np.argmin(straight))
    order = (np.arange(n) + first_turn) % n
    best_start, best_len, run_start, run_len = 0, 0, 0, 0
    for k, i in enumerate(order):
        if straight[i]:
            if run_len == 0:
                run_start = k
            run_len += 1
            if run_len > best_len:
                best_start, best_len = run_start, run_len
        else:
            run_len = 0
    mid = order[(best_start + best_len // 2) % n]
    end = best_start + best_len
    # The turn that ends the straight: from its end to where the curvature falls back.
    sharp = np.abs(kappa[order]) >= TURN_CURVATURE
    if not sharp.any():
        raise ValueError(f"route {route.name!r} has no turn sharper than {TURN_CURVATURE} 1/m")
    k = end
    while not sharp[k % n]:
        k += 1
    peak = k
    while sharp[k % n] and k < end + n:
        if abs(kappa[order[k % n]]) > abs(kappa[order[peak % n]]):
            peak = k
        k += 1
    return (
        Position("straight", float(mid) * CURVATURE_STEP_M),
        Position("turn", float(order[peak % n]) * CURVATURE_STEP_M),
    )


def smoothed_curvature(route: Route) -> np.ndarray:
    """1/m every CURVATURE_STEP_M along the closed route, smoothed (Gaussian, circular)."""
    n = int(route.length / CURVATURE_STEP_M)
    s = np.arange(n) * CURVATURE_STEP_M
    heading = np.array([route.point_at(float(x)).heading for x in s])
    turn = np.angle(np.exp(1j * (np.roll(heading, -1) - heading)))  # wrapped to (-pi, pi]
    sigma = CURVATURE_SMOOTHING_M / CURVATURE_STEP_M
    offsets = np.arange(n) - n // 2
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    kernel = np.roll(kernel / kernel.sum(), -(n // 2))
    smoothed = np.real(np.fft.ifft(np.fft.fft(turn) * np.fft.fft(kernel)))
    return smoothed / CURVATURE_STEP_M


# --- the faults ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fault:
    """One fault of the matrix: how it is injected and restored, and what must happen."""

    name: str
    title: str
    expect: Expect
    # The input's max age from the config (None: no input age bounds the reaction).
    max_age: Callable[[Config], float | None]
    inject: Callable[[_Run], int]  # returns the wire's clock just after the injection
    restore: Callable[[_Run], int] | None = None  # returns the wire's clock just after it
    operator: bool = False  # resuming needs a fresh deadman press
    # The operator link whose deadman arms the car (supervisor.deadman_link).
    link: Literal["joystick", "heartbeat"] = "joystick"
    vesc: VescSetting | None = None  # None: the car's recommended setting


@dataclass(frozen=True, slots=True)
class MatrixSetup:
    """What every run shares."""

    model: Path  # the learned model the car drives with
    out: Path  # run directories, built models, logs
    target_speed: float = TARGET_SPEED
    seed: int = 0
    recommended: VescSetting = field(default_factory=lambda: RECOMMENDED)


@dataclass
class _Run:
    """One fault run in progress: the mocked car, the process(es), and what was seen."""

    setup: MatrixSetup
    fault: Fault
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


def _call(get: Callable[[_Run], Callable[[], object]]) -> Callable[[_Run], int]:
    """An injection (or restoration) that is one plain call on the wire's loop."""
    return lambda run: run.car.act(get(run))


def _await(get: Callable[[_Run], Callable[[], Awaitable[object]]]) -> Callable[[_Run], int]:
    """One awaited call on the wire's loop (a fake unplugged or plugged back in)."""
    return lambda run: run.car.act_async(get(run))


def _imu_garbage(run: _Run) -> int:
    imu = run.wire.imu
    frames = round(FAULT_HOLD_S * run.cfg.imu.rate_hz)

    def inject() -> None:
        imu.garbage(IMU_GARBAGE_BYTES)
        imu.flip_bits(frames)  # every frame of the hold fails its CRC

    t = run.car.act(inject)
    # It restores itself: the corrupt frames are spent FAULT_HOLD_S later.
    run.t_back_ns = t + round(FAULT_HOLD_S * 1e9)
    return t


def _estop_tap(run: _Run) -> int:
    js = run.joystick
    button = run.cfg.joystick.estop_button

    async def tap() -> int:
        t = run.wire.clock()  # the press; tap() returns after the release
        await js.tap(button, ESTOP_TAP_S)
        return t

    t = run.car.bench.run(tap)
    run.t_back_ns = t + round(ESTOP_TAP_S * 1e9)
    return t


def _sigkill(run: _Run) -> int:
    proc = run.car.proc
    return run.car.act(lambda: proc.send_signal(signal.SIGKILL))


def _garbage_restart(run: _Run) -> int:
    model = run.model_path
    if model is None:  # pragma: no cover - the setup copies the model for this fault
        raise CarError("no model copy to overwrite")
    proc = run.car.proc

    def swap_and_restart() -> None:
        garbage_model(model, model, seed=run.setup.seed)
        proc.send_signal(signal.SIGTERM)  # `systemctl restart`: stop, then start

    return run.car.act(swap_and_restart)


def _mark(run: _Run) -> int:
    """No action: the fault (the NaN model) is there from the start."""
    return run.car.now_ns()


def _sup(key: str) -> Callable[[Config], float | None]:
    return lambda cfg: float(getattr(cfg.supervisor, key))


def _none(cfg: Config) -> float | None:
    return None


def _zero(cfg: Config) -> float | None:
    return 0.0  # an event, not an input that ages: the reaction has only the margin


def _faults() -> tuple[Fault, ...]:

    return (
        Fault(
            "imu_stall",
            "IMU stall",
            Expect.STOP,
            _sup("imu_max_age"),
            _call(lambda r: r.wire.imu.stall),
            _call(lambda r: r.wire.imu.resume),
        ),
        Fault(
            "imu_garbage",
            "IMU garbage",
            Expect.STOP,
            _sup("imu_max_age"),
            _imu_garbage,
        ),
        Fault(
            "pose_stop",
            "pose stop",
            Expect.STOP,
            _sup("localization_max_age"),
            _call(lambda r: r.wire.poses.stall),
            _call(lambda r: r.wire.poses.resume),
        ),
        Fault(
            "pose_lag",
            "pose lag 300 ms",
            Expect.STOP,
            _sup("localization_max_age"),
            _call(lambda r: partial(r.wire.poses.lag, POSE_LAG_S)),
            _call(lambda r: partial(r.wire.poses.lag, 0.0)),
        ),
        Fault(
            "lidar_drop",
            "LiDAR drop",
            Expect.STOP,
            _sup("lidar_max_age"),
            _await(lambda r: r.wire.lidar.unplug),
            _await(lambda r: r.wire.lidar.replug),
        ),
        Fault(
            "lidar_blind",
            "LiDAR blind",
            Expect.STOP,
            _sup("lidar_max_age"),
            _call(lambda r: partial(r.wire.lidar.blind, 1.0)),
            _call(lambda r: r.wire.lidar.unblind),
        ),
        Fault(
            "vesc_unplug",
            "VESC unplug",
            Expect.SILENT,
            _none,
            _await(lambda r: r.wire.vesc.unplug),
            _await(lambda r: r.wire.vesc.replug),
        ),
        Fault(
            "gamepad_radio_loss",
            "gamepad radio loss",
            Expect.STOP,
            _sup("joystick_max_age"),
            _call(lambda r: r.joystick.lose_radio),
            _call(lambda r: r.joystick.restore_radio),
            operator=True,
        ),
        Fault(
            "heartbeat_loss",
            "heartbeat link loss",
            Expect.STOP,
            _sup("joystick_max_age"),
            _call(lambda r: r.heartbeat.stall),
            _call(lambda r: r.heartbeat.resume),
            operator=True,
            link="heartbeat",
        ),
        Fault(
            "estop_tap",
            "e-stop tap 10 ms",
            Expect.STOP,
            _zero,
            _estop_tap,
            operator=True,
        ),
        Fault("sigkill", "SIGKILL", Expect.SILENT, _none, _sigkill, operator=True),
        Fault(
            "sigkill_default",
            "SIGKILL",
            Expect.SILENT,
            _none,
            _sigkill,
            operator=True,
            vesc=FIRMWARE_DEFAULT,
        ),
        Fault("model_nan", "model output NaN", Expect.DRIVE_ON, _none, _mark),
        Fault(
            "model_garbage_restart",
            "garbage model at restart",
            Expect.REFUSE,
            _zero,
            _garbage_restart,
        ),
    )


FAULTS: tuple[Fault, ...] = _faults()


# --- one run ---------------------------------------------------------------------------------


def _config(
    setup: MatrixSetup, model: Path, link: str = "joystick"
) -> tuple[Config, dict[str, str]]:
    overrides = {
        "controller.mode": "learned",
        "controller.model": str(model.resolve()),
        "controller.target_speed": str(setup.target_speed),
        "controller.carrot_distance": str(CARROT_DISTANCE),
        # The operator holds the deadman on a fake F710 (or a heartbeat sender); READY then
        # includes the gamepad (and the heartbeat, the deadman's link).
        "supervisor.require_deadman": "true",
        "supervisor.deadman_link": link,
        "joystick.required": "true",
    }
    cfg = config_mod.load(config_mod.shipped("bench"), overrides)
    return cfg, overrides


@contextlib.contextmanager
def _mocked_car(
    setup: MatrixSetup, fault: Fault, position: Position, track: Track, route: Route
) -> Iterator[_Run]:
    directory = setup.out / "runs" / f"{fault.name}-{position.name}"
    shutil.rmtree(directory, ignore_errors=True)
    directory.mkdir(parents=True)
    model = setup.model
    model_path = None
    if fault.expect is Expect.DRIVE_ON:
        model = nan_model(setup.model, setup.out / "models" / "nan.onnx")
    elif fault.expect is Expect.REFUSE:
        model = model_path = directory / "model.onnx"  # the copy the fault overwrites
        shutil.copyfile(setup.model, model)
    cfg, overrides = _config(setup, model, fault.link)
    start = route.point_at(position_start(route))
    sim = Simulator(
        track,
        backyard(setup.seed),
        seed=setup.seed,
        start=(start.x, start.y, start.heading),
        config=SimConfig(stuck_seconds=STUCK_OFF_S),
    )
    world = SimWorld(sim, cfg.car)
    vesc = fault.vesc or setup.recommended
    with contextlib.ExitStack() as stack:
        heartbeat = fault.link == "heartbeat"
        bench = WireThread(lambda: _wire(world, directory, cfg, vesc, setup.seed, heartbeat))
        stack.enter_context(bench)
        overrides |= bench.wire.overrides()
        run = _Run(
            setup,
            fault,
            position,
            cfg,
            overrides,
            Car(bench, world, _unstarted()),
            stack,
            directory,
            model_path=model_path,
        )
        # Unwound last in, first out: the processes stop (and flush their output) first.
        stack.callback(_save_logs, run)
        yield run


def _unstarted() -> RuntimeProcess:
    return RuntimeProcess("run", {})


def _wire(
    world: SimWorld, directory: Path, cfg: Config, vesc: VescSetting, seed: int, heartbeat: bool
) -> Wire:
    return Wire(
        world,
        directory,
        car=cfg.car,
        joystick=True,
        heartbeat=heartbeat,
        seed=seed,
        vesc_timeout_s=vesc.timeout_s,
        vesc_timeout_brake_current=vesc.brake_current_a,
    )


def position_start(route: Route) -> float:
    """Where the car starts, m along the route: LEAD_M before the straight's middle."""
    straight, _ = positions(route)
    return route.wrap(straight.s - LEAD_M)


def _save_logs(run: _Run) -> None:
    for k, proc in enumerate(run.processes):
        (run.directory / f"automata-{k}.log").write_text(proc.output + "\n", encoding="utf-8")


def _reach(run: _Run, position: Position, length: float) -> None:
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


def _standstill(run: _Run) -> int | None:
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


def _status(run: _Run, proc: RuntimeProcess, after: int) -> tuple[str, str]:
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


def _wait_resume(run: _Run) -> None:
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


def _follow_stop(run: _Run) -> None:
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


def _follow_kill(run: _Run) -> None:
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


def _follow_silent(run: _Run) -> None:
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


def _follow_drive_on(run: _Run) -> None:
    run.wait_clock(run.t_fault_ns + round(FAULT_HOLD_S * 1e9), "the watch on the NaN model")
    run.status, run.status_line = _status(run, run.car.proc, run.mark)
    # What the policy did with the model's output: "learned model N fallback M" (the last).
    steps = [s["step"] for s in run.car.proc.statuses() if "policy" in s["step"]]
    if steps:
        policy = (
            f"{steps[-1]['policy']} model {steps[-1]['model']} fallback {steps[-1]['fallback']}"
        )
        run.status = f"{run.status or 'armed'}; {policy}"


def _follow_refuse(run: _Run) -> None:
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


def _goals(run: _Run) -> Goals:
    fault, cfg = run.fault, run.cfg
    vesc = fault.vesc or run.setup.recommended
    silent = fault.expect is Expect.SILENT
    return Goals(
        expect=fault.expect,
        max_decel=cfg.car.max_decel,
        max_age_s=fault.max_age(cfg),
        firmware_timeout_s=vesc.timeout_s if silent else None,
        firmware_brake_decel=(run.car.world.brake_decel(vesc.brake_current_a) if silent else None),
    )


def _follow(run: _Run) -> None:
    fault = run.fault
    if fault.name.startswith("sigkill"):
        _follow_kill(run)
    elif fault.expect is Expect.SILENT:
        _follow_silent(run)
    elif fault.expect is Expect.DRIVE_ON:
        _follow_drive_on(run)
    elif fault.expect is Expect.REFUSE:
        _follow_refuse(run)
    else:
        _follow_stop(run)


def run_fault(
    setup: MatrixSetup, fault: Fault, position: Position, track: Track, route: Route
) -> FaultRow:
    """One run of ``fault`` at ``position``: its row (a 'no data' row if it could not finish)."""
    title = fault_title(fault, setup)
    try:
        with _mocked_car(setup, fault, position, track, route) as run:
            run.start_process()
            run.first_press(run.wait_ready())
            _reach(run, position, track.length)
            run.mark = run.car.proc.status_mark()
            run.t_fault_ns = fault.inject(run)
            _follow(run)
            t0 = run.t_fault_ns
            seen = Observed(
                t_fault_ns=t0,
                commands=run.wire.commands_since(t0 - round(PRE_FAULT_S * 1e9)),
                states=[s for s in list(run.car.world.history) if s.t_ns >= t0 - PRE_FAULT_S * 1e9],
                t_back_ns=run.t_back_ns,
                t_press_ns=run.t_press_ns,
                status=run.status,
                status_line=run.status_line,
                refused=run.refused,
                refused_exit=run.refused_exit,
            )
            return analyse(title, position.name, _goals(run), seen)
    except (CarError, TimeoutError) as e:
        return no_data(title, position.name, f"no data: {str(e).splitlines()[0]}")


def fault_title(fault: Fault, setup: MatrixSetup) -> str:
    if fault.expect is not Expect.SILENT:
        return fault.title
    vesc = fault.vesc or setup.recommended
    return f"{fault.title} (VESC {vesc.label})"


def matrix_header(setup: MatrixSetup) -> dict[str, object]:
    """What every row was measured against: the config's ages, the car, the VESC, the sim."""
    from automata.bench.car_model import CarParams
    from automata.bench.simulator import SimConfig

    cfg, _ = _config(setup, setup.model)
    route = load_route(TRACK_FILE)
    ages = {
        k: v
        for k, v in (
            (f, getattr(cfg.supervisor, f)) for f in type(cfg.supervisor).__dataclass_fields__
        )
        if k.endswith("_max_age")
    }
    return {
        "command": "automata bench faults",
        "mode": "learned",
        "model": str(setup.model),
        "target_speed_mps": setup.target_speed,
        "seed": setup.seed,
        "max_decel_mps2": cfg.car.max_decel,
        "supervisor_max_ages_s": ages,
        "positions_m": {p.name: round(p.s, 2) for p in positions(route)},
        "start_m": round(position_start(route), 2),
        "vesc_recommended": setup.recommended.label,
        "vesc_firmware_default": FIRMWARE_DEFAULT.label,
        # The simulator's command-to-motion latency sits between the fake VESC and the wheels:
        # it delays the firmware's own timeout brake too, which the standstill goal ignores.
        "sim_actuation_latency_ms": round(CarParams().latency * 1e3),
        "sim_amps_per_mps2": SimConfig().amps_per_accel,
    }


def run_matrix(
    setup: MatrixSetup,
    faults: Sequence[Fault] = FAULTS,
    which: Sequence[str] = ("straight", "turn"),
    progress: Callable[[FaultRow], None] | None = None,
) -> list[FaultRow]:
    """Every fault at every position, one fresh run each, in order."""
    track = load_track(TRACK_FILE)
    route = load_route(TRACK_FILE)
    places = [p for p in positions(route) if p.name in which]
    rows = []
    for fault in faults:
        for place in places:
            row = run_fault(setup, fault, place, track, route)
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows
