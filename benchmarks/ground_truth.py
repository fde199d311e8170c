"""How far the training samples' achieved speed v_r lies from the car's true ground speed.

    .venv/bin/python benchmarks/ground_truth.py [--minutes M] [--seed S] [--drive random|route]
                                                [--track backyard] [--no-slip] [--json]
                                                [--laps N] [--epochs E] [--train-seed S]

Collects ``--minutes`` of fast-mode data in one session (``automata.bench.fast.run_collection``;
by default the random driver in the backyard's wall-free field, as the shipped models' data)
with the simulator's wheel slip on (``SimConfig.wheel_slip``; ``--no-slip``: off, as the
shipped models' data were recorded), logging the simulator's true ground speed at every
odometry reading. Then builds the dataset twice, ``ground_truth: odometry`` and ``fused``, and
prints for each the RMSE and the mean of v_r minus the true ground speed averaged over the
same latency-shifted interval, overall and by speed band, and what the fused build cost
against the odometry one (a ratio of the two build times, same run). With ``--laps N`` it
also trains the learned model on each (``--train-seed``, default 0; at most ``--epochs``,
early stopping after 10) and drives N seeded backyard laps per speed of 1.6-2.5 m/s with each
and with the baseline (the experiment's laps: same seeds, same corridor and carrot), and
prints the failed turns and the mean lap time per speed; one process (``--minutes 15 --laps
5`` took 6-7 minutes on the 2-core dev machine). Figures, not a test: how the default of
``automata train --ground-truth`` was chosen.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from automata.bench.fast.mode import CollectDrive, TrackName, run_collection
from automata.bench.sim.simulator import Simulator
from automata.bench.sim.wheel_slip import WheelSlipParams
from automata.control.sampled_signal import SampledSignal
from automata.learn.dataset import (
    Dataset,
    DatasetConfig,
    GroundTruth,
    build_dataset,
    read_sessions,
)

BANDS = ((0.25, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 6.0))  # m/s of true ground speed

F64 = npt.NDArray[np.float64]


def sample_truth(ds: Dataset, truth_t: F64, truth_v: F64, cmd_t: F64) -> F64:
    """The true ground speed averaged over each sample's latency-shifted command interval."""
    latency = ds.config.latency_s
    t = ds.t_ns * 1e-9
    nxt = cmd_t[np.searchsorted(cmd_t, t, "right")]
    sig = SampledSignal.of(truth_t, truth_v, 1.0)
    means: F64 = sig.mean(t + latency, nxt + latency)
    return means


