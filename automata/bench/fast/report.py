"""The experiment's tables: failed turns per speed x turn, success rates next to the paper's.

``summarise`` turns fast-mode laps into one ``TrackSummary`` per track: for each controller the
number of laps in which each turn failed, per target speed (a turn is one trial per lap, as in
the paper's "failed turns out of 10 trials"), the overall turn success rate, the mean cross-track
error, how often the model's command was used, and the pace per target speed: the mean lap time
(at the pace driven, ``LapResult.lap_time``), the achieved ground speed and the plan's speed,
each beside the baseline's, and the failed turns at equal pace (``automata.bench.fast.pace``).
``paper_layout`` writes the counts in the layout of the paper's table (``PAPER``), so the two
can be read side by side; ``format_text`` and ``format_markdown`` print them next to each other.
Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

from automata.bench.fast.mode import LapResult
from automata.bench.fast.pace import EqualPace, equal_pace

# The IKD paper's results (Xiao, Biswas, Stone, RA-L 2021; the figure scripts of ut-amrl/ikd):
# failed turns out of 10 trials per speed (rows) and turn (columns), and the success rates.
# "seen" is the outdoor 8-turn track on the training terrain, "unseen" the indoor 4-turn one.
PAPER: Final[dict[str, dict[str, Any]]] = {
    "seen": {
        "speeds": [1.6, 1.7, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 2.5],
        "trials_per_turn": 10,
        "baseline": [
            [0, 0, 0, 0, 0, 9, 10, 0],
            [0, 2, 0, 0, 0, 10, 10, 0],
            [0, 8, 0, 0, 0, 10, 10, 0],
            [0, 9, 1, 6, 2, 10, 10, 0],
            [0, 10, 1, 7, 9, 10, 10, 0],
            [0, 5, 0, 10, 7, 10, 10, 0],
            [0, 6, 0, 10, 10, 10, 10, 0],
            [0, 5, 1, 10, 10, 10, 10, 0],
            [0, 7, 0, 10, 8, 9, 10, 1],
            [0, 7, 1, 10, 10, 9, 10, 1],
        ],
        "ablation": [
            [0, 0, 0, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 6, 0, 0],
            [0, 0, 0, 0, 0, 7, 1, 0],
            [0, 0, 0, 0, 0, 8, 0, 0],
            [0, 0, 0, 1, 0, 4, 1, 0],
            [0, 0, 0, 3, 1, 7, 0, 0],
            [0, 0, 0, 10, 1, 10, 6, 1],
            [0, 0, 0, 10, 3, 8, 7, 2],
            [0, 2, 1, 10, 4, 10, 10, 3],
        ],
        "learned": [
            [0, 0, 0, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 2, 0, 0],
            [0, 0, 0, 0, 0, 1, 0, 0],
            [0, 0, 0, 0, 0, 1, 1, 2],
            [0, 0, 0, 5, 0, 2, 1, 1],
            [0, 0, 0, 1, 0, 5, 3, 2],
            [0, 0, 0, 7, 0, 8, 9, 1],
            [0, 0, 0, 8, 0, 6, 8, 0],
            [0, 2, 0, 9, 3, 8, 5, 4],
        ],
        "success_rate": {"baseline": 0.524, "ablation": 0.829, "learned": 0.869},
    },
    "unseen": {
        "speeds": [2.4, 2.5, 2.6, 2.7, 2.8],
        "trials_per_turn": 10,
        "baseline": [[10, 0, 4, 1], [10, 0, 6, 3], [8, 0, 7, 0], [8, 0, 10, 5], [10, 0, 10, 9]],
        "learned": [[0, 0, 0, 1], [1, 0, 0, 3], [2, 1, 2, 1], [2, 2, 2, 1], [1, 1, 6, 0]],
        "success_rate": {"baseline": 0.495, "learned": 0.870},
    },
}

PAPER_KEY: Final = {"backyard": "seen", "indoor": "unseen"}
"""Which of the paper's experiments each bench track stands in for."""

