"""`automata run` (autonomous, the systemd service) and `automata collect` (teleop + recording)."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
from pathlib import Path

from automata import config as config_mod
from automata import exit_codes
from automata.control.ikd import IkdError
from automata.planning.route import RouteError
from automata.record.errors import RecordError
from automata.runtime import Mode, Runtime, install_event_loop_policy

log = logging.getLogger(__name__)

GIL_SWITCH_INTERVAL_S = 0.0005


def configure(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument(
        "--config", required=True, help="the car's config YAML (or a shipped name: bench)"
    )
    config_mod.add_override_argument(parser)
    if name == "collect":
        parser.add_argument("--seed", type=int, help="seed of the random driver")
    parser.add_argument(
        "--stats-json",
        type=Path,
        metavar="FILE",
        help="on exit, write the control loop's step and jitter figures to FILE as JSON",
    )
    parser.add_argument(
        "--status-file",
        type=Path,
        metavar="FILE",
        help="append the status to FILE as a JSON line at every status interval and once "
        "ready (what the journal's status line says, as data for benches and tools)",
    )


def run(args: argparse.Namespace) -> int:
    mode: Mode = "run" if args.command == "run" else "collect"
    try:
        cfg = config_mod.load(
            config_mod.locate(args.config), config_mod.overrides_from(args.overrides)
        )
        runtime = Runtime(cfg, mode, seed=getattr(args, "seed", None), status_file=args.status_file)
    except (config_mod.ConfigError, RouteError, IkdError, RecordError) as e:
        print(f"automata {args.command}: {e}", file=sys.stderr)
        return exit_codes.USAGE
    install_event_loop_policy()
    # The recorder's thread holds the GIL while it encodes a message (tens of us); with
    # Python's default 5 ms switch interval the control loop could wait that long for it.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    status = asyncio.run(runtime.run())
    if args.stats_json is not None:
        args.stats_json.write_text(json.dumps(runtime.stats(), indent=2) + "\n", encoding="utf-8")
    return status
