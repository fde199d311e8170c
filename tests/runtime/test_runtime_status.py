"""The status line, readiness and the step's own part of the line, from the parts they read."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from automata.config import Config, load, shipped
from automata.control.collect_status import (
    CollectCounters,
    CollectEvent,
    CollectResult,
    CollectStatus,
)
from automata.control.step import ControlStep, StepResult
from automata.control.supervisor import Reason, State, SupervisorOutput
from automata.drivers.car_devices import CarDevices
from automata.messages import STOP
from automata.runtime.assembly import control_step
from automata.runtime.pacing import LoopStats, Source, Wake
from automata.runtime.status import (
    READY_LINE,
    READY_TEXT,
    Part,
    StatusFile,
    devices_ready,
    snapshot,
    status_line,
)

DOWN = " | ".join(
    f"{name} DOWN (not connected)"
    for name in ("vn100", "vesc", "lidar", "localization", "joystick", "heartbeat")
)


@pytest.fixture
def cfg() -> Config:
    return load(shipped("bench"))


def joystick(cfg: Config) -> ControlStep:
    return control_step(
        replace(cfg, collect=replace(cfg.collect, drive="joystick")), "collect", seed=1
    )


def test_before_the_first_step_the_line_says_starting_and_no_figures(cfg: Config) -> None:
    line = status_line("collect", joystick(cfg), LoopStats(8), CarDevices.from_config(cfg), 0)
    assert line == (
        f"collect starting | {DOWN} | step p50 nanms p99 nanms jitter p99 nanms overruns 0 "
        "clock timer switches 0"
    )


def test_the_line_gives_the_state_its_reasons_the_figures_and_the_steps_own_part(
    cfg: Config,
) -> None:
    stats = LoopStats(8)
    stats.overruns = 3
    stats.woken(Wake(Source.IMU, 0, 0))
    stats.woken(Wake(Source.TIMER, 0, 0))  # the IMU was late: the timer took over
    stats.woken(Wake(Source.IMU, 0, 0))
    stats.timed(due_ns=0, start_ns=1_000_000, end_ns=1_250_000)
    stopping = SupervisorOutput(
        STOP, State.STOPPING, reasons=(Reason.IMU_STALE, Reason.LIDAR_STALE)
    )
    status = CollectStatus("random", STOP, events=(CollectEvent.ARC_BLOCKED,))
    stats.stepped(1_000_000, CollectResult(stopping, collect=status))
    step = control_step(
        replace(cfg, collect=replace(cfg.collect, drive="random")), "collect", seed=1
    )
    line = status_line("collect", step, stats, CarDevices.from_config(cfg), 2_000_000)
    assert line == (
        f"collect stopping (imu_stale,lidar_stale) | {DOWN} | step p50 0.25ms p99 0.25ms "
        f"jitter p99 1.00ms overruns 3 clock imu switches 2 | random (arc_blocked): "
        "no interventions"
    )


def test_a_controller_reports_its_mode_model_steps_and_fallbacks(cfg: Config) -> None:
    step = control_step(cfg, "run")
    assert step.status(None) == f"{cfg.controller.mode} model 0 fallback 0"
    assert step.model_latency() is None  # the baseline has no model


def test_a_joystick_collect_step_adds_nothing_and_counts_nothing(cfg: Config) -> None:
    step = joystick(cfg)
    assert step.status(StepResult(SupervisorOutput(STOP, State.ARMED))) == ""
    assert step.model_latency() is None
    assert CollectCounters().line() == "no interventions"


def test_ready_only_once_every_required_device_is_connected_and_delivered(cfg: Config) -> None:
    devices = CarDevices.from_config(cfg)
    assert devices.required  # the bench requires its devices
    assert not devices_ready(devices)
    for name, driver in devices.items():
        if name in devices.required:
            driver.health.set_connected(True)
    assert not devices_ready(devices)  # connected, but nothing delivered yet
    for name, driver in devices.items():
        if name in devices.required:
            driver.health.record_message(1)
    assert devices_ready(devices)


def test_the_status_as_data_says_what_the_line_says(cfg: Config) -> None:
    stats = LoopStats(8)
    stats.overruns = 2
    stats.timed(due_ns=0, start_ns=1_000_000, end_ns=1_500_000)
    stopped = SupervisorOutput(STOP, State.STOPPING, reasons=(Reason.IMU_STALE,))
    stats.stepped(1_000_000, StepResult(stopped))
    step = control_step(cfg, "run")
    devices = CarDevices.from_config(cfg)
    snap = snapshot("run", step, stats, devices, 2_000_000, ready=True)
    assert snap.line() == status_line("run", step, stats, devices, 2_000_000)
    data = json.loads(json.dumps(snap.to_json()))  # plain JSON, nothing lost on the way
    assert data["state"] == "stopping"
    assert data["reasons"] == ["imu_stale"]
    assert data["ready"] is True
    assert data["loop"]["overruns"] == 2
    assert data["loop"]["step_p99_ms"] == pytest.approx(0.5)
    assert set(data["devices"]) == {
        "vn100",
        "vesc",
        "lidar",
        "localization",
        "joystick",
        "heartbeat",
    }
    assert data["devices"]["vn100"]["connected"] is False
    assert data["step"]["policy"] == cfg.controller.mode
    assert data["step"]["model"] == 0
    assert data["step"]["fallback"] == 0
    assert data["line"] == snap.line()
    # The parts beside the loop (the scan republisher, the live view) end the line.
    part = Part("republish", "republish 127.0.0.1:1 sent 3 failed 0", {"sent": 3})
    more = snap.with_parts([part])
    assert more.line() == f"{snap.line()} | {part.text}"
    assert more.to_json()["parts"] == {"republish": {"sent": 3}}
    assert READY_LINE.endswith(READY_TEXT)


def test_a_status_file_that_cannot_be_written_is_said_once_and_never_reaches_the_loop(
    cfg: Config, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    snap = snapshot("run", control_step(cfg, "run"), LoopStats(8), CarDevices.from_config(cfg), 0)
    good = StatusFile(tmp_path / "status.jsonl")
    good.write(snap, "ready")
    good.write(snap, "interval")
    good.close()
    kinds = [json.loads(line)["kind"] for line in good.path.read_text().splitlines()]
    assert kinds == ["ready", "interval"]
    bad = StatusFile(tmp_path / "no-such-dir" / "status.jsonl")
    with caplog.at_level("WARNING"):
        bad.write(snap, "interval")  # no exception
        bad.write(snap, "interval")
        bad.close()
    said = [r for r in caplog.records if "no more status written there" in r.getMessage()]
    assert len(said) == 1