RATIO_REFERENCE: Final = {"hall": "unseen"}
"""Tracks whose tables show each controller's failed turns against the baseline's, beside the
paper's learned/baseline ratio of this experiment (unseen: 26 / 101 = 0.257). The hall has
its own turns, so only that ratio compares, not a table."""


def paper_failure_ratio(key: str) -> float:
    """The paper's learned/baseline failed-turn ratio in one experiment ("seen", "unseen")."""
    paper = PAPER[key]
    base = sum(sum(r) for r in paper["baseline"])
    return sum(sum(r) for r in paper["learned"]) / base


@dataclass(frozen=True, slots=True)
class ControllerSummary:
    """One controller on one track, over every speed."""

    mode: str
    failed: tuple[tuple[int, ...], ...]  # [speed][turn]: laps in which the turn failed
    laps: tuple[int, ...]  # [speed]: laps driven
    failures: int  # every failure, a turn failed twice in a lap counted twice
    incomplete_laps: int  # laps that ran out of time before covering the track
    cross_track_mean: float  # m, mean over laps of each lap's mean |offset| from the path
    model_share: float  # control steps on the model's command, mean over laps
    blend_mean: float  # an ensemble's mean baseline weight, mean over laps (NaN: no blend)
    paper_success_rate: float | None  # from the paper's table at these speeds (see summarise)
    # [speed]: means over the laps (NaN where no lap was driven)
    lap_time: tuple[float, ...] = ()  # s, at the pace driven (LapResult.lap_time)
    ground_speed: tuple[float, ...] = ()  # m/s, the simulator's truth
    plan_speed: tuple[float, ...] = ()  # m/s, u_B's
    command_speed: tuple[float, ...] = ()  # m/s, what went to the VESC

    @property
    def attempts(self) -> int:
        """Turn trials: laps times turns."""
        return sum(self.laps) * (len(self.failed[0]) if self.failed else 0)

    @property
    def failed_turns(self) -> int:
        return sum(sum(row) for row in self.failed)

    @property
    def success_rate(self) -> float:
        """Share of turn trials that did not fail (the paper's success rate)."""
        return 1.0 - self.failed_turns / self.attempts if self.attempts else math.nan

    def failure_rate_per_speed(self) -> list[float]:
        n = len(self.failed[0]) if self.failed else 0
        return [
            sum(row) / (laps * n) if laps and n else math.nan
            for row, laps in zip(self.failed, self.laps, strict=True)
        ]

    def failure_rate_per_turn(self) -> list[float]:
        total = sum(self.laps)
        if not self.failed or not total:
            return []
        return [sum(col) / total for col in zip(*self.failed, strict=True)]

    def failed_per_speed(self) -> list[int]:
        return [sum(row) for row in self.failed]

    def speed_held(self) -> list[float]:
        """[speed]: the achieved ground speed over the plan's."""
        return [
            g / p if p > 0.0 else math.nan
            for g, p in zip(self.ground_speed, self.plan_speed, strict=True)
        ]


