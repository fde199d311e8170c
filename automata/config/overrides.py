"""Overrides: keys set on the command line (``--set imu.port=/dev/pts/5``) or by a caller.

An override names a key by its dotted path and lands in the file's data before it is
converted, so it is held to the same rules as the file and a misspelled one is reported
like a misspelled key ("set by an override").
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterable, Mapping

from automata.config.convert import Context, Override, OverrideSection

KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


def parse_override(text: str) -> tuple[str, str]:
    """``"imu.port=/dev/pts/5"`` -> ``("imu.port", "/dev/pts/5")``; an argparse ``type``."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not KEY_RE.fullmatch(key):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected KEY=VALUE with a dotted key, e.g. imu.port=/dev/pts/5"
        )
    return key, value


def add_override_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--set KEY=VALUE`` (repeatable) to a command; read it with `overrides_from`."""
    parser.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        type=parse_override,
        default=[],
        help="override a config key, e.g. --set imu.port=/dev/pts/5 (repeatable)",
    )


def overrides_from(pairs: Iterable[tuple[str, str]]) -> dict[str, object]:
    """The overrides mapping from parsed ``--set`` pairs; a later pair wins."""
    return dict(pairs)


def merge_overrides(raw: object, overrides: Mapping[str, object], ctx: Context) -> object:
    """A copy of ``raw`` with each override in place; a malformed key goes to ``ctx``."""
    merged = _copy_tree(raw)
    for key, value in overrides.items():
        if not isinstance(key, str) or not KEY_RE.fullmatch(key):
            ctx.report(str(key), "not a dotted key path (override keys look like imu.port)")
            continue
        node = merged
        *parents, leaf = key.split(".")
        for part in parents:
            if not isinstance(node, dict):
                break
            child = node.get(part)
            if child is None:
                child = node[part] = OverrideSection()
            node = child
        if isinstance(node, dict):
            node[leaf] = Override(value)
        # Otherwise the file itself has a non-mapping where a section belongs: that is
        # reported by `convert.build`, and this override has nothing to land in.
    return merged


def _copy_tree(raw: object) -> object:
    if isinstance(raw, dict):
        return {k: _copy_tree(v) for k, v in raw.items()}
    return raw
