"""Which collection between the backyard's walls trains the best learned model?

    .venv/bin/python benchmarks/collection_modes.py [--laps N] [--json] [--only NAME ...]
                                                    [--train-seed S] [--latency S|auto ...]

Collects the experiment's 30 simulated minutes on the walled backyard twice, with
``drive: random`` and with ``drive: route``, and in the wall-free field (where the first
shipped models were collected), all seed 0 as ``automata bench experiment``; also random with
its speeds drawn from 1.0 m/s (``collect_speed_min``), 60 minutes of random, and both. Trains
the learned
model on each, on the two walled 30-minute ones together, and on the route's data for 100
epochs; and drives each N seeded laps at 2.0-2.5 m/s (where the controllers differ), with
the baseline on the same laps. Prints every failure per speed (a turn failed twice in a lap
counts twice). ``--only`` trains only the named variants (and collects only their data);
``--train-seed`` seeds the training alone (the data stay seed 0's), to see how much of a
difference is the training's luck. ``--latency`` trains each variant once per latency shift
of its samples (seconds, or ``auto``: the estimate ``automata train --latency auto`` takes
from that variant's recordings), and prints each model's validation curvature RMSE beside its
failures: the shift that predicts the data best is not the one that drives best. Takes about
25 minutes on the 2-core dev machine (about 2.5 minutes more per extra shift).
Figures, not a test: how the experiment's default collection
(``ExperimentConfig.collect_drive``, ``collect_minutes``, ``collect_speed_min``) was chosen.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np

from automata.bench.fast.experiment import (
    ExperimentConfig,
    collect,
    drive,
    paired_laps,
    train_models,
)
from automata.bench.worlds import CollectDrive, TrackName
from automata.control.ikd import Mode
from automata.latency import estimate_latency
from automata.learn.dataset import DatasetConfig, read_sessions

SPEEDS = (2.0, 2.1, 2.2, 2.3, 2.4, 2.5)

# A collection: where, how, simulated minutes, the lowest random speed (None: the config's 0).
COLLECTIONS: dict[str, tuple[TrackName | None, CollectDrive, float, float | None]] = {
    "random": ("backyard", "random", 30.0, None),
    "route": ("backyard", "route", 30.0, None),
    "field": (None, "random", 30.0, None),
    "random_v1": ("backyard", "random", 30.0, 1.0),
    "random_60": ("backyard", "random", 60.0, None),
    "random_60_v1": ("backyard", "random", 60.0, 1.0),
}
# A variant: the collections it trains on and its epochs.
VARIANTS: dict[str, tuple[tuple[str, ...], int]] = {
    "random": (("random",), 50),
    "route": (("route",), 50),
    "random+route": (("random", "route"), 50),
    "route, 100 epochs": (("route",), 100),
    "field (wall-free)": (("field",), 50),
    "random, from 1.0 m/s": (("random_v1",), 50),
    "random, 60 min": (("random_60",), 50),
    "random, 60 min, from 1.0 m/s": (("random_60_v1",), 50),
}


def _failures(
    mode: Mode, model: Path | None, laps: int, workers: int
) -> dict[float, tuple[int, float]]:
    """Per speed: the failed turns and the mean lap time at the pace driven (s)."""
    cfg = ExperimentConfig(laps=laps)
    done = drive(paired_laps(cfg, "backyard", SPEEDS, [(mode, model, None)]), workers)
    return {
        v: (
            sum(len(r.failures) for r in done if r.speed == v),
            float(np.mean([r.lap_time for r in done if r.speed == v])),
        )
        for v in SPEEDS
    }


AUTO = "auto"


def _shift(text: str) -> float | str:
    if text == AUTO:
        return text
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a latency shift of 0-1 s, or {AUTO}: got {text}")
    return value


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--laps", type=int, default=5, help="laps per speed (default 5)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--only",
        nargs="+",
        choices=VARIANTS,
        default=None,
        metavar="NAME",
        help="only these variants: " + ", ".join(repr(k) for k in VARIANTS),
    )
    p.add_argument("--train-seed", type=int, default=0, help="the training's seed (default 0)")
    p.add_argument(
        "--latency",
        nargs="+",
        type=_shift,
        default=[DatasetConfig().latency_s],
        metavar="S",
        help=f"the samples' latency shifts, s or {AUTO} (default {DatasetConfig().latency_s})",
    )
    args = p.parse_args()
    chosen = {k: v for k, v in VARIANTS.items() if args.only is None or k in args.only}
    results: dict[str, dict[float, tuple[int, float]]] = {}
    samples: dict[str, int] = {}
    rmse: dict[str, float] = {}  # the learned model's validation curvature RMSE, 1/m
    with tempfile.TemporaryDirectory(prefix="automata-collection-modes-") as tmp:
        out = Path(tmp)
        files: dict[str, list[Path]] = {}
        for name in sorted({c for data, _ in chosen.values() for c in data}):
            track, how, minutes, speed_min = COLLECTIONS[name]
            cfg = dataclasses.replace(
                ExperimentConfig(),
                collect_track=track,
                collect_drive=how,
                collect_minutes=minutes,
                collect_speed_min=speed_min,
                workers=args.workers,
            )
            files[name] = [f for r in collect(cfg, out / f"data_{name}") for f in r.files]
        for variant, (data_names, epochs) in chosen.items():
            data = [f for c in data_names for f in files[c]]
            for shift in args.latency:
                latency_s = shift if isinstance(shift, float) else _estimate(data)
                name = variant if len(args.latency) == 1 else f"{variant} @ {shift}"
                if shift == AUTO:
                    name += f" ({latency_s:.3f})"
                report = train_models(
                    data,
                    out / f"models_{len(samples)}",
                    seed=args.train_seed,
                    epochs=epochs,
                    patience=10,
                    kinds=("learned",),
                    latency_s=latency_s,
                )
                samples[name] = report.samples
                rmse[name] = report.validation_rmse["learned"]["curvature"]
                model = report.models.learned
                results[name] = _failures("learned", model, args.laps, args.workers)
    results["baseline"] = _failures("baseline", None, args.laps, args.workers)
    if args.json:
        figures = {"laps_per_speed": args.laps, "train_seed": args.train_seed}
        failures = {n: {v: f for v, (f, _) in r.items()} for n, r in results.items()}
        lap_times = {n: {v: t for v, (_, t) in r.items()} for n, r in results.items()}
        print(
            json.dumps(
                {
                    **figures,
                    "samples": samples,
                    "val_curvature_rmse": rmse,
                    "failures": failures,
                    "lap_time_s": lap_times,
                }
            )
        )
        return 0
    print(
        f"failures in {args.laps} backyard laps per speed (seed 0, training {args.train_seed}), "
        "and the mean lap time at the pace driven over all speeds"
    )
    width = max(30, *(len(k) for k in results))
    head = " ".join(f"{v:>4.1f}" for v in SPEEDS)
    print(f"  {'trained on':<{width}} {head}   sum  lap s  samples  val c RMSE")
    for name, row in results.items():
        cells = " ".join(f"{f:>4}" for f, _ in row.values())
        lap = float(np.mean([t for _, t in row.values()]))
        error = f"{rmse[name]:.3f}" if name in rmse else "-"
        print(
            f"  {name:<{width}} {cells} {sum(f for f, _ in row.values()):>5}  {lap:5.2f}"
            f"  {samples.get(name, '-')!s:>7}  {error:>10}"
        )
    return 0


def _estimate(files: list[Path]) -> float:
    """The latency ``automata train --latency auto`` would shift these recordings by."""
    return estimate_latency([s.motion_log() for s in read_sessions(files)]).latency_s


if __name__ == "__main__":
    raise SystemExit(main())
