"""A tiny pure-pursuit driver for bench tests (not the paper's baseline: no sampling, no model).

It steers at a carrot ``lookahead`` metres ahead on the path, from the simulated localization,
assuming ideal kinematics, at a constant target speed reached at the car's acceleration limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from automata.bench.sim.car_model import CarState
from automata.bench.sim.failures import Failure
from automata.bench.sim.simulator import Simulator
from automata.messages import Command

CONTROL_DT = 0.025  # 40 Hz, the runtime's control rate
MAX_CURVATURE = 1.35
MAX_ACCEL = 6.0


@dataclass
class LapResult:
    failures: list[Failure] = field(default_factory=list)
    sim_seconds: float = 0.0


def drive(
    sim: Simulator,
    speed: float,
    laps: float,
    lookahead: float = 1.3,
    trace: list[CarState] | None = None,
) -> LapResult:
    """Drive until the simulator's progress covers ``laps`` laps (or a generous time runs out).

    ``trace`` collects the true state after every control step.
    """
    track = sim.track
    if track is None:
        raise ValueError("pure pursuit needs a track")
    result = LapResult()
    target = sim.distance + laps * track.length
    deadline = sim.time + 3.0 * laps * track.length / speed + 10.0
    s_hint: float | None = None
    v_cmd = 0.0
    while sim.distance < target and sim.time < deadline:
        p = sim.pose()
        loc = track.locate(p.x, p.y, s_hint)
        s_hint = loc.s
        cx, cy, _ = track.point_at(loc.s + lookahead)
        dx, dy = cx - p.x, cy - p.y
        lateral = -math.sin(p.theta) * dx + math.cos(p.theta) * dy
        c = 2.0 * lateral / (dx * dx + dy * dy)
        c = max(-MAX_CURVATURE, min(MAX_CURVATURE, c))
        v_cmd = min(speed, v_cmd + MAX_ACCEL * CONTROL_DT)
        failures = sim.step(Command(v_cmd, c), CONTROL_DT)
        if trace is not None:
            trace.append(sim.state)
        if failures:
            result.failures.extend(failures)
            s_hint = None  # the car was put back on the path elsewhere
            v_cmd = 0.0
    result.sim_seconds = sim.time
    return result
