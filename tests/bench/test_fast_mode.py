"""Fast mode: the runtime's control step driving the simulator, deterministic for a seed."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from automata.bench.fast.mode import (
    FastModeError,
    LapResult,
    LapSpec,
    Schedule,
    TrackName,
    bench_config,
    lap_config,
    run_lap,
)
from automata.bench.fast.report import summarise
from automata.bench.sim.car_model import CarState
from automata.bench.sim.failures import nearest_turn_along
from automata.bench.sim.simulator import SimConfig
from automata.bench.worlds import WORLDS, track_for
from automata.config import Config
from automata.control.controller import Controller
from automata.control.step import StepResult
from automata.control.supervisor import Supervisor
from automata.planning.route import Route

CARROT = 1.3  # the experiment's planner setting
ABLATION = Path(__file__).resolve().parents[2] / "models" / "backyard_ablation.onnx"


def _lap(speed: float, seed: int, trial: int = 0, track: TrackName = "backyard") -> LapSpec:
    return LapSpec(track, "baseline", speed, trial, seed, carrot_distance=CARROT)


@pytest.fixture(scope="module")
def fast_lap() -> tuple[LapSpec, LapResult]:
    spec = _lap(2.5, seed=3)
    return spec, run_lap(spec)


def test_schedule_runs_each_input_at_its_rate() -> None:
    sched = Schedule.of(bench_config(), SimConfig())
    counts = [0, 0, 0, 0]
    ticks = 0
    for step, *due in sched.events():
        ticks += step
        if ticks >= 200:  # one simulated second at 200 Hz
            break
        for i, d in enumerate(due):
            counts[i] += d
    assert counts == [50, 40, 40, 40]  # odometry, pose, scan, control


def test_schedule_refuses_a_rate_off_the_physics_clock() -> None:
    # (A control rate off the IMU's, and so off the physics clock, is refused by the config.)
    cfg = bench_config(**{"vesc.poll_rate_hz": 30.0})
    with pytest.raises(FastModeError, match=r"vesc\.poll_rate_hz"):
        Schedule.of(cfg, SimConfig())


def test_slow_baseline_lap_completes_cleanly() -> None:
    r = run_lap(_lap(1.6, seed=11))
    assert r.completed
    assert r.failures == ()
    length = track_for(WORLDS["backyard"].route_file, 1.0).length
    # From rest, a lap at 1.6 m/s takes a little over length / 1.6 seconds.
    assert length / 1.6 < r.sim_seconds < 1.5 * length / 1.6
    assert 0.0 < r.cross_track_mean < 0.2
    assert r.model_share == 0.0
    assert len(r.trace) >= r.sim_seconds * 10 - 1  # 10 Hz


def test_same_seed_same_lap(fast_lap: tuple[LapSpec, LapResult]) -> None:
    spec, first = fast_lap
    again = run_lap(spec)
    assert again.failures == first.failures
    assert again.sim_seconds == first.sim_seconds
    np.testing.assert_array_equal(again.trace, first.trace)


def test_other_seed_other_lap(fast_lap: tuple[LapSpec, LapResult]) -> None:
    spec, first = fast_lap
    other = run_lap(replace(spec, seed=spec.seed + 1))
    n = min(len(other.trace), len(first.trace))
    assert not np.array_equal(other.trace[:n], first.trace[:n])
    # Another trial is another terrain jitter as well as other noise.
    third = run_lap(replace(spec, trial=spec.trial + 1))
    assert third.trace.shape != first.trace.shape or not np.array_equal(third.trace, first.trace)


def test_failures_are_blamed_on_the_nearest_turn_and_reach_the_report(
    fast_lap: tuple[LapSpec, LapResult],
) -> None:
    _, r = fast_lap
    assert r.failures, "2.5 m/s on the backyard must fail some turn"
    assert r.completed  # the car restarts after the turn and the lap goes on
    track = track_for(WORLDS["backyard"].route_file, 1.0)
    for f in r.failures:
        assert f.kind in ("collision", "stuck")
        assert 0.0 < f.t < r.sim_seconds
        expected = nearest_turn_along(track, track.locate(f.x, f.y).s).name
        assert f.turn == expected
    turns = [t.name for t in track.turns]
    s = summarise([r], "backyard", turns, [2.5], ["baseline"], 1)
    row = s.controllers["baseline"].failed[0]
    assert [turns[i] for i, n in enumerate(row) if n] == sorted(r.failed_turns)
    assert s.controllers["baseline"].failures == len(r.failures)


def test_indoor_lap_runs_on_its_own_route() -> None:
    r = run_lap(_lap(2.0, seed=5, track="indoor"))
    assert r.completed
    track = track_for(WORLDS["indoor"].route_file, 1.0)
    assert {f.turn for f in r.failures} <= {t.name for t in track.turns}
    assert float(np.nanmax(r.trace[:, 0])) > 8.0  # it drove to the hairpin at x ~ 9 m


def test_lap_drives_the_runtimes_controller_at_its_target_speed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    built: list[tuple[Config, Controller]] = []
    from_config = Controller.from_config

    def spy(cfg: Config, route: Route | None = None) -> Controller:
        controller = from_config(cfg, route)
        built.append((cfg, controller))
        return controller

    monkeypatch.setattr(Controller, "from_config", spy)
    spec = LapSpec("backyard", "ablation", 1.6, 0, 11, model=ABLATION, carrot_distance=CARROT)
    r = run_lap(spec)
    assert len(built) == 1  # one controller per lap, built as the runtime builds it
    cfg, controller = built[0]
    assert cfg == lap_config(spec)
    assert type(controller.supervisor) is Supervisor
    assert r.model_share > 0.9
    # The model asks for more than u_B on draggy ground; the plan must still hold the target
    # rather than ratchet up from the corrected command (which drove this lap at ~2.6 m/s).
    assert r.completed
    assert r.failures == ()
    length = track_for(WORLDS["backyard"].route_file, 1.0).length
    assert r.sim_seconds > 0.95 * length / 1.6


def test_observe_sees_every_control_step_with_the_command_sent_and_the_car() -> None:
    seen: list[tuple[float, float, float]] = []

    def observe(result: StepResult, state: CarState) -> None:
        plan = math.nan if result.decision is None else result.decision.command.speed
        seen.append((plan, result.final.command.speed, state.speed))

    r = run_lap(_lap(1.6, seed=11), observe=observe)
    # 40 Hz control over the lap's simulated time, one call each.
    assert abs(len(seen) - 40 * r.sim_seconds) <= 2
    plan, sent, truth = np.asarray(seen).T
    assert np.isfinite(plan[1:]).all()
    assert np.max(sent) <= 1.6 + 1e-9  # the target speed bounds what is sent
    assert np.max(truth) > 1.2
    # The lap is the same with or without an observer.
    assert run_lap(_lap(1.6, seed=11)).sim_seconds == r.sim_seconds
