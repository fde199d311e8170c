"""Reading the shipped systemd unit and udev rules the way the tests need them."""

from __future__ import annotations

import re
from pathlib import Path

SYSTEMD_DIR = Path(__file__).resolve().parents[2] / "systemd"
UNIT = SYSTEMD_DIR / "automata.service"
RULES = SYSTEMD_DIR / "99-automata.rules"
INSTALL_SH = SYSTEMD_DIR / "install.sh"

# section -> key -> every value, in file order (systemd keys may repeat)
Unit = dict[str, dict[str, list[str]]]


def parse_unit(text: str) -> Unit:
    """Sections and keys of a unit file; comments and blank lines dropped."""
    unit: Unit = {}
    section: dict[str, list[str]] | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = unit.setdefault(line[1:-1], {})
            continue
        if section is None:
            raise ValueError(f"key outside a section: {line!r}")
        key, sep, value = line.partition("=")
        if not sep:
            raise ValueError(f"not KEY=VALUE: {line!r}")
        section.setdefault(key.strip(), []).append(value.strip())
    return unit


_RULE_KEY = re.compile(r'\s*([A-Za-z_]+(?:\{[^}]*\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(?:,|$)')


def parse_rule(line: str) -> list[tuple[str, str, str]]:
    """A udev rule line as (key, operator, value) triples, in order."""
    out: list[tuple[str, str, str]] = []
    pos = 0
    while pos < len(line):
        m = _RULE_KEY.match(line, pos)
        if m is None:
            raise ValueError(f"cannot parse udev rule at {line[pos:]!r}")
        out.append((m.group(1), m.group(2), m.group(3)))
        pos = m.end()
    return out


def rules(text: str) -> list[list[tuple[str, str, str]]]:
    """Every rule of a rules file (comments and blank lines dropped)."""
    return [
        parse_rule(line.strip())
        for line in text.splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]
