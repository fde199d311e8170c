"""Training seeds that agree: choose the learned model among seeds by a held-out drive, and show
the spread the training's luck leaves.

One training is one draw: the training's seed alone moves the learned model's failed turns by
up to 2x on the same data. With ``train_seeds`` > 1 the experiment trains the learned model once
per seed and drives each candidate on a held-out drive: laps of their own (``held_out_specs``:
their own noise seeds and terrain jitter, never one of the experiment's laps) at the speeds
where the models differ, beside the baseline on the same laps. The candidate with the fewest
failed turns at equal pace there (``automata.bench.fast.pace``) is kept; ties go to the faster
one. The experiment's tables are then driven with it, and every candidate's laps give each
learned row its spread: the min, median and max over the seeds (``Spread``).

Pure but for ``held_out_specs``' seeds: no I/O, no training.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from automata.bench.fast.mode import LapResult, LapSpec
from automata.bench.fast.pace import equal_pace
from automata.bench.fast.report import TrackSummary, mean_finite, speed_key
from automata.bench.worlds import TrackName

# The held-out drive: the speeds where the learned models fail and differ (below 2.0 m/s they
# hardly fail), a few laps each; 3 x 3 laps per candidate, about a tenth of the backyard's.
HELD_OUT_SPEEDS: Final = (2.1, 2.3, 2.5)
HELD_OUT_LAPS: Final = 3
_HELD_OUT_TAG: Final = 7  # keeps the held-out laps' noise apart from the experiment's


def candidate_label(seed: int) -> str:
    """The label a candidate's laps carry: ``learned_seed<k>``."""
    return f"learned_seed{seed}"


def held_out_specs(
    track: TrackName,
    seed: int,
    first_trial: int,
    candidates: Mapping[int, Path],
    *,
    corridor_width: float,
    carrot_distance: float,
    speeds: Sequence[float] = HELD_OUT_SPEEDS,
    laps: int = HELD_OUT_LAPS,
) -> list[LapSpec]:
    """The held-out laps of every candidate and of the baseline: trials from ``first_trial``
    (past the experiment's, so their terrain jitter is unseen) with noise seeds of their own."""
    drivers: list[tuple[Path | None, str]] = [(None, "baseline")]
    drivers += [(model, candidate_label(s)) for s, model in candidates.items()]
    specs = []
    for v in speeds:
        for k in range(laps):
            trial = first_trial + k
            ss = np.random.SeedSequence([seed, _HELD_OUT_TAG, round(v * 100), trial])
            noise = int(ss.generate_state(1)[0])
            for model, label in drivers:
                specs.append(
                    LapSpec(
                        track=track,
                        mode="baseline" if model is None else "learned",
                        speed=v,
                        trial=trial,
                        seed=noise,
                        terrain_seed=seed,
                        model=model,
                        corridor_width=corridor_width,
                        carrot_distance=carrot_distance,
                        label=label,
                    )
                )
    return specs


@dataclass(frozen=True, slots=True)
class HeldOutScore:
    """One candidate on the held-out drive."""

    seed: int
    failed_turns: int
    baseline_at_pace: float  # the baseline's failed turns at the candidate's lap times
    lap_time: float  # s, mean over its laps

    @property
    def ratio(self) -> float:
        return self.failed_turns / self.baseline_at_pace if self.baseline_at_pace > 0 else 0.0


def held_out_scores(
    laps: Iterable[LapResult], seeds: Sequence[int], speeds: Sequence[float] = HELD_OUT_SPEEDS
) -> list[HeldOutScore]:
    """Each candidate's failures at equal pace on the held-out laps, in ``seeds``' order."""
    by_label: dict[str, dict[float, list[LapResult]]] = {}
    for r in laps:
        by_label.setdefault(r.mode, {}).setdefault(speed_key(r.speed), []).append(r)
    speeds = [speed_key(v) for v in speeds]

    def line(label: str) -> tuple[list[float], list[float]]:
        rows = by_label.get(label, {})
        times = [mean_finite(r.lap_time for r in rows.get(v, [])) for v in speeds]
        fails = [float(sum(len(r.failed_turns) for r in rows.get(v, []))) for v in speeds]
        return times, fails

    base_t, base_f = line("baseline")
    out = []
    for s in seeds:
        t, f = line(candidate_label(s))
        eq = equal_pace(t, f, base_t, base_f)
        out.append(HeldOutScore(s, int(eq.failures), eq.baseline, mean_finite(t)))
    return out


def choose(scores: Sequence[HeldOutScore]) -> HeldOutScore:
    """The fewest failed turns at equal pace; of equals, the faster laps, then the lower seed."""
    if not scores:
        raise ValueError("no candidate to choose from")
    return min(scores, key=lambda c: (c.ratio, c.lap_time, c.seed))


@dataclass(frozen=True, slots=True)
class Spread:
    """A learned row's figures over the training seeds: (min, median, max) of each."""

    seeds: tuple[int, ...]
    success_rate: tuple[float, float, float]
    equal_pace_ratio: tuple[float, float, float]  # failed turns at equal pace / the baseline's
    failed_turns: tuple[float, float, float]


def spread(per_seed: Mapping[int, TrackSummary], label: str) -> Spread | None:
    """``label``'s row of each seed's summary of one track, as a spread (None: no seed drove
    it, or the baseline never failed there)."""
    rates, ratios, fails = [], [], []
    for s in per_seed.values():
        if label not in s.controllers:
            continue
        eq = s.equal_pace(label)
        if eq is None or eq.ratio is None:
            continue
        rates.append(s.controllers[label].success_rate)
        ratios.append(eq.ratio)
        fails.append(float(s.controllers[label].failed_turns))
    if not rates:
        return None
    return Spread(tuple(per_seed), _mmm(rates), _mmm(ratios), _mmm(fails))


def _mmm(x: Sequence[float]) -> tuple[float, float, float]:
    return (min(x), statistics.median(x), max(x))


def spread_line(label: str, s: Spread) -> str:
    """One learned row's spread, for the report."""
    rate = "/".join(f"{100 * x:.1f}%" for x in s.success_rate)
    ratio = "/".join(f"{x:.3f}" for x in s.equal_pace_ratio)
    fails = "/".join(f"{x:g}" for x in s.failed_turns)
    return (
        f"{label} over {len(s.seeds)} training seeds (min/median/max): success {rate}; "
        f"failed turns {fails}; at equal pace / the baseline's {ratio}"
    )
