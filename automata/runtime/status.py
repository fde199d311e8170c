"""What the process says about itself: the status, readiness and the watchdog's test.

Pure: each takes the time and the parts it reads. The status is a typed snapshot
(``StatusSnapshot``): the runtime logs it as a line for a person every ``status.interval`` and
sends that as ``STATUS=``, and writes it as a JSON line for the benches and tools that ask
(``automata run --status-file``), so no program has to read the log's text. ``READY=1`` goes
once every required device streams, logged as ``READY_LINE``; ``WATCHDOG=1`` only while the
control loop keeps its schedule.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, TextIO

from automata.control.step import ControlStep
from automata.drivers.car_devices import CarDevices
from automata.drivers.health import HealthSnapshot
from automata.runtime.pacing import LoopStats

log = logging.getLogger("automata.runtime")

READY_TEXT: Final = "all required devices streaming"
READY_LINE: Final = f"ready: {READY_TEXT}"
"""What the process logs once, when it is ready (and sends as READY=1's STATUS=)."""
STARTING: Final = "starting"  # the supervisor's state before the first step

# The control loop is healthy while its last step is younger than this many periods:
# WATCHDOG=1 stops after that, and systemd restarts a loop that hangs.
HEALTHY_STEP_PERIODS = 4


def loop_healthy(stats: LoopStats, now_ns: int, period_ns: int) -> bool:
    """The watchdog's test: the control loop stepped within ``HEALTHY_STEP_PERIODS``."""
    return stats.healthy(now_ns, HEALTHY_STEP_PERIODS * period_ns)


def devices_ready(devices: CarDevices) -> bool:
    """Every required device is connected and has delivered at least one message."""
    for name, driver in devices.items():
        if name in devices.required:
            h = driver.health
            if not h.connected or h.messages == 0:
                return False
    return True


@dataclass(frozen=True, slots=True)
class LoopFigures:
    """The control loop's part of the status: step time and jitter over the latency window,
    overruns, what clocks it (the IMU or the timer) and how often that switched."""

    step_p50_ms: float
    step_p99_ms: float
    jitter_p99_ms: float
    overruns: int
    clock: str
    clock_switches: int


@dataclass(frozen=True, slots=True)
class Part:
    """A part of the process beside the loop (the scan republisher, the live view): its text
    for the line and its figures as data."""

    name: str
    text: str
    data: Mapping[str, Any]


@dataclass(frozen=True, slots=True)
class StatusSnapshot:
    """The process at one instant: the mode, the supervisor's state and why, every device's
    health, the loop's figures, the step's own counts, and the parts beside them."""

    t_ns: int  # the process's monotonic clock
    mode: str
    state: str  # the supervisor's (STARTING before the first step)
    reasons: tuple[str, ...]
    ready: bool
    devices: tuple[HealthSnapshot, ...]
    loop: LoopFigures
    step_text: str  # the step's part of the line ("" for none)
    step: Mapping[str, Any]  # the same as data (ControlStep.status_data)
    parts: tuple[Part, ...] = ()

    def line(self) -> str:
        """The status for a person: the journal's line and systemd's STATUS=."""
        why = f" ({','.join(self.reasons)})" if self.reasons else ""
        health = " | ".join(d.line() for d in self.devices)
        lp = self.loop
        own = f" | {self.step_text}" if self.step_text else ""
        parts = "".join(f" | {p.text}" for p in self.parts)
        return (
            f"{self.mode} {self.state}{why} | {health} | step p50 {lp.step_p50_ms:.2f}ms "
            f"p99 {lp.step_p99_ms:.2f}ms jitter p99 {lp.jitter_p99_ms:.2f}ms overruns "
            f"{lp.overruns} clock {lp.clock} switches {lp.clock_switches}{own}{parts}"
        )

    def with_parts(self, parts: Sequence[Part]) -> StatusSnapshot:
        return dataclasses.replace(self, parts=tuple(parts))

    def to_json(self) -> dict[str, Any]:
        """The status for a program: plain data (one JSON line of ``--status-file``)."""
        return {
            "t_ns": self.t_ns,
            "mode": self.mode,
            "state": self.state,
            "reasons": list(self.reasons),
            "ready": self.ready,
            "devices": {d.name: dataclasses.asdict(d) for d in self.devices},
            "loop": dataclasses.asdict(self.loop),
            "step": dict(self.step),
            "parts": {p.name: dict(p.data) for p in self.parts},
            "line": self.line(),
        }


class StatusFile:
    """The status as JSON lines in a file (``automata run --status-file``): one line a status
    interval and one when ready (``kind``), each written whole and flushed, so a reader never
    sees half a snapshot. The file is for benches and tools: a full disk or a bad path must not
    reach the control loop or the driver whose sample made the process ready, so a failure is
    said once and the file is given up."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._out: TextIO | None = None
        self._failed = False

    def write(self, snap: StatusSnapshot, kind: str) -> None:
        if self._failed:
            return
        # A device's detail may hold what JSON has no type for: it is written as its text.
        line = json.dumps({"kind": kind, **snap.to_json()}, default=str) + "\n"
        try:
            if self._out is None:
                self._out = self.path.open("a", encoding="utf-8")
            self._out.write(line)
            self._out.flush()
        except OSError as e:
            log.warning("status file %s: %s; no more status written there", self.path, e)
            self._failed = True
            self.close()

    def close(self) -> None:
        if self._out is not None:
            out, self._out = self._out, None
            try:
                out.close()
            except OSError as e:  # the last flush of a full disk: already said, or say it now
                log.warning("status file %s: %s", self.path, e)


def snapshot(
    mode: str,
    step: ControlStep,
    stats: LoopStats,
    devices: CarDevices,
    now_ns: int,
    *,
    ready: bool = False,
) -> StatusSnapshot:
    """The status now, from the loop's figures, the devices' health and the step's counts."""
    last = stats.last_result
    p50, p99 = stats.step_latency.percentiles()
    _, jitter_p99 = stats.jitter.percentiles()
    return StatusSnapshot(
        t_ns=now_ns,
        mode=mode,
        state=STARTING if last is None else last.final.state.value,
        reasons=() if last is None else tuple(r.value for r in last.final.reasons),
        ready=ready,
        devices=tuple(d.health.snapshot(now_ns) for _, d in devices.items()),
        loop=LoopFigures(
            step_p50_ms=p50,
            step_p99_ms=p99,
            jitter_p99_ms=jitter_p99,
            overruns=stats.overruns,
            clock=stats.source.value,
            clock_switches=stats.clock_switches,
        ),
        step_text=step.status(last),
        step=step.status_data(last),
    )


def status_line(
    mode: str, step: ControlStep, stats: LoopStats, devices: CarDevices, now_ns: int
) -> str:
    """The mode and the supervisor's state, each device, the loop's figures (with what clocks
    it, the IMU or the timer, and how often that switched), the step's own."""
    return snapshot(mode, step, stats, devices, now_ns).line()
