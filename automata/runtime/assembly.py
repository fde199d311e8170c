"""One assembly of the onboard parts: the control step, the recorder, and how samples reach them.

`automata run` and `automata collect` (and so the wire bench, which runs them over its fake
devices) build the car's drivers and attach an assembly to them (``onboard``); the fast mode
feeds the same assembly the simulator's samples on its virtual clock. Either way an IMU
sample reaches the step (its window) and the sinks by ``Assembly.imu``, a scan or a pose the
step (what it plans from them ahead of the IMU packet) and the sinks by ``Assembly.scan`` and
``Assembly.pose``, the other sensors the sinks by ``Assembly.record``, and each step's records
are put by ``Assembly.step`` once its command is out: the wiring exists once. The sinks are
the recorder and, with ``viz.enabled``, the live view (``automata.viz.live``, shown by the
runtime once it listens). On the car, with ``lidar.republish``, every scan is also sent on to
ROS (``Assembly.republisher``, ``automata.runtime.scan_share``).
"""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Final, Literal

from automata import config as config_mod
from automata.car_inputs import CAR_INPUTS, CarInput, TableMismatch, recorded_topics
from automata.config import Config, LidarConfig
from automata.control.controller import Controller
from automata.control.step import ControlStep, StepInputs, StepResult
from automata.control.teleop import CollectStep
from automata.drivers.car_devices import CarDevices
from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan
from automata.planning.route import Route, load_route
from automata.record import schema
from automata.record.codec import Message
from automata.record.steps import Sink, record_step
from automata.record.wellknown import CarBody
from automata.record.writer import FLUSH_INTERVAL_S, QUEUE_SIZE, RecordingWriter
from automata.runtime.scan_share import ScanRepublisher
from automata.viz.live import LiveView

log = logging.getLogger("automata.runtime")  # the process's lines, one logger name as before

Mode = Literal["run", "collect"]
Sample = ImuSample | Scan | Pose | Odometry | JoystickState  # what a recorded topic carries

# The sensors' topics, all recorded on the car (the fast mode leaves the scans out).
SENSOR_TOPICS: Final = recorded_topics(CAR_INPUTS)


@dataclass(frozen=True, slots=True)
class RecorderSettings:
    """How the recording is written besides the config's ``record`` section."""

    topics: frozenset[str] = SENSOR_TOPICS  # the sensor topics kept (steps: always)
    meta: Mapping[str, str] = field(default_factory=dict)  # beside the config and the mode
    prefix: str = "automata"  # starts the file names
    rotate_seconds: float | None = None  # None: record.rotate_seconds
    queue_size: int = QUEUE_SIZE
    flush_interval: float = FLUSH_INTERVAL_S


class Assembly:
    """A control step and its sinks: the recorder (None: not recording) and the live view
    (None: not shown), fed sample by sample; what is drawn at all times (``statics``, for a
    view); on the car, the scans' republisher (None: ``lidar.republish`` off)."""

    def __init__(
        self,
        step_fn: ControlStep,
        recorder: RecordingWriter | None,
        topics: frozenset[str] = SENSOR_TOPICS,
        statics: Sequence[tuple[str, Message]] = (),
    ) -> None:
        self.step_fn = step_fn
        self.recorder = recorder
        self.statics = tuple(statics)
        self.view: LiveView | None = None
        self.republisher: ScanRepublisher | None = None
        self._topics = topics if recorder is not None else frozenset()
        self._step_sink: Sink | None = recorder

    def show(self, view: LiveView) -> None:
        """Feed ``view`` too, from the next sample on (every sensor topic and every step)."""
        self.view = view
        self._step_sink = view if self.recorder is None else _Both(self.recorder, view)

    def imu(self, sample: ImuSample) -> None:
        """An IMU sample as it arrives: into the step (before the step that reads it), put."""
        self.step_fn.imu(sample)
        self.record(schema.TOPIC_IMU, sample)

    def scan(self, scan: Scan) -> None:
        """A scan as it arrives: put, then into the step (what it plans from it, now)."""
        self.record(schema.TOPIC_SCAN, scan)
        self.step_fn.scan(scan)

    def pose(self, pose: Pose) -> None:
        """A pose as it arrives: put, then into the step (what it plans from it, now)."""
        self.record(schema.TOPIC_POSE, pose)
        self.step_fn.pose(pose)

    def record(self, topic: str, sample: Sample) -> None:
        """A sensor sample at its host stamp: recorded if its topic is kept, and shown."""
        if self.recorder is not None and topic in self._topics:
            self.recorder.put(topic, sample.t_host_ns, sample)
        if self.view is not None:
            self.view.put(topic, sample.t_host_ns, sample)

    def step(
        self, inputs: StepInputs, now_ns: int, send: Callable[[Command], None] | None = None
    ) -> StepResult:
        """One control period: its command handed to ``send`` (the VESC) the moment it is
        known, then the period put (u_B, the final command, the supervisor's state, the plan)."""
        result = self.step_fn.step(inputs, now_ns)
        if send is not None:
            send(result.final.command)
        if self._step_sink is not None:
            record_step(self._step_sink, result, now_ns)
        return result

    def attach(self, devices: CarDevices, lidar: LidarConfig | None = None) -> None:
        """Listen to the drivers' topics: those that feed the step (the IMU, the scans and the
        poses) into it, every recorded topic to the sinks (a view may be shown later), and with
        ``lidar.republish`` in ``lidar`` every scan sent on to ROS (last: after the recorder
        has it)."""
        for row in CAR_INPUTS:
            topic = devices.driver(row.name).topic
            if row.feeds_step:
                topic.add_listener(getattr(self, row.field))  # Assembly.imu, .scan, .pose
            elif row.topic is not None:
                topic.add_listener(self._recording(row.topic))
        target = None if lidar is None else lidar.republish_target
        if lidar is not None and target is not None:
            driver = devices.lidar
            self.republisher = ScanRepublisher(target, lidar, lambda: driver.params)
            driver.topic.add_listener(self.republisher.publish)
            log.info("lidar: every scan republished to %s:%d", *target)

    def close_republisher(self) -> None:
        """Close the republisher's socket (at shutdown, once the drivers have stopped)."""
        if self.republisher is not None:
            self.republisher.close()

    def _recording(self, topic: str) -> Callable[[Sample], None]:
        return functools.partial(self.record, topic)


