"""The experiment end to end, small: collect, train, drive every controller, report."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
import yaml

from automata import exit_codes
from automata.bench.fast.experiment import (
    FALLBACK,
    HALL,
    ExperimentConfig,
    ExperimentResult,
    Models,
    hall_controllers,
    lap_seed,
    lap_specs,
    run_experiment,
    to_json_all,
)
from automata.cli import main
from automata.config import CarConfig, ControllerConfig, ImuConfig
from automata.control.ikd import IkdPolicy

# The module's fixture runs the whole experiment once, small (collection, two training seeds
# and the held-out drive, the ensemble, the hall's own model, every controller's laps): about a
# minute on a quiet 2-core machine, so the suite's 120 s per test is too tight beside a load.
pytestmark = pytest.mark.timeout(360)


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> ExperimentResult:
    return run_experiment(ExperimentConfig.quick(seed=1), tmp_path_factory.mktemp("quick"))


def _no_nan(text: str) -> object:
    def refuse(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_quick_experiment_runs_every_step(quick: ExperimentResult) -> None:
    cfg = quick.config
    assert set(quick.phases) >= {"collect", "train", "drive_backyard", "drive_indoor", "total"}
    assert "drive_seeds" in quick.phases
    assert set(quick.phases) >= {"hall_collect", "hall_train", "drive_hall"}
    assert quick.training is not None
    assert quick.training.samples > 1000
    # The hall's own model, from its own drive: route collection (1 simulated minute).
    assert quick.hall_training is not None
    assert quick.hall_training.samples > 500
    assert quick.hall_training.data_hash != quick.training.data_hash
    assert quick.hall_model == quick.models.learned.parent / "hall_learned.onnx"
    assert quick.hall_model.with_suffix(".card.md").is_file()
    # Every controller drove every setting once.
    expected = len(cfg.backyard_speeds) * 3 + len(cfg.indoor_speeds) * 2 + len(cfg.hall_speeds) * 4
    assert len(quick.laps) == expected
    assert {(r.track, r.mode) for r in quick.laps} == {
        ("backyard", "baseline"),
        ("backyard", "ablation"),
        ("backyard", "learned"),
        ("indoor", "baseline"),
        ("indoor", "learned"),
        (HALL, "baseline"),
        (HALL, "learned"),
        (HALL, FALLBACK),
        (HALL, "hall_learned"),
    }
    for r in quick.laps:
        if r.mode == "baseline":
            assert r.model_share == 0.0
        else:  # the model drove (the learned one once its IMU window had filled)
            assert r.model_share > 0.5, (r.track, r.mode, r.speed)
        # Only the ensemble blends; its weight is a mean of weights in [0, 1].
        assert (r.mode == FALLBACK) == math.isfinite(r.blend_mean), (r.mode, r.blend_mean)
        if r.mode == FALLBACK:
            assert 0.0 <= r.blend_mean <= 1.0
    # The ensemble is the learned model's: member 0 is the learned model, and it loads as one.
    assert quick.models.ensemble.is_file()
    assert "Uncertainty calibration" in quick.models.ensemble.with_suffix(".card.md").read_text()
    # The trained models satisfy the runtime's contract.
    car, imu = CarConfig(), ImuConfig()
    for kind in ("learned", "ablation"):
        path = quick.models.for_mode(kind)
        assert path is not None
        assert path.with_suffix(".card.md").is_file()
        IkdPolicy.from_config(ControllerConfig(mode=kind, model=path), car, imu)  # type: ignore[arg-type]
    fallback = ControllerConfig(mode="learned", model=quick.models.ensemble)
    assert IkdPolicy.from_config(fallback, car, imu).counters().blending


def test_the_learned_model_is_chosen_among_training_seeds_by_a_held_out_drive(
    quick: ExperimentResult,
) -> None:
    cfg = quick.config
    choice = quick.seeds
    assert choice is not None
    tried = [c.seed for c in choice.scores]
    assert tried == [cfg.seed, cfg.seed + 1]
    best = min(choice.scores, key=lambda c: (c.ratio, c.lap_time, c.seed))
    assert choice.chosen == best.seed
    assert all(c.baseline_at_pace > 0.0 for c in choice.scores)  # 2.1-2.5 m/s fail turns
    # The models kept are trained at that seed, and their cards say so.
    card = json.loads(quick.models.learned.with_suffix(".card.json").read_text())
    assert card["training"]["config"]["seed"] == choice.chosen
    # Every learned row of the backyard's model has its spread over the seeds.
    assert set(choice.spreads) == {"backyard", "indoor", HALL}
    for track, rows in choice.spreads.items():
        row = rows["learned"]
        assert row.seeds == (choice.chosen, *(s for s in tried if s != choice.chosen))
        lo, mid, hi = row.failed_turns
        assert lo <= mid <= hi, track
        kept = quick.summaries[track].controllers["learned"].failed_turns
        assert lo <= kept <= hi
    assert "over 2 training seeds (min/median/max)" in (quick.out / "report.md").read_text()
    data = _no_nan((quick.out / "results.json").read_text())
    assert isinstance(data, dict)
    assert data["seeds"]["chosen"] == choice.chosen
    assert len(data["seeds"]["held_out"]) == 2


def test_quick_experiment_writes_tables_json_and_plots(quick: ExperimentResult) -> None:
    out = quick.out
    data = _no_nan((out / "results.json").read_text())
    assert isinstance(data, dict)
    assert data["laps"] == len(quick.laps)
    assert data["laps_per_second"] > 0
    back = data["tracks"]["backyard"]["controllers"]
    back_speeds = data["tracks"]["backyard"]["speeds"]
    assert set(back) == {"baseline", "ablation", "learned"}
    for c in back.values():
        assert len(c["failed_turns"]) == len(quick.config.backyard_speeds)
        assert all(len(row) == 8 for row in c["failed_turns"])
        assert 0.0 <= c["success_rate"] <= 1.0
        assert c["cross_track_mean_m"] > 0.0
        assert c["paper_failed_turns"] is not None
        # Pace beside failures: every speed's lap time and ground speed, against the baseline's.
        assert all(t > 0.0 for t in c["lap_time_s"])
        assert all(0.0 < g < v + 0.5 for g, v in zip(c["ground_speed"], back_speeds, strict=True))
        assert all(0.0 < h < 1.2 for h in c["speed_held"])
        assert c["equal_pace"]["baseline_failed_turns"] >= 0.0
    assert back["baseline"]["lap_time_ratio"] == [1.0] * len(back_speeds)
    assert back["baseline"]["equal_pace"]["ratio"] in (None, 1.0)
    assert set(data["tracks"]["indoor"]["controllers"]) == {"baseline", "learned"}
    hall = data["tracks"][HALL]
    assert hall["turns"] == ["T1", "T2", "T3", "T4", "T5"]
    assert hall["speeds"] == list(quick.config.hall_speeds)
    assert list(hall["controllers"]) == ["baseline", "learned", FALLBACK, "hall_learned"]
    assert 0.0 <= hall["controllers"][FALLBACK]["blend_mean"] <= 1.0
    assert data["models"]["ensemble"] == str(quick.models.ensemble)
    assert hall["paper_failure_ratio"] == pytest.approx(26 / 101)  # the paper's unseen terrain
    base = hall["controllers"]["baseline"]
    assert sum(map(sum, base["failed_turns"])) > 0  # 2.2 m/s on wet tile fails a turn
    for c in hall["controllers"].values():
        assert all(len(row) == 5 for row in c["failed_turns"])
        assert 0.0 <= c["success_rate"] <= 1.0
        assert c["failure_ratio"] == sum(map(sum, c["failed_turns"])) / sum(
            map(sum, base["failed_turns"])
        )
    assert data["models"][HALL]["trained"] is True
    paper = yaml.safe_load((out / "results.yaml").read_text())
    assert set(paper) == {"seen", "unseen", HALL}
    assert paper["seen"]["trials_per_turn"] == 1
    assert paper["seen"]["baseline"] == back["baseline"]["failed_turns"]
    text = (out / "report.txt").read_text()
    assert "paper" in text
    assert "learned" in text
    for v in quick.config.backyard_speeds:
        png = out / "plots" / f"backyard_{v:.1f}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "plots" / "indoor_failure_rates.png").stat().st_size > 1000
    assert (out / "plots" / "hall_failure_rates.png").stat().st_size > 1000
    assert (out / "plots" / "backyard_pace.png").stat().st_size > 1000
    assert (out / "plots" / "hall_2.2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "== hall:" in text
    assert "hall_learned" in text
    assert "paper (unseen): 0.257" in text
    assert "### hall:" in (out / "report.md").read_text()
    assert to_json_all(quick)["tracks"] == data["tracks"]


def test_laps_are_paired_across_controllers() -> None:
    cfg = ExperimentConfig(laps=2, backyard_speeds=(2.0,), indoor_speeds=(2.4,))
    specs = lap_specs(cfg, Models(Path("l.onnx"), Path("a.onnx"), Path("e.onnx")))
    back = specs["backyard"]
    assert len(back) == 2 * 3
    by_trial: dict[int, set[int]] = {}
    for s in back:
        by_trial.setdefault(s.trial, set()).add(s.seed)
        assert s.model == (None if s.mode == "baseline" else Path(f"{s.mode[0]}.onnx"))
    assert all(len(seeds) == 1 for seeds in by_trial.values())  # one seed per trial
    assert by_trial[0] != by_trial[1]
    assert lap_seed(0, "backyard", 2.0, 0) != lap_seed(0, "indoor", 2.0, 0)
    assert lap_seed(0, "backyard", 2.0, 0) != lap_seed(1, "backyard", 2.0, 0)
    assert lap_seed(0, HALL, 2.0, 0) not in (lap_seed(0, t, 2.0, 0) for t in ("backyard", "indoor"))


def test_hall_laps_take_any_mode_and_its_own_model() -> None:
    cfg = ExperimentConfig(laps=2, hall_speeds=(2.0, 2.4))
    models = Models(Path("l.onnx"), Path("a.onnx"), Path("e.onnx"))
    own = Models.in_dir(Path("m"), HALL)
    assert own.learned == Path("m/hall_learned.onnx")
    # Without its own model (not trained yet) the hall has the backyard models' laps only.
    before = lap_specs(cfg, models)[HALL]
    assert {(s.mode, s.model, s.label) for s in before} == {
        ("baseline", None, None),
        ("learned", Path("l.onnx"), None),
    }
    hall = lap_specs(cfg, models, own)[HALL]
    assert len(hall) == 2 * 2 * 3
    mine = [s for s in hall if s.label == "hall_learned"]
    assert {(s.mode, s.model) for s in mine} == {("learned", own.learned)}
    # Paired: every controller drives lap k of a speed with the same seed and terrain.
    for v in cfg.hall_speeds:
        for trial in range(cfg.laps):
            same = {(s.seed, s.terrain_seed) for s in hall if s.speed == v and s.trial == trial}
            assert same == {(lap_seed(cfg.seed, HALL, v, trial), cfg.seed)}
    # Another controller on the hall is one more mode in the tuple.
    more = dataclasses.replace(cfg, hall_modes=("baseline", "learned", "ablation"))
    extra = [s for s in lap_specs(more, models, own)[HALL] if s.mode == "ablation"]
    assert len(extra) == 2 * 2
    assert {s.model for s in extra} == {Path("a.onnx")}
    assert hall_controllers(more) == ("baseline", "learned", "ablation", "hall_learned")
    # Off: no hall laps at all, the other tracks' unchanged.
    off = dataclasses.replace(cfg, hall=False)
    assert HALL not in lap_specs(off, models, own)
    assert lap_specs(off, models)["backyard"] == lap_specs(cfg, models)["backyard"]
    with pytest.raises(ValueError, match="hall_own_modes"):
        ExperimentConfig(hall_own_modes=("baseline",))


def test_cli_experiment_json_drives_given_models(
    quick: ExperimentResult, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    models_dir = quick.models.learned.parent
    argv = ["bench", "experiment", "--quick", "--json", "--no-progress"]
    argv += ["--out", str(tmp_path), "--models", str(models_dir), "--seed", "1"]
    assert main(argv) == 0
    data = _no_nan(capsys.readouterr().out)
    assert isinstance(data, dict)
    assert data["models"]["trained"] is False
    assert "collect" not in data["phases_s"]
    # The hall's own model lies beside the given ones: driven, not trained again.
    assert "hall_collect" not in data["phases_s"]
    assert data["models"][HALL]["trained"] is False
    # The same models, seeds and settings drive the same laps as in the full run.
    ours = json.loads((quick.out / "results.json").read_text())["tracks"]
    assert data["tracks"] == ours


def test_cli_lap_and_collect(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "lap", "--speed", "2.5", "--json"]) == 0
    lap = json.loads(capsys.readouterr().out)
    assert lap["completed"] is True
    assert lap["failures"]  # 2.5 m/s on the backyard fails some turn
    assert lap["baseline"] is None  # the baseline is its own reference
    assert lap["lap_time_s"] > lap["sim_seconds"]  # the jumps past its failures left out
    assert 0.0 < lap["ground_speed"] < lap["plan_speed"] <= 2.5
    out = tmp_path / "rec" / "data.mcap"
    assert main(["bench", "collect", "--out", str(out), "--minutes", "0.1", "--seed", "3"]) == 0
    assert "training samples: " in capsys.readouterr().out  # what the recording gives
    assert out.is_file()
    assert list(out.parent.iterdir()) == [out]  # no leftovers next to it
    # An existing recording is not overwritten: refused as given, before anything runs.
    again = ["bench", "collect", "--out", str(out), "--minutes", "0.1", "--seed", "3"]
    assert main(again) == exit_codes.USAGE
    capsys.readouterr()
    routed = tmp_path / "route.mcap"
    walled = ["bench", "collect", "--out", str(routed), "--minutes", "0.2", "--seed", "3"]
    assert main([*walled, "--track", "indoor", "--drive", "route", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["track"] == "indoor"
    assert figures["drive"] == "route"
    assert figures["collisions"] == 0
    assert figures["samples"] > 0
    assert figures["coverage_achieved"]["cells_covered"] > 0
    assert main([*walled, "--drive", "route"]) == exit_codes.USAGE  # a route drive needs a track
    assert main(["bench", "lap", "--speed", "2.0", "--mode", "learned"]) == exit_codes.USAGE


def test_cli_lap_judges_a_model_against_the_baseline_on_the_same_lap(
    quick: ExperimentResult, capsys: pytest.CaptureFixture[str]
) -> None:
    model = str(quick.models.learned)
    assert main(["bench", "lap", "--speed", "2.0", "--mode", "learned", "--model", model]) == 0
    text = capsys.readouterr().out
    assert "the baseline on the same lap: pace: lap time" in text
    argv = ["bench", "lap", "--speed", "2.0", "--mode", "learned", "--model", model, "--json"]
    assert main(argv) == 0
    lap = json.loads(capsys.readouterr().out)
    base = lap["baseline"]
    assert lap["lap_time_ratio"] == pytest.approx(lap["lap_time_s"] / base["lap_time_s"])
    assert lap["ground_speed_ratio"] == pytest.approx(lap["ground_speed"] / base["ground_speed"])


def test_model_comparison_sees_weights_not_dates(quick: ExperimentResult, tmp_path: Path) -> None:
    from automata.learn.model_diff import model_differences as _model_differences

    learned, ablation = quick.models.learned, quick.models.ablation
    assert _model_differences(learned, learned) == []
    assert _model_differences(learned, ablation)  # another network altogether
    assert _model_differences(learned, tmp_path / "missing.onnx") == [
        f"{tmp_path / 'missing.onnx'}: no such model"
    ]
