"""Training speed: the paper's data size (24,418 samples), 50 epochs, on this CPU.

    .venv/bin/python benchmarks/train_speed.py [--samples N] [--epochs N] [--threads N] [--json]

A synthetic drive with a known terrain effect (``automata.learn.synthetic``) is recorded
through the real MCAP writer and read back by the dataset builder (timed apart); the training
split is cut to exactly ``--samples`` samples; the learned model (f_theta, the large one) is
trained for ``--epochs`` epochs without early stopping, with the recipe of ``automata train``
(Adam 3e-4, weight decay 1e-3, batch 64, seeded, deterministic).

Target: train_seconds <= 60 on the 2-core dev machine (the paper: < 5 min on a laptop GPU).
Figures, not a test. With --json: one JSON object with at least the keys samples, epochs and
train_seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time

import numpy as np

from automata.learn import synthetic
from automata.learn.dataset import Dataset, build_dataset
from automata.learn.metrics import IDEAL
from automata.learn.train import TrainConfig, train, validation_table

PAPER_SAMPLES = 24_418
# Commands at 40 Hz, ~76% of them training samples after the validation blocks and guards.
_SECONDS_PER_SAMPLE = 1.0 / 40.0 / 0.74


def _cut_training_split(ds: Dataset, n: int) -> Dataset:
    tr, va = ds.train_index, ds.val_index
    if len(tr) < n:
        raise SystemExit(f"only {len(tr)} training samples were generated, {n} wanted")
    keep = np.sort(np.concatenate([tr[:n], va]))
    return dataclasses.replace(
        ds,
        desired=ds.desired[keep],
        imu=ds.imu[keep],
        command=ds.command[keep],
        t_ns=ds.t_ns[keep],
        session=ds.session[keep],
        val=ds.val[keep],
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=PAPER_SAMPLES, help="training samples")
    p.add_argument("--epochs", type=int, default=50)
    p.add_argument("--threads", type=int, default=TrainConfig().threads)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()

    drive = synthetic.drive(args.samples * _SECONDS_PER_SAMPLE + 30.0, seed=11)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        files = synthetic.write_recording(tmp, drive)
        record_s = time.perf_counter() - t
        t = time.perf_counter()
        ds = build_dataset(files)
        dataset_s = time.perf_counter() - t
    ds = _cut_training_split(ds, args.samples)
    cfg = TrainConfig(max_epochs=args.epochs, threads=args.threads)
    result = train("learned", ds, cfg, early_stopping=False)
    table = validation_table(ds, {"learned": result})
    figures = {
        "samples": len(ds.train_index),
        "epochs": result.epochs_run,
        "train_seconds": round(result.seconds, 2),
        "seconds_per_epoch": round(result.seconds / result.epochs_run, 3),
        "threads": args.threads,
        "val_samples": len(ds.val_index),
        "dataset_seconds": round(dataset_s, 2),
        "record_seconds": round(record_s, 2),
        "val_rmse_speed_learned": round(table["learned"].speed, 4),
        "val_rmse_speed_ideal": round(table[IDEAL].speed, 4),
        "val_rmse_curvature_learned": round(table["learned"].curvature, 4),
        "val_rmse_curvature_ideal": round(table[IDEAL].curvature, 4),
    }
    if args.json:
        print(json.dumps(figures))
    else:
        width = max(map(len, figures))
        for key, value in figures.items():
            print(f"{key:<{width}}  {value}")
        verdict = "meets" if result.seconds <= 60 else "misses"
        print(f"{verdict} the target of 60 s for {args.samples} samples x {args.epochs} epochs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
