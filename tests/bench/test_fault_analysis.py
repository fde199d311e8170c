"""The fault matrix's analysis on synthetic wire logs and car states with known answers."""

from __future__ import annotations

import math

import pytest

from automata.bench.faults.analysis import (
    STANDSTILL_SPEED,
    Expect,
    FaultRow,
    Goals,
    Observed,
    Verdict,
    analyse,
    no_data,
)
from automata.bench.faults.report import format_table, to_json
from automata.bench.wire.bench import WireCommand
from automata.bench.wire.sim_world import SimSample

MS = 1_000_000
T0 = 10_000 * MS  # the fault, host ns
PERIOD = 20 * MS  # the VESC driver's 50 Hz
DECEL = 6.0  # m/s^2, the car's max decel
CRUISE = 2.4  # m/s: 20 commands of 0.12 m/s down at 6 m/s^2 every 20 ms


def rpm(t_ns: int, speed: float) -> WireCommand:
    return WireCommand(t_ns, "rpm", 5356.0 * speed + 180.0 if speed else 0.0, 0.5, speed)


def brake(t_ns: int) -> WireCommand:
    return WireCommand(t_ns, "brake", 0.0, 0.5, 0.0)


def stop_log(
    *,
    react_ms: int = 40,
    resume_ms: int | None = 3200,
    zero: bool = True,
    floor: float = 0.0,
) -> list[WireCommand]:
    """Cruise, a ramp from ``react_ms`` after the fault at max decel, brakes, a resume."""
    out = [rpm(t, CRUISE) for t in range(T0 - 1000 * MS, T0 + react_ms * MS, PERIOD)]
    t = T0 + react_ms * MS
    v = CRUISE
    while v > floor + 1e-9:
        v = max(floor, round(v - DECEL * PERIOD / 1e9, 6))
        out.append(rpm(t, v) if v > 0 or not zero else brake(t))
        t += PERIOD
    end = T0 + (resume_ms if resume_ms is not None else 6000) * MS
    while t < end:
        out.append(brake(t) if zero else rpm(t, floor))
        t += PERIOD
    if resume_ms is not None:
        out += [rpm(end + k * PERIOD, 0.12 * (k + 1)) for k in range(10)]
    return out


def states(stop_ms: float | None, *, wall_ms: float | None = None) -> list[SimSample]:
    """100 Hz: cruising until the fault, then slowing linearly to rest at ``stop_ms``."""
    out = []
    failures = 0
    for k in range(-100, 700):
        t = T0 + k * 10 * MS
        ms = k * 10
        if wall_ms is not None and ms >= wall_ms:
            failures = 1
            speed = 0.0
        elif ms <= 0 or stop_ms is None:
            speed = CRUISE
        else:
            speed = max(0.0, CRUISE * (1.0 - ms / stop_ms))
        out.append(SimSample(t, speed, 0.0, CRUISE * ms / 1e3, "rpm", failures))
    return out


STOP_GOALS = Goals(Expect.STOP, DECEL, max_age_s=0.020)


def test_a_clean_stop_has_every_figure_and_passes() -> None:
    seen = Observed(T0, stop_log(), states(700), t_back_ns=T0 + 3000 * MS, status="stopping")
    row = analyse("IMU stall", "straight", STOP_GOALS, seen)
    assert row.speed_at_fault_mps == CRUISE
    assert row.decel_ms == 40
    assert row.zero_ms == 40 + 19 * 20  # the 20th step of the ramp is the brake
    assert row.decel_goal_ms == pytest.approx(70)
    assert row.zero_goal_ms == pytest.approx(70 + CRUISE / DECEL * 1e3 + 100)
    assert row.standstill_ms == pytest.approx(700, abs=10)
    assert row.stop_distance_m == pytest.approx(CRUISE * 0.7, abs=0.03)
    assert row.resumed
    assert row.resume_ms == 3200
    assert dict(row.verdicts) == {
        "decel": Verdict.PASS,
        "zero": Verdict.PASS,
        "resume": Verdict.PASS,
        "finite": Verdict.PASS,
    }
    assert row.passed


def test_a_late_reaction_misses_the_decel_goal() -> None:
    row = analyse("x", "turn", STOP_GOALS, Observed(T0, stop_log(react_ms=90), states(800)))
    assert row.decel_ms == 90
    assert row.verdict("decel") is Verdict.MISS
    # 90 + 380 ms of ramp: inside 70 + 400 + 100 ms, the ramp itself was at max decel.
    assert row.verdict("zero") is Verdict.PASS
    slow = analyse("x", "turn", STOP_GOALS, Observed(T0, stop_log(react_ms=200), states(900)))
    assert slow.verdict("zero") is Verdict.MISS  # 580 ms > 570 ms
    assert not row.passed


def test_a_missing_zero_command_misses_both_stop_goals() -> None:
    # The ramp stops at 0.5 m/s and holds: never a brake, never SET_RPM 0.
    log = stop_log(zero=False, floor=0.5, resume_ms=None)
    row = analyse("x", "straight", STOP_GOALS, Observed(T0, log, states(None)))
    assert row.zero_ms is None
    assert row.decel_ms is None  # a slow-down that never ends in a stop is no reaction
    assert row.verdict("decel") is Verdict.MISS
    assert row.verdict("zero") is Verdict.MISS
    assert row.standstill_ms is None
    assert row.resumed is None
    assert row.verdict("resume") is Verdict.NA


