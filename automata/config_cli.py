"""`automata check-config FILE [--set KEY=VALUE ...]`: validate a config, print it resolved.

Output: the resolved config as YAML on stdout. A config that cannot be used: each problem on
stderr naming its key, exit 2 (``exit_codes.USAGE``: the status `automata run` refuses the
same config with). A config that can be used but weakens the safety case (an input bound off
loopback, a pose age judged by arrival where the stamp could be used, ...): after the config,
each warning on stderr as ``warning: KEY: why``, wrapped to be read in a terminal, then a line
that counts them, and exit 0, because a warning is a choice the operator may have made on
purpose. The warnings come last so that the config's 150 lines do not scroll them away.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from typing import Final

from automata import config, exit_codes


def configure(parser: argparse.ArgumentParser, name: str) -> None:
    """Add the arguments of `check-config` (``name`` is the subcommand's name)."""
    parser.add_argument(
        "file",
        help="the config YAML, or the name of a shipped one (ut_automata, bench)",
    )
    config.add_override_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Print the resolved config as YAML; on a bad config print why, naming each key."""
    try:
        cfg = config.load(config.locate(args.file), config.overrides_from(args.overrides))
    except config.ConfigError as e:
        print(f"automata check-config: {e}", file=sys.stderr)
        return exit_codes.USAGE
    loc = cfg.localization
    print(f"# resolved from {cfg.source}")
    print(
        f"# localization.age_from {loc.age_from}: poses aged by "
        f"{'stamp' if loc.ages_by_stamp else 'arrival'}"
    )
    print(config.to_yaml(cfg), end="", flush=True)
    warnings = config.warnings(cfg)
    for warning in warnings:
        print(wrap_warning(str(warning)), file=sys.stderr)
    print(
        f"automata check-config: {cfg.source}: usable, "
        + (
            f"{len(warnings)} warning(s) above: read each before driving"
            if warnings
            else "no warning"
        ),
        file=sys.stderr,
    )
    return exit_codes.OK


WIDTH: Final = 100  # a terminal's line, as the project's code is wrapped


def wrap_warning(warning: str) -> str:
    """One warning as lines a person reads: the key first, the why indented below."""
    return textwrap.fill(
        f"automata check-config: warning: {warning}",
        width=WIDTH,
        subsequent_indent="    ",
        break_long_words=False,
        break_on_hyphens=False,
    )
