"""The experiment's figures (matplotlib's Agg canvas: files only, no display, no pyplot state).

- ``plot_trajectories``: one target speed on one track, every lap of every controller over the
  path and the walls, one colour per controller, and at each turn label a circle per controller
  whose size grows with the laps that failed there (as in the paper's trajectory figures);
- ``plot_failure_rates``: bar charts of the failure rate per target speed and per turn;
- ``plot_pace``: the failure rate against the lap time, a line per controller (the Pareto view).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Final

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from automata.bench.fast.mode import LapResult
from automata.bench.fast.report import TrackSummary, speed_key
from automata.bench.sim.track import Track

COLOURS: Final = {
    "baseline": "tab:red",
    "ablation": "tab:orange",
    "learned": "tab:blue",
    "hall_learned": "tab:green",  # the hall's own model (experiment.own_label)
    "learned_fallback": "tab:purple",  # the ensemble with its blend (experiment.FALLBACK)
}
DPI: Final = 80  # small files: the README commits one
_CIRCLE_AREA = 40.0  # points^2 per failed lap at a turn (10 failed laps: 0.4 m across)
_CIRCLE_SPACING_M = 0.35  # the controllers' circles side by side at a turn


def _colour(mode: str) -> str:
    return COLOURS.get(mode, "tab:gray")


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def plot_trajectories(
    track: Track,
    results: Sequence[LapResult],
    speed: float,
    modes: Sequence[str],
    path: Path,
) -> Path:
    """Every lap at ``speed`` of ``results`` (the laps of ``track``); circles sized by failed
    laps at each turn."""
    laps = [r for r in results if speed_key(r.speed) == speed_key(speed)]
    fig = _figure(7.5, 5.5)
    ax = fig.subplots()
    ax.add_collection(
        LineCollection(list(track.walls.reshape(-1, 2, 2)), colors="0.55", linewidths=1.0)
    )
    ax.plot(track.points[:, 0], track.points[:, 1], "--", color="black", lw=0.8, label="path")
    for mode in modes:
        mine = [r for r in laps if r.mode == mode]
        for k, r in enumerate(mine):
            ax.plot(
                r.trace[:, 0],
                r.trace[:, 1],
                "-",
                lw=0.8,
                color=_colour(mode),
                alpha=0.55,
                label=f"{mode} ({len(mine)} laps)" if k == 0 else None,
            )
            hits = [(f.x, f.y) for f in r.failures]
            if hits:
                hx, hy = zip(*hits, strict=True)
                ax.plot(hx, hy, "x", ms=4, color=_colour(mode), alpha=0.8)
    # One circle per controller beside each turn label, its area the laps that failed there.
    for i, mode in enumerate(modes):
        counts = {t.name: 0 for t in track.turns}
        for r in laps:
            if r.mode == mode:
                for name in r.failed_turns:
                    counts[name] += 1
        dx = (i - (len(modes) - 1) / 2) * _CIRCLE_SPACING_M
        failed = [t for t in track.turns if counts[t.name]]
        ax.scatter(
            [t.x + dx for t in failed],
            [t.y for t in failed],
            s=[_CIRCLE_AREA * counts[t.name] for t in failed],
            facecolors="none",
            edgecolors=_colour(mode),
            linewidths=1.8,
            zorder=5,
        )
    for label in track.turns:
        ax.annotate(
            label.name, (label.x, label.y), textcoords="offset points", xytext=(8, 8), fontsize=9
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{track.name} at {speed:.1f} m/s: every lap; circles sized by failed laps per turn",
        fontsize=10,
    )
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    return path


def plot_failure_rates(summary: TrackSummary, path: Path) -> Path:
    """Failure rate per target speed (left) and per turn (right), one bar per controller."""
    modes = list(summary.controllers)
    fig = _figure(11, 4)
    left, right = fig.subplots(1, 2)
    width = 0.8 / max(1, len(modes))
    x_speed = np.arange(len(summary.speeds))
    x_turn = np.arange(len(summary.turns))
    for i, mode in enumerate(modes):
        c = summary.controllers[mode]
        offset = (i - (len(modes) - 1) / 2) * width
        per_speed = [0.0 if math.isnan(v) else v for v in c.failure_rate_per_speed()]
        left.bar(x_speed + offset, per_speed, width, color=_colour(mode), label=mode)
        right.bar(x_turn + offset, c.failure_rate_per_turn(), width, color=_colour(mode))
    left.set_xticks(x_speed, [f"{v:.1f}" for v in summary.speeds])
    left.set_xlabel("target speed (m/s)")
    left.set_ylabel("failed turns / turns attempted")
    left.set_title(f"{summary.track}: failure rate per speed")
    right.set_xticks(x_turn, list(summary.turns))
    right.set_xlabel("turn")
    right.set_ylabel("failed laps / laps")
    right.set_title(f"{summary.track}: failure rate per turn (all speeds)")
    for ax in (left, right):
        ax.set_ylim(0.0, 1.0)
        ax.grid(True, axis="y", alpha=0.3)
    left.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def plot_pace(summary: TrackSummary, path: Path) -> Path:
    """Failure rate against mean lap time, one line per controller over its target speeds.

    The Pareto view: a controller is better than the baseline only where its line lies below
    the baseline's at the same lap time; one that fails less by driving slower sits on or
    above the baseline's line, further right."""
    fig = _figure(6.5, 4.5)
    ax = fig.subplots()
    for mode, c in summary.controllers.items():
        rates = c.failure_rate_per_speed()
        pts = [
            (t, r, v)
            for t, r, v in zip(c.lap_time, rates, summary.speeds, strict=True)
            if math.isfinite(t) and math.isfinite(r)
        ]
        if not pts:
            continue
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=_colour(mode), label=mode)
        for t, r, v in (pts[0], pts[-1]):
            ax.annotate(f"{v:.1f}", (t, r), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel("mean lap time at the pace driven (s)")
    ax.set_ylabel("failed turns / turns attempted")
    ax.set_ylim(bottom=0.0)
    ax.set_title(f"{summary.track}: failures against pace (labels: target m/s)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path
