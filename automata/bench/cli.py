"""`automata bench ...`: the mocked car's commands. This room only parses and prints; the
work is in the rooms below (``fast``, ``wire``, ``faults``, the worlds of ``worlds``).

    automata bench experiment [--out DIR] [--json] [--laps N] [--quick] [--models DIR]
                              [--collect-track T --collect-drive random|route]
                              [--collect-minutes M --collect-speed-min V] [--train-seeds N]
    automata bench models --out DIR [--seed S] [--compare DIR]   collect + train: the models
    automata bench collect --out FILE --minutes M --seed S [--track T --drive random|route]
    automata bench lap --mode MODE --speed V [--model FILE] [--track T] [--trial K]
    automata bench wire-lap [--mode MODE] [--viz [--viz-port PORT]] [--against-baseline]
    automata bench wire-collect [--drive random|route] [--minutes M] [--set KEY=VALUE]
    automata bench faults [--json] [--only NAME ...] [--out DIR]   the fault matrix (wire)

``automata.cli`` calls ``configure(parser, "bench")`` and then ``run(args)``. Each verb is one
entry of ``VERBS``: a function adding its arguments and one running it.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from automata import exit_codes
from automata.bench.worlds import TRACK_NAMES
from automata.config import ConfigError

if TYPE_CHECKING:
    from automata.bench.fast.experiment import ExperimentConfig
    from automata.bench.fast.mode import LapResult

DEFAULT_OUT = Path("bench-experiment")  # relative to where the command is typed


@dataclass(frozen=True, slots=True)
class Verb:
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def configure(parser: argparse.ArgumentParser, name: str) -> None:
    """Add the bench verbs as sub-commands of ``automata bench``."""
    if name != "bench":
        raise ValueError(f"automata.bench.cli has no command {name!r}")
    sub = parser.add_subparsers(dest="bench_verb", required=True, metavar="VERB")
    for verb, spec in VERBS.items():
        p = sub.add_parser(verb, help=spec.help, description=spec.help)
        spec.configure(p)
        p.set_defaults(_bench_run=spec.run)


def run(args: argparse.Namespace) -> int:
    status: int = args._bench_run(args)
    return status


def _fail(verb: str, message: str, status: int) -> int:
    print(f"automata bench {verb}: error: {message}", file=sys.stderr)
    return status


# --- experiment ----------------------------------------------------------------------------


def _configure_experiment(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})"
    )
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--laps", type=int, default=None, help="laps per setting (default 10)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="smoke run: 2 minutes of data, 2 epochs, 1 lap at a few speeds",
    )
    p.add_argument("--seed", type=int, default=0, help="the seed of everything (default 0)")
    p.add_argument("--workers", type=int, default=None, help="processes (default 2; quick 1)")
    p.add_argument(
        "--models",
        type=Path,
        default=None,
        metavar="DIR",
        help="drive these models (DIR/backyard_{learned,ablation}.onnx): no collection, no "
        "training",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--no-hall",
        action="store_true",
        help="skip the harder unseen track (hall: wet tile under two turns; its own "
        "collection, training and laps)",
    )
    _add_collect_where(p)
    _add_train_seeds(p)


_FIELD = "field"  # --collect-track: the wall-free field (ExperimentConfig.collect_track None)


def _add_collect_where(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--collect-track",
        choices=(*TRACK_NAMES, _FIELD),
        default=None,
        help="collect the training data on this track between its walls (default: backyard, "
        "as a user must); field: the endless wall-free field, with the random driver",
    )
    p.add_argument(
        "--collect-drive",
        choices=("random", "route"),
        default=None,
        help="how the collection drives on the track: random (the default: the paper's "
        "uniform (v, c) with the collision check and the geofence) or route (the baseline at "
        "random speeds with curvature perturbations)",
    )
    p.add_argument(
        "--collect-minutes",
        type=float,
        default=None,
        metavar="M",
        help="simulated minutes of collection (default 30; quick 2)",
    )
    p.add_argument(
        "--collect-speed-min",
        type=float,
        default=None,
        metavar="V",
        help="the collection's lowest random speed, m/s (collect.speed_min; default the bench "
        "config's, 0)",
    )


def _add_train_seeds(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--train-seeds",
        type=int,
        default=None,
        metavar="N",
        help="train the learned model with N seeds and keep the best on a held-out drive "
        "(default 5; quick 2; 1: the seed alone)",
    )


def _with_train_seeds(cfg: ExperimentConfig, args: argparse.Namespace) -> ExperimentConfig:
    return cfg if args.train_seeds is None else replace(cfg, train_seeds=args.train_seeds)


def _collect_where(cfg: ExperimentConfig, args: argparse.Namespace) -> ExperimentConfig:
    """``cfg`` with the collection the options name, else its own."""
    if args.collect_track == _FIELD:
        cfg = replace(cfg, collect_track=None, collect_drive=args.collect_drive or "random")
    elif args.collect_track is not None:
        cfg = replace(cfg, collect_track=args.collect_track)
    if args.collect_drive is not None:
        cfg = replace(cfg, collect_drive=args.collect_drive)
    if args.collect_minutes is not None:
        cfg = replace(cfg, collect_minutes=args.collect_minutes)
    if args.collect_speed_min is not None:
        cfg = replace(cfg, collect_speed_min=args.collect_speed_min)
    return cfg


def _run_experiment(args: argparse.Namespace) -> int:
    from automata.bench.fast.experiment import ExperimentConfig, Models, run_experiment, to_json_all
    from automata.bench.fast.report import format_text

    cfg = ExperimentConfig.quick(args.seed) if args.quick else ExperimentConfig(seed=args.seed)
    try:
        cfg = _with_train_seeds(_collect_where(cfg, args), args)
        if args.no_hall:
            cfg = replace(cfg, hall=False)
        if args.laps is not None:
            cfg = replace(cfg, laps=args.laps)
        if args.workers is not None:
            cfg = replace(cfg, workers=args.workers)
    except ValueError as e:
        return _fail("experiment", str(e), exit_codes.USAGE)
    models = Models.in_dir(args.models) if args.models is not None else None
    say = (lambda m: print(m, file=sys.stderr)) if args.json else print
    try:
        result = run_experiment(
            cfg, args.out, models=models, progress=not args.no_progress, log=say
        )
    except (FileNotFoundError, ConfigError) as e:
        return _fail("experiment", str(e), exit_codes.USAGE)
    if args.json:
        print(json.dumps(to_json_all(result)))
        return exit_codes.OK
    for s in result.summaries.values():
        print(format_text(s))
        print()
    phases = ", ".join(f"{k} {v:.1f} s" for k, v in result.phases.items())
    print(f"{len(result.laps)} laps, {result.laps_per_second:.2f} laps/s; {phases}")
    print(f"wrote {args.out}/: results.json, results.yaml, report.md, report.txt, plots/")
    return exit_codes.OK


# --- models --------------------------------------------------------------------------------


def _configure_models(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="e.g. models")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--keep-data",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep the recordings here (default: a temporary directory, removed)",
    )
    p.add_argument(
        "--compare",
        type=Path,
        default=None,
        metavar="DIR",
        help="then check that the weights and the data hash equal those of the models in DIR "
        "(exit 1 if not)",
    )
    p.add_argument("--no-progress", action="store_true")
    _add_collect_where(p)
    _add_train_seeds(p)


def _run_models(args: argparse.Namespace) -> int:
    from automata.bench.fast.experiment import (
        HALL,
        ExperimentConfig,
        collect,
        collect_hall,
        train_backyard,
        train_models,
    )
    from automata.learn.model_diff import model_differences

    try:
        cfg = _with_train_seeds(_collect_where(ExperimentConfig(seed=args.seed), args), args)
    except ValueError as e:
        return _fail("models", str(e), exit_codes.USAGE)
    progress = not args.no_progress
    with tempfile.TemporaryDirectory(prefix="automata-collect-") as tmp:
        data = args.keep_data or Path(tmp)
        rec = collect(cfg, data, progress=progress)
        # The candidates of the training seeds go beside the recordings, not into --out.
        files = [f for r in rec for f in r.files]
        trained = train_backyard(
            cfg, files, args.out, candidates_dir=data / "seeds", progress=progress, log=print
        )
        report = trained.report
        # The hall's own model, as the experiment trains it (its drive: route collection).
        hall_rec = collect_hall(cfg, data / HALL, progress=progress)
        hall = train_models(
            [f for r in hall_rec for f in r.files],
            args.out,
            seed=cfg.seed,
            epochs=cfg.epochs,
            patience=cfg.patience,
            progress=progress,
            kinds=("learned",),
            track=HALL,
        )
    for name, r in (("backyard", report), (HALL, hall)):
        print(f"{name}: {r.samples} samples, data {r.data_hash}")
        for kind, rmse in r.validation_rmse.items():
            print(f"  {kind:<17} validation RMSE {json.dumps(rmse)}")
    built = [report.models.learned, report.models.ablation, hall.models.learned]
    if cfg.ensemble:
        built.insert(2, report.models.ensemble)
    print("wrote " + ", ".join(str(p) for p in built) + " (each + .card.md/.card.json)")
    if args.compare is None:
        return exit_codes.OK
    same = True
    for ours in built:
        theirs = args.compare / ours.name
        differences = model_differences(ours, theirs)
        same = same and not differences
        print(f"  {ours.name}: " + ("identical to " + str(theirs) if not differences else ""))
        for d in differences:
            print(f"    {d}")
    return exit_codes.OK if same else exit_codes.FAILURE


# --- collect -------------------------------------------------------------------------------


def _configure_collect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, metavar="FILE", help="the .mcap to write")
    p.add_argument("--minutes", type=float, required=True, help="simulated minutes")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--terrain-seed", type=int, default=0)
    p.add_argument(
        "--track",
        choices=TRACK_NAMES,
        default=None,
        help="collect on this track between its walls, as a user must (default: the "
        "wall-free field the shipped models were collected in)",
    )
    p.add_argument(
        "--drive",
        choices=("random", "route"),
        default="random",
        help="random: the random driver (on a track: collision check and geofence); route: "
        "the baseline at random speeds with curvature perturbations (needs --track)",
    )
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def _run_collect(args: argparse.Namespace) -> int:
    from automata.bench.fast.coverage import coverage
    from automata.bench.fast.mode import run_collection
    from automata.bench.worlds import CARROT_DISTANCE
    from automata.learn.dataset import build_dataset
    from automata.learn.errors import DataError

    out: Path = args.out
    if out.suffix != ".mcap":
        return _fail("collect", f"{out}: --out must name an .mcap file", exit_codes.USAGE)
    if not args.minutes > 0:
        return _fail("collect", "--minutes must be > 0", exit_codes.USAGE)
    if args.drive == "route" and args.track is None:
        return _fail(
            "collect", "--drive route needs --track (the route to follow)", exit_codes.USAGE
        )
    if out.exists():
        return _fail("collect", f"{out}: exists; not overwritten", exit_codes.USAGE)
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=".collect-", dir=out.parent) as tmp:
        result = run_collection(
            Path(tmp),
            minutes=args.minutes,
            seed=args.seed,
            terrain_seed=args.terrain_seed,
            drive=args.drive,
            track=args.track,
            # On a track the planner steers as in the experiment's laps (its 1.0 m corridor).
            carrot_distance=None if args.track is None else CARROT_DISTANCE,
        )
        if len(result.files) != 1:
            return _fail(
                "collect",
                f"the recording rotated into {len(result.files)} files",
                exit_codes.FAILURE,
            )
        shutil.move(result.files[0], out)
    wall = time.perf_counter() - t0
    try:
        data = build_dataset([out], split="none")
    except DataError as e:
        return _fail("collect", f"{out}: no training samples: {e}", exit_codes.FAILURE)
    commanded = coverage(data.command[:, 0], data.command[:, 1])
    achieved = coverage(data.desired[:, 0], data.desired[:, 1])
    collisions = result.collisions
    counters = result.counters
    if args.json:
        figures = {
            "file": str(out),
            "track": result.track,
            "drive": result.drive,
            "sim_seconds": result.sim_seconds,
            "wall_seconds": round(wall, 2),
            "commands": result.commands,
            "imu_samples": result.imu_samples,
            "dropped": result.dropped,
            "collisions": collisions,
            "failures": [asdict(f) for f in result.failures],
            "collector": None if counters is None else asdict(counters),
            "samples": len(data),
            "sample_drops": data.drops,
            "coverage_commanded": commanded.to_json(),
            "coverage_achieved": achieved.to_json(),
        }
        print(json.dumps(figures))
    else:
        where = f"{result.track} track" if result.track else "wall-free field"
        print(
            f"wrote {out}: {result.sim_seconds / 60:.1f} simulated minutes of {result.drive} "
            f"driving on the {where}, {result.commands} commands, {result.imu_samples} IMU "
            f"samples, {result.dropped} dropped, in {wall:.1f} s"
        )
        if result.track is not None:
            what = ", ".join(
                f"{f.kind} at {f.turn}, {f.t:.1f} s into the drive" for f in result.failures
            )
            print(f"  walls touched: {collisions}; failures: {what or 'none'}")
            stuck = len(result.failures) - collisions
            if stuck:
                # A stuck car is put back on the route by the bench and driving goes on; the
                # samples it stood for are dropped as slow when the data is built.
                print(
                    f"  {stuck} time(s) stuck and put back on the route: the recording is "
                    "usable (the standing samples are dropped when training)"
                )
        print(f"  training samples: {len(data)} ({_drops(data.drops)})")
        if counters is not None:
            print(f"  collector: {counters.line()}")
        print("\n".join(commanded.lines("  commanded (v_c, c_c)")))
        print("\n".join(achieved.lines("  achieved (v_r, c_r)")))
    return exit_codes.OK if result.dropped == 0 and collisions == 0 else exit_codes.FAILURE


def _drops(drops: Mapping[str, int]) -> str:
    total = sum(drops.values())
    if not total:
        return "none dropped"
    return "dropped: " + ", ".join(f"{n} {why}" for why, n in sorted(drops.items()) if n)


# --- lap -----------------------------------------------------------------------------------


def _configure_lap(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("baseline", "ablation", "learned"), default="baseline")
    p.add_argument("--speed", type=float, required=True, help="target speed, m/s")
    p.add_argument("--model", type=Path, default=None, help="the ONNX model (ablation, learned)")
    p.add_argument("--track", choices=TRACK_NAMES, default="backyard")
    p.add_argument("--seed", type=int, default=0, help="the experiment's seed")
    p.add_argument("--trial", type=int, default=0, help="which lap of the setting")
    p.add_argument("--json", action="store_true")


def _run_lap(args: argparse.Namespace) -> int:
    from automata.bench.fast.experiment import lap_seed
    from automata.bench.fast.mode import LapSpec, run_lap
    from automata.bench.worlds import CARROT_DISTANCE
    from automata.control.ikd import IkdError

    if args.mode != "baseline" and args.model is None:
        return _fail("lap", f"--model is required with --mode {args.mode}", exit_codes.USAGE)
    spec = LapSpec(
        track=args.track,
        mode=args.mode,
        speed=args.speed,
        trial=args.trial,
        seed=lap_seed(args.seed, args.track, args.speed, args.trial),
        terrain_seed=args.seed,
        model=args.model,
        carrot_distance=CARROT_DISTANCE,
    )
    t0 = time.perf_counter()
    try:
        r = run_lap(spec)
    except (IkdError, ConfigError) as e:
        return _fail("lap", str(e), exit_codes.USAGE)
    wall = time.perf_counter() - t0
    # The same lap (seed, terrain) by the baseline: the pace is judged against it.
    base = None if args.mode == "baseline" else run_lap(replace(spec, mode="baseline", model=None))
    failures = [{"turn": f.turn, "kind": f.kind, "t": round(f.t, 3)} for f in r.failures]
    if args.json:
        print(
            json.dumps(
                {
                    "track": r.track,
                    "mode": r.mode,
                    "speed": r.speed,
                    "seed": r.seed,
                    "completed": r.completed,
                    "failures": failures,
                    "failed_turns": sorted(r.failed_turns),
                    "cross_track_mean_m": r.cross_track_mean,
                    "model_share": r.model_share,
                    "blend_mean": _finite(r.blend_mean),
                    "sim_seconds": r.sim_seconds,
                    "wall_seconds": wall,
                    **_lap_pace(r),
                    "baseline": None if base is None else _lap_pace(base),
                    "lap_time_ratio": None if base is None else _finite(r.lap_time / base.lap_time),
                    "ground_speed_ratio": None
                    if base is None
                    else _finite(r.ground_speed_mean / base.ground_speed_mean),
                }
            )
        )
        return exit_codes.OK
    what = ", ".join(f"{f['turn']} ({f['kind']} at {f['t']:.1f} s)" for f in failures) or "none"
    print(
        f"{r.track} {r.mode} at {r.speed:g} m/s: "
        f"{'lap completed' if r.completed else 'lap NOT completed'} in {r.sim_seconds:.1f} s "
        f"simulated, {wall:.2f} s wall ({r.sim_seconds / wall:.0f}x real time)"
    )
    print(f"  failed turns: {what}")
    print(f"  {_pace_line(r)}")
    if base is not None:
        print(
            f"  the baseline on the same lap: {_pace_line(base)}, "
            f"{len(base.failed_turns)} failed turns; lap time / baseline's "
            f"{r.lap_time / base.lap_time:.3f}, ground speed / baseline's "
            f"{r.ground_speed_mean / base.ground_speed_mean:.3f}"
        )
    print(
        f"  mean cross-track error {r.cross_track_mean:.3f} m (max {r.cross_track_max:.2f}); "
        f"model command on {100 * r.model_share:.0f}% of steps"
    )
    if math.isfinite(r.blend_mean):
        print(f"  the baseline's mean weight in the ensemble's command {r.blend_mean:.3f}")
    return exit_codes.OK


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _lap_pace(r: LapResult) -> dict[str, float | None]:
    return {
        "lap_time_s": _finite(r.lap_time),
        "ground_speed": _finite(r.ground_speed_mean),
        "plan_speed": _finite(r.plan_speed_mean),
        "command_speed": _finite(r.command_speed_mean),
        "speed_held": _finite(r.speed_held),
    }


def _pace_line(r: LapResult) -> str:
    return (
        f"pace: lap time {r.lap_time:.2f} s at the pace driven (failures' jumps left out), "
        f"ground speed {r.ground_speed_mean:.2f} m/s, {r.speed_held:.2f} of the plan's "
        f"{r.plan_speed_mean:.2f} (sent {r.command_speed_mean:.2f})"
    )


# --- wire-lap -----------------------------------------------------------------------------

DEFAULT_WIRE_MODEL = Path("models/backyard_learned.onnx")  # the shipped model, from the repo
# wire-lap --viz: the car's own viz.port (Foxglove's default), not the bench's "any free port":
# a newcomer points Foxglove at it first, and the lap is on screen from its first metre.
WATCH_PORT = 8765


def _configure_wire_lap(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("baseline", "ablation", "learned"), default="learned")
    p.add_argument(
        "--model",
        type=Path,
        default=None,
        help=f"ONNX model for ablation/learned (default {DEFAULT_WIRE_MODEL} for learned)",
    )
    p.add_argument("--speed", type=float, default=2.0, help="target speed, m/s (default 2.0)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument(
        "--against-baseline",
        action="store_true",
        help="then drive the same lap with the baseline and print the pace against it",
    )
    p.add_argument(
        "--keep-recording",
        type=Path,
        metavar="DIR",
        help="copy the process's recording (MCAP) to DIR, e.g. for `automata replay`",
    )
    p.add_argument(
        "--viz",
        action="store_true",
        help="watch it drive live: the live view on, its ws:// URL printed before the lap",
    )
    p.add_argument(
        "--viz-port",
        type=int,
        default=None,
        metavar="PORT",
        help=f"with --viz: the view's port (default {WATCH_PORT}, Foxglove's own: a Foxglove "
        "already connecting to it, which retries by itself, shows the lap from its start; "
        "0: any free port)",
    )


def _run_wire_lap(args: argparse.Namespace) -> int:
    from automata.bench.wire.lap import LiveViewing, run_wire_lap
    from automata.bench.worlds import CARROT_DISTANCE

    model = args.model
    if model is None and args.mode == "learned":
        model = DEFAULT_WIRE_MODEL
    if args.mode != "baseline" and (model is None or not model.is_file()):
        return _fail(
            "wire-lap", f"{args.mode} mode needs a model file (--model): {model}", exit_codes.USAGE
        )
    if args.viz_port is not None and (not args.viz or not 0 <= args.viz_port <= 65535):
        return _fail("wire-lap", "--viz-port needs --viz and a port 0..65535", exit_codes.USAGE)
    report = run_wire_lap(
        mode=args.mode,
        model=model if args.mode != "baseline" else None,
        target_speed=args.speed,
        carrot_distance=CARROT_DISTANCE,
        seed=args.seed,
        keep_recording=args.keep_recording,
        # The URL goes where a person reads it, even beside --json on stdout.
        viz=LiveViewing(
            WATCH_PORT if args.viz_port is None else args.viz_port,
            sys.stderr if args.json else None,
        )
        if args.viz
        else None,
    )
    base = None
    if args.against_baseline and args.mode != "baseline":
        base = run_wire_lap(
            mode="baseline",
            model=None,
            target_speed=args.speed,
            carrot_distance=CARROT_DISTANCE,
            seed=args.seed,
        )
    ratios = (
        {}
        if base is None
        else {
            "lap_time_ratio": report.lap_time_at_pace / base.lap_time_at_pace,
            "ground_speed_ratio": report.ground_speed_mean / base.ground_speed_mean,
        }
    )
    if args.json:
        extra = {} if base is None else {"baseline": asdict(base), **ratios}
        print(json.dumps(asdict(report) | extra))
    else:
        print(report.text())
        if args.keep_recording is not None:
            kept = sorted(args.keep_recording.glob("*.mcap"))
            for f in kept:
                print(f"  recording kept: {f} (automata replay {f}; or open it in Foxglove)")
        if base is not None:
            print(f"the baseline on the same lap:\n{base.text()}")
            print(
                f"lap time / baseline's {ratios['lap_time_ratio']:.3f}, "
                f"ground speed / baseline's {ratios['ground_speed_ratio']:.3f}"
            )
    completed = report.completed and (base is None or base.completed)
    return exit_codes.OK if completed else exit_codes.FAILURE


# --- wire-collect --------------------------------------------------------------------------


def _configure_wire_collect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drive", choices=("random", "route"), default="route")
    p.add_argument("--minutes", type=float, default=10.0, help="wall time (default 10)")
    p.add_argument("--track", choices=TRACK_NAMES, default="backyard")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--set",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="more config keys for the process, e.g. collect.speed_top_share=0.5",
    )
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")


def _run_wire_collect(args: argparse.Namespace) -> int:
    from automata.bench.wire.collect import WireCollectError, run_wire_collect
    from automata.bench.worlds import CARROT_DISTANCE

    if not args.minutes > 0:
        return _fail(
            "wire-collect", f"--minutes: must be > 0, got {args.minutes}", exit_codes.USAGE
        )
    try:
        report = run_wire_collect(
            drive=args.drive,
            minutes=args.minutes,
            track=args.track,
            seed=args.seed,
            carrot_distance=CARROT_DISTANCE,
            overrides=dict(kv.partition("=")[::2] for kv in args.set),
        )
    except ConfigError as e:
        return _fail("wire-collect", str(e), exit_codes.USAGE)
    except WireCollectError as e:
        return _fail("wire-collect", str(e), exit_codes.FAILURE)
    if args.json:
        print(json.dumps(asdict(report) | {"collisions": report.collisions}))
    else:
        print(report.text())
    return exit_codes.OK if report.collisions == 0 else exit_codes.FAILURE


# --- faults ----------------------------------------------------------------------------


def _configure_faults(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object of every row")
    p.add_argument(
        "--only",
        nargs="+",
        metavar="NAME",
        default=None,
        help="only these faults (NAME, or NAME:straight / NAME:turn for one position); "
        "`--only list` prints the names",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep the runs' logs, the built models and results.json/.txt here "
        "(default: a temporary directory, removed)",
    )
    p.add_argument(
        "--model",
        type=Path,
        default=DEFAULT_WIRE_MODEL,
        help=f"the learned model the car drives with (default {DEFAULT_WIRE_MODEL})",
    )
    p.add_argument("--speed", type=float, default=None, help="target speed, m/s (default 2.5)")
    p.add_argument("--seed", type=int, default=0)


def _run_faults(args: argparse.Namespace) -> int:
    from automata.bench.faults.matrix import matrix_header, run_matrix
    from automata.bench.faults.operator import TARGET_SPEED, MatrixSetup
    from automata.bench.faults.report import format_table, to_json
    from automata.bench.faults.scenarios import FAULTS

    if args.only == ["list"]:
        for f in FAULTS:
            print(f"{f.name:<22} {f.title}")
        return exit_codes.OK
    speed = TARGET_SPEED if args.speed is None else args.speed
    if not args.model.is_file():
        return _fail("faults", f"{args.model}: no such model (--model)", exit_codes.USAGE)
    wanted: dict[str, set[str]] = {}
    for item in args.only or [f.name for f in FAULTS]:
        name, _, where = item.partition(":")
        if name not in {f.name for f in FAULTS} or where not in ("", "straight", "turn"):
            return _fail("faults", f"--only {item}: not a fault[:straight|turn]", exit_codes.USAGE)
        wanted.setdefault(name, set()).update({where} if where else {"straight", "turn"})
    say = (lambda m: print(m, file=sys.stderr)) if args.json else print
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="automata-faults-") as tmp:
        out = args.out or Path(tmp)
        setup = MatrixSetup(model=args.model, out=out, target_speed=speed, seed=args.seed)
        rows = []
        for fault in (f for f in FAULTS if f.name in wanted):
            rows += run_matrix(
                setup,
                [fault],
                sorted(wanted[fault.name], key=("straight", "turn").index),
                progress=lambda r: say(f"  {r.fault} at {r.position}: {r.note or r.status}"),
            )
        wall = time.perf_counter() - t0
        header = matrix_header(setup) | {"wall_seconds": round(wall, 1)}
        text = format_table(rows, header)
        report = to_json(rows, header)
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
            (args.out / "results.txt").write_text(text + "\n")
    if args.json:
        print(json.dumps(report))
    else:
        print(text)
    return exit_codes.OK


VERBS: dict[str, Verb] = {
    "experiment": Verb(
        "the paper's experiment: collect, train, drive 300 + 100 laps (+ the hall's 150), report",
        _configure_experiment,
        _run_experiment,
    ),
    "models": Verb(
        "collect and train the shipped models (seeded): the backyard's learned, ablation and "
        "ensemble models and the hall's own",
        _configure_models,
        _run_models,
    ),
    "collect": Verb(
        "a fast-mode data collection as one MCAP file: the random driver in the wall-free "
        "field, or random / route drive on a walled track; prints walls touched and coverage",
        _configure_collect,
        _run_collect,
    ),
    "lap": Verb("one fast-mode lap with a controller", _configure_lap, _run_lap),
    "wire-lap": Verb(
        "one lap of the real `automata run` process on the fake devices (what make bench shows)",
        _configure_wire_lap,
        _run_wire_lap,
    ),
    "wire-collect": Verb(
        "`automata collect` with drive: random or route, the real process on the fake devices "
        "between a track's walls; exit 1 if it touched a wall",
        _configure_wire_collect,
        _run_wire_collect,
    ),
    "faults": Verb(
        "the fault matrix: the real `automata run` on the fake devices, one fault per run",
        _configure_faults,
        _run_faults,
    ),
}
