"""What a replay found, per step and per turn: the model's commands against what was sent and
what the car then did. Pure: a ``Replay`` in; rows, a JSON-ready summary and text out.

Per step (``step_rows``, the CSV): the time, where the car was on the route (and in which
turn), the baseline's u_B, the replayed policy's command and source, the replayed final command
(after the supervisor), the command that was sent, and what the car did over the step's
interval shifted by the latency (mean wheel speed; mean yaw rate / that speed).

Per turn pass (one lap through one turn zone of ``turns.turn_zones``) and per turn over all
passes: how far the replayed command is from the sent one (RMS and max of the difference), how
far what the car did was from what the planner wanted (u_B), and which way the replayed policy
corrects u_B (its mean difference: a model asking for more curvature than u_B where the car
understeered is correcting the right way).

The pace (``pace``): the progress along the route the poses show over the recording's time, the
laps' times, and the mean speeds the plan asked (u_B, the baseline's), the car was sent and the
wheels reported, each as a share of the plan's: a model that drives slower than the plan asks
shows it here.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Final

import numpy as np

from automata.planning.route import Route
from automata.replay.replayer import Replay
from automata.replay.turns import TurnZone, zone_at

# Below this a replayed and a sent command are the same (float32 model output, float64 math).
SAME_TOLERANCE: Final = 1e-9


@dataclass(frozen=True, slots=True)
class StepRow:
    """One control step, flat (a CSV row; NaN where a value does not exist)."""

    t_s: float  # since the first step
    distance_m: float  # progress along the route (unwrapped)
    s_m: float  # on the path
    lap: int
    cross_track_m: float
    turn: str  # the turn zone's label, "" on a straight
    baseline_speed: float
    baseline_curvature: float
    policy_speed: float
    policy_curvature: float
    policy_source: str
    policy_fallback: str
    replayed_speed: float
    replayed_curvature: float
    replayed_state: str
    replayed_reasons: str
    sent_speed: float
    sent_curvature: float
    sent_source: str
    sent_state: str
    measured_speed: float
    measured_curvature: float


def step_rows(result: Replay, route: Route, zones: Sequence[TurnZone]) -> list[StepRow]:
    rows = []
    nan = math.nan
    t0 = result.steps[0].recorded.t_ns if result.steps else 0
    zs = tuple(zones)
    for st in result.steps:
        res, rec = st.result, st.recorded
        prog, dec, pol, fin = res.progress, res.decision, res.policy, res.final
        zone = zone_at(zs, prog.s, route.length) if prog is not None else None
        u_b = dec.command if dec is not None else rec.baseline
        rows.append(
            StepRow(
                t_s=(rec.t_ns - t0) * 1e-9,
                distance_m=prog.distance if prog is not None else nan,
                s_m=prog.s if prog is not None else nan,
                lap=prog.lap if prog is not None else -1,
                cross_track_m=prog.cross_track if prog is not None else nan,
                turn=zone.label if zone is not None else "",
                baseline_speed=u_b.speed if u_b is not None else nan,
                baseline_curvature=u_b.curvature if u_b is not None else nan,
                policy_speed=pol.command.speed if pol is not None else nan,
                policy_curvature=pol.command.curvature if pol is not None else nan,
                policy_source=pol.source if pol is not None else "",
                policy_fallback=(pol.fallback or "") if pol is not None else "",
                replayed_speed=fin.command.speed,
                replayed_curvature=fin.command.curvature,
                replayed_state=fin.state.value,
                replayed_reasons=",".join(r.value for r in fin.reasons),
                sent_speed=rec.final.speed,
                sent_curvature=rec.final.curvature,
                sent_source=rec.source or "",
                sent_state=rec.state or "",
                measured_speed=st.measured_speed,
                measured_curvature=st.measured_curvature,
            )
        )
    return rows


def _stats(x: Iterable[float]) -> dict[str, float | None]:
    a = np.asarray([v for v in x if math.isfinite(v)], dtype=np.float64)
    if a.size == 0:
        return {"rms": None, "max_abs": None, "mean": None, "n": 0}
    return {
        "rms": float(np.sqrt(np.mean(a * a))),
        "max_abs": float(np.max(np.abs(a))),
        "mean": float(np.mean(a)),
        "n": int(a.size),
    }


def _figures(rows: Sequence[StepRow]) -> dict[str, Any]:
    """The comparisons over some steps."""
    return {
        "steps": len(rows),
        "model_steps": sum(r.policy_source == "model" for r in rows),
        "replayed_minus_sent": {
            "speed": _stats(r.replayed_speed - r.sent_speed for r in rows),
            "curvature": _stats(r.replayed_curvature - r.sent_curvature for r in rows),
        },
        "measured_minus_baseline": {
            "speed": _stats(r.measured_speed - r.baseline_speed for r in rows),
            "curvature": _stats(r.measured_curvature - r.baseline_curvature for r in rows),
        },
        "policy_minus_baseline": {
            "speed": _stats(r.policy_speed - r.baseline_speed for r in rows),
            "curvature": _stats(r.policy_curvature - r.baseline_curvature for r in rows),
        },
    }


def _mean(x: Iterable[float]) -> float | None:
    a = [v for v in x if math.isfinite(v)]
    return sum(a) / len(a) if a else None


def _share(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b is not None and b > 0.0 else None


def pace(rows: Sequence[StepRow]) -> dict[str, Any]:
    """How fast the recording drove: from the poses (progress along the route over time, and
    the time of every whole lap) beside the plan's, the sent and the wheels' mean speeds."""
    located = [r for r in rows if math.isfinite(r.distance_m)]
    duration = located[-1].t_s - located[0].t_s if len(located) > 1 else 0.0
    progress = located[-1].distance_m - located[0].distance_m if len(located) > 1 else 0.0
    starts = [b.t_s for a, b in itertools.pairwise(located) if b.lap > a.lap]
    plan = _mean(r.baseline_speed for r in rows)
    sent = _mean(r.sent_speed for r in rows)
    along = progress / duration if duration > 0.0 else None
    return {
        "seconds": duration,
        "progress_m": progress,
        "pose_speed": along,
        "lap_times_s": [b - a for a, b in itertools.pairwise(starts)],
        "plan_speed": plan,
        "sent_speed": sent,
        "wheel_speed": _mean(r.measured_speed for r in rows),
        "sent_share_of_plan": _share(sent, plan),
        "pose_share_of_plan": _share(along, plan),
    }


@dataclass(frozen=True, slots=True)
class TurnPass:
    """One lap's pass through one turn."""

    label: str
    lap: int  # at the pass's first step
    t_start_s: float
    t_end_s: float
    first: int  # row indices, end exclusive
    end: int


