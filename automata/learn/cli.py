"""`automata train`, `automata export`, `automata evaluate-model`: the training box's commands.

Imported by ``automata.cli`` when one of these commands runs. torch is imported only inside
the run paths that need it (``evaluate-model`` runs on onnxruntime alone).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np

from automata import exit_codes
from automata.latency import LatencyError, estimate_latency
from automata.learn.dataset import (
    GROUND_TRUTHS,
    Dataset,
    DatasetConfig,
    build_dataset,
    dataset_from_sessions,
    latency_record,
    read_sessions,
)
from automata.learn.errors import DataError, ExportError, LearnError
from automata.model_contract import ModelKind

log = logging.getLogger(__name__)

_KINDS: tuple[ModelKind, ...] = ("learned", "ablation")
AUTO: Final = "auto"
# An estimated latency is kept to 0.1 ms: far below its resolution, and the card stays readable.
LATENCY_DECIMALS: Final = 4
# A bootstrap spread above this (s) is worth a warning: the data hardly show the latency.
LATENCY_SPREAD_WARN_S: Final = 0.02
# The top of the speed range is thin when fewer than THIN_TOP_SHARE of the training samples
# reach TOP_FRACTION of the fastest target speed: there the model extrapolates, and it drives
# slower than asked (benchmarks/speed_bias.py at 2.5 m/s on the bench's backyard: the shipped
# data hold 0.6 % of their samples at >= 2.0 m/s and the model sends 0.95 of the plan's
# speed, 0.81 in the sharpest turns; route data with speed_top_share 0.5 hold 4.4 % and the
# model sends 1.05 of it).
TOP_SPEED_DEFAULT: Final = 3.0  # m/s: collect.speed_max's default, the paper's top speed
TOP_FRACTION: Final = 0.8
THIN_TOP_SHARE: Final = 0.02


def configure(parser: argparse.ArgumentParser, name: str) -> None:
    """Add the arguments of ``name`` ("train", "export" or "evaluate-model")."""
    parser.set_defaults(_learn_command=name)
    if name == "train":
        parser.add_argument(
            "--data",
            nargs="+",
            required=True,
            metavar="REC",
            type=Path,
            help="MCAP recordings of joystick driving (automata collect)",
        )
        parser.add_argument(
            "--kind",
            choices=_KINDS,
            default="learned",
            help="the model to export (the other is trained for comparison)",
        )
        parser.add_argument(
            "--out",
            required=True,
            type=Path,
            metavar="models/NAME.onnx",
            help="the model file; checkpoint, card and plot go next to it",
        )
        _dataset_options(parser)
        d = _train_defaults()
        parser.add_argument("--epochs", type=int, default=d.max_epochs)
        parser.add_argument(
            "--patience",
            type=int,
            default=d.patience,
            help="early stopping: epochs without a better validation loss",
        )
        parser.add_argument("--seed", type=int, default=d.seed)
        parser.add_argument(
            "--top-speed",
            type=float,
            default=TOP_SPEED_DEFAULT,
            metavar="M/S",
            help="the fastest target speed the model will be asked to drive: a warning when "
            f"under {THIN_TOP_SHARE:.0%} of the training samples reach "
            f"{TOP_FRACTION:.0%} of it (default {TOP_SPEED_DEFAULT:g}, collect.speed_max's)",
        )
        parser.add_argument(
            "--ensemble",
            type=int,
            default=None,
            metavar="K",
            help="train K learned members (seeds seed..seed+K-1) and export them as one graph "
            "that also returns their spread (command_std) and the IMU window's out-of-range "
            "score (imu_score): the policy then blends towards the baseline when unsure "
            "(default: one plain model)",
        )
        parser.add_argument(
            "--ensemble-share",
            choices=("trunk", "first", "none"),
            default="trunk",
            help="layers the members share, trained once (member 0's): trunk (the first two, "
            "default: K = 5 costs about 1.5 single models' inference), first (the 600 -> 256 "
            "layer: 1 + 0.3 (K-1) times one model, a wider spread), none (K times)",
        )
        parser.add_argument(
            "--h-speed", type=float, default=d.h_speed, help="loss weight of the speed error"
        )
        parser.add_argument(
            "--h-curvature",
            type=float,
            default=d.h_curvature,
            help="loss weight of the curvature error",
        )
        parser.add_argument(
            "--threads",
            type=int,
            default=1,
            help="torch threads (0: all cores; 1 is fastest for batch 64)",
        )
        parser.add_argument("--no-progress", action="store_true", help="no progress bar")
        parser.add_argument(
            "--no-dynamic",
            action="store_true",
            help="skip the dynamic-batch twin NAME.dynamic.onnx",
        )
    elif name == "export":
        parser.add_argument("checkpoint", type=Path, help="NAME.pt written by automata train")
        parser.add_argument("--out", required=True, type=Path, metavar="models/NAME.onnx")
        parser.add_argument(
            "--no-dynamic",
            action="store_true",
            help="skip the dynamic-batch twin NAME.dynamic.onnx",
        )
    elif name == "evaluate-model":
        parser.add_argument("model", type=Path, help="an exported IKD model (.onnx)")
        parser.add_argument(
            "--data",
            nargs="+",
            required=True,
            metavar="REC",
            type=Path,
            help="held-out recordings: every usable sample is evaluated",
        )
        _dataset_options(parser)
        parser.add_argument("--json", action="store_true", help="print one JSON object")
    else:
        raise ValueError(f"automata.learn.cli has no command {name!r}")


def _train_defaults() -> Any:
    # TrainConfig lives with torch; its defaults are restated here so that building the
    # parser does not import torch. A test keeps the two in step.
    return argparse.Namespace(max_epochs=50, patience=10, seed=0, h_speed=1.0, h_curvature=1.0)


def _dataset_options(parser: argparse.ArgumentParser) -> None:
    d = DatasetConfig()
    parser.add_argument(
        "--latency",
        type=_latency_arg,
        default=d.latency_s,
        metavar="S|auto",
        help=f"the delay from command to motion the measured motion is shifted by, in s "
        f"(default {d.latency_s}), or 'auto': estimate it from the recordings (cross-correlation "
        "of commanded and measured speed and yaw rate), print it with its spread and use it "
        "(train also writes it in the card and the model's metadata). The estimate includes "
        "part of the car's lag behind its dead time: a model trained at the dead time drives "
        "better (docs/guide.md, 'Train a model')",
    )
    parser.add_argument(
        "--min-speed",
        type=float,
        default=d.min_speed,
        metavar="M/S",
        help="drop samples with |v_r| below this",
    )
    parser.add_argument(
        "--block",
        type=float,
        default=d.block_s,
        metavar="S",
        help="length of the train/validation split blocks",
    )
    parser.add_argument("--val-fraction", type=float, default=d.val_fraction)
    parser.add_argument(
        "--ground-truth",
        choices=GROUND_TRUTHS,
        default=d.ground_truth,
        help=f"where the achieved speed v_r comes from (default {d.ground_truth}): the wheel "
        "odometry, or 'fused': the wheels, the localization poses and the IMU smoothed over "
        "both sides of each sample in time, so wheel spin or lock does not teach the model "
        "the car went faster or slower than it did (needs /pose in the recordings; written "
        "in the card)",
    )


def _latency_arg(text: str) -> float | str:
    if text == AUTO:
        return AUTO
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds or {AUTO!r}, got {text!r}") from None


def _dataset_config(args: argparse.Namespace, latency_s: float | None = None) -> DatasetConfig:
    return dataclasses.replace(
        DatasetConfig(),
        latency_s=args.latency if latency_s is None else latency_s,
        min_speed=args.min_speed,
        block_s=args.block,
        val_fraction=args.val_fraction,
        ground_truth=args.ground_truth,
    )


def _load_dataset(args: argparse.Namespace, split: Literal["blocks", "none"]) -> Dataset:
    """The dataset of ``--data``; with ``--latency auto`` shifted by the latency estimated
    from the same recordings (read once), which is printed with its spread."""
    if args.latency != AUTO:
        return build_dataset(args.data, _dataset_config(args), split=split)
    signals = read_sessions(args.data, poses=args.ground_truth == "fused")
    try:
        est = estimate_latency([s.motion_log() for s in signals])
    except LatencyError as e:
        where = ", ".join(str(p) for p in args.data)
        raise DataError(where, "latency", f"--latency auto: {e}") from e
    print(f"latency from the data: {est.line()}")
    if not est.spread_s <= LATENCY_SPREAD_WARN_S:
        print(
            f"warning: the latency's spread exceeds {LATENCY_SPREAD_WARN_S * 1e3:.0f} ms: the "
            "recordings hardly show it (drive more, with more changes of speed and curvature, or "
            "give --latency SECONDS)",
            file=sys.stderr,
        )
    print(
        "note: this aligns command and motion, the lag behind the dead time included; on the "
        "bench a model trained at it drove worse than one at the dead time (give --latency "
        "SECONDS if you know your car's)",
        file=sys.stderr,
    )
    latency_s = round(est.latency_s, LATENCY_DECIMALS)
    cfg = _dataset_config(args, latency_s)
    return dataset_from_sessions(signals, cfg, split=split, latency=latency_record(latency_s, est))


def run(args: argparse.Namespace) -> int:
    name = args._learn_command
    try:
        if name == "train":
            return _train(args)
        if name == "export":
            return _export(args)
        return _evaluate(args)
    except ExportError as e:  # the inputs were fine; the export or its parity check failed
        print(f"automata {name}: error: {e}", file=sys.stderr)
        return exit_codes.FAILURE
    # Recordings that make no dataset, a checkpoint or model that cannot be read, an option
    # out of range (caught by a config's validation): what the command was given.
    except (LearnError, ValueError) as e:
        print(f"automata {name}: error: {e}", file=sys.stderr)
        return exit_codes.USAGE


def _check_out(out: Path) -> None:
    if out.suffix != ".onnx":
        raise LearnError(f"{out}: --out must name an .onnx file")


def _print_drops(summary: dict[str, Any]) -> None:
    dropped = ", ".join(f"{k} {v}" for k, v in summary["dropped"].items() if v) or "none"
    print(
        f"{summary['samples']} samples from {summary['candidates']} commands "
        f"({summary['train_samples']} train, {summary['val_samples']} validation); "
        f"dropped: {dropped}"
    )


# The paper trained on 30 minutes of driving; a model from much less has seen too few of the
# terrain's moments to be trusted at speed.
ADVISED_MINUTES: Final = 30.0
# Commands dropped as standing or creeping (the low_speed rule) beyond this share of them: the
# drive spent its time slow, not where the model will drive.
SLOW_SHARE_WARN: Final = 0.2


def data_warnings(ds: Dataset) -> list[str]:
    """What a newcomer should know about the data before trusting the model: too few minutes
    of driving, too many commands dropped as slow."""
    out = []
    minutes = 0.0
    for k in np.unique(ds.session):
        t = ds.t_ns[ds.session == k]
        minutes += float(t.max() - t.min()) / 60e9 if t.size else 0.0
    if minutes < ADVISED_MINUTES:
        out.append(
            f"warning: {minutes:.1f} minutes of driving, {minutes / ADVISED_MINUTES:.0%} of the "
            f"advised {ADVISED_MINUTES:g} (the paper's): the model has seen little of the "
            "terrain; collect more before driving it fast"
        )
    slow = ds.drops.get("low_speed", 0)
    if ds.candidates and slow / ds.candidates > SLOW_SHARE_WARN:
        out.append(
            f"warning: {slow / ds.candidates:.0%} of the commands were dropped as slow "
            f"(under {ds.config.min_speed:g} m/s, where curvature is ill-defined): the drive "
            "stood or crept much of its time; drive at speed for longer"
        )
    return out


def thin_top_warning(ds: Dataset, top_speed: float) -> str | None:
    """A warning when the training split's achieved speeds hardly reach the top of the
    range the model will drive (``top_speed``); None when they do."""
    v = ds.desired[ds.train_index, 0]
    edge = TOP_FRACTION * top_speed
    share = float((v >= edge).mean()) if v.size else 0.0
    if share >= THIN_TOP_SHARE:
        return None
    return (
        f"warning: only {share:.1%} of the training samples reach {edge:.2f} m/s "
        f"({TOP_FRACTION:.0%} of --top-speed {top_speed:g}; want >= {THIN_TOP_SHARE:.0%}): the "
        "model extrapolates at the top of its speed range and will drive slower than asked "
        "there; collect more fast driving (collect.drive: route with collect.speed_top_share, "
        "docs/guide.md, 'Collect training data'). A command outside the model's coverage goes "
        "to the baseline on the car (controller.coverage_min_samples)"
    )


def _train(args: argparse.Namespace) -> int:
    _check_out(args.out)
    from automata.learn import checkpoint
    from automata.learn.metrics import format_table
    from automata.learn.release import release
    from automata.learn.train import (
        TrainConfig,
        TrainResult,
        ideal_loss,
        plot_losses,
        train,
        validation_table,
    )

    ds = _load_dataset(args, "blocks")
    _print_drops(ds.summary())
    thin = thin_top_warning(ds, args.top_speed)
    for warning in [*data_warnings(ds), *([] if thin is None else [thin])]:
        print(warning)
    cfg = TrainConfig(
        max_epochs=args.epochs,
        patience=args.patience,
        seed=args.seed,
        h_speed=args.h_speed,
        h_curvature=args.h_curvature,
        threads=args.threads,
    )
    if args.ensemble is not None:
        return _train_ensemble(args, ds, cfg)
    kind: ModelKind = args.kind
    order = [kind, *(k for k in _KINDS if k != kind)]
    results: dict[str, TrainResult] = {
        k: train(k, ds, cfg, progress=not args.no_progress) for k in order
    }
    table = validation_table(ds, results)
    print(format_table(table))
    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    main = results[args.kind]
    ckpt = out.with_suffix(".pt")
    checkpoint.save(ckpt, main, ds, table)
    plot = plot_losses(results, out.with_name(out.stem + ".loss.png"), baseline=ideal_loss(ds, cfg))
    va = ds.val_index
    rel = release(
        main.model,
        args.kind,
        out,
        data=ds.summary(),
        training=checkpoint.training_record(main),
        validation_rmse={k: dataclasses.asdict(v) for k, v in table.items()},
        val_imu=ds.imu[va],
        val_desired=ds.desired[va],
        dynamic_batch=not args.no_dynamic,
    )
    _print_release(rel, extra=[ckpt, plot])
    return exit_codes.OK


def _train_ensemble(args: argparse.Namespace, ds: Dataset, cfg: Any) -> int:
    from automata.config import ControllerConfig
    from automata.learn import checkpoint
    from automata.learn.ensemble import ImuFeatureRange, reference, train_ensemble
    from automata.learn.metrics import format_table, rmse
    from automata.learn.nets import LearnedIKD
    from automata.learn.release import release_members
    from automata.learn.train import ideal_loss, plot_losses, train, validation_table

    if args.kind != "learned":
        raise LearnError("--ensemble: only the learned model (--kind learned) has members")
    out: Path = args.out
    members = train_ensemble(
        ds, args.ensemble, cfg, progress=not args.no_progress, share=args.ensemble_share
    )
    results = {"learned": members[0], "ablation": train("ablation", ds, cfg)}
    table = validation_table(ds, results)
    va = ds.val_index
    features = ImuFeatureRange.fit(ds.imu[ds.train_index], members[0].norm.imu_mean)
    models = [m.model for m in members if isinstance(m.model, LearnedIKD)]
    mean, _, _ = reference(models, features, ds.imu[va], ds.desired[va])
    table = {f"ensemble of {args.ensemble}": rmse(mean.astype("float32"), ds.command[va]), **table}
    print(format_table(table))
    out.parent.mkdir(parents=True, exist_ok=True)
    # The checkpoint holds member 0 (the plain model of --seed); the ensemble is its file.
    ckpt = out.with_suffix(".pt")
    checkpoint.save(ckpt, members[0], ds, table)
    plot = plot_losses(
        {f"member {i}": m for i, m in enumerate(members)},
        out.with_name(out.stem + ".loss.png"),
        baseline=ideal_loss(ds, cfg),
    )
    rel, cal = release_members(
        members,
        ds,
        out,
        share=args.ensemble_share,
        validation_rmse={k: dataclasses.asdict(v) for k, v in table.items()},
        dynamic_batch=not args.no_dynamic,
    )
    defaults = ControllerConfig()
    over = cal.table["over"]["u"]
    print(
        f"uncertainty on validation: {over['low'] * 100:.1f} % over {defaults.uncertainty_low:g}, "
        f"{over['high'] * 100:.1f} % over {defaults.uncertainty_high:g}"
    )
    _print_release(rel, extra=[ckpt, plot])
    return exit_codes.OK


def _print_release(rel: Any, extra: list[Path]) -> None:
    rep = rel.export
    print(
        f"parity onnxruntime vs torch on {rep.parity_samples} validation samples: "
        f"max abs {rep.parity_max_abs:.3g}"
        + (f" (dynamic {rep.parity_dynamic_max_abs:.3g})" if rep.dynamic_path else "")
    )
    files = [
        rep.path,
        *([rep.dynamic_path] if rep.dynamic_path else []),
        rel.card_md,
        rel.card_json,
        *extra,
    ]
    print("wrote " + ", ".join(str(f) for f in files))


def _export(args: argparse.Namespace) -> int:
    _check_out(args.out)
    from automata.learn import checkpoint
    from automata.learn.release import release

    ck = checkpoint.load(args.checkpoint)
    rel = release(
        ck.model,
        ck.kind,
        args.out,
        data=ck.data,
        training=ck.training,
        validation_rmse=ck.metrics,
        val_imu=ck.val_imu,
        val_desired=ck.val_desired,
        dynamic_batch=not args.no_dynamic,
    )
    _print_release(rel, extra=[])
    return exit_codes.OK


def _evaluate(args: argparse.Namespace) -> int:
    from automata.learn.evaluate import evaluate, load_model
    from automata.learn.metrics import format_table

    model = load_model(args.model)
    ds = _load_dataset(args, "none")
    table = evaluate(model, ds.imu, ds.desired, ds.command)
    if args.json:
        print(
            json.dumps(
                {
                    "model": str(args.model),
                    "kind": model.kind,
                    "samples": len(ds),
                    "data_hash": ds.content_hash,
                    "dropped": ds.drops,
                    "rmse": {k: dataclasses.asdict(v) for k, v in table.items()},
                }
            )
        )
    else:
        print(
            f"{len(ds)} samples from {ds.candidates} commands; dropped: "
            + (", ".join(f"{k} {v}" for k, v in ds.drops.items() if v) or "none")
        )
        print(format_table(table, title="RMSE on the data"))
    return exit_codes.OK