def errors(ds: Dataset, truth: F64) -> dict[str, Any]:
    err = ds.desired[:, 0].astype(np.float64) - truth
    out: dict[str, Any] = {
        "samples": len(ds),
        "rmse": float(np.sqrt(np.mean(err**2))),
        "mean_error": float(np.mean(err)),
        "p99_abs_error": float(np.quantile(np.abs(err), 0.99)),
    }
    bands = {}
    for lo, hi in BANDS:
        m = (truth >= lo) & (truth < hi)
        if m.any():
            bands[f"{lo:g}-{hi:g}"] = {
                "samples": int(m.sum()),
                "rmse": float(np.sqrt(np.mean(err[m] ** 2))),
                "mean_error": float(np.mean(err[m])),
            }
    out["bands"] = bands
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drive", choices=("random", "route"), default="random")
    ap.add_argument("--track", choices=("backyard",), default=None)
    ap.add_argument("--no-slip", action="store_true", help="the wheels' steady slip only")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--laps", type=int, default=0, help="train and drive N laps per speed")
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--train-seed", type=int, default=0, help="the training's seed")
    args = ap.parse_args()
    drive: CollectDrive = args.drive
    track: TrackName | None = args.track

    truth: list[tuple[int, float]] = []

    def log_truth(sim: Simulator) -> None:
        truth.append((sim.now_ns, sim.state.speed))

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run_collection(
            Path(tmp),
            minutes=args.minutes,
            seed=args.seed,
            drive=drive,
            track=track,
            wheel_slip=None if args.no_slip else WheelSlipParams(),
            on_odometry=log_truth,
        )
        collect_s = time.perf_counter() - t0
        built: dict[str, tuple[Dataset, float]] = {}
        methods: tuple[GroundTruth, ...] = ("odometry", "fused")
        for method in methods:
            t0 = time.perf_counter()
            ds = build_dataset(result.files, DatasetConfig(ground_truth=method), split="none")
            built[method] = (ds, time.perf_counter() - t0)
        cmd_t = np.sort(np.concatenate([s.cmd_t for s in read_sessions(result.files)])) * 1e-9
        laps = (
            laps_of(result.files, methods, Path(tmp), args.laps, args.epochs, args.train_seed)
            if args.laps > 0
            else {}
        )

    tt: F64 = np.array([t for t, _ in truth], dtype=np.float64) * 1e-9
    tv: F64 = np.array([v for _, v in truth], dtype=np.float64)
    report: dict[str, Any] = {
        "minutes": args.minutes,
        "seed": args.seed,
        "drive": drive,
        "track": track or "field",
        "wheel_slip": not args.no_slip,
        "collect_seconds": collect_s,
        "train_seed": args.train_seed,
    }
    for name, (ds, seconds) in built.items():
        report[name] = errors(ds, sample_truth(ds, tt, tv, cmd_t)) | {
            "content_hash": ds.content_hash,
            "build_seconds": seconds,
        }
    report["rmse_ratio_fused_to_odometry"] = report["fused"]["rmse"] / report["odometry"]["rmse"]
    report["build_cost_ratio_fused_to_odometry"] = (
        report["fused"]["build_seconds"] / report["odometry"]["build_seconds"]
    )
    if laps:
        report["laps"] = laps
    if args.json:
        print(json.dumps(report))
        return
    print(
        f"{args.minutes:g} min of {drive} ({report['track']}), seed {args.seed}, wheel slip "
        f"{'on' if report['wheel_slip'] else 'off'}: v_r minus the true ground speed"
    )
    print(
        "| v_r from | samples | RMSE m/s | mean m/s | p99 abs m/s | "
        + " | ".join(f"RMSE {lo:g}-{hi:g}" for lo, hi in BANDS)
        + " |"
    )
    print("|---|---:|---:|---:|---:|" + "---:|" * len(BANDS))
    for method in methods:
        r = report[method]
        cells = [
            f"{r['bands'][k]['rmse']:.4f}" if k in r["bands"] else "-"
            for k in (f"{lo:g}-{hi:g}" for lo, hi in BANDS)
        ]
        print(
            f"| {method} | {r['samples']} | {r['rmse']:.4f} | {r['mean_error']:+.4f} | "
            f"{r['p99_abs_error']:.4f} | " + " | ".join(cells) + " |"
        )
    print(
        f"fused / odometry RMSE: {report['rmse_ratio_fused_to_odometry']:.3f}; the fused build "
        f"took {report['build_cost_ratio_fused_to_odometry']:.2f}x the odometry one's time"
    )
    if laps:
        print(
            f"\n{args.laps} backyard laps per speed: failed turns (mean lap time at the pace "
            "driven, s / ground speed, m/s)"
        )
        print("| controller | " + " | ".join(f"{v:g} m/s" for v in SPEEDS) + " | sum |")
        print("|---|" + "---:|" * (len(SPEEDS) + 1))
        for name, rows in laps.items():
            cells = [
                f"{rows[str(v)]['failures']} ({rows[str(v)]['lap_s']:.2f} / "
                f"{rows[str(v)]['ground_speed']:.2f})"
                for v in SPEEDS
            ]
            total = sum(rows[str(v)]["failures"] for v in SPEEDS)
            print(f"| {name} | " + " | ".join(cells) + f" | {total} |")


SPEEDS = (1.6, 1.8, 2.0, 2.2, 2.4, 2.5)


def laps_of(
    files: Sequence[Path],
    methods: Sequence[GroundTruth],
    tmp: Path,
    laps: int,
    epochs: int,
    seed: int,
) -> dict[str, dict[str, dict[str, float]]]:
    """Train the learned model on each dataset, then drive the laps with it and the baseline:
    per speed the failed turns, the lap time at the pace driven and the ground speed."""
    from automata.bench.fast.experiment import ExperimentConfig, drive, paired_laps, train_models

    models: dict[str, Path | None] = {"baseline": None}
    for name in methods:
        report = train_models(
            files,
            tmp / name,
            seed=seed,
            epochs=epochs,
            patience=10,
            kinds=("learned",),
            ground_truth=name,
        )
        models[f"learned ({name})"] = report.models.learned
    out: dict[str, dict[str, dict[str, float]]] = {}
    cfg = ExperimentConfig(laps=laps)
    for label, model in models.items():
        driver = ("baseline" if model is None else "learned", model, None)
        done = drive(paired_laps(cfg, "backyard", SPEEDS, [driver]), 1)  # type: ignore[list-item]
        out[label] = {
            str(v): {
                "failures": sum(len(r.failures) for r in done if r.speed == v),
                "lap_s": float(np.mean([r.lap_time for r in done if r.speed == v])),
                "ground_speed": float(np.mean([r.ground_speed_mean for r in done if r.speed == v])),
            }
            for v in SPEEDS
        }
    return out


if __name__ == "__main__":
    main()
