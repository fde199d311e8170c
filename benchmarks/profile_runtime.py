"""The cost of the process: `automata run` and `automata collect` at the car's rates, profiled.

    .venv/bin/python benchmarks/profile_runtime.py [--seconds N] [--top K]
        [--modes run collect] [--against DIR] [--no-profile]

Each mode drives the simulated backyard track through the fakes of ``automata.bench.wire.bench``
(200 Hz IMU, 40 Hz scans, 40 Hz poses; the process steps at 40 Hz): ``run`` in learned mode
with ``models/backyard_learned.onnx``, ``collect`` with ``collect.drive: route`` (the planner's
arc plus a perturbation, checked against the scan). For each mode:

- cpu: the process's user + system time over ``--seconds`` (after it is ready and has
  settled), as a percentage of one core, with recording on and off, and the main thread's
  share of it (the event loop: drivers and control step; the rest is the recorder's thread
  and onnxruntime's). No profiler is attached.
- profile: one more run with recording on under ``benchmarks/profile_child.py`` (cProfile in
  every thread, on each thread's own CPU clock, so time blocked in a poll or a queue is not
  counted); the top functions by own time, and the project's own functions by cumulative
  time, each as a share of all the CPU time the profilers saw.

``--against DIR`` runs every measurement also with ``PYTHONPATH=DIR`` (a checkout of the code
before a change, e.g. ``git worktree add /tmp/before main``), alternating with this tree, and
prints the ratio: the machine is shared, so only figures from one run compare.

Figures, not a test. The target: <= 15 % of one core in run mode, recording on.
"""

from __future__ import annotations

import argparse
import functools
import os
import pstats
import signal
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from automata.bench.sim.failures import COLLECT_STUCK_S
from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import Terrain, backyard
from automata.bench.sim.track import CORRIDOR_WIDTH
from automata.bench.wire.bench import READY_LINE, START_TIMEOUT_S, RuntimeProcess, Wire, WireThread
from automata.bench.wire.sim_world import SimWorld
from automata.bench.worlds import WORLDS, track_for
from automata.config import load, shipped

ROOT = Path(__file__).resolve().parents[1]
CHILD = Path(__file__).resolve().with_name("profile_child.py")
MODEL = ROOT / "models" / "backyard_learned.onnx"
TRACK = "backyard"
# Past ready the IMU window fills (0.5 s) and the car starts rolling before the span.
SETTLE_S = 2.0

Mode = Literal["run", "collect"]
MODES: tuple[Mode, ...] = ("run", "collect")


@dataclass(frozen=True, slots=True)
class Tree:
    """Where the child imports ``automata`` from."""

    name: str
    path: Path


def _world(mode: Mode, seed: int) -> SimWorld:
    """The simulator as the wire lap (run) and the wire collection (collect) set it up."""
    car = load(shipped("bench")).car
    setup = WORLDS[TRACK]
    walls = track_for(setup.route_file, CORRIDOR_WIDTH)
    if mode == "run":
        return SimWorld(Simulator(walls, backyard(seed), seed=seed), car)
    terrain = Terrain.generate(setup.layout, seed, 0)
    # Collecting stands still on purpose now and then: stuck only as late as fast mode says.
    sim_cfg = SimConfig(jitter_per_lap=False, stuck_seconds=COLLECT_STUCK_S)
    sim = Simulator(walls, terrain, seed=seed, car_config=car, config=sim_cfg)
    return SimWorld(sim, car)


def _overrides(mode: Mode, record: bool) -> dict[str, str]:
    out = {"record.enabled": str(record).lower(), "route.file": str(WORLDS[TRACK].route_file)}
    if mode == "run":
        return out | {"controller.mode": "learned", "controller.model": str(MODEL)}
    return out | {"collect.drive": "route", "collect.seed": "0"}


@dataclass(frozen=True, slots=True)
class Share:
    """CPU over a span as % of one core: the whole process, and its main thread alone."""

    total: float
    main: float


