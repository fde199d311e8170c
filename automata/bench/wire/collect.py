"""`automata collect` with an automatic drive: the real process between the simulated walls.

The wire bench's check of the collect drives (the goal: ten minutes of ``drive: random`` and
of ``drive: route`` without touching a wall). The real `automata collect` process drives
the simulated car on a walled track through the fake devices (VN-100 and VESC on ptys, the
Hokuyo on TCP with the simulator's scans, LOC2 poses over UDP) for ``minutes`` of wall time,
on the process's own clock; the report counts every wall the body touched (the simulator
puts the car back on the path after the blamed turn, as in the laps), the distance driven,
and the last status line, which carries the collector's counters.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
import numpy.typing as npt

from automata.bench.sim.failures import COLLECT_STUCK_S
from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import Terrain
from automata.bench.sim.track import CORRIDOR_WIDTH
from automata.bench.wire.bench import START_TIMEOUT_S, RuntimeProcess, Wire, WireThread
from automata.bench.wire.sim_world import SimWorld
from automata.bench.worlds import WORLDS, CollectDrive, TrackName, track_for
from automata.config import load, shipped

TOP_FRACTION = 0.9  # of collect.speed_max: the top of the collection's range


class WireCollectError(RuntimeError):
    """The process stopped before the collection's time was up."""


@dataclass(frozen=True, slots=True)
class WireCollectReport:
    drive: str
    track: str
    minutes: float  # wall time the process collected for
    sim_seconds: float
    distance_m: float
    failures: tuple[tuple[str, str], ...]  # (turn, kind): a wall touched, or stuck
    recordings: int  # MCAP files the process wrote
    last_status: str
    commands: int = 0  # commands the recordings hold (/command/final)
    # Their share at or above TOP_FRACTION of collect.speed_max: how much of the data is
    # at the top of the range the model will be asked to drive.
    top_share: float = 0.0
    speed_max: float = 0.0

    @property
    def collisions(self) -> int:
        return sum(1 for _, kind in self.failures if kind == "collision")

    def text(self) -> str:
        fails = ", ".join(f"{t} ({k})" for t, k in self.failures) or "none"
        return "\n".join(
            [
                f"wire-mode collect: automata collect (drive: {self.drive}) on the mocked car, "
                f"{self.track} track, {self.minutes:.1f} min",
                f"  {self.distance_m:.0f} m in {self.sim_seconds:.0f} s; walls touched: "
                f"{self.collisions}; failures: {fails}",
                f"  recordings: {self.recordings} file(s), {self.commands} commands, "
                f"{100 * self.top_share:.1f} % at >= {TOP_FRACTION:.0%} of speed_max "
                f"({TOP_FRACTION * self.speed_max:.2f} m/s)",
                f"  last status: {self.last_status}",
            ]
        )


def run_wire_collect(
    *,
    drive: CollectDrive,
    minutes: float,
    track: TrackName = "backyard",
    seed: int = 0,
    carrot_distance: float | None = None,
    overrides: dict[str, str] | None = None,
) -> WireCollectReport:
    """Collect for ``minutes`` of wall time with the real process; what the car hit.
    ``overrides``: more dotted config keys for the process (``collect.speed_top_share``)."""
    cfg = load(shipped("bench"), overrides=dict(overrides or {}))
    setup = WORLDS[track]
    walls = track_for(setup.route_file, CORRIDOR_WIDTH)
    terrain = Terrain.generate(setup.layout, seed, 0)
    # Collecting, the car stands still on purpose (a drawn speed near 0, a blocked arc):
    # stuck only after as long as the fast-mode collection allows.
    sim_cfg = SimConfig(jitter_per_lap=False, stuck_seconds=COLLECT_STUCK_S)
    sim = Simulator(walls, terrain, seed=seed, car_config=cfg.car, config=sim_cfg)
    world = SimWorld(sim, cfg.car)
    with TemporaryDirectory(prefix="automata-wire-collect-") as tmp:
        directory = Path(tmp)
        bench = WireThread(lambda: Wire(world, directory, car=cfg.car, seed=seed))
        keys = {
            **(overrides or {}),
            "collect.drive": drive,
            "collect.seed": str(seed),
            "route.file": str(setup.route_file),
        }
        if carrot_distance is not None:
            keys["controller.carrot_distance"] = str(carrot_distance)
        with bench:
            keys |= bench.wire.overrides()
            with RuntimeProcess("collect", keys, status=True) as proc:
                proc.wait_ready(START_TIMEOUT_S)
                t0, start_s, start_m = time.monotonic(), sim.time, sim.distance
                # A wall touched is recorded by the simulator itself; the wait ends early
                # only if the process does.
                exited = bench.wire.wait_until(lambda: proc.returncode is not None, minutes * 60)
                elapsed = time.monotonic() - t0
                if exited:
                    raise WireCollectError(f"automata collect exited early:\n{proc.output}")
                sim_seconds, distance = sim.time - start_s, sim.distance - start_m
                status = proc.last_status_line()
                proc.terminate()
            files = sorted(bench.wire.recordings.glob("*.mcap"))
            speeds = _command_speeds(files)
    top = cfg.collect.speed_max
    return WireCollectReport(
        drive=drive,
        track=track,
        minutes=elapsed / 60.0,
        sim_seconds=sim_seconds,
        distance_m=distance,
        failures=tuple((f.turn, f.kind) for f in world.failures),
        recordings=len(files),
        last_status=status,
        commands=int(speeds.size),
        top_share=float(np.mean(speeds >= TOP_FRACTION * top)) if speeds.size else 0.0,
        speed_max=top,
    )


def _command_speeds(files: list[Path]) -> npt.NDArray[np.float64]:
    """The speed of every command the recordings hold (none: an empty array)."""
    from automata.learn.dataset import read_sessions  # numpy only: no torch
    from automata.learn.errors import DataError

    if not files:
        return np.empty(0)
    try:
        sessions = read_sessions(files)
    except DataError:
        return np.empty(0)
    return np.concatenate([s.cmd[:, 0] for s in sessions])