@dataclass(frozen=True, slots=True)
class TrackSummary:
    """Every controller's results on one track, in the paper's table layout."""

    track: str
    speeds: tuple[float, ...]
    turns: tuple[str, ...]
    laps_per_setting: int
    controllers: Mapping[str, ControllerSummary]

    @property
    def paper(self) -> dict[str, Any] | None:
        """The paper's experiment this track stands in for, if any."""
        key = PAPER_KEY.get(self.track)
        return None if key is None else PAPER[key]

    def paper_table(self, mode: str) -> list[list[int]] | None:
        """The paper's failed-turn rows for ``mode`` at this summary's speeds (None: absent)."""
        paper = self.paper
        if paper is None or mode not in paper:
            return None
        rows = dict(zip(paper["speeds"], paper[mode], strict=True))
        if not all(v in rows for v in self.speeds):
            return None
        table = [rows[v] for v in self.speeds]
        return table if all(len(r) == len(self.turns) for r in table) else None

    @property
    def paper_ratio(self) -> float | None:
        """The paper's learned/baseline ratio this track's ratios compare with, if any."""
        key = RATIO_REFERENCE.get(self.track)
        return None if key is None else paper_failure_ratio(key)

    def failure_ratio(self, mode: str) -> float | None:
        """``mode``'s failed turns over the baseline's (None: no baseline here, or it never
        failed)."""
        base = self.controllers.get("baseline")
        if base is None or base.failed_turns == 0:
            return None
        return self.controllers[mode].failed_turns / base.failed_turns

    def pace_ratios(self, mode: str) -> tuple[list[float], list[float]] | None:
        """[speed]: ``mode``'s mean lap time and achieved ground speed over the baseline's at
        the same target speed (None: no baseline on this track)."""
        base = self.controllers.get("baseline")
        if base is None:
            return None
        c = self.controllers[mode]
        return (
            [_over(a, b) for a, b in zip(c.lap_time, base.lap_time, strict=True)],
            [_over(a, b) for a, b in zip(c.ground_speed, base.ground_speed, strict=True)],
        )

    def equal_pace(self, mode: str) -> EqualPace | None:
        """``mode``'s failed turns against the baseline's interpolated to the same lap times
        (None: no baseline on this track)."""
        base = self.controllers.get("baseline")
        if base is None:
            return None
        c = self.controllers[mode]
        return equal_pace(c.lap_time, c.failed_per_speed(), base.lap_time, base.failed_per_speed())

    def paper_success_rate(self, mode: str) -> float | None:
        """The paper's success rate over this summary's speeds (at all of the paper's speeds,
        its published rate to rounding: 1 - 381/800 = 0.524 for the seen baseline)."""
        paper = self.paper
        table = self.paper_table(mode)
        if paper is None or table is None or not table:
            return None
        trials = int(paper["trials_per_turn"]) * len(table) * len(table[0])
        return 1.0 - sum(sum(r) for r in table) / trials


