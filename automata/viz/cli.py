"""`automata viz ...`: seeing the car in Foxglove.

    automata viz layout [--out PATH]   the layout that opens ready (stdout without --out)

The shipped file is written by
``automata viz layout --out docs/foxglove/automata_layout.json`` (a test keeps it equal to
what this writes).

Exit status: 0 written; 2 (``exit_codes.USAGE``) ``--out`` cannot be a file here (its
directory does not exist, or it is a directory), nothing written; 1 the write itself failed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from automata import exit_codes


def configure(parser: argparse.ArgumentParser, name: str) -> None:
    """Add the viz verbs as sub-commands of ``automata viz``."""
    if name != "viz":
        raise ValueError(f"automata.viz.cli has no command {name!r}")
    sub = parser.add_subparsers(dest="viz_verb", required=True, metavar="VERB")
    p = sub.add_parser(
        "layout",
        help="write the Foxglove layout (import it in Foxglove: Layouts, Import from file)",
        description="Write the Foxglove layout: the map, the supervisor, control plots, rates.",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="PATH",
        help="the JSON file to write (its directory must exist); stdout without it",
    )
    p.set_defaults(_viz_run=_run_layout)


def run(args: argparse.Namespace) -> int:
    status: int = args._viz_run(args)
    return status


def _run_layout(args: argparse.Namespace) -> int:
    # Imported here: `automata viz --help` needs neither the SDK's layouts nor the schema.
    from automata.viz.layout import layout_json

    text = layout_json()
    out: Path | None = args.out
    if out is None:
        sys.stdout.write(text)
        return exit_codes.OK
    # Checked before writing, so a mistyped path is the caller's error (2), not a failure.
    if out.is_dir():
        return _fail(f"--out {out}: is a directory, not a file", exit_codes.USAGE)
    if not out.parent.is_dir():
        return _fail(f"--out {out}: directory {out.parent} does not exist", exit_codes.USAGE)
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as e:
        return _fail(f"--out {out}: cannot write: {e.strerror or e}", exit_codes.FAILURE)
    print(f"automata viz layout: wrote {out}", file=sys.stderr)
    return exit_codes.OK


def _fail(message: str, status: int) -> int:
    print(f"automata viz layout: error: {message}", file=sys.stderr)
    return status
