"""`automata replay REC.mcap --model M.onnx [--out DIR]`: a model on a recording, before driving.

Runs the control step offline on the recording's inputs (``replayer``) and prints, per turn,
what the model would have commanded against what was sent and what the car then did; with
``--out`` also writes every step (``steps.csv``), the summary (``summary.json``,
``summary.txt``) and a plot (``replay.png``, when matplotlib is installed). No torch: this runs
on the car as well as on the training box.

Exit status: 0 replayed; 2 the recording, the model or the config cannot be used (the message
says which and why), as `automata run` exits on a bad config.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import math
import sys
from pathlib import Path
from typing import Any, Final

from automata import config as config_mod
from automata import exit_codes
from automata.latency import LatencyError, estimate_latency, read_model_latency
from automata.replay.replayer import Replay, ReplayError, replace_latency, replay
from automata.replay.summary import (
    CSV_FIELDS,
    csv_record,
    format_text,
    step_rows,
    summarise,
)
from automata.replay.turns import turn_zones

# The training box's default shift (automata.learn.dataset.DatasetConfig.latency_s; a test
# keeps the two equal), for a model that does not say its own and a recording that shows none.
DEFAULT_LATENCY_S: Final = 0.08
_MODEL: Final = "model"
_AUTO: Final = "auto"


def configure(parser: argparse.ArgumentParser, name: str) -> None:
    if name != "replay":
        raise ValueError(f"automata.replay.cli has no command {name!r}")
    parser.epilog = (
        "Replays the runtime's control step on the recording's inputs, in the order the process "
        "got them. Exit status: 0 replayed; 2 the recording, the model or the config cannot be "
        "used (the message names the cause)."
    )
    parser.add_argument(
        "recording",
        nargs="+",
        type=Path,
        metavar="REC.mcap",
        help="one session's recording (its rotated files in any order) of `automata run` or "
        "`automata collect` (which needs poses)",
    )
    parser.add_argument(
        "--model",
        type=Path,
        metavar="M.onnx",
        help="the IKD model to run in place of the recorded one, in the mode its metadata "
        "states (default: the recorded config's controller.mode and controller.model)",
    )
    parser.add_argument(
        "--config",
        type=Path,
        metavar="CFG",
        help="the car's config YAML (or a shipped name) instead of the one the recording holds",
    )
    config_mod.add_override_argument(parser)
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write steps.csv, summary.json, summary.txt and replay.png here",
    )
    parser.add_argument(
        "--latency",
        default=_MODEL,
        metavar="S|auto|model",
        help="how long after each command the car's motion is read, in s; 'auto': estimated "
        "from this recording; 'model' (default): the model's (its metadata or card), else auto",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def _fail(message: str) -> int:
    print(f"automata replay: error: {message}", file=sys.stderr)
    return exit_codes.USAGE


def run(args: argparse.Namespace) -> int:
    latency_arg: str = args.latency
    if latency_arg not in (_MODEL, _AUTO):
        try:
            given = float(latency_arg)
        except ValueError:
            return _fail(f"--latency: expected seconds, 'auto' or 'model', got {latency_arg!r}")
        if not (math.isfinite(given) and given >= 0.0):
            return _fail(f"--latency: must be a finite number >= 0, got {latency_arg!r}")
    try:
        result = replay(
            args.recording,
            model=args.model,
            config_path=args.config,
            overrides=config_mod.overrides_from(args.overrides),
        )
    except ReplayError as e:
        return _fail(str(e))
    result, latency = _measure(result, latency_arg)
    rows = step_rows(result, result.route, turn_zones(result.route))
    summary = summarise(result, rows, turn_zones(result.route), latency)
    if args.out is not None:
        try:
            summary["files"] = _write(args.out, rows, summary, result)
        except OSError as e:
            return _fail(f"{args.out}: cannot write: {e.strerror}")
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print(format_text(summary), end="")
        if args.out is not None:
            print("wrote " + ", ".join(summary["files"]))
    return exit_codes.OK


def _measure(result: Replay, how: str) -> tuple[Replay, dict[str, Any]]:
    """The replay with what the car did measured at the chosen latency, and the latencies."""
    model = (
        None if result.model is None else read_model_latency(result.model, result.model_metadata)
    )
    try:
        own = estimate_latency([result.motion])
        recording = own.line()
        own_s: float | None = own.latency_s
        own_record: dict[str, Any] | None = own.as_dict()
    except LatencyError as e:
        recording, own_s, own_record = f"not measured ({e})", None, None
    if how == _MODEL and model is not None:
        shift, source = model.latency_s, f"the model's, {model.line()}"
    elif how in (_MODEL, _AUTO) and own_s is not None:
        shift, source = own_s, "estimated from this recording"
    elif how in (_MODEL, _AUTO):
        shift, source = DEFAULT_LATENCY_S, "the training default: neither model nor recording"
    else:
        shift, source = float(how), "--latency"
    return replace_latency(result, shift), {
        "shift_s": shift,
        "shift_source": source,
        "recording": recording,
        "recording_estimate": own_record,
        "model": None if model is None else model.line(),
        "model_s": None if model is None else model.latency_s,
    }


def _write(out: Path, rows: list[Any], summary: dict[str, Any], result: Replay) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    steps = out / "steps.csv"
    with open(steps, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        w.writerows(csv_record(r) for r in rows)
    written = [str(steps)]
    if importlib.util.find_spec("matplotlib") is None:  # the car: the numbers are in steps.csv
        summary["recording"]["notes"].append("no plot: matplotlib is not installed here")
    else:
        from automata.replay.plot import plot_replay

        title = f"{', '.join(f.name for f in result.recording.files)}: {summary['model']}"
        written.append(str(plot_replay(rows, out / "replay.png", title)))
    (out / "summary.json").write_text(
        json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    (out / "summary.txt").write_text(format_text(summary), encoding="utf-8")
    return [*written, str(out / "summary.json"), str(out / "summary.txt")]
