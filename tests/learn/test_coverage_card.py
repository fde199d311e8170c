"""The training inputs' (v, |c|) coverage: in the dataset's summary, the card, the model's
metadata (which the car's policy reads back), and the warning when the top speeds are thin."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from automata import model_contract as mi
from automata.control.ikd import OnnxIkdModel
from automata.learn.cli import TOP_FRACTION, thin_top_warning
from automata.learn.dataset import Dataset
from automata.learn.nets import Normalisation, make_model
from automata.learn.release import release
from automata.model_coverage import SampleCoverage


def test_the_summary_counts_the_training_inputs(synthetic_dataset: Dataset) -> None:
    ds = synthetic_dataset
    cov = SampleCoverage.from_json(ds.summary()["coverage"])
    tr = ds.train_index
    v, c = ds.desired[tr, 0], np.abs(ds.desired[tr, 1])
    inside = (v < cov.speed_edges[-1]) & (c < cov.curvature_edges[-1])
    assert cov.total == int(inside.sum())
    # One cell by hand: the one of the first training sample.
    i = int(np.searchsorted(cov.speed_edges, v[0], side="right")) - 1
    j = int(np.searchsorted(cov.curvature_edges, c[0], side="right")) - 1
    lo_v, hi_v = cov.speed_edges[i], cov.speed_edges[i + 1]
    lo_c, hi_c = cov.curvature_edges[j], cov.curvature_edges[j + 1]
    here = (v >= lo_v) & (v < hi_v) & (c >= lo_c) & (c < hi_c)
    assert cov.count_at(float(v[0]), float(ds.desired[tr[0], 1])) == int(here.sum()) > 0
    # Validation samples are not what the model learned from.
    assert cov.total < len(ds)


def test_a_released_model_carries_its_coverage_to_the_card_and_the_car(
    synthetic_dataset: Dataset, tmp_path: Path
) -> None:
    ds = synthetic_dataset
    tr, va = ds.train_index, ds.val_index
    torch.manual_seed(0)
    model = make_model(
        "ablation", Normalisation.fit(ds.imu[tr], ds.desired[tr], ds.command[tr])
    ).eval()
    rel = release(
        model,
        "ablation",
        tmp_path / "m.onnx",
        data=ds.summary(),
        training={
            "config": {"seed": 0},
            "epochs_run": 0,
            "best_epoch": 0,
            "stopped_early": False,
            "seconds": 0.0,
        },
        validation_rmse={"ablation": {"speed": 0.1, "curvature": 0.1}},
        val_imu=ds.imu[va],
        val_desired=ds.desired[va],
        dynamic_batch=False,
    )
    loaded = OnnxIkdModel(rel.export.path, "ablation")
    assert loaded.coverage == ds.coverage()
    assert mi.META_COVERAGE in loaded.metadata
    md = rel.card_md.read_text()
    assert "Training samples by achieved speed" in md
    row = ds.coverage().counts[2]  # the 1.0-1.5 m/s band
    assert "| 1-1.5 | " + " | ".join(str(n) for n in row) + " |" in md
    # A summary without the coverage (a checkpoint from before it): no key, no check.
    old = {k: v for k, v in ds.summary().items() if k != "coverage"}
    rel_old = release(
        model,
        "ablation",
        tmp_path / "old.onnx",
        data=old,
        training={
            "config": {"seed": 0},
            "epochs_run": 0,
            "best_epoch": 0,
            "stopped_early": False,
            "seconds": 0.0,
        },
        validation_rmse={"ablation": {"speed": 0.1, "curvature": 0.1}},
        val_imu=ds.imu[va],
        val_desired=ds.desired[va],
        dynamic_batch=False,
    )
    assert OnnxIkdModel(rel_old.export.path, "ablation").coverage is None
    assert "Training samples by achieved speed" not in rel_old.card_md.read_text()


def test_train_warns_when_the_top_speeds_are_thin(synthetic_dataset: Dataset) -> None:
    ds = synthetic_dataset
    v = ds.desired[ds.train_index, 0]
    fast = float(np.percentile(v, 99))  # about 1 % of the samples are faster than this
    warning = thin_top_warning(ds, fast / TOP_FRACTION)
    assert warning is not None
    assert "warning" in warning
    slow = float(np.percentile(v, 50))  # half of them are
    assert thin_top_warning(ds, slow / TOP_FRACTION) is None
    # The dataset is what it is: only the training split counts.
    val_only = dataclasses.replace(ds, val=np.ones_like(ds.val))
    assert thin_top_warning(val_only, slow / TOP_FRACTION) is not None


def test_train_warns_of_few_minutes_and_of_a_drive_spent_slow(synthetic_dataset: Dataset) -> None:
    from automata.learn.cli import ADVISED_MINUTES, data_warnings

    ds = synthetic_dataset
    minutes = sum(
        float(ds.t_ns[ds.session == k].max() - ds.t_ns[ds.session == k].min()) / 60e9
        for k in np.unique(ds.session)
    )
    assert minutes < ADVISED_MINUTES  # the synthetic drive is short
    warnings = data_warnings(ds)
    assert any(f"{minutes:.1f} minutes of driving" in w for w in warnings)
    slow = dataclasses.replace(ds, drops={**ds.drops, "low_speed": ds.candidates // 2})
    assert any("50% of the commands were dropped as slow" in w for w in data_warnings(slow))
    brisk = dataclasses.replace(ds, drops={**ds.drops, "low_speed": 0})
    assert not any("dropped as slow" in w for w in data_warnings(brisk))
