"""Replay: the runtime's control step on a recording reproduces what was sent, and reports
what another model would have sent. Recordings are made in-process (``recorded_drive``); the
real process on the wire bench is ``tests/system/test_system_replay.py``."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from recorded_drive import ABLATION, LEARNED, drive_config, record_drive

from automata.cli import main
from automata.learn.dataset import DatasetConfig
from automata.record.reader import RecordingReader
from automata.replay import cli as replay_cli
from automata.replay import replayer
from automata.replay.replayer import replay

# Exact: the same model on the same inputs in the same order gives the same float32 outputs,
# and the supervisor's float64 arithmetic is the same code.
SAME = 0.0


@pytest.fixture(scope="module")
def learned_drive(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Six seconds of the learned model driving the backyard, its IMU packets back-dated."""
    return record_drive(tmp_path_factory.mktemp("learned"), seconds=6.0, late_imu=True)


def test_replaying_the_recorded_model_reproduces_every_final_command(
    learned_drive: list[Path],
) -> None:
    result = replay(learned_drive, model=LEARNED)
    assert len(result.steps) >= 200
    worst = max(
        max(
            abs(s.result.final.command.speed - s.recorded.final.speed),
            abs(s.result.final.command.curvature - s.recorded.final.curvature),
        )
        for s in result.steps
    )
    assert worst <= SAME
    # The model drove: the comparison is of learned commands, not of baseline fallbacks.
    used = sum(
        s.result.policy is not None and s.result.policy.source == "model" for s in result.steps
    )
    assert used >= 0.8 * len(result.steps)
    assert all(
        s.recorded.source == (s.result.policy.source if s.result.policy else None)
        for s in result.steps
    )
    # u_B too: the baseline planned the same from the same poses, scans and speeds.
    assert all(
        s.recorded.baseline == (s.result.decision.command if s.result.decision else None)
        for s in result.steps
    )


def test_the_recording_order_is_what_the_step_saw_not_the_stamps(
    learned_drive: list[Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The back-dated IMU packets come after their step in the file but before it in log
    time. Replay follows the file; in log-time order it would hand them to the step."""
    records = list(RecordingReader(learned_drive, order="written"))
    late = 0
    for i, r in enumerate(records):
        nxt = records[i + 1] if i + 1 < len(records) else None
        if r.topic == "/supervisor" and nxt is not None and nxt.topic == "/imu":
            late += nxt.log_time_ns < r.log_time_ns
    assert late >= 100  # most steps had two packets back-dated past them

    def by_log_time(paths: list[Path], order: str) -> RecordingReader:
        return RecordingReader(paths)

    monkeypatch.setattr(replayer, "RecordingReader", by_log_time)
    wrong = replay(learned_drive, model=LEARNED)
    assert any(s.result.final.command != s.recorded.final for s in wrong.steps)


def test_another_model_is_compared_with_what_was_sent(learned_drive: list[Path]) -> None:
    result = replay(learned_drive, model=ABLATION, latency_s=0.08)
    assert result.mode == "ablation"
    differs = [
        s
        for s in result.steps
        if abs(s.result.final.command.curvature - s.recorded.final.curvature) > 1e-3
    ]
    assert len(differs) > len(result.steps) // 2
    measured = [s.measured_speed for s in result.steps if math.isfinite(s.measured_speed)]
    assert len(measured) > 0.8 * len(result.steps)
    assert max(measured) > 1.0  # the car drove
    from automata.replay.summary import format_text, step_rows, summarise
    from automata.replay.turns import turn_zones

    zones = turn_zones(result.route)
    rows = step_rows(result, result.route, zones)
    text = format_text(summarise(result, rows, zones, {}))
    verdict = next(line for line in text.splitlines() if line.startswith("verdict: "))
    assert f"of {len(rows)} replayed commands differ from those sent" in verdict


def test_the_cli_writes_steps_summary_and_plot(
    learned_drive: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = ["replay", *map(str, learned_drive), "--model", str(LEARNED), "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    steps = summary["overall"]["steps"]
    assert summary["overall"]["same_as_sent"] == steps
    assert summary["controller_mode"] == "learned"
    assert summary["latency"]["shift_s"] == 0.08  # the shipped model's metadata: fixed 0.08 s
    assert "metadata" in summary["latency"]["shift_source"]
    assert summary["latency"]["recording_estimate"]["value_s"] >= 0.0
    labels = [t["label"] for t in summary["turns"]]
    assert labels == [f"T{i}" for i in range(1, 9)]
    assert any(t["passes"] for t in summary["turns"])
    for name in ("steps.csv", "summary.json", "summary.txt", "replay.png"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "steps.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == steps
    assert rows[0].keys() >= {"t_s", "turn", "replayed_speed", "sent_speed", "measured_speed"}
    assert any(r["turn"] == "T1" for r in rows)
    assert "replayed exactly as sent" in (out / "summary.txt").read_text()
    # The pace, from the poses: six seconds from rest, not yet a lap.
    pace = summary["pace"]
    assert pace["lap_times_s"] == []
    assert 4.0 < pace["seconds"] < 6.5
    assert 0.5 < pace["pose_speed"] == pytest.approx(pace["progress_m"] / pace["seconds"])
    assert pace["pose_speed"] < pace["plan_speed"] <= 2.0  # it started from rest
    assert 0.8 < pace["sent_share_of_plan"] < 1.05
    text = (out / "summary.txt").read_text()
    assert "pace: " in text
    assert "verdict: reproduced: every replayed command is the one sent" in text
    assert "car-u_B c RMS: " in text  # the columns are explained


def test_the_cli_replays_with_the_recorded_config_and_model_by_default(
    learned_drive: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["replay", *map(str, learned_drive), "--latency", "0.1"]) == 0
    printed = capsys.readouterr().out
    assert "(learned)" in printed
    assert "read 100.0 ms after each command (--latency)" in printed


def test_a_baseline_recording_replayed_with_the_learned_model(tmp_path: Path) -> None:
    files = record_drive(tmp_path / "rec", seconds=4.0, cfg=drive_config("baseline", None))
    result = replay(files, model=LEARNED)
    assert result.mode == "learned"
    assert all(s.recorded.source == "baseline" for s in result.steps)
    assert (
        sum(s.result.policy is not None and s.result.policy.source == "model" for s in result.steps)
        > 0
    )


def test_the_default_shift_is_the_training_default() -> None:
    assert DatasetConfig().latency_s == replay_cli.DEFAULT_LATENCY_S
