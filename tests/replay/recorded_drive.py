"""Recordings for the replay tests, made in-process as `automata run` makes them.

``record_drive`` drives the bench's simulator with the runtime's ``Controller`` on fast mode's
schedule (automata.bench.fast.mode) and records as the runtime does: every sample when it is
delivered (the recorder is a listener of each device topic), then each step's records right
after the step (``record_step``). With ``late_imu`` the newest two IMU samples of each control
instant are delivered after the step, stamped before it, as the VN-100 driver back-dates
packets that arrive together: a replay in log-time order would wrongly give them to the step.

``rewrite`` copies a recording, as written, leaving topics out: a recording that lacks them.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import replace
from pathlib import Path

from automata import config as config_mod
from automata.bench.fast.mode import Schedule, bench_config
from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.worlds import WORLDS, route_for, terrain_for, track_for
from automata.config import Config
from automata.control.controller import Controller
from automata.control.step import StepInputs
from automata.messages import STOP, Command, ImuSample, Odometry, Pose, Scan
from automata.record import schema
from automata.record.reader import RecordingReader, read_info
from automata.record.steps import record_step
from automata.record.writer import RecordingWriter
from automata.runtime.assembly import drawn_statics

MODELS = Path(__file__).resolve().parents[2] / "models"
LEARNED = MODELS / "backyard_learned.onnx"
ABLATION = MODELS / "backyard_ablation.onnx"
QUEUE = 1 << 20  # offline nothing may be dropped: the queue holds the whole drive


def drive_config(mode: str = "learned", model: Path | None = LEARNED) -> Config:
    cfg = bench_config()
    return replace(
        cfg,
        controller=replace(cfg.controller, mode=mode, model=model, target_speed=2.0),
        route=replace(cfg.route, file=WORLDS["backyard"].route_file),
    )


def record_drive(
    directory: Path,
    *,
    seconds: float = 6.0,
    cfg: Config | None = None,
    seed: int = 0,
    late_imu: bool = False,
    mode: str = "run",
    rotate_seconds: float = 600.0,
) -> list[Path]:
    cfg = cfg or drive_config()
    setup = WORLDS["backyard"]
    sim_cfg = SimConfig()
    sim = Simulator(
        track_for(setup.route_file, 1.0),
        terrain_for(setup.layout, 0, 1),
        seed=seed,
        car_config=cfg.car,
        config=sim_cfg,
    )
    route = route_for(setup.route_file)
    controller = Controller.from_config(cfg, route)
    schedule = Schedule.of(cfg, sim_cfg)
    h = schedule.physics_ns / 1e9
    writer = RecordingWriter(
        directory,
        config=config_mod.to_dict(cfg) | {"mode": mode},
        queue_size=QUEUE,
        rotate_seconds=rotate_seconds,
        statics=drawn_statics(cfg, route),
    )
    imu: ImuSample | None = None
    pose: Pose | None = None
    scan: Scan | None = None
    odom: Odometry | None = None
    command: Command = STOP

    def deliver(sample: ImuSample) -> None:
        nonlocal imu
        controller.window.push(sample)
        imu = sample
        writer.put(schema.TOPIC_IMU, sample.t_host_ns, sample)

    with writer:
        for ticks, due_odom, due_pose, due_scan, due_control in schedule.events():
            held: list[ImuSample] = []
            if ticks:
                # A failed turn puts the car back (the simulator's doing); the runtime is not
                # told, so neither is this controller (fast mode tells its own).
                sim.step(command, ticks * h)
                samples = sim.imu_samples()
                if late_imu and due_control:
                    samples, held = samples[:-2], samples[-2:]
                for sample in samples:
                    deliver(sample)
            if sim.time >= seconds:
                break
            now = sim.now_ns
            if due_odom:
                odom = sim.odometry()
                writer.put(schema.TOPIC_ODOM, now, odom)
            if due_pose:
                pose = sim.pose()
                writer.put(schema.TOPIC_POSE, now, pose)
            if due_scan:
                scan = sim.scan()
                writer.put(schema.TOPIC_SCAN, now, scan)
            if due_control:
                result = controller.step(StepInputs(imu, pose, scan, odom), now)
                command = result.final.command
                record_step(writer, result, now)
            for sample in held:
                deliver(sample)
    assert writer.stats.dropped == 0
    assert writer.stats.invalid == 0
    return list(writer.files)


def rewrite(
    files: list[Path],
    directory: Path,
    *,
    without: Collection[str] = (),
    config: Mapping[str, object] | None = None,
) -> list[Path]:
    """The recording again, as written, without the topics ``without`` (and another config)."""
    info = read_info(files[0])
    writer = RecordingWriter(
        directory, config=info.config if config is None else config, queue_size=QUEUE
    )
    with writer:
        for rec in RecordingReader(files, order="written"):
            if rec.topic not in without:
                writer.put(rec.topic, rec.log_time_ns, rec.message)
    return list(writer.files)