def _over(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0.0 else math.nan


def speed_key(speed: float) -> float:
    """Target speeds as table keys: to the 0.01 m/s (1.6 + 0.1 * 7 is not 2.3)."""
    return round(speed, 2)


def summarise(
    results: Iterable[LapResult],
    track: str,
    turns: Sequence[str],
    speeds: Sequence[float],
    modes: Sequence[str],
    laps_per_setting: int,
) -> TrackSummary:
    """The laps of one track, counted per controller, speed and turn."""
    keys = [speed_key(v) for v in speeds]
    column = {t: i for i, t in enumerate(turns)}
    row = {v: i for i, v in enumerate(keys)}
    by_mode: dict[str, list[LapResult]] = {m: [] for m in modes}
    for r in results:
        if r.track == track and r.mode in by_mode and speed_key(r.speed) in row:
            by_mode[r.mode].append(r)
    shell = TrackSummary(track, tuple(keys), tuple(turns), laps_per_setting, {})
    out: dict[str, ControllerSummary] = {}
    for mode in modes:
        laps = by_mode[mode]
        failed = [[0] * len(turns) for _ in keys]
        count = [0] * len(keys)
        at_speed: list[list[LapResult]] = [[] for _ in keys]
        for r in laps:
            i = row[speed_key(r.speed)]
            count[i] += 1
            at_speed[i].append(r)
            for t in r.failed_turns:
                if t not in column:
                    raise ValueError(f"lap {r.trial} at {r.speed} m/s: unknown turn {t!r}")
                failed[i][column[t]] += 1
        xte = [r.cross_track_mean for r in laps if math.isfinite(r.cross_track_mean)]
        out[mode] = ControllerSummary(
            mode=mode,
            failed=tuple(tuple(r) for r in failed),
            laps=tuple(count),
            failures=sum(len(r.failures) for r in laps),
            incomplete_laps=sum(not r.completed for r in laps),
            cross_track_mean=sum(xte) / len(xte) if xte else math.nan,
            model_share=sum(r.model_share for r in laps) / len(laps) if laps else math.nan,
            blend_mean=mean_finite(r.blend_mean for r in laps),
            paper_success_rate=shell.paper_success_rate(mode),
            lap_time=tuple(mean_finite(r.lap_time for r in rs) for rs in at_speed),
            ground_speed=tuple(mean_finite(r.ground_speed_mean for r in rs) for rs in at_speed),
            plan_speed=tuple(mean_finite(r.plan_speed_mean for r in rs) for rs in at_speed),
            command_speed=tuple(mean_finite(r.command_speed_mean for r in rs) for rs in at_speed),
        )
    return dataclasses.replace(shell, controllers=out)


def mean_finite(values: Iterable[float]) -> float:
    """The mean of the finite values (NaN: none)."""
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def paper_layout(summaries: Iterable[TrackSummary]) -> dict[str, Any]:
    """Plain data in the layout of the paper's table file (``seen``/``unseen`` sections)."""
    out: dict[str, Any] = {}
    for s in summaries:
        section: dict[str, Any] = {
            "track": s.track,
            "speeds": list(s.speeds),
            "turns": list(s.turns),
            "trials_per_turn": s.laps_per_setting,
        }
        for mode, c in s.controllers.items():
            section[mode] = [list(r) for r in c.failed]
        section["success_rate"] = {m: round(c.success_rate, 3) for m, c in s.controllers.items()}
        out[PAPER_KEY.get(s.track, s.track)] = section
    return out


def to_json(s: TrackSummary) -> dict[str, Any]:
    """One track's results as plain data (the experiment's ``--json`` object)."""
    return {
        "speeds": list(s.speeds),
        "turns": list(s.turns),
        "laps_per_setting": s.laps_per_setting,
        "controllers": {
            mode: {
                "failed_turns": [list(r) for r in c.failed],
                "laps": list(c.laps),
                "success_rate": c.success_rate,
                "paper_success_rate": c.paper_success_rate,
                "cross_track_mean_m": c.cross_track_mean,
                "failures": c.failures,
                "incomplete_laps": c.incomplete_laps,
                "model_share": c.model_share,
                "blend_mean": c.blend_mean,
                "failure_rate_per_speed": c.failure_rate_per_speed(),
                "failure_rate_per_turn": c.failure_rate_per_turn(),
                "paper_failed_turns": s.paper_table(mode),
                "failure_ratio": s.failure_ratio(mode),
                **_pace_json(s, mode),
            }
            for mode, c in s.controllers.items()
        },
        "paper_failure_ratio": s.paper_ratio,
    }


def _pace_json(s: TrackSummary, mode: str) -> dict[str, Any]:
    c = s.controllers[mode]
    ratios = s.pace_ratios(mode)
    eq = s.equal_pace(mode)
    return {
        "lap_time_s": list(c.lap_time),
        "ground_speed": list(c.ground_speed),
        "plan_speed": list(c.plan_speed),
        "command_speed": list(c.command_speed),
        "speed_held": c.speed_held(),
        "lap_time_ratio": None if ratios is None else ratios[0],
        "ground_speed_ratio": None if ratios is None else ratios[1],
        "equal_pace": None
        if eq is None
        else {
            "failed_turns": eq.failures,
            "baseline_failed_turns": eq.baseline,
            "ratio": eq.ratio,
            "speeds_faster_than_baseline": eq.faster,
            "speeds_slower_than_baseline": eq.slower,
        },
    }


def pace_lines(s: TrackSummary) -> list[str]:
    """Per target speed, each controller's mean lap time and achieved ground speed (the share
    of the plan's it held in brackets), and each one's failures at equal pace."""
    name_w = max(10, *(len(m) for m in s.controllers))
    cols = "".join(f" {m:>{max(len(m), 17)}}" for m in s.controllers)
    lines = ["pace: mean lap time s / achieved ground speed m/s (its share of the plan's)"]
    lines.append(f"  m/s{cols}")
    for i, v in enumerate(s.speeds):
        cells = ""
        for m, c in s.controllers.items():
            cell = f"{c.lap_time[i]:5.2f} / {c.ground_speed[i]:4.2f} ({c.speed_held()[i]:4.2f})"
            cells += f" {cell:>{max(len(m), 17)}}"
        lines.append(f"  {v:3.1f}{cells}")
    for mode in s.controllers:
        if mode == "baseline":
            continue
        lines.append(f"  {mode:<{name_w}} {_pace_verdict(s, mode)}")
    return lines


def _pace_cells(s: TrackSummary, mode: str) -> tuple[str, str, str]:
    """The rates table's pace columns: the worst speed's lap time over the baseline's, the
    mean share of the plan's speed held, the failures at equal pace over the baseline's."""
    ratios = s.pace_ratios(mode)
    eq = s.equal_pace(mode)
    laps = [r for r in ratios[0] if math.isfinite(r)] if ratios is not None else []
    held = [h for h in s.controllers[mode].speed_held() if math.isfinite(h)]
    return (
        f"{max(laps):.3f}" if laps else "-",
        f"{sum(held) / len(held):.3f}" if held else "-",
        "-" if eq is None else _ratio(eq.ratio),
    )


def _pace_verdict(s: TrackSummary, mode: str) -> str:
    ratios = s.pace_ratios(mode)
    eq = s.equal_pace(mode)
    if ratios is None or eq is None:
        return "no baseline on this track"
    laps = [r for r in ratios[0] if math.isfinite(r)]
    worst = f"{max(laps):.3f}" if laps else "-"
    text = (
        f"lap time / baseline's: worst speed {worst}; failed turns at equal pace "
        f"{eq.failures:g} against the baseline's {eq.baseline:.1f} ({_ratio(eq.ratio)})"
    )
    if eq.faster:
        text += f"; {eq.faster} speed(s) faster than the baseline's fastest lap (its end held)"
    if eq.slower:
        text += f"; {eq.slower} speed(s) slower than its slowest (its end held: flatters)"
    return text


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100.0 * x:.1f}%"


