"""Fast-mode speed: laps per second of the mocked car driven by the runtime's control step.

    .venv/bin/python benchmarks/fast_mode.py [--laps N] [--workers W] [--models DIR] [--json]

Drives N seeded backyard laps per controller at 2.0 m/s (the middle of the experiment's
sweep) in W processes, with the models in DIR (default ``models/``; without them only the
baseline drives) and prints laps per second, simulated seconds per wall second, and what one
lap costs per controller. The experiment's own figure is ``laps_per_second`` in
``automata bench experiment --json``; the target there is the 300 backyard laps in at most
3 minutes (>= 1.67 laps/s on the 2-core dev machine). Figures, not a test.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from automata.bench.fast.experiment import CARROT_DISTANCE, Models, drive, lap_seed
from automata.bench.fast.mode import LapSpec, run_lap

ROOT = Path(__file__).resolve().parents[1]
SPEED = 2.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--laps", type=int, default=4, help="laps per controller (default 4)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--models", type=Path, default=ROOT / "models")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    models = Models.in_dir(args.models)
    modes = ["baseline"] + [
        m for m in ("ablation", "learned") if (models.for_mode(m) or Path()).is_file()
    ]
    specs = [
        LapSpec(
            "backyard",
            mode,  # type: ignore[arg-type]
            SPEED,
            k,
            lap_seed(0, "backyard", SPEED, k),
            model=models.for_mode(mode),
            carrot_distance=CARROT_DISTANCE,
        )
        for k in range(args.laps)
        for mode in modes
    ]
    per_mode = {}
    for mode in modes:  # one lap each in this process: the cost of a lap, warm
        spec = next(s for s in specs if s.mode == mode)
        run_lap(spec)
        t0 = time.perf_counter()
        r = run_lap(spec)
        wall = time.perf_counter() - t0
        per_mode[mode] = {"lap_s": wall, "realtime_factor": r.sim_seconds / wall}
    t0 = time.perf_counter()
    laps = drive(specs, args.workers)
    wall = time.perf_counter() - t0
    sim = sum(r.sim_seconds for r in laps)
    out = {
        "laps": len(laps),
        "workers": args.workers,
        "wall_s": wall,
        "laps_per_second": len(laps) / wall,
        "sim_seconds_per_wall_second": sim / wall,
        "per_controller": per_mode,
        "target_laps_per_second": 300 / 180,
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{len(laps)} laps at {SPEED} m/s in {wall:.1f} s on {args.workers} workers:")
    print(f"  {out['laps_per_second']:.2f} laps/s (target >= {300 / 180:.2f}),")
    print(f"  {out['sim_seconds_per_wall_second']:.1f} simulated s per wall s")
    for mode, m in per_mode.items():
        print(f"  {mode:<9} one lap {m['lap_s']:.2f} s ({m['realtime_factor']:.0f}x real time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
