"""Why is the learned command slower than the plan? The speed bias, band by band.

    .venv/bin/python benchmarks/speed_bias.py [--model models/backyard_learned.onnx]
        [--track backyard] [--speed 2.5] [--trials 0 1 2] [--data FILE ...]
        [--collect-minutes M] [--sessions N] [--drive random|route] [--set KEY=VALUE ...]
        [--train DIR | --attach-coverage OUT.onnx] [--set-lap KEY=VALUE ...] [--json]

Four measurements, each printed as a table (``--json``: one object):

- **drive**: fast-mode laps (as ``automata bench lap``) of the baseline and the model on the
  same seeds. Per control step: the plan's u_B (v_B, c_B), the policy's speed (the model's,
  clamped), the speed sent (after the supervisor) and the car's true ground speed one
  actuation later. Per band of plan speed and of |c_B|: sent / plan, model / plan, the share
  of steps where the supervisor sent less than the model's speed (its ramps or its free-path
  cap) and where the cap itself bound, and achieved / plan (steps near a failure left out).
- **validation**: the model on the validation split of training data (``--data``, or a fresh
  collection of ``--collect-minutes`` as the experiment collects on ``--track``, seed 0's
  sessions, ``--drive``): per band of achieved speed v_r, the data's own command - motion
  (v_c - v_r), the model's error (v_hat - v_c) and its answer against the motion
  (v_hat - v_r), overall and per phase (accelerating, steady, braking: the achieved speed's
  slope over the sample's neighbours beyond +-ACCEL_PHASE m/s^2).
- **latency**: per phase, v_r - v_c averaged over the samples at v_r >= LATENCY_FROM at each
  latency shift of the dataset, and the shift where it crosses zero: how far the motion lags
  its command speeding up against slowing down.
- **coverage**: the samples' 2-D histogram, command speed v_c x |c_c|, and the share of the
  commands sent at or above 90 % of ``collect.speed_max``.

``--train DIR`` trains the learned model on the data as the experiment does (seed 0) and
measures it in place of ``--model``; ``--attach-coverage`` measures a copy of ``--model`` with
its own data's coverage in its metadata; ``--set`` changes the collection's config
(``collect.speed_top_share=0.5``), ``--set-lap`` the laps' (``controller.coverage_min_samples=0``).
Figures, not a test. On the 2-core dev machine: about a minute per 10 simulated minutes of
collection, one to two minutes per training, a few seconds per lap.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from automata.bench.fast.experiment import collection_seed, lap_seed
from automata.bench.fast.mode import LapSpec, bench_config, run_collection
from automata.bench.sim.car_model import CarState
from automata.bench.sim.track import CORRIDOR_WIDTH
from automata.bench.worlds import CARROT_DISTANCE, CollectDrive, TrackName
from automata.config import Config
from automata.control.ikd import Mode, OnnxIkdModel, model_kind
from automata.control.step import StepResult
from automata.learn.dataset import (
    Dataset,
    DatasetConfig,
    build_dataset,
    dataset_from_sessions,
    read_sessions,
)

F64 = npt.NDArray[np.float64]

SPEED_BANDS = (0.0, 1.0, 1.5, 2.0, 2.4, 2.6, 3.01)  # m/s, plan speed (drive) or v_r (data)
CURVATURE_BANDS = (0.0, 0.2, 0.5, 1.0, 10.0)  # 1/m, |c|
ACCEL_PHASE = 0.5  # m/s^2: beyond this achieved acceleration a sample is speeding up / braking
LATENCIES = (0.0, 0.04, 0.08, 0.12, 0.16, 0.2, 0.24, 0.28, 0.32, 0.4)  # s
LATENCY_FROM = 1.0  # m/s: the latency table's samples, v_r at or above (the moving car)
TOP_SHARE = 0.9  # of collect.speed_max: the commands counted as the top of the range
# The car's true speed is read this many control steps after the command (the simulator's
# 90 ms delay and its 0.2 s motor lag: the command has mostly acted 0.25-0.3 s later).
ACT_STEPS = 10
RATE_HZ = 40  # the bench config's control rate: step k is at k / 40 s into the lap
# Around a failure (a wall touched, a stuck car) the achieved speed is the restart's, not the
# controller's: s before the failure and after it that are left out of the achieved figures.
FAILURE_PAD_S = (0.5, 1.0)


def _band(edges: Sequence[float], i: int) -> str:
    hi = edges[i + 1]
    return f"{edges[i]:g}-{hi:g}" if hi < 5.0 else f">={edges[i]:g}"


def _ratio(num: F64, den: F64) -> float | None:
    d = float(den.sum())
    return round(float(num.sum()) / d, 4) if num.size and d > 0 else None


# --- drive -----------------------------------------------------------------------------


def _lap_steps(
    track: TrackName,
    mode: Mode,
    model: Path | None,
    speed: float,
    trial: int,
    base: Config | None = None,
) -> tuple[dict[str, F64], dict[str, float]]:
    from automata.bench.fast.mode import run_lap

    rows: list[tuple[float, float, float, float, float]] = []
    truth: list[float] = []

    def observe(result: StepResult, state: CarState) -> None:
        truth.append(state.speed)
        d, p = result.decision, result.policy
        if d is None or p is None or not result.final.autonomous:
            rows.append((math.nan,) * 5)
        else:
            s = (d.command.speed, d.curvature, p.command.speed, result.final.command.speed)
            rows.append((*s, d.speed_cap))

    spec = LapSpec(
        track=track,
        mode=mode,
        speed=speed,
        trial=trial,
        seed=lap_seed(0, track, speed, trial),
        model=model,
        corridor_width=CORRIDOR_WIDTH,
        carrot_distance=CARROT_DISTANCE,
    )
    r = run_lap(spec, base=base, observe=observe)
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 5)
    v = np.asarray(truth, dtype=np.float64)
    achieved = np.full(v.shape, np.nan)
    achieved[:-ACT_STEPS] = v[ACT_STEPS:]
    # A failure puts the car back at rest: its steps say nothing about the pace asked.
    t = np.arange(v.size) / RATE_HZ
    for f in r.failures:
        achieved[(t >= f.t - FAILURE_PAD_S[0]) & (t <= f.t + FAILURE_PAD_S[1])] = np.nan
    steps = {
        "plan_v": a[:, 0],
        "plan_c": a[:, 1],
        "policy_v": a[:, 2],
        "sent_v": a[:, 3],
        "cap": a[:, 4],
        "achieved_v": achieved,
    }
    lap = {
        "lap_s": round(r.sim_seconds, 3),
        "mean_ground_speed": round(float(np.mean(v)), 4),
        "failures": len(r.failures),
        "model_share": round(r.model_share, 3),
    }
    return steps, lap


def drive_table(
    track: TrackName,
    speed: float,
    trials: Sequence[int],
    model: Path,
    base: Config | None = None,
) -> dict[str, Any]:
    """Per controller: the laps and, per (plan speed, |plan curvature|) band, the ratios."""
    out: dict[str, Any] = {}
    drivers: tuple[tuple[Mode, Path | None], ...] = (("baseline", None), (model_kind(model), model))
    for mode, path in drivers:
        parts: list[dict[str, F64]] = []
        laps = []
        for k in trials:
            steps, lap = _lap_steps(track, mode, path, speed, k, base)
            parts.append(steps)
            laps.append(lap | {"trial": k})
        s = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        ok = np.isfinite(s["plan_v"]) & (s["plan_v"] > 0.0)
        bands = []
        for i in range(len(SPEED_BANDS) - 1):
            for j in range(len(CURVATURE_BANDS) - 1):
                m = ok & (s["plan_v"] >= SPEED_BANDS[i]) & (s["plan_v"] < SPEED_BANDS[i + 1])
                c = np.abs(s["plan_c"])
                m &= (c >= CURVATURE_BANDS[j]) & (c < CURVATURE_BANDS[j + 1])
                n = int(m.sum())
                if n == 0:
                    continue
                cut = s["sent_v"][m] < s["policy_v"][m] - 1e-6
                capped = cut & (s["sent_v"][m] >= s["cap"][m] - 1e-6)
                act = m & np.isfinite(s["achieved_v"])
                bands.append(
                    {
                        "plan_speed": _band(SPEED_BANDS, i),
                        "plan_abs_curvature": _band(CURVATURE_BANDS, j),
                        "steps": n,
                        "sent_over_plan": _ratio(s["sent_v"][m], s["plan_v"][m]),
                        "policy_over_plan": _ratio(s["policy_v"][m], s["plan_v"][m]),
                        "supervisor_cut_share": round(float(cut.mean()), 3),
                        "cap_cut_share": round(float(capped.mean()), 3),
                        "achieved_over_plan": _ratio(s["achieved_v"][act], s["plan_v"][act]),
                    }
                )
        fast = ok & (s["plan_v"] >= 2.0)
        act = fast & np.isfinite(s["achieved_v"])
        out[mode] = {
            "laps": laps,
            "mean_lap_s": round(float(np.mean([lp["lap_s"] for lp in laps])), 3),
            "sent_over_plan_ge_2": _ratio(s["sent_v"][fast], s["plan_v"][fast]),
            "achieved_over_plan_ge_2": _ratio(s["achieved_v"][act], s["plan_v"][act]),
            "bands": bands,
        }
    return out


# --- data ------------------------------------------------------------------------------


def _slope(ds: Dataset) -> F64:
    """d v_r / dt per sample from its neighbours in the same session (NaN at a gap)."""
    v = ds.desired[:, 0].astype(np.float64)
    t = ds.t_ns.astype(np.float64) * 1e-9
    out = np.full(v.shape, np.nan)
    same = (ds.session[2:] == ds.session[:-2]) & (t[2:] - t[:-2] < 0.08)
    with np.errstate(invalid="ignore", divide="ignore"):
        out[1:-1] = np.where(same, (v[2:] - v[:-2]) / (t[2:] - t[:-2]), np.nan)
    return out


def _phases(ds: Dataset) -> dict[str, npt.NDArray[np.bool_]]:
    a = _slope(ds)
    return {
        "accelerating": a > ACCEL_PHASE,
        "steady": np.abs(a) <= ACCEL_PHASE,
        "braking": a < -ACCEL_PHASE,
    }


def _predict(model: OnnxIkdModel, ds: Dataset, idx: npt.NDArray[np.int64]) -> F64:
    out = np.empty(idx.size)
    for n, i in enumerate(idx):
        v, _ = model.infer(float(ds.desired[i, 0]), float(ds.desired[i, 1]), ds.imu[i])
        out[n] = v
    return out


def validation_table(ds: Dataset, model_path: Path) -> dict[str, Any]:
    """The model's speed on validation samples against the label and the motion, by v_r."""
    model = OnnxIkdModel(model_path, model_kind(model_path))
    va = ds.val_index
    v_hat = _predict(model, ds, va)
    v_c = ds.command[va, 0].astype(np.float64)
    v_r = ds.desired[va, 0].astype(np.float64)
    phases = {k: m[va] for k, m in _phases(ds).items()}
    rows = []
    for i in range(len(SPEED_BANDS) - 1):
        band = (v_r >= SPEED_BANDS[i]) & (v_r < SPEED_BANDS[i + 1])
        row: dict[str, Any] = {"v_r": _band(SPEED_BANDS, i), "samples": int(band.sum())}
        for name, m in (("all", band), *((k, band & p) for k, p in phases.items())):
            n = int(m.sum())
            row[name] = {
                "samples": n,
                "command_minus_motion": round(float(np.mean(v_c[m] - v_r[m])), 4) if n else None,
                "model_minus_label": round(float(np.mean(v_hat[m] - v_c[m])), 4) if n else None,
                "model_minus_motion": round(float(np.mean(v_hat[m] - v_r[m])), 4) if n else None,
            }
        rows.append(row)
    return {"validation_samples": int(va.size), "bands": rows}


