"""Failures at equal pace, and the pace a lap reports."""

from __future__ import annotations

import math

import pytest

from automata.bench.fast.experiment import CARROT_DISTANCE, lap_seed
from automata.bench.fast.mode import LapSpec, run_lap
from automata.bench.fast.pace import baseline_at, equal_pace


def test_the_baseline_is_interpolated_to_the_controllers_lap_times() -> None:
    # The baseline: 20 s laps fail 2 turns, 16 s laps 10 (faster laps fail more).
    times, fails = [16.0, 20.0], [10.0, 2.0]
    assert baseline_at(times, fails, 18.0) == pytest.approx(6.0)
    assert baseline_at(times, fails, 15.0) == 10.0  # held at the fastest lap's end
    assert baseline_at(times, fails, 25.0) == 2.0
    assert math.isnan(baseline_at(times, fails, math.nan))
    assert math.isnan(baseline_at([math.nan], [1.0], 18.0))


def test_a_controller_that_fails_less_by_driving_slower_has_not_won() -> None:
    base_t, base_f = [16.0, 18.0, 20.0], [10.0, 6.0, 2.0]
    # Asked 16 and 18 s laps' speeds, it laps in 18 and 20 s and fails 6 and 2: exactly the
    # baseline at those lap times, though half the baseline's failures at the same targets.
    slow = equal_pace([18.0, 20.0], [6.0, 2.0], base_t, base_f)
    assert slow.failures == 8.0
    assert slow.baseline == pytest.approx(8.0)
    assert slow.ratio == pytest.approx(1.0)
    assert (slow.faster, slow.slower) == (0, 0)
    # At the baseline's own lap times with fewer failures it is a win.
    paced = equal_pace([16.0, 18.0], [2.0, 1.0], base_t, base_f)
    assert paced.ratio == pytest.approx(3.0 / 16.0)
    # Slower than the baseline's slowest lap: counted, and reported as outside its line.
    beyond = equal_pace([22.0, 15.0], [0.0, 1.0], base_t, base_f)
    assert (beyond.faster, beyond.slower) == (1, 1)
    assert beyond.ratio == pytest.approx(1.0 / 12.0)
    assert equal_pace([18.0], [0.0], base_t, [0.0, 0.0, 0.0]).ratio is None


def test_a_lap_reports_its_pace_without_the_restarts_jumps() -> None:
    v = 2.5
    r = run_lap(
        LapSpec(
            track="backyard",
            mode="baseline",
            speed=v,
            trial=0,
            seed=lap_seed(0, "backyard", v, 0),
            carrot_distance=CARROT_DISTANCE,
        )
    )
    assert r.failures  # the baseline fails turns at 2.5 m/s and is put back past them
    # Its own progress is less than the lap (the jumps past failed turns are left out), so
    # the lap time at its pace is longer than the time the lap took.
    assert 0.0 < r.driven < r.track_length
    assert r.lap_time > r.sim_seconds
    assert r.pace == pytest.approx(r.driven / r.sim_seconds)
    assert 0.5 * r.plan_speed_mean < r.ground_speed_mean < r.plan_speed_mean
    assert 0.0 < r.speed_held < 1.0
    assert r.plan_speed_mean <= v + 1e-9
    # A lap without a failure: the lap time is the lap's own.
    slow = run_lap(
        LapSpec(
            track="backyard",
            mode="baseline",
            speed=1.0,
            trial=0,
            seed=lap_seed(0, "backyard", 1.0, 0),
            carrot_distance=CARROT_DISTANCE,
        )
    )
    assert not slow.failures
    assert slow.lap_time == pytest.approx(slow.sim_seconds, rel=0.02)


def test_the_wire_laps_ground_speed_is_a_mean_over_time_not_over_samples() -> None:
    from automata.bench.wire.lap import time_mean

    # 1 m/s for 9 s, then a burst of samples at 3 m/s within the last second.
    samples = [(0.0, 1.0), (9.0, 1.0), (9.5, 3.0), (9.6, 3.0), (9.7, 3.0), (10.0, 3.0)]
    area = 9.0 * 1.0 + 0.5 * 2.0 + 0.5 * 3.0
    assert time_mean(samples) == pytest.approx(area / 10.0)
    assert math.isnan(time_mean([(1.0, 2.0)]))


def test_wire_lap_announces_the_live_view_from_the_process_status() -> None:
    import io

    from automata.bench.wire.lap import _announce

    out = io.StringIO()
    _announce({"parts": {"viz": {"url": "ws://127.0.0.1:8765", "viewers": 0}}}, out)
    assert out.getvalue().splitlines()[0] == "live view: ws://127.0.0.1:8765"
    out = io.StringIO()
    _announce({"parts": {}}, out)  # the view could not listen: the process drives on without
    assert out.getvalue().startswith("live view: none")