def _ratio(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def format_text(s: TrackSummary) -> str:
    """Per controller: our failed-turn table and the paper's side by side, then the rates."""
    lines = [f"== {s.track}: failed turns out of {s.laps_per_setting} laps (bench | paper) =="]
    width = 3 * len(s.turns)
    for mode, c in s.controllers.items():
        paper = s.paper_table(mode)
        head = "".join(f"{t:>3}" for t in s.turns)
        lines.append(f"{mode}")
        lines.append(f"  m/s {head} sum |" + (f" {head} sum" if paper else " (not in the paper)"))
        for i, v in enumerate(s.speeds):
            ours = "".join(f"{n:>3}" for n in c.failed[i])
            text = f"  {v:3.1f} {ours:>{width}} {sum(c.failed[i]):>3} |"
            if paper:
                text += " " + "".join(f"{n:>3}" for n in paper[i]) + f" {sum(paper[i]):>3}"
            lines.append(text)
    lines.append("")
    ratio = s.paper_ratio
    name_w = max(10, *(len(m) for m in s.controllers))
    rates = f"  {'controller':<{name_w}} {'success':>8} {'paper':>7} {'xte m':>7} {'model':>6}"
    lines.append(rates + (f" {'/base':>6}" if ratio is not None else ""))
    for mode, c in s.controllers.items():
        line = (
            f"  {mode:<{name_w}} {_pct(c.success_rate):>8} {_pct(c.paper_success_rate):>7} "
            f"{c.cross_track_mean:7.3f} {_pct(c.model_share):>6}"
        )
        lines.append(line + (f" {_ratio(s.failure_ratio(mode)):>6}" if ratio is not None else ""))
    if ratio is not None:
        key = RATIO_REFERENCE[s.track]
        lines.append(f"  /base: failed turns against the baseline's; paper ({key}): {ratio:.3f}")
    lines += [f"  {line}" for line in _blend_lines(s)]
    lines += ["", *pace_lines(s)]
    return "\n".join(lines)


def _pace_markdown(s: TrackSummary) -> list[str]:
    """The pace table: per speed, each controller's lap time and ground speed (and the share
    of the plan's speed it held), then each one's failures at equal pace."""
    modes = list(s.controllers)
    out = [
        "Pace: mean lap time (s) / achieved ground speed (m/s) (share of the plan's speed held)",
        "",
        "| m/s | " + " | ".join(modes) + " |",
        "|---:|" + "---:|" * len(modes),
    ]
    for i, v in enumerate(s.speeds):
        cells = [
            f"{c.lap_time[i]:.2f} / {c.ground_speed[i]:.2f} ({c.speed_held()[i]:.2f})"
            for c in s.controllers.values()
        ]
        out.append(f"| {v:.1f} | " + " | ".join(cells) + " |")
    verdicts = [f"- {m}: {_pace_verdict(s, m)}" for m in modes if m != "baseline"]
    return [*out, "", *verdicts] if verdicts else out


def _blend_lines(s: TrackSummary) -> list[str]:
    """A line per controller that blends towards the baseline (an ensemble model)."""
    return [
        f"{mode}: the baseline's mean weight in its command {c.blend_mean:.3f} "
        "(the uncertainty blend, over the model's steps)"
        for mode, c in s.controllers.items()
        if math.isfinite(c.blend_mean)
    ]


def format_markdown(s: TrackSummary) -> str:
    """The same as ``format_text`` as Markdown tables (for the README)."""
    out = [f"### {s.track}: failed turns out of {s.laps_per_setting} laps per speed", ""]
    ratio = s.paper_ratio
    head = "| controller | success | paper | mean cross-track error | model used |"
    if ratio is not None:
        key = RATIO_REFERENCE[s.track]
        head += f" failed turns / baseline's (paper, {key}: {ratio:.3f}) |"
    paced = "baseline" in s.controllers
    if paced:
        head += " lap time / baseline's, worst speed | speed held | at equal pace / baseline's |"
    out.append(head)
    out.append("|---|" + "---:|" * (head.count("|") - 2))
    for mode, c in s.controllers.items():
        line = (
            f"| {mode} | {_pct(c.success_rate)} | {_pct(c.paper_success_rate)} | "
            f"{c.cross_track_mean:.3f} m | {_pct(c.model_share)} |"
        )
        if ratio is not None:
            line += f" {_ratio(s.failure_ratio(mode))} |"
        if paced:
            line += " " + " | ".join(_pace_cells(s, mode)) + " |"
        out.append(line)
    blends = _blend_lines(s)
    if blends:
        out += ["", *blends]
    out += ["", *_pace_markdown(s)]
    for mode, c in s.controllers.items():
        paper = s.paper_table(mode)
        out += ["", f"**{mode}** (bench" + (" \\| paper)" if paper else ")"), ""]
        head = " | ".join(s.turns)
        sep = "|".join(["---:"] * (len(s.turns) + 1))
        if paper:
            out.append(f"| m/s | {head} | sum | | {head} | sum |")
            out.append(f"|---:|{sep}|---|{sep}|")
        else:
            out.append(f"| m/s | {head} | sum |")
            out.append(f"|---:|{sep}|")
        for i, v in enumerate(s.speeds):
            ours = " | ".join(str(n) for n in c.failed[i])
            line = f"| {v:.1f} | {ours} | {sum(c.failed[i])} |"
            if paper:
                theirs = " | ".join(str(n) for n in paper[i])
                line += f" | {theirs} | {sum(paper[i])} |"
            out.append(line)
    return "\n".join(out)
