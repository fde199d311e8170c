"""Training: beats ideal kinematics where the terrain changes the car; seeded; early stops."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from automata.learn import nets
from automata.learn.dataset import Dataset
from automata.learn.metrics import IDEAL
from automata.learn.train import (
    TrainConfig,
    TrainResult,
    ideal_loss,
    plot_losses,
    predict,
    train,
    validation_table,
)

EPOCHS = 10


@pytest.fixture(scope="module")
def results(synthetic_dataset: Dataset) -> dict[str, TrainResult]:
    cfg = TrainConfig(max_epochs=EPOCHS)
    return {k: train(k, synthetic_dataset, cfg) for k in ("learned", "ablation")}


def test_learned_beats_ablation_beats_ideal_kinematics(
    synthetic_dataset: Dataset, results: dict[str, TrainResult]
) -> None:
    table = validation_table(synthetic_dataset, results)
    ideal, learned, ablation = table[IDEAL], table["learned"], table["ablation"]
    # The rough patches scale speed by 0.8 and curvature by 0.6: ideal kinematics is wrong
    # there, the ablation can only learn the average, the IMU tells the patches apart.
    assert learned.speed < 0.6 * ideal.speed
    assert learned.curvature < 0.6 * ideal.curvature
    assert learned.speed < ablation.speed
    assert learned.curvature < ablation.curvature
    assert ablation.speed < ideal.speed
    best = results["learned"].val_loss[results["learned"].best_epoch - 1]
    assert best < ideal_loss(synthetic_dataset, TrainConfig())


def test_loss_is_the_h_weighted_error_in_si_units(
    synthetic_dataset: Dataset, results: dict[str, TrainResult]
) -> None:
    r = results["learned"]
    va = synthetic_dataset.val_index
    pred = predict(r.model, synthetic_dataset.imu[va], synthetic_dataset.desired[va])
    err = (pred.astype(np.float64) - synthetic_dataset.command[va]) ** 2
    assert err.sum(axis=1).mean() == pytest.approx(min(r.val_loss), rel=1e-4)
    assert r.best_epoch == int(np.argmin(r.val_loss)) + 1  # the kept weights are the best


def test_same_seed_same_model(synthetic_dataset: Dataset) -> None:
    cfg = TrainConfig(max_epochs=2, seed=7)
    a = train("ablation", synthetic_dataset, cfg)
    b = train("ablation", synthetic_dataset, cfg)
    assert a.train_loss == b.train_loss
    for (ka, va), (kb, vb) in zip(
        a.model.state_dict().items(), b.model.state_dict().items(), strict=True
    ):
        assert ka == kb
        assert torch.equal(va, vb)
    c = train("ablation", synthetic_dataset, TrainConfig(max_epochs=2, seed=8))
    assert c.train_loss != a.train_loss


def test_early_stopping_on_a_flat_validation_loss(synthetic_dataset: Dataset) -> None:
    # A learning rate too small to move a float32 weight: the validation loss never improves.
    r = train("ablation", synthetic_dataset, TrainConfig(lr=1e-30, patience=2, max_epochs=50))
    assert r.stopped_early
    assert r.epochs_run == 3
    assert r.best_epoch == 1


def test_hyperparameters_and_sizes_are_the_papers() -> None:
    cfg = TrainConfig()
    assert (cfg.lr, cfg.weight_decay, cfg.batch_size, cfg.max_epochs) == (3e-4, 1e-3, 64, 50)
    z = np.zeros((10, 2), np.float32)
    norm = nets.Normalisation.fit(np.zeros((10, 100, 6), np.float32), z, z)
    learned = nets.LearnedIKD(norm)
    sizes = [(m.in_features, m.out_features) for m in learned.encoder if hasattr(m, "in_features")]
    assert sizes == [(600, 256), (256, 256), (256, 2)]
    head = [(m.in_features, m.out_features) for m in learned.head if hasattr(m, "in_features")]
    assert head == [(4, 32), (32, 32), (32, 2)]
    ablation = nets.AblationIKD(norm)
    head = [(m.in_features, m.out_features) for m in ablation.head if hasattr(m, "in_features")]
    assert head == [(2, 32), (32, 32), (32, 2)]


def test_loss_plot_is_a_png(results: dict[str, TrainResult], tmp_path: Path) -> None:
    path = plot_losses(results, tmp_path / "loss.png", baseline=0.1)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
