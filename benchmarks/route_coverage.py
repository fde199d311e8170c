"""How fast does `collect.drive: route` drive, and does it touch a wall, per speed option?

    .venv/bin/python benchmarks/route_coverage.py [--minutes 10] [--track backyard]
        [--seeds 0] [--only NAME ...] [--json]

Collects ``--minutes`` simulated minutes of ``drive: route`` in fast mode (the runtime's
collect step on the simulator, as ``automata bench collect --drive route``, the bench's 1.0 m
corridor and the experiment's carrot) per variant of the collector's speed options
(``collect.speed_top_share``, ``collect.speed_perturbation``, and ``collect.speed_min`` for
comparison), and prints per variant the share of the commands sent at or above 90 % of
``collect.speed_max`` (the goal: >= 10 %), the median and 90th percentile command speed, the
walls touched and the stuck stops, and the collector's interventions. Figures, not a test:
how the defaults of the speed options were chosen. About 50 s per variant and 10 minutes on
the 2-core dev machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from automata.bench.fast.experiment import collection_seed
from automata.bench.fast.mode import bench_config, run_collection
from automata.bench.sim.track import CORRIDOR_WIDTH
from automata.bench.worlds import CARROT_DISTANCE
from automata.learn.dataset import read_sessions

TOP_SHARE = 0.9  # of collect.speed_max: the goal's top of the range
GOAL = 0.10  # share of the commands at the top

# Every variant states both options: the config's defaults are one of them.
VARIANTS: dict[str, dict[str, object]] = {
    "uniform": {"collect.speed_top_share": 0.0, "collect.speed_perturbation": 0.0},
    "top 0.3": {"collect.speed_top_share": 0.3, "collect.speed_perturbation": 0.0},
    "top 0.5": {"collect.speed_top_share": 0.5, "collect.speed_perturbation": 0.0},
    "speed +-0.5": {"collect.speed_top_share": 0.0, "collect.speed_perturbation": 0.5},
    "top 0.3, speed +-0.5": {
        "collect.speed_top_share": 0.3,
        "collect.speed_perturbation": 0.5,
    },
    "top 0.5, speed +-0.5": {
        "collect.speed_top_share": 0.5,
        "collect.speed_perturbation": 0.5,
    },
    "from 2.0 m/s": {"collect.speed_min": 2.0, "collect.speed_top_share": 0.0},
}


def measure(
    name: str, overrides: dict[str, object], minutes: float, track: str, seed: int
) -> dict[str, Any]:
    cfg = bench_config(**overrides)
    speed_max = cfg.collect.speed_max
    with tempfile.TemporaryDirectory(prefix="route-coverage-") as tmp:
        r = run_collection(
            Path(tmp),
            minutes=minutes,
            seed=collection_seed(seed, 0, track),
            terrain_seed=seed,
            base=cfg,
            prefix="route",
            drive="route",
            track=track,  # type: ignore[arg-type]
            corridor_width=CORRIDOR_WIDTH,
            carrot_distance=CARROT_DISTANCE,
        )
        v = np.concatenate([s.cmd[:, 0] for s in read_sessions(r.files)])
    return {
        "variant": name,
        "overrides": overrides,
        "seed": seed,
        "commands": int(v.size),
        "top_share": round(float(np.mean(v >= TOP_SHARE * speed_max)), 4),
        "median_mps": round(float(np.median(v)), 3),
        "p90_mps": round(float(np.percentile(v, 90)), 3),
        "collisions": r.collisions,
        "stuck": sum(1 for f in r.failures if f.kind != "collision"),
        "collector": None if r.counters is None else asdict(r.counters),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--track", choices=("backyard", "indoor", "hall"), default="backyard")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--only", nargs="+", choices=sorted(VARIANTS), default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for name in args.only or VARIANTS:
        for seed in args.seeds:
            row = measure(name, VARIANTS[name], args.minutes, args.track, seed)
            rows.append(row)
            if not args.json:
                print(
                    f"{name:<22} seed {seed}: {100 * row['top_share']:5.1f} % at >= "
                    f"{TOP_SHARE:.0%} of speed_max (goal {GOAL:.0%}), median "
                    f"{row['median_mps']:.2f} m/s, p90 {row['p90_mps']:.2f}; walls touched "
                    f"{row['collisions']}, stuck {row['stuck']}",
                    flush=True,
                )
    if args.json:
        print(json.dumps({"minutes": args.minutes, "track": args.track, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
