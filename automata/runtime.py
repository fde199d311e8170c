"""The onboard process: drivers, the control loop, the recorder and the status, in one loop.

Tasks, all owned here and stopped in order:
- one per driver (a driver never raises a device error; an exception is a bug, reported and
  the driver restarted after ``DRIVER_RESTART_DELAY_S``);
- the control loop, on an absolute schedule (tick k at start + k * period; a late tick is
  counted as an overrun and the schedule skips ahead, never bunching steps); an exception in
  it brings the process down safely: brake, flush, exit non-zero, and systemd restarts us;
- the status line (and ``STATUS=`` to systemd), ``READY=1`` once every required device
  streams, and ``WATCHDOG=1`` only while the control loop keeps its schedule.
The recorder is a listener on every topic and writes on its own thread: disk never stalls
the loop. SIGINT/SIGTERM: brake to zero at max decel through the supervisor, brake the
motor, flush the recording, exit 0.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from automata import config as config_mod
from automata.config import Config
from automata.control.collect_status import CollectResult
from automata.control.controller import Controller, StepInputs, StepResult
from automata.control.latency import (
    LatencyError,
    ModelLatency,
    MotionHistory,
    MotionLog,
    estimate_latency,
    read_model_latency,
)
from automata.control.teleop import CollectStep
from automata.drivers.car_devices import CarDevices
from automata.record import schema
from automata.record.errors import RecordError
from automata.record.steps import record_step
from automata.record.writer import RecordingWriter
from automata.sdnotify import Notifier

log = logging.getLogger(__name__)

Mode = Literal["run", "collect"]

DRIVER_RESTART_DELAY_S = 1.0  # a driver that crashed on a bug: not a hot loop of tracebacks
# On SIGTERM the supervisor ramps the speed down at max decel; from 3 m/s at 6 m/s^2 that
# is 0.5 s. Past this the motor is braked regardless.
SHUTDOWN_RAMP_TIMEOUT_S = 1.5
# The control loop is healthy while its last step is younger than this many periods:
# WATCHDOG=1 stops after that, and systemd restarts a loop that hangs.
HEALTHY_STEP_PERIODS = 4
# Test hook: with AUTOMATA_TEST_HOOKS=1, SIGUSR1 stalls the control loop (it stops
# stepping without blocking the event loop), so a test can see the watchdog pings stop.
TEST_HOOKS_ENV = "AUTOMATA_TEST_HOOKS"
# The car's own latency is estimated from the last LATENCY_WINDOW_S of commands and
# measurements every LATENCY_INTERVAL_S (off the control loop, in a worker thread: tens of ms of
# numpy) and once at shutdown. A minute holds enough command changes; half a minute between
# estimates is often enough to see a change and costs well under 0.1 % of a core.
LATENCY_WINDOW_S = 60.0
LATENCY_INTERVAL_S = 30.0


class LatencyStats:
    """p50/p99 over the newest ``size`` values, in a preallocated ring."""

    def __init__(self, size: int) -> None:
        self._values = np.zeros(size)
        self._n = 0

    def add(self, value: float) -> None:
        self._values[self._n % self._values.size] = value
        self._n += 1

    def percentiles(self) -> tuple[float, float]:
        if self._n == 0:
            return math.nan, math.nan
        v = self._values[: min(self._n, self._values.size)]
        p50, p99 = np.percentile(v, (50, 99))
        return float(p50), float(p99)


@dataclass
class LoopCounters:
    steps: int = 0
    overruns: int = 0
    last_step_ns: int = 0
    last_result: StepResult | None = None


class Runtime:
    def __init__(
        self,
        cfg: Config,
        mode: Mode,
        *,
        notifier: Notifier | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
        seed: int | None = None,
    ) -> None:
        self.cfg = cfg
        self.mode = mode
        self.clock = clock
        self.notifier = notifier or Notifier.from_environ()
        self.devices = CarDevices.from_config(cfg, clock=clock)
        self.step_fn: Controller | CollectStep
        if mode == "run":
            if cfg.route.file is None:
                problem = config_mod.Problem(
                    "route.file", "required by `automata run` (the route to follow)"
                )
                raise config_mod.ConfigError([problem], cfg.source)
            self.step_fn = Controller.from_config(cfg)
            self.devices.imu.topic.add_listener(self.step_fn.window.push)
        else:
            if seed is None:
                seed = (
                    cfg.collect.seed
                    if cfg.collect.seed is not None
                    else int.from_bytes(os.urandom(4), "little")
                )
            log.info("collect: %s driving, seed %d", cfg.collect.drive, seed)
            self.step_fn = CollectStep(cfg, seed)
        # The car's latency: a ring of recent commands and measurements (see LATENCY_*).
        self.motion = MotionHistory(
            LATENCY_WINDOW_S,
            command_hz=cfg.controller.rate_hz,
            odom_hz=cfg.vesc.poll_rate_hz,
            imu_hz=cfg.imu.rate_hz,
        )
        self.devices.vesc.topic.add_listener(self.motion.odometry)
        self.devices.imu.topic.add_listener(self.motion.imu)
        self.model_latency = self._model_latency()
        if self.model_latency is not None:
            log.info("model latency %s", self.model_latency.line())
        self.period_ns = round(1e9 / cfg.controller.rate_hz)
        self.step_latency = LatencyStats(cfg.status.latency_window)
        self.jitter = LatencyStats(cfg.status.latency_window)
        self.counters = LoopCounters()
        self.recorder = self._make_recorder()
        self._shutdown = asyncio.Event()
        self._unstalled = asyncio.Event()
        self._unstalled.set()
        self._ready_sent = False
        # READY=1 as soon as the last required device delivers, not at the next status line.
        for name, driver in self.devices.items():
            if name in self.devices.required:
                driver.topic.add_listener(self._check_ready)

    # --- wiring ---------------------------------------------------------------------------

    def _make_recorder(self) -> RecordingWriter | None:
        rec = self.cfg.record
        if not rec.enabled:
            return None
        writer = RecordingWriter(
            rec.directory,
            config=config_mod.to_dict(self.cfg) | {"mode": self.mode},
            rotate_bytes=int(rec.rotate_megabytes * 1e6),
            rotate_seconds=rec.rotate_seconds,
        )
        d = self.devices
        for topic_name, topic in (
            (schema.TOPIC_IMU, d.imu.topic),
            (schema.TOPIC_SCAN, d.lidar.topic),
            (schema.TOPIC_POSE, d.localization.topic),
            (schema.TOPIC_ODOM, d.vesc.topic),
            (schema.TOPIC_JOYSTICK, d.joystick.topic),
        ):
            topic.add_listener(_recording_listener(writer, topic_name))
        return writer

    def _model_latency(self) -> ModelLatency | None:
        if not isinstance(self.step_fn, Controller) or self.step_fn.policy.model is None:
            return None
        model = self.step_fn.policy.model
        return read_model_latency(model.path, model.metadata)

    def latency_line(self, history: MotionLog | None = None) -> str:
        """The car's latency over the last LATENCY_WINDOW_S beside the model's.

        ``history``: a copy of the rings (``self.motion.log()``, taken on the loop's thread);
        given one, this may run in any thread.
        """
        # Driving itself, the car closes a loop (the controller answers the motion it sees,
        # so commands follow the motion as well as lead it), which biases the estimate; under
        # the operator or the random driver it does not.
        loop = " (closed loop)" if self.mode == "run" else ""
        try:
            car = estimate_latency([self.motion.log() if history is None else history])
            text = f"car{loop} {car.line()}"
        except LatencyError as e:
            text = f"car{loop} not measured: {e}"
        if self.model_latency is not None:
            text += f" | model {self.model_latency.line()}"
        return text

    async def _latency_loop(self) -> None:
        while True:
            await asyncio.sleep(LATENCY_INTERVAL_S)
            line = await asyncio.to_thread(self.latency_line, self.motion.log())
            if "not measured" not in line.split("|")[0]:  # parked: no line every half minute
                log.info("latency: %s", line)

    def request_shutdown(self) -> None:
        self._shutdown.set()

    # --- the process ----------------------------------------------------------------------

    async def run(self) -> int:
        """Run until SIGINT/SIGTERM (exit 0) or a control-loop failure (exit 1)."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.request_shutdown)
        if os.environ.get(TEST_HOOKS_ENV) == "1":
            loop.add_signal_handler(signal.SIGUSR1, self._toggle_stall)
        if not self.cfg.supervisor.require_deadman:
            log.warning(
                "*** supervisor.require_deadman is false: the car drives with nobody "
                "holding the deadman. BENCH ONLY. ***"
            )
        for warning in config_mod.warnings(self.cfg):  # what `check-config` warns about
            log.warning("config: %s", warning)
        # The VESC's task too: its run() returns once stop() has braked it at shutdown.
        drivers = [
            asyncio.create_task(self._keep_driver(name, driver), name=f"driver-{name}")
            for name, driver in self.devices.items()
        ]
        control = asyncio.create_task(self._control_loop(), name="control")
        status = asyncio.create_task(self._status_loop(), name="status")
        watchdog = asyncio.create_task(self._watchdog_loop(), name="watchdog")
        latency = asyncio.create_task(self._latency_loop(), name="latency")
        shutdown = asyncio.create_task(self._shutdown.wait(), name="shutdown-wait")
        for helper in (status, watchdog, latency):
            helper.add_done_callback(_report_failure)
        status_code = 0
        try:
            await asyncio.wait({control, shutdown}, return_when=asyncio.FIRST_COMPLETED)
            if not control.done():
                self.notifier.stopping("stopping: signal")
                # The loop steps on with shutdown set: the supervisor ramps to zero.
                # asyncio.wait, not wait_for (which can lose a cancel on 3.10/3.11), and
                # watching the loop itself: a failure during the ramp must not go unseen.
                ramp = asyncio.ensure_future(self._stopped_moving())
                await asyncio.wait(
                    {control, ramp},
                    timeout=SHUTDOWN_RAMP_TIMEOUT_S,
                    return_when=asyncio.FIRST_COMPLETED,
                )
                ramp.cancel()
            if control.done() and not control.cancelled() and control.exception() is not None:
                exc = control.exception()
                log.critical("control loop failed: %r; braking and exiting", exc, exc_info=exc)
                self.notifier.stopping("stopping: control loop failed")
                status_code = 1
        finally:
            for t in (control, status, watchdog, latency, shutdown):
                t.cancel()
            await self.devices.vesc.stop()  # brake, then silence: the firmware releases
            for t in drivers:
                t.cancel()
            await asyncio.gather(
                control,
                status,
                watchdog,
                latency,
                shutdown,
                *drivers,
                return_exceptions=True,
            )
            log.info("latency at shutdown: %s", self.latency_line())
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
                loop.remove_signal_handler(sig)
            try:
                if self.recorder is not None:
                    await asyncio.to_thread(self.recorder.close)
            except RecordError as e:
                log.error("the recording could not be finished: %s", e)
                status_code = 1
            finally:
                self.notifier.close()
                log.info("stopped (exit %d)", status_code)
        return status_code

    async def _stopped_moving(self) -> None:
        while True:
            last = self.counters.last_result
            if last is not None and last.final.command.speed == 0.0 and self._shutdown.is_set():
                return
            await asyncio.sleep(self.period_ns / 1e9)

    async def _keep_driver(self, name: str, driver: Any) -> None:
        while True:
            try:
                await driver.run()
                return
            except Exception:  # a bug in a driver: report it, restart the driver
                log.exception(
                    "driver %s crashed; restarting in %.1f s", name, DRIVER_RESTART_DELAY_S
                )
                driver.health.record_error("crash")
                await asyncio.sleep(DRIVER_RESTART_DELAY_S)

    # --- the control loop -----------------------------------------------------------------

    def inputs(self) -> StepInputs:
        d = self.devices
        return StepInputs(
            imu=d.imu.topic.latest,
            pose=d.localization.topic.latest,
            scan=d.lidar.topic.latest,
            odometry=d.vesc.topic.latest,
            joystick=d.joystick.topic.latest,
            heartbeat=d.heartbeat.topic.latest,
            shutdown=self._shutdown.is_set(),
        )

    async def _control_loop(self) -> None:
        period = self.period_ns
        start = self.clock()
        k = 0
        while True:
            k += 1
            due = start + k * period
            delay = due - self.clock()
            if delay > 0:
                await asyncio.sleep(delay / 1e9)
            else:
                missed = (-delay) // period
                if missed:
                    self.counters.overruns += missed
                    k += missed
                    due += missed * period
                await asyncio.sleep(0)  # let the drivers run even when we are late
            await self._unstalled.wait()
            t0 = self.clock()
            self.jitter.add((t0 - due) / 1e6)
            self.step_once(t0)
            self.step_latency.add((self.clock() - t0) / 1e6)

    def step_once(self, now_ns: int) -> StepResult:
        result = self.step_fn.step(self.inputs(), now_ns)
        cmd = result.final.command
        self.devices.vesc.set_command(cmd.speed, cmd.curvature)
        self.motion.command(now_ns, cmd.speed, cmd.curvature)
        self.counters.steps += 1
        self.counters.last_step_ns = now_ns
        self.counters.last_result = result
        if self.recorder is not None:
            record_step(self.recorder, result, now_ns)
        return result

    def _toggle_stall(self) -> None:
        if self._unstalled.is_set():
            self._unstalled.clear()
        else:
            self._unstalled.set()
        log.warning(
            "test hook: control loop %s", "resumed" if self._unstalled.is_set() else "stalled"
        )

    # --- status, readiness, watchdog ------------------------------------------------------

    def loop_healthy(self, now_ns: int) -> bool:
        last = self.counters.last_step_ns
        return last > 0 and now_ns - last < HEALTHY_STEP_PERIODS * self.period_ns

    def devices_ready(self, now_ns: int) -> bool:
        for name, driver in self.devices.items():
            if name in self.devices.required:
                h = driver.health
                if not h.connected or h.messages == 0:
                    return False
        return True

    def status_line(self, now_ns: int) -> str:
        last = self.counters.last_result
        state = "starting" if last is None else last.final.state.value
        reasons = (
            ""
            if last is None or not last.final.reasons
            else (" (" + ",".join(r.value for r in last.final.reasons) + ")")
        )
        p50, p99 = self.step_latency.percentiles()
        _, jitter_p99 = self.jitter.percentiles()
        devices = " | ".join(d.health.snapshot(now_ns).line() for _, d in self.devices.items())
        extra = ""
        if isinstance(self.step_fn, Controller):
            pc = self.step_fn.policy.counters()
            extra = (
                f" | {self.cfg.controller.mode} model {pc.model} fallback "
                f"{pc.not_ready + pc.non_finite + pc.out_of_range}{pc.blend_line()}"
            )
        elif isinstance(self.step_fn, CollectStep) and self.step_fn.counters is not None:
            status = last.collect if isinstance(last, CollectResult) else None
            events = () if status is None else status.events
            now = f" ({','.join(e.value for e in events)})" if events else ""
            extra = f" | {self.cfg.collect.drive}{now}: {self.step_fn.counters.line()}"
        return (
            f"{self.mode} {state}{reasons} | {devices} | step p50 {p50:.2f}ms p99 {p99:.2f}ms "
            f"jitter p99 {jitter_p99:.2f}ms overruns {self.counters.overruns}{extra}"
        )

    def stats(self) -> dict[str, float | int | None]:
        """The control loop's figures over the last ``status.latency_window`` steps (ms).

        Step: the compute time of one step; jitter: how late a step started after its tick.
        """
        step_p50, step_p99 = self.step_latency.percentiles()
        jitter_p50, jitter_p99 = self.jitter.percentiles()
        figures = {
            "step_p50_ms": step_p50,
            "step_p99_ms": step_p99,
            "jitter_p50_ms": jitter_p50,
            "jitter_p99_ms": jitter_p99,
        }
        return {
            "steps": self.counters.steps,
            "overruns": self.counters.overruns,
            "window": self.cfg.status.latency_window,
            **{k: (v if math.isfinite(v) else None) for k, v in figures.items()},
        }

    async def _status_loop(self) -> None:
        interval = self.cfg.status.interval
        while True:
            await asyncio.sleep(interval)
            now = self.clock()
            line = self.status_line(now)
            log.info("%s", line)
            self.notifier.status(line)

    def _check_ready(self, sample: object) -> None:
        """A listener on each required device: READY=1 with the sample that completes the set."""
        if self._ready_sent or not self.devices_ready(self.clock()):
            return
        self._ready_sent = True
        self.notifier.ready("all required devices streaming")
        log.info("ready: all required devices streaming")

    async def _watchdog_loop(self) -> None:
        interval = self.notifier.watchdog_interval
        if interval is None:
            return
        while True:
            await asyncio.sleep(interval)
            if self.loop_healthy(self.clock()):
                self.notifier.watchdog()


def _report_failure(task: asyncio.Task[None]) -> None:
    """A status or watchdog task that died on a bug says so (the watchdog then lapses)."""
    if not task.cancelled() and task.exception() is not None:
        log.error("task %s failed", task.get_name(), exc_info=task.exception())


def _recording_listener(writer: RecordingWriter, topic: str) -> Callable[[Any], None]:
    def put(sample: Any) -> None:
        writer.put(topic, sample.t_host_ns, sample)

    return put


def install_event_loop_policy() -> None:
    """uvloop when installed (lower latency on the Jetson), plain asyncio otherwise."""
    try:
        import uvloop
    except ImportError:
        return
    asyncio.set_event_loop_policy(uvloop.EventLoopPolicy())
