"""Fast mode: the runtime's control step drives the simulator on its virtual clock, in-process.

``run_lap`` drives one lap of a track with the controller the runtime builds (a fresh
``Controller.from_config`` per lap) and its very ``Controller.step`` (route, baseline, IKD
policy, supervisor); ``run_collection`` drives the data collection with the runtime's
``CollectStep`` (the paper's random driver in a wall-free field, or a user's collection on a
walled track), recorded by the runtime's recorder. Both through the runtime's ``Assembly``
(automata.runtime.assembly): the same IMU feed, recording and step records as on the car.
Nothing waits for a wall clock: the simulator is stepped from one sensor or control instant to
the next, so a run is deterministic for its seed and many times faster than real time.

The schedule is the car's: IMU samples at 200 Hz (into the step by ``Assembly.imu``, the
runtime's listener), LiDAR scans and localization poses at 40 Hz, VESC telemetry at the
configured poll rate (50 Hz), the control step at ``controller.rate_hz`` (40 Hz). The final
command goes to ``Simulator.step`` at every instant, as the VESC driver resends it. A failure
(wall touched, or stuck) makes the simulator put the car back after the blamed turn; the
controller's tracker is then told (``Controller.restart_lap``) to find the car afresh.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Final

import numpy as np
import numpy.typing as npt

from automata import config as config_mod
from automata.bench.sim.car_model import CarState
from automata.bench.sim.failures import COLLECT_STUCK_S, Failure
from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import BACKYARD
from automata.bench.sim.track import Track
from automata.bench.sim.wheel_slip import WheelSlipParams
from automata.bench.worlds import WORLDS, CollectDrive, TrackName, route_for, terrain_for, track_for
from automata.config import Config, with_target_speed
from automata.control.collect_status import CollectCounters
from automata.control.controller import Controller
from automata.control.ikd import Mode
from automata.control.step import StepInputs, StepResult
from automata.control.teleop import CollectStep
from automata.messages import STOP, Command, ImuSample, Odometry, Pose, Scan
from automata.record import schema
from automata.runtime.assembly import Assembly, RecorderSettings, drawn_statics, open_recorder

SCAN_HZ: Final = 40  # the UST-10LX sweeps at 40 Hz
POSE_HZ: Final = 40  # the localizer's output rate on the car
# A lap that takes this many times its length at the target speed (plus the slack) is not
# going to end: the run stops and the lap is reported incomplete.
LAP_TIME_FACTOR: Final = 4.0
LAP_TIME_SLACK_S: Final = 20.0
TRACE_EVERY: Final = 4  # control steps between trajectory points (10 Hz at 40 Hz)
# The recorder's queue is bounded and put() never blocks; collection outruns the writer thread
# by far, so the producer waits for the thread whenever a quarter of the queue is taken.
_RECORD_QUEUE: Final = 1 << 16
_RECORD_BACKLOG: Final = _RECORD_QUEUE // 4
_RECORD_WAIT_S: Final = 30.0  # the writer drains 16 000 records in well under a second
_RECORD_FLUSH_S: Final = 0.05  # chunk flush interval while collecting: short waits above
# Scans are computed for the collision checks but not recorded (run_collection).
_COLLECT_TOPICS: Final = frozenset({schema.TOPIC_IMU, schema.TOPIC_POSE, schema.TOPIC_ODOM})


class FastModeError(RuntimeError):
    """A fast-mode run that cannot go on (a schedule that does not fit the physics clock)."""


def bench_config(**overrides: object) -> Config:
    """The shipped bench config (``automata/configs/bench.yaml``) with dotted-key overrides."""
    if not overrides:
        return _shipped_bench_config()
    return config_mod.load(config_mod.shipped("bench"), overrides=overrides)


@functools.lru_cache(maxsize=1)
def _shipped_bench_config() -> Config:
    return config_mod.load(config_mod.shipped("bench"))


@dataclass(frozen=True, slots=True)
class FailureRecord:
    """One failure in a lap: which turn it was blamed on, what happened, when and where."""

    turn: str
    kind: str
    t: float  # s since the start of the lap
    x: float
    y: float

    @staticmethod
    def of(f: Failure, start_ns: int) -> FailureRecord:
        return FailureRecord(f.turn, f.kind, (f.t_ns - start_ns) / 1e9, f.x, f.y)


@dataclass(frozen=True, slots=True, eq=False)
class LapResult:
    """One lap: its setting, failures, cross-track error and a 10 Hz trace of the true path."""

    track: str
    mode: str  # the controller: LapSpec.label, or its mode
    speed: float
    trial: int
    seed: int
    completed: bool  # the lap's length was covered before the time limit
    sim_seconds: float
    failures: tuple[FailureRecord, ...]
    cross_track_mean: float  # m, mean |offset| of the true position from the path per step
    cross_track_max: float
    model_share: float  # control steps whose command came from the model (0 for baseline)
    # (n, 2) x, y of the base at 10 Hz; a row of NaN where the car was put back after a failure
    trace: npt.NDArray[np.float32] = field(repr=False)
    # An ensemble's mean baseline weight over its model steps (uncertainty_blend); NaN for a
    # plain model or the baseline.
    blend_mean: float = math.nan
    # The pace, means over the lap's control steps (m/s): the simulator's true ground speed,
    # the plan's (u_B, the time-optimal speed on the chosen arc; NaN before the first pose) and
    # what went to the VESC. A controller that fails fewer turns by driving slower than the
    # plan shows it here.
    ground_speed_mean: float = math.nan
    plan_speed_mean: float = math.nan
    command_speed_mean: float = math.nan
    # m along the path the car drove itself (Simulator.driven), and the path's length
    driven: float = math.nan
    track_length: float = math.nan

    @property
    def failed_turns(self) -> frozenset[str]:
        """Turns that failed at least once in this lap (a trial of a turn fails or not)."""
        return frozenset(f.turn for f in self.failures)

    @property
    def pace(self) -> float:
        """The pace the car drove, m/s along the path: its own progress over the lap's time.

        A failure puts the car back past the turn it failed, which shortens the lap itself: a
        controller that fails often would lap faster than one that drives every turn. Its own
        progress leaves those jumps out, and the time keeps what the failures cost (the wait
        before a stuck car is declared stuck, the start from rest)."""
        return self.driven / self.sim_seconds if self.sim_seconds > 0.0 else math.nan

    @property
    def lap_time(self) -> float:
        """s a whole lap takes at this lap's pace (the track's length over ``pace``): the
        lap's own time when it had no failure, and comparable between controllers when it had."""
        pace = self.pace
        return self.track_length / pace if pace > 0.0 else math.nan

    @property
    def speed_held(self) -> float:
        """The achieved ground speed as a share of the plan's (1: the car drove the plan's
        pace; the baseline falls short only by the car's lag)."""
        if not self.plan_speed_mean > 0.0:
            return math.nan
        return self.ground_speed_mean / self.plan_speed_mean