def turn_passes(rows: Sequence[StepRow]) -> list[TurnPass]:
    out: list[TurnPass] = []
    i = 0
    while i < len(rows):
        if not rows[i].turn:
            i += 1
            continue
        # A zone over the start line counts a lap in its middle: still one pass.
        j = i
        while j < len(rows) and rows[j].turn == rows[i].turn:
            j += 1
        out.append(TurnPass(rows[i].turn, rows[i].lap, rows[i].t_s, rows[j - 1].t_s, i, j))
        i = j
    return out


def summarise(
    result: Replay,
    rows: Sequence[StepRow],
    zones: Sequence[TurnZone],
    latency: Mapping[str, Any],
) -> dict[str, Any]:
    """The replay's summary as plain data (``format_text`` prints it)."""
    passes = turn_passes(rows)
    same = sum(
        abs(r.replayed_speed - r.sent_speed) <= SAME_TOLERANCE
        and abs(r.replayed_curvature - r.sent_curvature) <= SAME_TOLERANCE
        for r in rows
    )
    by_label: dict[str, list[StepRow]] = {z.label: [] for z in zones}
    for p in passes:
        by_label.setdefault(p.label, []).extend(rows[p.first : p.end])
    rec = result.recording
    return {
        "recording": {
            "files": [str(f) for f in rec.files],
            "session": rec.session,
            "mode": rec.mode,
            "records": {k: v for k, v in rec.counts.items() if v},
            "notes": list(rec.notes),
        },
        "model": None if result.model is None else str(result.model),
        "controller_mode": result.mode,
        "latency": dict(latency),
        "overall": _figures(rows) | {"same_as_sent": same},
        "pace": pace(rows),
        "turns": [
            {"label": label, "passes": sum(p.label == label for p in passes)} | _figures(turn_rows)
            for label, turn_rows in by_label.items()
        ],
        "passes": [
            {"label": p.label, "lap": p.lap, "t_start_s": p.t_start_s, "t_end_s": p.t_end_s}
            | _figures(rows[p.first : p.end])
            for p in passes
        ],
    }


def _f(x: object, scale: float = 1.0, digits: int = 3) -> str:
    if isinstance(x, int | float) and math.isfinite(x):
        return f"{x * scale:.{digits}f}"
    return "-"