def latency_table(signals: list[Any]) -> dict[str, Any]:
    """Per phase, mean(v_r - v_c) of the fast samples at each shift, and its zero crossing."""
    curves: dict[str, list[float | None]] = {"accelerating": [], "steady": [], "braking": []}
    counts: dict[str, list[int]] = {k: [] for k in curves}
    for lat in LATENCIES:
        ds = dataset_from_sessions(signals, DatasetConfig(latency_s=lat), split="none")
        fast = ds.desired[:, 0] >= LATENCY_FROM
        for name, m in _phases(ds).items():
            sel = fast & m
            n = int(sel.sum())
            counts[name].append(n)
            gap = ds.desired[sel, 0].astype(np.float64) - ds.command[sel, 0]
            curves[name].append(round(float(np.mean(gap)), 4) if n else None)
    zero: dict[str, float | None] = {}
    for name, ys in curves.items():
        zero[name] = None
        for k in range(len(LATENCIES) - 1):
            y0, y1 = ys[k], ys[k + 1]
            if y0 is not None and y1 is not None and (y0 <= 0.0 <= y1 or y1 <= 0.0 <= y0):
                f = 0.0 if y1 == y0 else -y0 / (y1 - y0)
                zero[name] = round(LATENCIES[k] + f * (LATENCIES[k + 1] - LATENCIES[k]), 3)
                break
    return {
        "latencies_s": list(LATENCIES),
        "from_mps": LATENCY_FROM,
        "motion_minus_command": curves,
        "samples": counts,
        "zero_crossing_s": zero,
    }


