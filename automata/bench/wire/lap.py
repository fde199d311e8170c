"""One lap of the real `automata run` process driving the simulated car over the wire.

What `make bench` shows a newcomer: the terrain simulator behind the fake devices (VN-100
and VESC on ptys, Hokuyo on TCP, LOC2 poses over UDP), the real process as a child on its
own clock, and a report of the lap it drove: time, failed turns, cross-track error, and the
process's own control-loop figures. With ``viz`` the process's live view is on and its URL is
printed before the lap starts, to watch the car drive in Foxglove.
"""

from __future__ import annotations

import itertools
import json
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from automata.bench.sim.simulator import Simulator
from automata.bench.sim.terrain import backyard
from automata.bench.sim.track import load_track
from automata.bench.wire.bench import START_TIMEOUT_S, RuntimeProcess, Wire, WireThread
from automata.bench.wire.sim_world import SimWorld
from automata.bench.worlds import WORLDS
from automata.config import load, shipped

# A lap of the backyard track is about 40 m; at the slowest target speed the experiment
# drives (1.6 m/s) with a few failed turns and restarts that is well under two minutes.
LAP_TIMEOUT_S = 180.0
# What the process logs once its live view listens, or could not (``Runtime._start_view``):
# for a person, and for the benchmarks that also run trees from before ``--status-file``.
VIZ_LINE = r"viz: (live view on (?P<url>ws://\S+)|.*running without the live view)"
HOW_TO_WATCH = "open Foxglove, Open connection, Foxglove WebSocket, this URL: {url}"


@dataclass(frozen=True, slots=True)
class LiveViewing:
    """Watch the lap live: the process's view on, at ``port`` (None: the config's), its URL
    printed to ``out`` (None: stdout) before the lap starts."""

    port: int | None = None
    out: TextIO | None = None


@dataclass(frozen=True, slots=True)
class WireLapReport:
    mode: str
    target_speed: float
    completed: bool
    lap_seconds: float  # simulated time from the first motion to the lap line
    distance_m: float
    failures: tuple[tuple[str, str], ...]  # (turn, kind)
    mean_cross_track_m: float
    max_cross_track_m: float
    runtime: dict[str, object]  # the process's --stats-json figures
    last_status: str
    # The pace (the simulator's truth): the car's own progress over the lap's time (a
    # failure's jump past its turn left out, as in the fast mode's LapResult.pace), the lap
    # time at that pace, and the mean ground speed over the lap's time.
    pace: float = float("nan")
    lap_time_at_pace: float = float("nan")
    ground_speed_mean: float = float("nan")

    def text(self) -> str:
        fails = ", ".join(f"{t} ({k})" for t, k in self.failures) or "none"
        rt = self.runtime
        lines = [
            f"wire-mode lap: automata run ({self.mode}, target {self.target_speed:.1f} m/s) "
            f"on the mocked car, backyard track",
            f"  lap {'completed' if self.completed else 'NOT completed'} in "
            f"{self.lap_seconds:.1f} s over {self.distance_m:.1f} m",
            f"  failed turns: {fails}",
            f"  pace: lap time {self.lap_time_at_pace:.2f} s at the pace driven (failures' "
            f"jumps left out), ground speed {self.ground_speed_mean:.2f} m/s",
            f"  cross-track error: mean {self.mean_cross_track_m:.3f} m, max "
            f"{self.max_cross_track_m:.3f} m",
            f"  control loop at exit: {rt.get('steps')} steps, step p50/p99 "
            f"{_ms(rt.get('step_p50_ms'))}/{_ms(rt.get('step_p99_ms'))} ms, jitter p99 "
            f"{_ms(rt.get('jitter_p99_ms'))} ms, overruns {rt.get('overruns')}",
            f"  last status line, before the lap's end: {self.last_status}",
            "  (the bench's config sets supervisor.require_deadman: false, so it arms with "
            "the joystick DOWN; a car's config must not)",
        ]
        return "\n".join(lines)


def _ms(v: object) -> str:
    return f"{v:.2f}" if isinstance(v, float) else "-"


