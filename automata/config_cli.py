"""`automata check-config FILE [--set KEY=VALUE ...]`: validate a config, print it resolved."""

from __future__ import annotations

import argparse
import sys

from automata import config

# Exit status for a config that cannot be used (argparse itself uses 2 for bad arguments).
EXIT_BAD_CONFIG = 1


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
        return EXIT_BAD_CONFIG
    print(f"# resolved from {cfg.source}")
    print(config.to_yaml(cfg), end="")
    for warning in config.config_warnings(cfg):
        print(f"automata check-config: warning: {warning}", file=sys.stderr)
    return 0