def coverage_table(ds: Dataset, commands: F64, speed_max: float) -> dict[str, Any]:
    """The samples' (v_c, |c_c|) histogram and the commands' share at the top of the range."""
    v, c = ds.command[:, 0], np.abs(ds.command[:, 1])
    grid, _, _ = np.histogram2d(v, c, bins=(SPEED_BANDS, CURVATURE_BANDS))
    sent = commands[commands > 0.0]
    return {
        "speed_bands": [_band(SPEED_BANDS, i) for i in range(len(SPEED_BANDS) - 1)],
        "curvature_bands": [_band(CURVATURE_BANDS, j) for j in range(len(CURVATURE_BANDS) - 1)],
        "samples": grid.astype(int).tolist(),
        "commands": int(commands.size),
        "median_command_mps": round(float(np.median(commands)), 3) if commands.size else None,
        "top_share": round(float(np.mean(commands >= TOP_SHARE * speed_max)), 4),
        "top_share_of_moving": round(float(np.mean(sent >= TOP_SHARE * speed_max)), 4)
        if sent.size
        else None,
        "top_from_mps": round(TOP_SHARE * speed_max, 3),
    }


def _collect(
    minutes: float,
    drive: CollectDrive,
    out: Path,
    sessions: int,
    overrides: dict[str, object],
    track: TrackName = "backyard",
) -> tuple[list[Path], dict[str, Any]]:
    """The experiment's collection on a walled track (the backyard's, or the hall's own):
    its seeds, ``sessions`` recordings of ``minutes / sessions`` each, with the bench
    config's ``overrides``."""
    files: list[Path] = []
    touched = stuck = 0
    for k in range(sessions):
        r = run_collection(
            out,
            minutes=minutes / sessions,
            seed=collection_seed(0, k, None if track == "backyard" else track),
            terrain_seed=0,
            base=bench_config(**overrides) if overrides else None,
            prefix=f"collect-s{k}",
            drive=drive,
            track=track,
            corridor_width=CORRIDOR_WIDTH,
            carrot_distance=CARROT_DISTANCE,
        )
        files += r.files
        touched += r.collisions
        stuck += sum(1 for f in r.failures if f.kind != "collision")
    info = {"minutes": minutes, "drive": drive, "sessions": sessions, "overrides": overrides}
    return files, info | {"walls_touched": touched, "stuck": stuck}