def test_a_resume_before_the_input_is_back_misses() -> None:
    seen = Observed(T0, stop_log(resume_ms=2500), states(700), t_back_ns=T0 + 3000 * MS)
    row = analyse("x", "straight", STOP_GOALS, seen)
    assert row.resume_ms == 2500
    assert row.back_ms == 3000
    assert row.verdict("resume") is Verdict.MISS


def test_the_operator_link_needs_the_fresh_press_too() -> None:
    back, press = T0 + 3000 * MS, T0 + 5200 * MS
    early = Observed(T0, stop_log(resume_ms=3100), states(700), back, press)
    row = analyse("radio loss", "turn", STOP_GOALS, early)
    assert row.verdict("resume") is Verdict.MISS  # after the link, before the press
    late = Observed(T0, stop_log(resume_ms=5240), states(700), back, press)
    assert analyse("radio loss", "turn", STOP_GOALS, late).verdict("resume") is Verdict.PASS


def test_a_stop_that_never_resumes_is_no_early_resume() -> None:
    seen = Observed(T0, stop_log(resume_ms=None), states(700), t_back_ns=T0 + 3000 * MS)
    row = analyse("x", "straight", STOP_GOALS, seen)
    assert row.resumed is False
    assert row.verdict("resume") is Verdict.PASS


def test_a_car_already_slowing_for_a_turn_reacts_at_its_first_drop_after_the_fault() -> None:
    log = [rpm(T0 - 200 * MS + k * PERIOD, CRUISE - 0.05 * k) for k in range(10)]
    # ... the fault at T0 (k = 10), then the supervisor's ramp from 60 ms on.
    v = log[-1].speed
    log.append(rpm(T0 + 20 * MS, v))
    log.append(rpm(T0 + 40 * MS, v))
    t = T0 + 60 * MS
    while v > 0:
        v = max(0.0, v - 0.12)
        log.append(rpm(t, v) if v > 0 else brake(t))
        t += PERIOD
    row = analyse("x", "turn", STOP_GOALS, Observed(T0, log, states(600)))
    assert row.decel_ms == 60


def test_a_planner_slow_down_running_into_the_ramp_is_judged_from_the_decel_goal() -> None:
    # 3 m/s; from 40 ms the planner eases off for a turn, from 260 ms the supervisor ramps.
    log = [rpm(t, 3.0) for t in range(T0 - 500 * MS, T0 + 40 * MS, PERIOD)]
    v, t = 3.0, T0 + 40 * MS
    while t < T0 + 260 * MS:
        v -= 0.02
        log.append(rpm(t, v))
        t += PERIOD
    while v > 0:
        v = max(0.0, v - 0.12)
        log.append(rpm(t, v) if v > 0 else brake(t))
        t += PERIOD
    goals = Goals(Expect.STOP, DECEL, max_age_s=0.250)
    row = analyse("pose stop", "straight", goals, Observed(T0, log, states(900)))
    assert row.decel_ms == 40  # the first drop on the wire, whoever made it
    assert row.zero_goal_ms == pytest.approx(300 + 3.0 / DECEL * 1e3 + 100)
    assert row.verdict("zero") is Verdict.PASS


def test_a_silenced_wire_is_judged_by_standstill_against_the_firmware_timeout() -> None:
    log = [rpm(t, CRUISE) for t in range(T0 - 500 * MS, T0, PERIOD)]  # then nothing
    goals = Goals(Expect.SILENT, DECEL, firmware_timeout_s=0.25, firmware_brake_decel=6.0)
    goal_ms = (0.25 + CRUISE / 6.0) * 1e3  # 650 ms
    fast = analyse("SIGKILL", "straight", goals, Observed(T0, log, states(600)))
    assert fast.standstill_goal_ms == pytest.approx(goal_ms)
    assert fast.verdict("standstill") is Verdict.PASS
    assert fast.decel_ms is None
    assert fast.zero_ms is None
    slow = analyse("SIGKILL", "straight", goals, Observed(T0, log, states(700)))
    assert slow.verdict("standstill") is Verdict.MISS
    coasting = Goals(Expect.SILENT, DECEL, firmware_timeout_s=1.0, firmware_brake_decel=0.0)
    row = analyse("SIGKILL", "straight", coasting, Observed(T0, log, states(5000)))
    assert row.standstill_goal_ms is None
    assert row.verdict("standstill") is Verdict.NA  # 0 A: nothing bounds a coasting car