def check_table(table: Sequence[CarInput]) -> None:
    """Raise ``TableMismatch`` unless each input of ``table`` that feeds the step has its
    method here (what ``Assembly.attach`` listens with)."""
    for row in table:
        if row.feeds_step and not callable(getattr(Assembly, row.field, None)):
            raise TableMismatch(f"Assembly has no {row.field}() for the {row.name} input")


check_table(CAR_INPUTS)


class _Both:
    """The recorder and the view as one sink: a step's records are built once for both."""

    __slots__ = ("_recorder", "_view")

    def __init__(self, recorder: RecordingWriter, view: LiveView) -> None:
        self._recorder = recorder
        self._view = view

    def put(self, topic: str, t_ns: int, message: Message) -> bool:
        """The recorder's answer (the view's False only says that nobody watches)."""
        recorded = self._recorder.put(topic, t_ns, message)
        self._view.put(topic, t_ns, message)
        return recorded


def control_step(
    cfg: Config, mode: Mode, *, seed: int | None = None, route: Route | None = None
) -> ControlStep:
    """The step of ``mode``: the controller (run) or the collector (collect: ``seed`` needed).

    ``route``: ``route.file``'s route, already loaded (default: loaded here).
    """
    if mode == "run":
        return Controller.from_config(cfg, route)  # a ConfigError without route.file
    if seed is None:
        raise ValueError("collect: the collector needs a seed (collect_seed)")
    return CollectStep(cfg, seed, route)


def drawn_statics(cfg: Config, route: Route | None) -> list[tuple[str, Message]]:
    """What Foxglove draws at all times: the laser's mount, the car's body, the route."""
    body = CarBody.of(cfg)
    statics: list[tuple[str, Message]] = [
        (schema.TOPIC_TF_STATIC, body),
        (schema.TOPIC_SCENE_CAR, body),
    ]
    if route is not None:
        statics.append((schema.TOPIC_SCENE_ROUTE, route))
    return statics


def open_recorder(
    cfg: Config,
    mode: Mode,
    settings: RecorderSettings,
    statics: Sequence[tuple[str, Message]] = (),
) -> RecordingWriter:
    """The recorder of ``record.directory``, its files starting with the config and the mode,
    and what is drawn at all times (``drawn_statics``)."""
    rec = cfg.record
    return RecordingWriter(
        rec.directory,
        config=config_mod.to_dict(cfg) | {"mode": mode} | dict(settings.meta),
        prefix=settings.prefix,
        rotate_bytes=int(rec.rotate_megabytes * 1e6),
        rotate_seconds=rec.rotate_seconds
        if settings.rotate_seconds is None
        else settings.rotate_seconds,
        queue_size=settings.queue_size,
        flush_interval=settings.flush_interval,
        statics=statics,
    )


def assemble(
    cfg: Config,
    mode: Mode,
    *,
    seed: int | None = None,
    route: Route | None = None,
    recording: RecorderSettings | None = None,
) -> Assembly:
    """The step of ``mode`` and, with ``recording``, its recorder (opened last: nothing to
    close if the step cannot be built)."""
    if route is None and cfg.route.file is not None:
        route = load_route(cfg.route.file)  # once: the step follows it, the recording draws it
    step_fn = control_step(cfg, mode, seed=seed, route=route)
    statics = drawn_statics(cfg, route)
    if recording is None:
        return Assembly(step_fn, None, statics=statics)
    recorder = open_recorder(cfg, mode, recording, statics)
    return Assembly(step_fn, recorder, recording.topics, statics)


def collect_seed(cfg: Config, seed: int | None) -> int:
    """The random driver's seed: the command line's, else ``collect.seed``, else fresh."""
    if seed is not None:
        return seed
    if cfg.collect.seed is not None:
        return cfg.collect.seed
    return int.from_bytes(os.urandom(4), "little")


def onboard(
    cfg: Config, mode: Mode, *, seed: int | None, clock: Callable[[], int]
) -> tuple[CarDevices, Assembly]:
    """The car's drivers and the assembly attached to them, recording if ``record.enabled``."""
    devices = CarDevices.from_config(cfg, clock=clock)
    if mode == "collect":
        seed = collect_seed(cfg, seed)
        log.info("collect: %s driving, seed %d", cfg.collect.drive, seed)
    assembly = assemble(
        cfg,
        mode,
        seed=seed,
        recording=RecorderSettings() if cfg.record.enabled else None,
    )
    assembly.attach(devices, cfg.lidar)
    return devices, assembly
