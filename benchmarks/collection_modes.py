"""Which collection between the backyard's walls trains the best learned model?

    .venv/bin/python benchmarks/collection_modes.py [--laps N] [--json]

Collects the experiment's 30 simulated minutes on the walled backyard twice, with
``drive: random`` and with ``drive: route``, and in the wall-free field (the models before
issue 12), all seed 0 as ``automata bench experiment``; trains the learned model on each, on
the two walled ones together, and on the route's data for 100 epochs; and drives each N
seeded laps at 2.0-2.5 m/s (where the controllers differ), with the baseline on the same laps.
Prints every failure per speed (a turn failed twice in a lap counts twice). Takes over 30
minutes on the 2-core dev machine. Figures, not a test: how the experiment's default
collection (``ExperimentConfig.collect_drive``) was chosen.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from automata.bench.experiment import (
    CARROT_DISTANCE,
    ExperimentConfig,
    collect,
    drive,
    lap_seed,
    train_models,
)
from automata.bench.fast import CollectDrive, LapSpec, TrackName
from automata.bench.track import CORRIDOR_WIDTH
from automata.control.ikd import Mode

SPEEDS = (2.0, 2.1, 2.2, 2.3, 2.4, 2.5)


def _failures(mode: Mode, model: Path | None, laps: int, workers: int) -> dict[float, int]:
    specs = [
        LapSpec(
            track="backyard",
            mode=mode,
            speed=v,
            trial=k,
            seed=lap_seed(0, "backyard", v, k),
            model=model,
            corridor_width=CORRIDOR_WIDTH,
            carrot_distance=CARROT_DISTANCE,
        )
        for v in SPEEDS
        for k in range(laps)
    ]
    done = drive(specs, workers)
    return {v: sum(len(r.failures) for r in done if r.speed == v) for v in SPEEDS}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--laps", type=int, default=5, help="laps per speed (default 5)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    results: dict[str, dict[float, int]] = {}
    samples: dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix="automata-collection-modes-") as tmp:
        out = Path(tmp)
        files: dict[str, list[Path]] = {}
        where: dict[str, tuple[TrackName | None, CollectDrive]] = {
            "random": ("backyard", "random"),
            "route": ("backyard", "route"),
            "field": (None, "random"),
        }
        for name, (track, how) in where.items():
            cfg = dataclasses.replace(
                ExperimentConfig(), collect_track=track, collect_drive=how, workers=args.workers
            )
            files[name] = [f for r in collect(cfg, out / f"data_{name}") for f in r.files]
        variants = {
            "random": (files["random"], 50),
            "route": (files["route"], 50),
            "random+route": (files["random"] + files["route"], 50),
            "route, 100 epochs": (files["route"], 100),
            "field (wall-free)": (files["field"], 50),
        }
        for name, (data, epochs) in variants.items():
            report = train_models(
                data,
                out / f"models_{len(samples)}",
                seed=0,
                epochs=epochs,
                patience=10,
                kinds=("learned",),
            )
            samples[name] = report.samples
            results[name] = _failures("learned", report.models.learned, args.laps, args.workers)
    results["baseline"] = _failures("baseline", None, args.laps, args.workers)
    if args.json:
        print(json.dumps({"laps_per_speed": args.laps, "samples": samples, "failures": results}))
        return 0
    print(f"failures in {args.laps} backyard laps per speed (seed 0)")
    print(f"  {'trained on':<30} " + " ".join(f"{v:>4.1f}" for v in SPEEDS) + "   sum  samples")
    for name, row in results.items():
        cells = " ".join(f"{row[v]:>4}" for v in SPEEDS)
        print(f"  {name:<30} {cells} {sum(row.values()):>5}  {samples.get(name, '-')!s:>7}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
