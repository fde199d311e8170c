"""The report: failed-turn counts per speed x turn, success rates, the paper beside them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from automata.bench.fast.mode import FailureRecord, LapResult
from automata.bench.fast.report import (
    PAPER,
    format_markdown,
    format_text,
    paper_failure_ratio,
    paper_layout,
    summarise,
)

TURNS = [f"T{i}" for i in range(1, 9)]


def _lap(
    mode: str,
    speed: float,
    trial: int,
    failed: list[str],
    xte: float = 0.1,
    track: str = "backyard",
) -> LapResult:
    fails = tuple(FailureRecord(t, "collision", 1.0 + i, 0.0, 0.0) for i, t in enumerate(failed))
    return LapResult(
        track=track,
        mode=mode,
        speed=speed,
        trial=trial,
        seed=trial,
        completed=True,
        sim_seconds=20.0,
        failures=fails,
        cross_track_mean=xte,
        cross_track_max=0.3,
        model_share=0.0 if mode == "baseline" else 0.9,
        trace=np.zeros((0, 2), np.float32),
    )


def test_counts_laps_per_turn_not_failures() -> None:
    laps = [
        _lap("baseline", 2.0, 0, ["T5", "T5", "T7"], xte=0.1),  # T5 twice in one lap: one trial
        _lap("baseline", 2.0, 1, ["T5"], xte=0.3),
        _lap("baseline", 1.6 + 0.1 * 7, 0, []),  # 2.3000000000000003 is the 2.3 row
        _lap("baseline", 2.3, 1, ["T1"]),
        _lap("learned", 2.0, 0, []),
        _lap("learned", 9.9, 0, ["T1"]),  # not a speed of the table: ignored
    ]
    s = summarise(laps, "backyard", TURNS, [2.0, 2.3], ["baseline", "learned"], 2)
    b = s.controllers["baseline"]
    assert b.failed == ((0, 0, 0, 0, 2, 0, 1, 0), (1, 0, 0, 0, 0, 0, 0, 0))
    assert b.laps == (2, 2)
    assert b.failures == 5
    assert b.attempts == 32
    assert math.isclose(b.success_rate, 1 - 4 / 32)
    assert math.isclose(b.cross_track_mean, (0.1 + 0.3 + 0.1 + 0.1) / 4)
    assert b.failure_rate_per_speed() == [3 / 16, 1 / 16]
    assert b.failure_rate_per_turn()[4] == 2 / 4
    learned = s.controllers["learned"]
    assert learned.laps == (1, 0)
    assert learned.success_rate == 1.0
    assert math.isnan(learned.failure_rate_per_speed()[1])


def test_paper_rates_beside_ours() -> None:
    speeds = PAPER["seen"]["speeds"]
    s = summarise([], "backyard", TURNS, speeds, ["baseline", "ablation", "learned"], 10)
    for mode, rate in PAPER["seen"]["success_rate"].items():
        assert s.controllers[mode].paper_success_rate is not None
        assert abs(s.controllers[mode].paper_success_rate - rate) < 6e-4  # type: ignore[operator]
    assert s.paper_table("baseline") == PAPER["seen"]["baseline"]
    part = summarise([], "backyard", TURNS, [2.5], ["baseline"], 10)
    assert part.paper_table("baseline") == [PAPER["seen"]["baseline"][-1]]
    assert part.controllers["baseline"].paper_success_rate == 1 - 48 / 80
    other = summarise([], "backyard", TURNS, [3.0], ["baseline"], 10)
    assert other.paper_table("baseline") is None  # the paper drove no 3.0 m/s laps


def test_text_markdown_and_paper_layout() -> None:
    laps = [_lap("baseline", 2.5, 0, ["T6"]), _lap("learned", 2.5, 0, [])]
    s = summarise(laps, "backyard", TURNS, [2.5], ["baseline", "learned"], 1)
    text = format_text(s)
    row = next(line for line in text.splitlines() if line.strip().startswith("2.5"))
    ours, paper = row.split("|")
    assert ours.split()[1:] == ["0", "0", "0", "0", "0", "1", "0", "0", "1"]
    assert paper.split() == [str(n) for n in PAPER["seen"]["baseline"][-1]] + ["48"]
    assert "52.4%" not in text  # at 2.5 m/s alone the paper's baseline succeeded 40%
    assert "40.0%" in text
    md = format_markdown(s)
    assert "| baseline | 87.5% | 40.0% |" in md
    layout = paper_layout([s])
    assert layout["seen"]["baseline"] == [[0, 0, 0, 0, 0, 1, 0, 0]]
    assert layout["seen"]["success_rate"] == {"baseline": 0.875, "learned": 1.0}


def test_hall_shows_each_controllers_failures_against_the_baseline() -> None:
    assert paper_failure_ratio("unseen") == 26 / 101  # 0.257, the goal's reference
    assert paper_failure_ratio("seen") == 105 / 381  # the 0.275
    turns = ["T1", "T2", "T3", "T4", "T5"]
    laps = [
        _lap("baseline", 2.0, 0, ["T2", "T4"], track="hall"),
        _lap("baseline", 2.2, 0, ["T2", "T4", "T4"], track="hall"),  # T4 twice: one trial
        _lap("learned", 2.0, 0, ["T4"], track="hall"),
        _lap("hall_learned", 2.2, 0, [], track="hall"),
    ]
    modes = ["baseline", "learned", "hall_learned"]
    s = summarise(laps, "hall", turns, [2.0, 2.2], modes, 1)
    assert s.paper_ratio == 26 / 101
    assert s.failure_ratio("baseline") == 1.0
    assert s.failure_ratio("learned") == 1 / 4
    assert s.failure_ratio("hall_learned") == 0.0
    text = format_text(s)
    assert "hall_learned" in text
    assert "paper (unseen): 0.257" in text
    assert "0.250" in text
    md = format_markdown(s)
    assert "failed turns / baseline's (paper, unseen: 0.257)" in md
    assert "| learned | 80.0% | - |" in md  # one lap (at 2.0 m/s): 1 of 5 turns failed
    # A track without a baseline, or whose baseline never failed, has no ratio.
    clean = summarise([_lap("baseline", 2.0, 0, [], track="hall")], "hall", turns, [2.0], modes, 1)
    assert clean.failure_ratio("learned") is None
    # The backyard's and the indoor track's tables look as before (no ratio column).
    yard = summarise([], "backyard", TURNS, [2.0], ["baseline", "learned"], 1)
    assert "/base" not in format_text(yard)
    assert "failed turns / baseline's (paper" not in format_markdown(yard)


def test_a_blending_controller_reports_its_mean_baseline_weight() -> None:
    turns = ["T1", "T2", "T3", "T4", "T5"]
    laps = [
        _lap("baseline", 2.0, 0, ["T2"], track="hall"),
        dataclasses.replace(_lap("learned_fallback", 2.0, 0, [], track="hall"), blend_mean=0.2),
        dataclasses.replace(_lap("learned_fallback", 2.0, 1, [], track="hall"), blend_mean=0.4),
    ]
    modes = ["baseline", "learned_fallback"]
    s = summarise(laps, "hall", turns, [2.0], modes, 2)
    assert s.controllers["learned_fallback"].blend_mean == pytest.approx(0.3)
    assert math.isnan(s.controllers["baseline"].blend_mean)
    line = "learned_fallback: the baseline's mean weight in its command 0.300"
    assert line in format_text(s)
    assert line in format_markdown(s)
    # No blending controller, no such line.
    plain = summarise(laps[:1], "hall", turns, [2.0], ["baseline"], 1)
    assert "mean weight" not in format_text(plain) + format_markdown(plain)
