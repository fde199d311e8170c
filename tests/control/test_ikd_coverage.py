"""The policy's coverage check: a desired motion where the training data were thin glides to
the baseline, counted; a model without coverage metadata runs exactly as before."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from onnx_models import constant_weights, metadata_for, write_model

from automata import model_contract as mi
from automata.config import CarConfig
from automata.control.ikd import IkdPolicy, ModelMismatch, OnnxIkdModel
from automata.control.uncertainty_blend import BlendSettings
from automata.messages import Command
from automata.model_coverage import CoverageFormatError, SampleCoverage

CAR = CarConfig()
PERIOD_NS = 25_000_000  # the control step at 40 Hz
MODEL = Command(1.0, 0.2)  # what the constant model always answers
INSIDE = Command(1.2, 0.5)
OUTSIDE = Command(2.6, 0.5)


def coverage_text() -> str:
    # 50 samples in the cell of INSIDE, 5 in the cell of OUTSIDE, nothing elsewhere.
    v = [1.2] * 50 + [2.6] * 5
    c = [0.5] * 50 + [-0.45] * 5
    return SampleCoverage.of(v, c).to_metadata()


def model_path(tmp_path: Path, coverage: str | None) -> Path:
    meta = metadata_for("ablation", coverage=coverage)
    weights = constant_weights("ablation", MODEL.speed, MODEL.curvature)
    return write_model(tmp_path / "m.onnx", weights, metadata=meta)


def policy(tmp_path: Path, coverage: str | None, min_samples: int = 10) -> IkdPolicy:
    path = model_path(tmp_path, coverage)
    model = OnnxIkdModel(path, "ablation")
    return IkdPolicy("ablation", model, car=CAR, coverage_min_samples=min_samples)


def test_sample_coverage_counts_cells_and_round_trips_through_metadata() -> None:
    cov = SampleCoverage.from_metadata(coverage_text())
    assert cov.count_at(1.2, 0.5) == 50
    assert cov.count_at(1.2, -0.5) == 50  # |c|: both sides share a cell
    assert cov.count_at(2.6, 0.41) == 5
    assert cov.count_at(0.2, 0.0) == 0
    assert cov.count_at(99.0, 0.0) == 0  # beyond the grid
    assert cov.count_at(float("nan"), 0.0) == 0
    assert cov.total == 55
    assert cov.share_from(2.5) == pytest.approx(5 / 55)


@pytest.mark.parametrize(
    "text",
    [
        "not json",
        '{"version": 99, "speed_edges": [0, 1], "abs_curvature_edges": [0, 1], "counts": [[1]]}',
        '{"version": 1, "speed_edges": [0, 1], "abs_curvature_edges": [0, 1], "counts": [[1, 2]]}',
        '{"version": 1, "speed_edges": [1, 0], "abs_curvature_edges": [0, 1], "counts": [[1]]}',
        '{"version": 1, "speed_edges": [0, 1], "abs_curvature_edges": [0, 1], "counts": [[-1]]}',
    ],
)
def test_a_malformed_coverage_is_refused(text: str) -> None:
    with pytest.raises(CoverageFormatError):
        SampleCoverage.from_metadata(text)


def test_a_model_with_a_malformed_coverage_is_refused_naming_the_key(tmp_path: Path) -> None:
    with pytest.raises(ModelMismatch, match=mi.META_COVERAGE):
        OnnxIkdModel(model_path(tmp_path, "[1, 2]"), "ablation")


def test_outside_the_coverage_the_command_glides_to_the_baseline_and_is_counted(
    tmp_path: Path,
) -> None:
    p = policy(tmp_path, coverage_text())
    now = 0
    # Inside: blended in from the baseline (w starts at 1), then the model's own.
    for _ in range(20):
        out = p.command(INSIDE, None, now)
        now += PERIOD_NS
    assert out.command.speed == pytest.approx(MODEL.speed, abs=1e-6)
    assert out.blend == 0.0
    # Outside (5 samples < 10): w rises no faster than dt / blend_time to 1.
    weights = []
    for _ in range(12):
        out = p.command(OUTSIDE, None, now)
        weights.append(out.blend)
        now += PERIOD_NS
    step = PERIOD_NS / 1e9 / BlendSettings().blend_time_s
    assert np.all(np.diff([0.0, *weights]) <= step + 1e-9)
    assert weights[-1] == 1.0
    assert out.command == OUTSIDE  # the baseline's u_B, exactly
    c = p.counters()
    assert c.outside_coverage == 12
    assert c.uncertain == 12
    assert c.blending
    assert "outside 12" in c.blend_line()


def test_a_model_without_coverage_runs_exactly_as_before(tmp_path: Path) -> None:
    p = policy(tmp_path, None)
    out = p.command(OUTSIDE, None, 0)  # the first step: no glide in, no blend
    assert out.command.speed == pytest.approx(MODEL.speed, abs=1e-6)
    assert out.command.curvature == pytest.approx(MODEL.curvature, abs=1e-6)
    assert (out.uncertainty, out.blend) == (None, 0.0)
    c = p.counters()
    assert not c.blending
    assert c.outside_coverage is None
    assert c.blend_line() == ""


def test_min_samples_0_turns_the_check_off(tmp_path: Path) -> None:
    p = policy(tmp_path, coverage_text(), min_samples=0)
    out = p.command(OUTSIDE, None, 0)
    assert out.command.speed == pytest.approx(MODEL.speed, abs=1e-6)
    assert not p.counters().blending


def test_the_threshold_is_the_configured_minimum(tmp_path: Path) -> None:
    p = policy(tmp_path, coverage_text(), min_samples=5)  # the outside cell holds 5
    now = 0
    for _ in range(20):
        out = p.command(OUTSIDE, None, now)
        now += PERIOD_NS
    assert out.command.speed == pytest.approx(MODEL.speed, abs=1e-6)
    assert p.counters().outside_coverage == 0