def main_thread_seconds(pid: int) -> float:
    """User + system CPU time of the process's main thread (its task id is the pid)."""
    stat = Path(f"/proc/{pid}/task/{pid}/stat").read_text(encoding="ascii")
    fields = stat[stat.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def session(
    mode: Mode, tree: Tree, *, seconds: float, record: bool, profile: Path | None, seed: int = 0
) -> Share:
    """One process for ``seconds`` past settling; its CPU (profiled: the profile is written
    to ``profile`` and the CPU figure includes the profiler's cost)."""
    world = _world(mode, seed)
    program = ("-m", "automata.cli") if profile is None else (str(CHILD), str(profile))
    with tempfile.TemporaryDirectory(prefix="profile-runtime-") as tmp:
        car = load(shipped("bench")).car
        with WireThread(lambda: Wire(world, Path(tmp), car=car, seed=seed)) as bench:
            overrides = bench.wire.overrides() | _overrides(mode, record)
            env = {"PYTHONPATH": str(tree.path)}
            with RuntimeProcess(mode, overrides, env=env, program=program) as proc:
                proc.wait_for_line(READY_LINE, START_TIMEOUT_S)
                time.sleep(SETTLE_S)
                if profile is not None:
                    proc.send_signal(signal.SIGUSR1)
                t0, cpu0, main0 = (
                    time.monotonic(),
                    proc.cpu_seconds(),
                    main_thread_seconds(proc.pid),
                )
                time.sleep(seconds)
                t1, cpu1, main1 = (
                    time.monotonic(),
                    proc.cpu_seconds(),
                    main_thread_seconds(proc.pid),
                )
                code = proc.terminate()
                if code != 0:
                    raise SystemExit(f"automata {mode} exited {code}:\n{proc.output}")
    span = (t1 - t0) / 100.0
    return Share((cpu1 - cpu0) / span, (main1 - main0) / span)


def _name(key: tuple[str, int, str]) -> str:
    file, line, func = key
    if file == "~":  # a builtin: cProfile names it "<built-in method ...>"
        return func
    path = Path(file)
    parts = path.parts
    for top in ("automata", "firmware_protocol"):
        if top in parts:
            return f"{'/'.join(parts[parts.index(top) :])}:{line}({func})"
    return f"{path.name}:{line}({func})"


def _own(key: tuple[str, int, str]) -> bool:
    parts = Path(key[0]).parts
    return "site-packages" not in parts and ("automata" in parts or "firmware_protocol" in parts)


def top_lines(path: Path, top: int) -> list[str]:
    """The profile's top functions by own time, then the project's by cumulative time."""
    stats: dict[tuple[str, int, str], tuple[int, int, float, float, object]]
    stats = pstats.Stats(str(path)).stats  # type: ignore[attr-defined]
    total = sum(tt for _, _, tt, _, _ in stats.values()) or 1.0

    def rows(keys: list[tuple[str, int, str]]) -> list[str]:
        out = []
        for key in keys:
            _, calls, tt, ct, _ = stats[key]
            out.append(
                f"  {100 * tt / total:6.1f} {100 * ct / total:6.1f} {calls:>9}  {_name(key)}"
            )
        return out

    by_own = sorted(stats, key=lambda k: stats[k][2], reverse=True)[:top]
    by_cum = sorted((k for k in stats if _own(k)), key=lambda k: stats[k][3], reverse=True)
    head = f"  {'own %':>6} {'cum %':>6} {'calls':>9}  function"
    return [
        f"by own time (of {total:.2f} s CPU seen by the profilers):",
        head,
        *rows(by_own),
        "the project's functions by cumulative time:",
        head,
        *rows(by_cum[:top]),
    ]


@dataclass(frozen=True, slots=True)
class Cpu:
    """CPU % of one core per tree over ``repeat`` rounds, each round running every tree."""

    rounds: tuple[dict[str, Share], ...]

    def median(self, tree: str, main: bool = False) -> float:
        return statistics.median(_pick(r[tree], main) for r in self.rounds)

    def ratio(self, tree: str, base: str, main: bool = False) -> float:
        """The median over rounds of tree / base (a round runs each tree once, back to back)."""
        return statistics.median(_pick(r[tree], main) / _pick(r[base], main) for r in self.rounds)


def _pick(share: Share, main: bool) -> float:
    return share.main if main else share.total


def measure_cpu(trees: list[Tree], repeat: int, measure: Callable[[Tree], Share]) -> Cpu:
    rounds = []
    for k in range(repeat):
        order = trees if k % 2 == 0 else trees[::-1]  # neither tree always runs first
        rounds.append({tree.name: measure(tree) for tree in order})
    return Cpu(tuple(rounds))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="measured span per run")
    parser.add_argument("--top", type=int, default=15, help="functions listed per table")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    parser.add_argument("--against", type=Path, help="a checkout of the code before a change")
    parser.add_argument("--repeat", type=int, default=3, help="CPU runs per tree and setting")
    parser.add_argument("--no-profile", action="store_true", help="CPU figures only")
    args = parser.parse_args()
    trees = [Tree("this", ROOT)]
    if args.against is not None:
        trees.insert(0, Tree("before", args.against.resolve()))
    print(f"the process at the car's rates, {args.seconds:g} s per run, track {TRACK}")
    cpu: dict[tuple[Mode, bool], Cpu] = {}
    with tempfile.TemporaryDirectory(prefix="profile-runtime-stats-") as tmp:
        for mode in args.modes:
            for record in (True, False):
                cpu[mode, record] = measure_cpu(
                    trees,
                    args.repeat,
                    functools.partial(
                        session, mode, seconds=args.seconds, record=record, profile=None
                    ),
                )
            if args.no_profile:
                continue
            for tree in trees:
                out = Path(tmp) / f"{mode}-{tree.name}.pstats"
                session(mode, tree, seconds=args.seconds, record=True, profile=out)
                print(f"\n{mode} ({tree.name}: {tree.path}), recording on, profiled")
                print("\n".join(top_lines(out, args.top)))
    print(f"\nCPU, % of one core (median of {args.repeat} runs each)")
    names = [t.name for t in trees]
    header = f"{'':24}" + "".join(f"{n:>10}" for n in names)
    print(header + (f"{'this/before':>13}" if len(trees) > 1 else ""))
    for (mode, record), figures in cpu.items():
        for main in (False, True):
            label = f"{mode}, recording {'on' if record else 'off'}"
            label = "  of which main thread" if main else label
            line = f"{label:<24}" + "".join(f"{figures.median(n, main):>10.1f}" for n in names)
            if len(trees) > 1:
                line += f"{figures.ratio('this', 'before', main):>13.2f}"
            print(line)
        runs = "; ".join(", ".join(f"{r[n].total:.1f}" for r in figures.rounds) for n in names)
        print(f"{'':24}runs: {runs}")


if __name__ == "__main__":
    main()