def run_wire_lap(
    *,
    mode: str,
    model: Path | None,
    target_speed: float,
    carrot_distance: float | None = None,
    seed: int = 0,
    keep_recording: Path | None = None,
    viz: LiveViewing | None = None,
) -> WireLapReport:
    """Drive one lap; ``keep_recording``: copy the process's recording there (for replay);
    ``viz``: with the live view on, its URL printed before the lap starts."""
    car = load(shipped("bench")).car
    track = load_track(WORLDS["backyard"].route_file)
    sim = Simulator(track, backyard(seed), seed=seed)
    world = SimWorld(sim, car)
    with tempfile.TemporaryDirectory(prefix="automata-wire-lap-") as tmp:
        directory = Path(tmp)
        stats_file = directory / "stats.json"
        bench = WireThread(lambda: Wire(world, directory, car=car, seed=seed))
        overrides = {"controller.mode": mode, "controller.target_speed": str(target_speed)}
        if carrot_distance is not None:
            overrides["controller.carrot_distance"] = str(carrot_distance)
        if model is not None:
            overrides["controller.model"] = str(model.resolve())
        if viz is not None:
            overrides["viz.enabled"] = "true"
            if viz.port is not None:
                overrides["viz.port"] = str(viz.port)
        crossings: list[float] = []
        with bench:
            overrides |= bench.wire.overrides()
            stats = ("--stats-json", str(stats_file))
            with RuntimeProcess("run", overrides, args=stats, status=True) as proc:
                ready = proc.wait_ready(START_TIMEOUT_S)
                if viz is not None:
                    _announce(ready, viz.out or sys.stdout)
                start_s = sim.time
                start_distance = sim.distance
                start_driven = sim.driven
                speeds: list[tuple[float, float]] = []  # (s, m/s), at every world step

                def lap_done() -> bool:
                    loc = sim.location
                    if loc is not None:
                        crossings.append(abs(loc.offset))
                    speeds.append((sim.time, sim.state.speed))
                    return sim.distance - start_distance >= track.length

                completed = bench.wire.wait_until(lap_done, LAP_TIMEOUT_S)
                lap_seconds = sim.time - start_s
                distance = sim.distance - start_distance
                driven = sim.driven - start_driven
                status = proc.last_status_line()
                proc.terminate()
            if keep_recording is not None:
                shutil.copytree(bench.wire.recordings, keep_recording, dirs_exist_ok=True)
        runtime = json.loads(stats_file.read_text()) if stats_file.exists() else {}
    pace = driven / lap_seconds if lap_seconds > 0.0 else float("nan")
    return WireLapReport(
        mode=mode,
        target_speed=target_speed,
        completed=completed,
        lap_seconds=lap_seconds,
        distance_m=distance,
        failures=tuple((f.turn, f.kind) for f in world.failures),
        mean_cross_track_m=sum(crossings) / len(crossings) if crossings else float("nan"),
        max_cross_track_m=max(crossings, default=float("nan")),
        runtime=runtime,
        last_status=status,
        pace=pace,
        lap_time_at_pace=track.length / pace if pace > 0.0 else float("nan"),
        ground_speed_mean=time_mean(speeds),
    )


def time_mean(samples: list[tuple[float, float]]) -> float:
    """The time-weighted mean of (t, value) samples in time order (NaN: under two instants)."""
    if len(samples) < 2 or samples[-1][0] <= samples[0][0]:
        return float("nan")
    area = sum((t1 - t0) * (v0 + v1) / 2 for (t0, v0), (t1, v1) in itertools.pairwise(samples))
    return area / (samples[-1][0] - samples[0][0])


def _announce(ready: dict[str, object], out: TextIO) -> None:
    """The live view's URL from the process's first status (before the lap starts)."""
    parts = ready.get("parts")
    view = parts.get("viz") if isinstance(parts, dict) else None
    url = view.get("url") if isinstance(view, dict) else None
    if not isinstance(url, str):
        print("live view: none (the process runs without it: its log says why)", file=out)
        return
    print(f"live view: {url}", file=out)
    print(HOW_TO_WATCH.format(url=url), file=out, flush=True)
