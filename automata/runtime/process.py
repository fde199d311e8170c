"""The onboard process: its tasks, the control loop and the lifecycle.

What it runs is put together by ``automata.runtime.assembly.onboard`` (the drivers, the
control step, the recorder); this module owns the tasks and stops them in order:
- one per driver (``tasks.keep_driver``: a driver never raises a device error; an exception
  is a bug, reported and the driver restarted);
- the control loop, clocked by the IMU (``pacing.Heartbeat``: the step runs when the packet
  that completes its period arrives, and a timer on an absolute schedule takes over when it
  is late, so the supervisor runs when the IMU stalls; late periods are counted as overruns,
  never bunched); each command goes to the VESC in the step's own loop iteration; an
  exception in the loop brings the process down safely: brake, flush, exit non-zero, and
  systemd restarts us;
- the status (``status.StatusSnapshot``): its line in the journal and as ``STATUS=`` to
  systemd, and with ``status_file`` a JSON line of it in that file for the benches and tools;
  ``READY=1`` once every required device streams, and ``WATCHDOG=1`` only while the control
  loop keeps its schedule (``status``);
- the car's latency estimate (``car_latency``);
- with ``viz.enabled``, the live view (``automata.viz.live``): started first (a port in use
  is logged and the car runs without it), flushed after each step's command has gone out and
  half a period later, stopped after the drivers.
The recorder is a listener on every topic and writes on its own thread: disk never stalls
the loop. SIGINT/SIGTERM: brake to zero at max decel through the supervisor, brake the
motor, flush the recording, exit 0.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

from automata import config as config_mod
from automata import exit_codes
from automata.config import Config
from automata.control.step import StepInputs, StepResult
from automata.drivers.bounded import set_done, until_done
from automata.messages import Command, ImuSample
from automata.record.errors import RecordError
from automata.runtime import status
from automata.runtime.assembly import Mode, onboard
from automata.runtime.car_latency import CarLatency
from automata.runtime.pacing import IMU_GRACE_PACKETS, Heartbeat, LoopStats, Wake
from automata.runtime.tasks import StallHook, keep_driver, report_failure
from automata.sdnotify import Notifier
from automata.viz.live import LiveView, ViewStartError

log = logging.getLogger("automata.runtime")  # the process's lines, one logger name as before

# On SIGTERM the supervisor ramps the speed down at max decel; from 3 m/s at 6 m/s^2 that
# is 0.5 s. Past this the motor is braked regardless.
SHUTDOWN_RAMP_TIMEOUT_S = 1.5
# Test hook: with AUTOMATA_TEST_HOOKS=1, SIGUSR1 stalls the control loop (``StallHook``).
TEST_HOOKS_ENV = "AUTOMATA_TEST_HOOKS"


class Runtime:
    def __init__(
        self,
        cfg: Config,
        mode: Mode,
        *,
        notifier: Notifier | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
        seed: int | None = None,
        status_file: Path | None = None,
    ) -> None:
        """``status_file``: append each status as a JSON line there (``StatusSnapshot``)."""
        self.cfg = cfg
        self.mode = mode
        self.clock = clock
        self.notifier = notifier or Notifier.from_environ()
        self.devices, self.assembly = onboard(cfg, mode, seed=seed, clock=clock)
        self.step_fn = self.assembly.step_fn
        self.latency = CarLatency(cfg, self.step_fn.model_latency(), closed_loop=mode == "run")
        self.latency.attach(self.devices)
        self.period_ns = round(1e9 / cfg.controller.rate_hz)
        self.loop_stats = LoopStats(cfg.status.latency_window)
        divisor = config_mod.imu_divisor(cfg)
        self.heartbeat = Heartbeat(
            divisor, self.period_ns, IMU_GRACE_PACKETS * self.period_ns // divisor
        )
        self._beat_waiter: asyncio.Future[None] | None = None  # the loop, waiting for a step
        # After the IMU window's listener (``onboard`` attached it): the step that this packet
        # wakes sees a window ending with it.
        self.devices.imu.topic.add_listener(self._imu_packet)
        self._shutdown = asyncio.Event()
        self._stall = StallHook()
        self._ready_sent = False
        self._status_out = None if status_file is None else status.StatusFile(status_file)
        # READY=1 as soon as the last required device delivers, not at the next status line.
        for name, driver in self.devices.items():
            if name in self.devices.required:
                driver.topic.add_listener(self._check_ready)

    def request_shutdown(self) -> None:
        self._shutdown.set()

    # --- the process ----------------------------------------------------------------------

    async def run(self) -> int:
        """Run until SIGINT/SIGTERM (exit 0) or a control-loop failure (exit 1)."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.request_shutdown)
        if os.environ.get(TEST_HOOKS_ENV) == "1":
            loop.add_signal_handler(signal.SIGUSR1, self._stall.toggle)
        if not self.cfg.supervisor.require_deadman:
            log.warning(
                "*** supervisor.require_deadman is false: the car drives with nobody "
                "holding the deadman. BENCH ONLY. ***"
            )
        for warning in config_mod.warnings(self.cfg):  # what `check-config` warns about
            log.warning("config: %s", warning)
        view = self._start_view()
        # The VESC's task too: its run() returns once stop() has braked it at shutdown.
        drivers = [
            asyncio.create_task(keep_driver(name, driver), name=f"driver-{name}")
            for name, driver in self.devices.items()
        ]
        control = asyncio.create_task(self._control_loop(), name="control")
        status_task = asyncio.create_task(self._status_loop(), name="status")
        watchdog = asyncio.create_task(self._watchdog_loop(), name="watchdog")
        latency = asyncio.create_task(self.latency.run(), name="latency")
        shutdown = asyncio.create_task(self._shutdown.wait(), name="shutdown-wait")
        for helper in (status_task, watchdog, latency):
            helper.add_done_callback(report_failure)
        status_code = exit_codes.OK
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
                status_code = exit_codes.FAILURE
        finally:
            for t in (control, status_task, watchdog, latency, shutdown):
                t.cancel()
            await self.devices.vesc.stop()  # brake, then silence: the firmware releases
            for t in drivers:
                t.cancel()
            await asyncio.gather(
                control,
                status_task,
                watchdog,
                latency,
                shutdown,
                *drivers,
                return_exceptions=True,
            )
            log.info("latency at shutdown: %s", self.latency.line())
            if self.assembly.republisher is not None:
                log.info("lidar %s", self.assembly.republisher.line())
            self.assembly.close_republisher()
            if view is not None:
                view.stop()
                log.info("%s", view.line())
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
                loop.remove_signal_handler(sig)
            try:
                recorder = self.assembly.recorder
                if recorder is not None:
                    await asyncio.to_thread(recorder.close)
            except RecordError as e:
                log.error("the recording could not be finished: %s", e)
                status_code = exit_codes.FAILURE
            finally:
                self.notifier.close()
                log.info("stopped (exit %d)", status_code)
        return status_code

    def _start_view(self) -> LiveView | None:
        """The live view when ``viz.enabled``, shown by the assembly; None when off, or when
        it cannot listen: the car runs without it (logged as an error naming the port)."""
        viz = self.cfg.viz
        if not viz.enabled:
            return None
        try:
            view = LiveView.start(viz, self.assembly.statics)
        except ViewStartError as e:
            log.error("viz: %s; running without the live view", e)
            return None
        self.assembly.show(view)
        log.info("viz: live view on %s (Foxglove: Open connection, Foxglove WebSocket)", view.url)
        return view

    async def _stopped_moving(self) -> None:
        while True:
            last = self.loop_stats.last_result
            if last is not None and last.final.command.speed == 0.0 and self._shutdown.is_set():
                return
            await asyncio.sleep(self.period_ns / 1e9)

    # --- the control loop -----------------------------------------------------------------

    def inputs(self) -> StepInputs:
        return self.devices.newest(shutdown=self._shutdown.is_set())

    async def _control_loop(self) -> None:
        self.heartbeat.start(self.clock())
        loop = asyncio.get_running_loop()
        half_period_s = self.period_ns / 2e9
        while True:
            wake = await self._next_wake()
            await self._stall.wait()
            t0 = self.clock()
            self.loop_stats.woken(wake)
            self.step_once(t0)
            self.loop_stats.timed(wake.due_ns, t0, self.clock())
            view = self.assembly.view
            if view is not None:
                # Off the step's path: once this iteration yields, with the command written,
                # and again mid-period, as far from either step as can be (the IMU's rate).
                loop.call_soon(view.flush)
                loop.call_later(half_period_s, view.flush)

    async def _next_wake(self) -> Wake:
        """The next step due: the IMU packet that completes the period, or the timer's."""
        beat = self.heartbeat
        wake = beat.take(self.clock())
        if wake is not None:
            await asyncio.sleep(0)  # due already (the loop is late): let the drivers run
            return wake
        loop = asyncio.get_running_loop()
        while wake is None:
            waiter = self._beat_waiter = loop.create_future()
            # The deadline may move later while we wait (a packet of this period arrived:
            # the grace): woken at the earlier one, take() says not yet and we wait again.
            try:
                await until_done(waiter, (beat.deadline() - self.clock()) / 1e9)
            finally:
                self._beat_waiter = None
            wake = beat.take(self.clock())
        return wake

    def _imu_packet(self, sample: ImuSample) -> None:
        """A listener on the IMU: the packet that completes a period wakes the loop now."""
        completes = self.heartbeat.packet(sample.t_host_ns)  # counted whether or not we wait
        if completes and self._beat_waiter is not None:
            set_done(self._beat_waiter)

    def step_once(self, now_ns: int) -> StepResult:
        result = self.assembly.step(self.inputs(), now_ns, self._send)
        cmd = result.final.command
        self.latency.command(now_ns, cmd.speed, cmd.curvature)
        self.loop_stats.stepped(now_ns, result)
        return result

    def _send(self, command: Command) -> None:
        self.devices.vesc.set_command(command.speed, command.curvature)

    # --- status, readiness, watchdog ------------------------------------------------------

    def status_snapshot(self, now_ns: int) -> status.StatusSnapshot:
        snap = status.snapshot(
            self.mode, self.step_fn, self.loop_stats, self.devices, now_ns, ready=self._ready_sent
        )
        parts = []
        share = self.assembly.republisher
        if share is not None:
            parts.append(status.Part("republish", share.line(), share.figures()))
        view = self.assembly.view
        if view is not None:
            stats = view.stats()
            data = {**dataclasses.asdict(stats), "url": view.url}
            parts.append(status.Part("viz", stats.line(), data))
        return snap.with_parts(parts)

    def status_line(self, now_ns: int) -> str:
        return self.status_snapshot(now_ns).line()

    def _publish_status(self) -> None:
        """The status now: logged, sent to systemd, and written to the status file."""
        snap = self.status_snapshot(self.clock())
        line = snap.line()
        log.info("%s", line)
        self.notifier.status(line)
        self._write_status(snap, "interval")

    def _write_status(self, snap: status.StatusSnapshot, kind: str) -> None:
        if self._status_out is not None:
            self._status_out.write(snap, kind)

    def stats(self) -> dict[str, float | int | None]:
        """The control loop's figures over the last ``status.latency_window`` steps (ms)."""
        return self.loop_stats.figures()

    async def _status_loop(self) -> None:
        interval = self.cfg.status.interval
        try:
            while True:
                await asyncio.sleep(interval)
                self._publish_status()
        finally:
            if self._status_out is not None:
                self._status_out.close()

    def _check_ready(self, sample: object) -> None:
        """A listener on each required device: READY=1 with the sample that completes the set."""
        if self._ready_sent or not status.devices_ready(self.devices):
            return
        self._ready_sent = True
        self.notifier.ready(status.READY_TEXT)
        log.info("%s", status.READY_LINE)
        self._write_status(self.status_snapshot(self.clock()), "ready")  # seen at once

    async def _watchdog_loop(self) -> None:
        interval = self.notifier.watchdog_interval
        if interval is None:
            return
        while True:
            await asyncio.sleep(interval)
            if status.loop_healthy(self.loop_stats, self.clock(), self.period_ns):
                self.notifier.watchdog()


def install_event_loop_policy() -> None:
    """uvloop when installed (lower latency on the Jetson), plain asyncio otherwise."""
    try:
        import uvloop
    except ImportError:
        return
    asyncio.set_event_loop_policy(uvloop.EventLoopPolicy())
