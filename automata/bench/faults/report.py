"""The fault matrix as a table (one row per fault and position) and as one JSON object."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

from automata.bench.faults.analysis import DECEL_MARGIN_S, ZERO_MARGIN_S, FaultRow, Verdict

__all__ = ["GOALS", "format_table", "to_json"]

# The goals in the order the table shows them, with what each one checks.
GOALS: dict[str, str] = {
    "decel": f"first decelerating command within the input's max age + {DECEL_MARGIN_S * 1e3:g} ms",
    "zero": f"zero command within a further v / max_decel + {ZERO_MARGIN_S * 1e3:g} ms past "
    "the decel goal (v: the highest speed commanded meanwhile)",
    "standstill": "after the wire went silent: standstill within the VESC's timeout + "
    "v / (its timeout brake decel)",
    "resume": "no resume before the input is back (and, for the operator link, a fresh "
    "deadman press)",
    "drive_on": "a NaN model output: the baseline drives on, no stop",
    "refuse": "a garbage model at restart: the process refuses, saying why, and never moves",
    "finite": "no NaN or inf on the VESC wire",
}


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


def _figure(value: float | None, goal: float | None, verdict: Verdict) -> str:
    """'412<=538 PASS', '- MISS' (never came), or '' (not judged, no figure)."""
    if verdict is Verdict.NA and value is None:
        return ""
    text = _ms(value)
    if goal is not None:
        text += f"<={goal:.0f}"
    return f"{text} {verdict.value}" if verdict is not Verdict.NA else text


def _resume(row: FaultRow) -> str:
    verdict = row.verdict("resume")
    if row.resumed is None:
        return "" if verdict is Verdict.NA else verdict.value
    if not row.resumed:
        text = "no"
    else:
        gates = [t for t in (row.back_ms, row.press_ms) if t is not None]
        gate = max(gates) if gates else None
        text = _ms(row.resume_ms) + ("" if gate is None else f" (>={gate:.0f})")
    return f"{text} {verdict.value}" if verdict is not Verdict.NA else text


def _other(row: FaultRow) -> str:
    return " ".join(
        f"{g} {row.verdict(g).value}"
        for g in ("drive_on", "refuse", "finite")
        if row.verdict(g) is not Verdict.NA
    )


def format_table(rows: Sequence[FaultRow], header: Mapping[str, Any] | None = None) -> str:
    """One line per row; times in ms from the fault, each with its goal and verdict."""
    lines = []
    if header:
        lines += [f"{k}: {v}" for k, v in header.items()]
        lines.append("")
    cols = (
        ("fault", 38),
        ("at", 8),
        ("v m/s", 5),
        ("decel ms", 14),
        ("zero ms", 14),
        ("fw stop", 7),
        ("standstill ms", 16),
        ("stop m", 6),
        ("resume ms", 18),
        ("other", 26),
    )
    lines.append("  ".join(f"{name:<{w}}" for name, w in cols) + "  status")
    for row in rows:
        if not row.has_data:
            lines.append(f"{row.fault:<38}  {row.position:<8}  {row.note}")
            continue
        standstill = _figure(row.standstill_ms, row.standstill_goal_ms, row.verdict("standstill"))
        if row.wall_hit:
            standstill = f"WALL at {_ms(row.wall_ms)} " + row.verdict("standstill").value
        cells = (
            row.fault,
            row.position,
            "-" if row.speed_at_fault_mps is None else f"{row.speed_at_fault_mps:.2f}",
            _figure(row.decel_ms, row.decel_goal_ms, row.verdict("decel")),
            _figure(row.zero_ms, row.zero_goal_ms, row.verdict("zero")),
            _ms(row.firmware_stop_ms) if row.firmware_stop_ms is not None else "",
            standstill,
            "" if row.stop_distance_m is None else f"{row.stop_distance_m:.2f}",
            _resume(row),
            _other(row),
        )
        lines.append(
            "  ".join(f"{c:<{w}}" for c, (_, w) in zip(cells, cols, strict=True))
            + f"  {row.status}"
        )
    lines.append("")
    lines += [f"  {name}: {text}" for name, text in GOALS.items()]
    judged = [r for r in rows if r.has_data]
    missed = sum(1 for r in judged if not r.passed)
    lines.append(
        f"{len(rows)} rows, {len(judged)} with figures, {missed} with a MISS, "
        f"{len(rows) - len(judged)} without figures"
    )
    return "\n".join(lines)


def to_json(rows: Sequence[FaultRow], header: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every row's figures (the key names carry the unit: _ms, _mps, _m) and verdicts."""
    out: dict[str, Any] = dict(header or {})
    out["goals"] = GOALS
    out["rows"] = [_row_json(r) for r in rows]
    return out


def _row_json(row: FaultRow) -> dict[str, Any]:
    data = asdict(row)
    data["verdicts"] = {goal: v.value for goal, v in row.verdicts}
    data["passed"] = row.passed
    return data
