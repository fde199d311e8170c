"""The fault matrix: the real `automata run` on the wire-mode mocked car, one fault per run.

Each run starts a fresh mocked car (the terrain simulator behind every fake device, the
wire harness of ``automata.bench.wire.bench``) and a fresh ``automata run`` process: learned mode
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
``analysis.analyse`` turns the wire's command log and the simulator's states into the
row.
"""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from automata import config as config_mod
from automata.bench.faults.analysis import Expect, FaultRow, Goals, Observed, analyse, no_data
from automata.bench.faults.models import nan_model
from automata.bench.faults.operator import (
    FIRMWARE_DEFAULT,
    MatrixSetup,
    Run,
    VescSetting,
    follow,
    reach,
)
from automata.bench.faults.scenarios import FAULTS, Fault
from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import backyard
from automata.bench.sim.track import Position, Track, load_track, positions
from automata.bench.wire.bench import RuntimeProcess, Wire, WireThread
from automata.bench.wire.car import Car, CarError
from automata.bench.wire.sim_world import SimWorld
from automata.bench.worlds import CARROT_DISTANCE, WORLDS
from automata.config import Config
from automata.planning.route import Route, load_route

__all__ = ["fault_title", "matrix_header", "position_start", "run_fault", "run_matrix"]

# The planner drives the bench's corridor with its carrot 1.3 m ahead (worlds'
# CARROT_DISTANCE), on the backyard track as `make bench` does.
TRACK_FILE = WORLDS["backyard"].route_file
# The car starts at rest this far before the straight's middle: enough to reach 2.5 m/s
# (0.5 m at 6 m/s^2, plus the motor's lag) and to fill the 0.5 s IMU window on the way.
LEAD_M = 3.0
PRE_FAULT_S = 1.0  # of the wire's log kept before the fault (the speed it had)
# The simulator's stuck rule (2 s under 0.1 m/s: a failure, the car put back after the
# nearest turn) is for laps; here the car stands on purpose, while the process starts and
# while a fault holds. Walls touched are still failures.
STUCK_OFF_S = 3600.0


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
) -> Iterator[Run]:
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
        run = Run(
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


def _save_logs(run: Run) -> None:
    for k, proc in enumerate(run.processes):
        (run.directory / f"automata-{k}.log").write_text(proc.output + "\n", encoding="utf-8")


def _goals(run: Run) -> Goals:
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


def run_fault(
    setup: MatrixSetup, fault: Fault, position: Position, track: Track, route: Route
) -> FaultRow:
    """One run of ``fault`` at ``position``: its row (a 'no data' row if it could not finish)."""
    title = fault_title(fault, setup)
    try:
        with _mocked_car(setup, fault, position, track, route) as run:
            run.start_process()
            run.first_press(run.wait_ready())
            reach(run, position, track.length)
            run.mark = run.car.proc.status_mark()
            run.t_fault_ns = fault.inject(run)
            follow(run)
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
    from automata.bench.sim.car_model import CarParams
    from automata.bench.sim.simulator import SimConfig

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