@dataclass(frozen=True, slots=True)
class Schedule:
    """Sensor and control periods in physics steps (each rate must divide the physics rate)."""

    physics_ns: int
    control: int
    odometry: int
    scan: int
    pose: int

    @staticmethod
    def of(cfg: Config, sim: SimConfig) -> Schedule:
        def ticks(name: str, hz: float) -> int:
            n = sim.physics_hz / hz
            if abs(n - round(n)) > 1e-9 or round(n) < 1:
                raise FastModeError(
                    f"{name} at {hz:g} Hz is not a whole number of "
                    f"{sim.physics_hz} Hz physics steps"
                )
            return round(n)

        return Schedule(
            physics_ns=1_000_000_000 // sim.physics_hz,
            control=ticks("controller.rate_hz", cfg.controller.rate_hz),
            odometry=ticks("vesc.poll_rate_hz", cfg.vesc.poll_rate_hz),
            scan=ticks("the LiDAR", SCAN_HZ),
            pose=ticks("localization", POSE_HZ),
        )

    def events(self) -> Iterator[tuple[int, bool, bool, bool, bool]]:
        """(physics steps to the next instant, odometry, pose, scan, control due there), forever.

        The first instant is t = 0 itself (0 steps), where every reading and a first control
        step happen, as when the runtime starts with all devices streaming.
        """
        periods = (self.odometry, self.pose, self.scan, self.control)
        tick = 0
        yield 0, True, True, True, True
        while True:
            nxt = min((tick // p + 1) * p for p in periods)
            due = tuple(nxt % p == 0 for p in periods)
            yield nxt - tick, due[0], due[1], due[2], due[3]
            tick = nxt


@dataclass(frozen=True, slots=True)
class LapSpec:
    """One seeded lap: the track, the controller and its target speed, the trial's seeds.

    ``terrain_seed`` fixes the terrain's smooth field. ``trial`` (0, 1, ...) numbers the laps
    of a setting: lap ``trial`` has the terrain jitter (the reshuffled leaves) of lap
    ``trial + 1``, lap 0's being the one the training data is collected on. ``seed`` seeds the
    car's and the sensors' noise.
    """

    track: TrackName
    mode: Mode
    speed: float
    trial: int
    seed: int
    terrain_seed: int = 0
    model: Path | None = None
    corridor_width: float = 1.0
    carrot_distance: float | None = None  # None: the bench config's
    sim: SimConfig = field(default_factory=SimConfig)
    # The controller's name in the tables (LapResult.mode) when not the mode's: a mode driven
    # with another model, e.g. "hall_learned" (the learned mode, the hall's own model).
    label: str | None = None


def lap_config(spec: LapSpec, base: Config | None = None) -> Config:
    """The run config of a lap: the bench config with the lap's mode, model, speed and route."""
    cfg = base or bench_config()
    setup = WORLDS[spec.track]
    controller = replace(cfg.controller, mode=spec.mode, model=spec.model)
    if spec.carrot_distance is not None:
        controller = replace(controller, carrot_distance=spec.carrot_distance)
    cfg = replace(cfg, controller=controller, route=replace(cfg.route, file=setup.route_file))
    return with_target_speed(cfg, spec.speed)


def run_lap(
    spec: LapSpec,
    *,
    base: Config | None = None,
    observe: Callable[[StepResult, CarState], None] | None = None,
) -> LapResult:
    """Drive one lap from rest at the start line; see the module docstring for the schedule.

    ``observe`` is called after every control step with its result and the car's true state
    (how a benchmark reads the plan, the policy's and the sent command against the motion).
    """
    cfg = lap_config(spec, base)
    setup = WORLDS[spec.track]
    track = track_for(setup.route_file, spec.corridor_width)
    terrain = terrain_for(setup.layout, spec.terrain_seed, spec.trial + 1)
    sim = Simulator(track, terrain, seed=spec.seed, car_config=cfg.car, config=spec.sim)
    controller = Controller.from_config(cfg, route_for(setup.route_file))
    assembly = Assembly(controller, recorder=None)  # a lap is not recorded
    before = controller.policy.counters().model

    schedule = Schedule.of(cfg, spec.sim)
    h = schedule.physics_ns / 1e9
    max_ticks = max(1, math.floor(0.1 / h + 1e-9))  # Simulator.step takes at most 0.1 s
    target = sim.distance + track.length
    deadline = LAP_TIME_FACTOR * track.length / max(spec.speed, 0.1) + LAP_TIME_SLACK_S
    start_ns = sim.now_ns

    imu: ImuSample | None = None
    pose: Pose | None = None
    scan: Scan | None = None
    odom: Odometry | None = None
    command: Command = STOP
    failures: list[FailureRecord] = []
    offsets: list[float] = []
    trace: list[tuple[float, float]] = []
    ground_speeds: list[float] = []
    plan_speeds: list[float] = []
    command_speeds: list[float] = []
    steps = 0
    for ticks, due_odom, due_pose, due_scan, due_control in schedule.events():
        while ticks > 0:
            n = min(ticks, max_ticks)
            ticks -= n
            for f in sim.step(command, n * h):
                failures.append(FailureRecord.of(f, start_ns))
                controller.restart_lap()
                trace += [(f.x, f.y), (math.nan, math.nan)]  # the car was carried away
            for sample in sim.imu_samples():
                assembly.imu(sample)
                imu = sample
        if sim.distance >= target or sim.time >= deadline:
            break
        if due_odom:
            odom = sim.odometry()
        if due_pose:
            pose = sim.pose()
            assembly.pose(pose)
        if due_scan:
            scan = sim.scan()
            assembly.scan(scan)
        if due_control:
            result = assembly.step(StepInputs(imu, pose, scan, odom), sim.now_ns)
            command = result.final.command
            ground_speeds.append(sim.state.speed)
            command_speeds.append(command.speed)
            if result.decision is not None:
                plan_speeds.append(result.decision.command.speed)
            if observe is not None:
                observe(result, sim.state)
            loc = sim.location
            if loc is not None:
                offsets.append(abs(loc.offset))
            if steps % TRACE_EVERY == 0:
                trace.append((sim.state.x, sim.state.y))
            steps += 1
    counters = controller.policy.counters()
    model_steps = counters.model - before
    return LapResult(
        track=spec.track,
        mode=spec.mode if spec.label is None else spec.label,
        speed=spec.speed,
        trial=spec.trial,
        seed=spec.seed,
        completed=sim.distance >= target,
        sim_seconds=sim.time,
        failures=tuple(failures),
        cross_track_mean=float(np.mean(offsets)) if offsets else math.nan,
        cross_track_max=float(np.max(offsets)) if offsets else math.nan,
        model_share=model_steps / steps if steps else 0.0,
        blend_mean=counters.blend_mean if counters.blending else math.nan,
        trace=np.asarray(trace, dtype=np.float32).reshape(-1, 2),
        ground_speed_mean=_mean(ground_speeds),
        plan_speed_mean=_mean(plan_speeds),
        command_speed_mean=_mean(command_speeds),
        driven=sim.driven,
        track_length=track.length,
    )


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


@dataclass(frozen=True, slots=True)
class CollectionResult:
    """What ``run_collection`` wrote: the recording's files and its record counts."""

    files: tuple[Path, ...]
    sim_seconds: float
    commands: int
    imu_samples: int
    dropped: int  # records the writer could not take (0 unless the disk failed)
    track: str | None = None  # None: the wall-free field
    drive: str = "random"
    # On a track: every wall touched (and every stuck car), each followed by a restart.
    failures: tuple[FailureRecord, ...] = ()
    counters: CollectCounters | None = None  # the collector's interventions

    @property
    def collisions(self) -> int:
        """Times the body touched a wall."""
        return sum(1 for f in self.failures if f.kind == "collision")


def collection_config(
    cfg: Config,
    *,
    seed: int,
    out_dir: Path,
    drive: CollectDrive = "random",
    track: TrackName | None = None,
    carrot_distance: float | None = None,
) -> Config:
    """The config a fast-mode collection runs: the drive and, on a track, its route.

    In the wall-free field (no track) there is no route, so no geofence: the random driver
    alone, as the shipped models were collected, with its collision check on the field's
    empty scans.
    """
    if track is None and drive != "random":
        raise ValueError(f"drive={drive!r} needs a track (the route to follow)")
    route = replace(cfg.route, file=None if track is None else WORLDS[track].route_file)
    controller = cfg.controller
    if carrot_distance is not None:
        controller = replace(controller, carrot_distance=carrot_distance)
    supervisor = cfg.supervisor
    if track is None:
        # Nothing within the LiDAR's 30 m in the field: every beam fails, which the blindness
        # check would call blind. There is nothing to be blind to, so it is off here.
        supervisor = replace(supervisor, lidar_blind_fraction=1.0)
    return replace(
        cfg,
        collect=replace(cfg.collect, drive=drive, seed=seed),
        route=route,
        controller=controller,
        supervisor=supervisor,
        record=replace(cfg.record, directory=out_dir),
    )


def run_collection(
    out_dir: Path,
    *,
    minutes: float,
    seed: int,
    terrain_seed: int = 0,
    base: Config | None = None,
    prefix: str = "collect",
    progress: Callable[[float], None] | None = None,
    drive: CollectDrive = "random",
    track: TrackName | None = None,
    corridor_width: float = 1.0,
    carrot_distance: float | None = None,
    wheel_slip: WheelSlipParams | None = None,
    on_odometry: Callable[[Simulator], None] | None = None,
) -> CollectionResult:
    """The paper's data collection: ``minutes`` of ``drive`` through the runtime's collect step.

    Without ``track`` (the default, how the shipped models were collected) the random driver
    drives free over the backyard terrain: no walls, the terrain map repeats beyond its
    bounds. With ``track`` the car collects as a user must: on that track, between its walls
    (``corridor_width`` wide), on its terrain (lap 0's jitter throughout, the one the
    experiment's laps never drive), with ``drive`` random (collision check and geofence) or
    route (the baseline with random speeds and curvature perturbations; ``carrot_distance``
    overrides the config's). A wall touched is a failure: recorded in the result, and the car
    is put back on the path after the blamed turn, as in the laps.

    Either way through the runtime's ``CollectStep`` and its supervisor, recorded like
    ``automata collect`` records: IMU, odometry, poses, the final command (and u_B on the
    route), the supervisor's and the collector's state, all at their car rates. Scans are
    computed for the collision checks but not recorded: the training box does not read them
    and they would be most of the file. ``prefix`` starts the file names (the training box
    orders sessions by name). ``progress`` is called with the simulated seconds done, about
    once a second of them. ``wheel_slip`` lets the reported wheels slip (``SimConfig``; off,
    as the shipped models' data were recorded); ``on_odometry`` is called with the simulator at
    every odometry reading, e.g. to log the true ground speed beside the recording.
    """
    cfg = collection_config(
        base or bench_config(),
        seed=seed,
        out_dir=out_dir,
        drive=drive,
        track=track,
        carrot_distance=carrot_distance,
    )
    walls: Track | None = None
    if track is None:
        sim_cfg = SimConfig()
        terrain = terrain_for(BACKYARD, terrain_seed, 0)
        route = None
    else:
        setup = WORLDS[track]
        walls = track_for(setup.route_file, corridor_width)
        # The training data keep lap 0's terrain jitter however many laps they drive.
        sim_cfg = SimConfig(jitter_per_lap=False, stuck_seconds=COLLECT_STUCK_S)
        terrain = terrain_for(setup.layout, terrain_seed, 0)
        route = route_for(setup.route_file)
    if wheel_slip is not None:
        sim_cfg = replace(sim_cfg, wheel_slip=wheel_slip)
    schedule = Schedule.of(cfg, sim_cfg)
    if walls is None:
        # As the shipped models' data were made: the simulator's own default car.
        sim = Simulator(None, terrain, seed=seed, config=sim_cfg)
    else:
        sim = Simulator(walls, terrain, seed=seed, car_config=cfg.car, config=sim_cfg)
    step_fn = CollectStep(cfg, seed, route)
    settings = RecorderSettings(
        topics=_COLLECT_TOPICS,
        meta={"bench": "fast"},
        prefix=prefix,
        rotate_seconds=max(cfg.record.rotate_seconds, minutes * 60.0 + 60.0),
        queue_size=_RECORD_QUEUE,
        flush_interval=_RECORD_FLUSH_S,
    )
    writer = open_recorder(cfg, "collect", settings, drawn_statics(cfg, route))
    assembly = Assembly(step_fn, writer, settings.topics)
    h = schedule.physics_ns / 1e9
    end = minutes * 60.0
    start_ns = sim.now_ns
    imu: ImuSample | None = None
    odom: Odometry | None = None
    pose: Pose | None = None
    scan: Scan | None = None
    command: Command = STOP
    failures: list[FailureRecord] = []
    commands = imus = 0
    next_report = 1.0
    try:
        for ticks, due_odom, due_pose, due_scan, due_control in schedule.events():
            if ticks:
                for f in sim.step(command, ticks * h):
                    failures.append(FailureRecord.of(f, start_ns))
                    step_fn.restart()
                for sample in sim.imu_samples():
                    assembly.imu(sample)
                    imu = sample
                    imus += 1
            if sim.time >= end:
                break
            now = sim.now_ns
            if due_odom:
                odom = sim.odometry()  # stamped now, as the pose
                assembly.record(schema.TOPIC_ODOM, odom)
                if on_odometry is not None:
                    on_odometry(sim)
            if due_pose:
                pose = sim.pose()
                assembly.pose(pose)
            if due_scan:
                scan = sim.scan()
                assembly.scan(scan)
            if due_control:
                inputs = StepInputs(imu=imu, pose=pose, scan=scan, odometry=odom)
                result = assembly.step(inputs, now)
                command = result.final.command
                commands += 1
                stats = writer.stats
                if stats.enqueued - stats.written - stats.invalid > _RECORD_BACKLOG:
                    writer.wait_flushed(now - 1, _RECORD_WAIT_S)
            if progress is not None and sim.time >= next_report:
                progress(sim.time)
                next_report += 1.0
    finally:
        writer.close()
    if progress is not None:
        progress(sim.time)
    return CollectionResult(
        files=tuple(writer.files),
        sim_seconds=sim.time,
        commands=commands,
        imu_samples=imus,
        dropped=writer.stats.dropped,
        track=track,
        drive=drive,
        failures=tuple(failures),
        counters=step_fn.counters,
    )