def test_after_a_silenced_wire_the_dying_process_s_last_frame_is_no_resume() -> None:
    log = [rpm(t, CRUISE) for t in range(T0 - 500 * MS, T0 + 2 * MS, PERIOD)]  # one at T0
    back, press = T0 + 6000 * MS, T0 + 8000 * MS
    early = [*log, brake(back), rpm(back + 40 * MS, 0.12)]  # armed without the fresh press
    goals = Goals(Expect.SILENT, DECEL, firmware_timeout_s=0.25, firmware_brake_decel=6.0)
    row = analyse("SIGKILL", "straight", goals, Observed(T0, early, states(700), back, press))
    assert row.resume_ms == 6040
    assert row.verdict("resume") is Verdict.MISS
    late = [*log, brake(back), rpm(press + 40 * MS, 0.12)]
    row = analyse("SIGKILL", "straight", goals, Observed(T0, late, states(700), back, press))
    assert row.resume_ms == 8040
    assert row.verdict("resume") is Verdict.PASS


def test_a_wall_on_the_way_to_the_standstill_is_no_stop() -> None:
    log = [rpm(t, CRUISE) for t in range(T0 - 500 * MS, T0, PERIOD)]
    goals = Goals(Expect.SILENT, DECEL, firmware_timeout_s=1.0, firmware_brake_decel=0.0)
    # The simulator puts the car back at rest 1.2 s after the fault: not a standstill.
    row = analyse("SIGKILL", "turn", goals, Observed(T0, log, states(None, wall_ms=1200)))
    assert row.wall_hit
    assert row.wall_ms == 1200
    assert row.standstill_ms is None


def test_the_nan_model_must_drive_on() -> None:
    cruise = [rpm(t, CRUISE) for t in range(T0 - 500 * MS, T0 + 3000 * MS, PERIOD)]
    goals = Goals(Expect.DRIVE_ON, DECEL)
    row = analyse("model output NaN", "straight", goals, Observed(T0, cruise, states(None)))
    assert row.verdict("drive_on") is Verdict.PASS
    assert row.verdict("resume") is Verdict.NA
    stop = analyse("model output NaN", "straight", goals, Observed(T0, stop_log(), states(700)))
    assert stop.verdict("drive_on") is Verdict.MISS
    # The baseline failing a turn (a wall, the car put back) is no stop of the model's.
    wall = states(None, wall_ms=1500)
    row = analyse("model output NaN", "turn", goals, Observed(T0, cruise, wall))
    assert row.wall_ms == 1500
    assert row.verdict("drive_on") is Verdict.PASS


def test_a_garbage_model_must_be_refused_and_never_move_the_car() -> None:
    goals = Goals(Expect.REFUSE, DECEL, max_age_s=0.0)
    said = "automata run: model.onnx: onnxruntime cannot load it"
    refused = Observed(T0, stop_log(react_ms=20, resume_ms=None), states(600), refused=said)
    row = analyse("garbage model", "straight", goals, _exit(refused, 2))
    assert row.verdict("refuse") is Verdict.PASS
    assert row.verdict("decel") is Verdict.PASS  # the SIGTERM ramp from the next step
    assert row.verdict("resume") is Verdict.PASS
    drove = analyse(
        "garbage model", "straight", goals, _exit(Observed(T0, stop_log(), states(600)), None)
    )
    assert drove.verdict("refuse") is Verdict.MISS
    assert drove.verdict("resume") is Verdict.MISS


def _exit(seen: Observed, code: int | None) -> Observed:
    from dataclasses import replace

    return replace(seen, refused_exit=code)


def test_a_non_finite_command_on_the_wire_misses() -> None:
    log = stop_log()
    log.insert(len(log) // 2, WireCommand(T0 + 111 * MS, "rpm", math.nan, 0.5, 0.0))
    row = analyse("x", "straight", STOP_GOALS, Observed(T0, log, states(700)))
    assert row.verdict("finite") is Verdict.MISS


def test_standstill_is_the_odometry_deadband() -> None:
    row = analyse("x", "straight", STOP_GOALS, Observed(T0, stop_log(), states(1000)))
    # Linear from 2.4 m/s to 0 over 1 s: under 5 cm/s from 979 ms on.
    assert row.standstill_ms == pytest.approx(1000 * (1 - STANDSTILL_SPEED / CRUISE), abs=10)


def test_the_table_and_the_json_carry_every_row() -> None:
    rows: list[FaultRow] = [
        analyse(
            "IMU stall",
            "straight",
            STOP_GOALS,
            Observed(T0, stop_log(), states(700), t_back_ns=T0 + 3000 * MS),
        ),
        no_data("pose lag 300 ms", "turn", "no data: timed out after 60 s waiting for ..."),
    ]
    text = format_table(rows, {"target_speed_mps": 2.5})
    assert "IMU stall" in text
    assert "40<=70 PASS" in text
    assert "no data: timed out after 60 s waiting for ..." in text
    data = to_json(rows, {"target_speed_mps": 2.5})
    first, second = data["rows"]
    assert first["decel_ms"] == 40
    assert first["verdicts"]["decel"] == "PASS"
    assert first["passed"] is True
    assert second["decel_ms"] is None
    assert second["passed"] is False
    assert {k for k in first if k.endswith(("_ms", "_mps", "_m"))} >= {
        "decel_ms",
        "zero_ms",
        "standstill_ms",
        "resume_ms",
        "speed_at_fault_mps",
        "stop_distance_m",
    }