def format_text(summary: Mapping[str, Any]) -> str:
    rec, ov = summary["recording"], summary["overall"]
    rs, ms = ov["replayed_minus_sent"], ov["measured_minus_baseline"]
    lat = summary["latency"]
    lines = [
        f"replay of {', '.join(rec['files'])} ({rec['mode'] or 'unknown'} mode) with "
        f"{summary['model'] or 'no model'} ({summary['controller_mode']})",
        *(f"note: {n}" for n in rec["notes"]),
        f"latency: the car's motion is read {_f(lat.get('shift_s'), 1e3, 1)} ms after each "
        f"command ({lat.get('shift_source', '?')}); recording: {lat.get('recording', '-')}; "
        f"model: {lat.get('model') or ('none' if summary['model'] is None else 'not stated')}",
        f"{ov['steps']} steps, {ov['model_steps']} on the model's command, "
        f"{ov['same_as_sent']} replayed exactly as sent",
        f"replayed - sent: speed RMS {_f(rs['speed']['rms'])} max {_f(rs['speed']['max_abs'])} "
        f"m/s; curvature RMS {_f(rs['curvature']['rms'])} max {_f(rs['curvature']['max_abs'])} "
        "1/m",
        f"car did - u_B: speed RMS {_f(ms['speed']['rms'])} m/s; curvature RMS "
        f"{_f(ms['curvature']['rms'])} 1/m",
        _pace_line(summary["pace"]),
        "",
        "| turn | passes | steps | model | replayed-sent v RMS | c RMS | c max | car-u_B c RMS "
        "| policy-u_B c mean |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for t in summary["turns"]:
        d, m, p = t["replayed_minus_sent"], t["measured_minus_baseline"], t["policy_minus_baseline"]
        lines.append(
            f"| {t['label']} | {t['passes']} | {t['steps']} | {t['model_steps']} | "
            f"{_f(d['speed']['rms'])} | {_f(d['curvature']['rms'])} | "
            f"{_f(d['curvature']['max_abs'])} | {_f(m['curvature']['rms'])} | "
            f"{_f(p['curvature']['mean'])} |"
        )
    lines += ["", *COLUMNS, "", verdict(summary)]
    return "\n".join(lines) + "\n"


COLUMNS: Final = (
    "replayed-sent: the replayed command less the one the recording sent (0: reproduced);",
    "car-u_B c RMS: how far the curvature the car drove (gyro / wheel speed) was from the "
    "plan's u_B;",
    "policy-u_B c mean: which way the replayed policy moves u_B's curvature (the same sign as "
    "the turn where the car understeered: it corrects the right way).",
)


def verdict(summary: Mapping[str, Any]) -> str:
    """One line: did the replay reproduce the recording, and what the policy does to u_B."""
    ov = summary["overall"]
    steps, same = ov["steps"], ov["same_as_sent"]
    if not steps:
        return "verdict: no control step to replay"
    if same == steps:
        head = "verdict: reproduced: every replayed command is the one sent"
    else:
        rs = ov["replayed_minus_sent"]
        head = (
            f"verdict: {steps - same} of {steps} replayed commands differ from those sent "
            f"(speed RMS {_f(rs['speed']['rms'])} m/s, curvature RMS "
            f"{_f(rs['curvature']['rms'])} 1/m)"
        )
    share = summary["pace"]["sent_share_of_plan"]
    return f"{head}; the car was sent {_f(share)} of the plan's (u_B's) speed"


def _pace_line(p: Mapping[str, Any]) -> str:
    laps = p["lap_times_s"]
    lap_text = (
        f"{len(laps)} whole laps, mean {sum(laps) / len(laps):.2f} s" if laps else "no whole lap"
    )
    return (
        f"pace: {_f(p['pose_speed'], digits=2)} m/s along the route by the poses over "
        f"{_f(p['seconds'], digits=1)} s ({lap_text}); the plan asked "
        f"{_f(p['plan_speed'], digits=2)} m/s (u_B), the car was sent "
        f"{_f(p['sent_speed'], digits=2)} ({_f(p['sent_share_of_plan'], digits=3)} of the "
        f"plan's), the wheels said {_f(p['wheel_speed'], digits=2)}"
    )


CSV_FIELDS: Final = tuple(StepRow.__dataclass_fields__)


def csv_record(row: StepRow) -> dict[str, object]:
    """A row for ``csv.DictWriter``: NaN as an empty cell."""
    return {
        k: ("" if isinstance(v, float) and not math.isfinite(v) else v)
        for k, v in asdict(row).items()
    }