def _train(files: list[Path], out: Path, epochs: int, latency: float | None) -> Path:
    """The learned model from ``files``, as the experiment trains it (seed 0)."""
    from automata.bench.fast.experiment import train_models

    report = train_models(
        files, out, seed=0, epochs=epochs, patience=10, kinds=("learned",), latency_s=latency
    )
    return report.models.learned


def _with_coverage(model: Path, ds: Dataset, out: Path) -> Path:
    """A copy of ``model`` with the coverage of its own training data in its metadata (as
    ``automata train`` now writes it): the data must be the model's (its data hash)."""
    import onnx

    from automata import model_contract as mi

    proto = onnx.load(str(model))
    meta = {p.key: p.value for p in proto.metadata_props}
    if meta.get(mi.META_DATA_HASH) != ds.content_hash:
        raise SystemExit(
            f"{model}: trained on {meta.get(mi.META_DATA_HASH)}, the data are {ds.content_hash}"
        )
    entry = proto.metadata_props.add()
    entry.key, entry.value = mi.META_COVERAGE, ds.coverage().to_metadata()
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save_model(proto, str(out))
    return out


def _overrides(pairs: Sequence[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--set {pair!r}: expected KEY=VALUE")
        out[key] = json.loads(value)
    return out


# --- output ----------------------------------------------------------------------------


def _print(figures: dict[str, Any]) -> None:
    d = figures.get("drive")
    if d:
        for mode, t in d.items():
            laps = ", ".join(f"{lp['lap_s']:.2f} s ({lp['failures']} failures)" for lp in t["laps"])
            print(
                f"drive {mode}: laps {laps}; sent/plan at v_B >= 2 {t['sent_over_plan_ge_2']}, "
                f"achieved/plan {t['achieved_over_plan_ge_2']}"
            )
            print(
                "  plan v     |c_B|     steps  sent/plan model/plan sup-cut cap-cut achieved/plan"
            )
            for b in t["bands"]:
                print(
                    f"  {b['plan_speed']:<10} {b['plan_abs_curvature']:<9} {b['steps']:5d}  "
                    f"{b['sent_over_plan']!s:>9} {b['policy_over_plan']!s:>10} "
                    f"{b['supervisor_cut_share']:7.3f} {b['cap_cut_share']:7.3f} "
                    f"{b['achieved_over_plan']!s:>13}"
                )
    v = figures.get("validation")
    if v:
        print(f"validation ({v['validation_samples']} samples), m/s:")
        print("  v_r        phase         n   v_c-v_r  v_hat-v_c  v_hat-v_r")
        for row in v["bands"]:
            for name in ("all", "accelerating", "steady", "braking"):
                r = row[name]
                if r["samples"]:
                    print(
                        f"  {row['v_r']:<10} {name:<12} {r['samples']:5d} "
                        f"{r['command_minus_motion']:8.3f} {r['model_minus_label']:10.3f} "
                        f"{r['model_minus_motion']:10.3f}"
                    )
    lat = figures.get("latency")
    if lat:
        print(f"latency: mean v_r - v_c (m/s) of samples at v_r >= {lat['from_mps']} m/s")
        print("  shift s " + " ".join(f"{x:7.2f}" for x in lat["latencies_s"]))
        for name, ys in lat["motion_minus_command"].items():
            cells = " ".join("      -" if y is None else f"{y:7.3f}" for y in ys)
            print(f"  {name:<8}{cells}  zero at {lat['zero_crossing_s'][name]} s")
    cov = figures.get("coverage")
    if cov:
        print(
            f"coverage: {cov['commands']} commands, median {cov['median_command_mps']} m/s, "
            f"{100 * cov['top_share']:.1f} % at >= {cov['top_from_mps']} m/s "
            f"({100 * (cov['top_share_of_moving'] or 0):.1f} % of the moving ones)"
        )
        print("  samples v_c \\ |c_c| " + " ".join(f"{b:>8}" for b in cov["curvature_bands"]))
        for name, row in zip(cov["speed_bands"], cov["samples"], strict=True):
            print(f"  {name:<20} " + " ".join(f"{n:8d}" for n in row))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=Path("models/backyard_learned.onnx"))
    ap.add_argument("--track", choices=("backyard", "indoor", "hall"), default="backyard")
    ap.add_argument("--speed", type=float, default=2.5)
    ap.add_argument("--trials", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--data", type=Path, nargs="*", default=[], help="recordings (MCAP)")
    ap.add_argument("--collect-minutes", type=float, default=0.0, help="0: no collection")
    ap.add_argument("--drive", choices=("random", "route"), default="random")
    ap.add_argument("--latency", type=float, default=None, help="the dataset's shift, s")
    ap.add_argument("--sessions", type=int, default=1, help="recordings the minutes split into")
    ap.add_argument(
        "--set", nargs="*", default=[], metavar="KEY=VALUE", help="collection config overrides"
    )
    ap.add_argument(
        "--train",
        type=Path,
        default=None,
        metavar="DIR",
        help="train the learned model of the data into DIR and measure it instead of --model",
    )
    ap.add_argument(
        "--set-lap",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="the laps' config overrides (controller.coverage_min_samples=0)",
    )
    ap.add_argument(
        "--attach-coverage",
        type=Path,
        default=None,
        metavar="OUT.onnx",
        help="write a copy "
        "of --model with the coverage of the data (its own training data, by its hash) and "
        "measure that",
    )
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    figures: dict[str, Any] = {"speed": args.speed}
    with tempfile.TemporaryDirectory(prefix="speed-bias-") as tmp:
        files = list(args.data)
        if args.collect_minutes > 0:
            got, info = _collect(
                args.collect_minutes,
                args.drive,
                Path(tmp),
                args.sessions,
                _overrides(args.set),
                args.track,
            )
            files += got
            figures["collection"] = info
        model: Path = args.model
        if args.train is not None:
            model = _train(files, args.train, args.epochs, args.latency)
        elif args.attach_coverage is not None:
            cfg0 = (
                DatasetConfig() if args.latency is None else DatasetConfig(latency_s=args.latency)
            )
            model = _with_coverage(model, build_dataset(files, cfg0), args.attach_coverage)
        figures["model"] = str(model)
        if args.trials:
            lap_set = _overrides(args.set_lap)
            base = bench_config(**lap_set) if lap_set else None
            figures["drive"] = drive_table(args.track, args.speed, args.trials, model, base)
            figures["lap_overrides"] = lap_set
        if files:
            signals = read_sessions(files)
            cfg = DatasetConfig() if args.latency is None else DatasetConfig(latency_s=args.latency)
            ds = dataset_from_sessions(signals, cfg)
            speed_max = bench_config(**_overrides(args.set)).collect.speed_max
            commands = np.concatenate([s.cmd[:, 0] for s in signals])
            figures["validation"] = validation_table(ds, model)
            figures["latency"] = latency_table(signals)
            figures["coverage"] = coverage_table(ds, commands, speed_max)
    if args.json:
        print(json.dumps(figures))
    else:
        _print(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
