"""What the system tests share: the bench config, a car on the route, and the deadlines.

The mocked car is the wire harness (automata.bench.wire.bench) with the kinematic world closing
the loop: the world moves exactly as the commands on the VESC wire say, so its trajectory is
the wire's commands integrated, and "the commands follow the route" is checked on it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

from automata import config
from automata.bench.wire.bench import RuntimeProcess, Wire, WireThread
from automata.bench.wire.car import EVENT_TIMEOUT_S, Car, finite, stopped
from automata.bench.wire.kinematic_world import KinematicState, KinematicWorld

# Re-exported for the system tests, which import them from here.
__all__ = [
    "BENCH",
    "CRUISE_SPEED",
    "EVENT_TIMEOUT_S",
    "REACTION_S",
    "READY_TIMEOUT_S",
    "ROUTE",
    "Car",
    "car",
    "finite",
    "progress_along",
    "start_pose",
    "states_since",
    "stop_deadline",
    "stopped",
]
from automata.planning.route import Progress, Route, load_route

BENCH = config.load(config.shipped("bench"))
assert BENCH.route.file is not None  # bench.yaml ships a route
ROUTE: Route = load_route(BENCH.route.file)

# From a process start to every device streaming: Python and onnxruntime imports, the
# IMU's configuration handshake and the first status tick (1 s). Generous for a loaded box.
READY_TIMEOUT_S = 30.0
# The reaction time allowed once an input is stale (issue 5: "stop within 100 ms of an input
# going stale"): the next control step (25 ms at 40 Hz), the VESC driver's next command tick
# (20 ms at 50 Hz) and the scheduling of two processes on a shared 2-core machine.
REACTION_S = 0.100
# Cruising: fast enough that the ramp-down is long enough to be seen on the wire.
CRUISE_SPEED = 1.0


def start_pose() -> tuple[float, float, float]:
    p = ROUTE.point_at(0.0)
    return p.x, p.y, p.heading


def stop_deadline(max_age: float, peak_speed: float) -> float:
    """Seconds from an input's last sample to the first brake on the wire, at most.

    The input is stale after ``max_age``; within ``REACTION_S`` more the supervisor is
    ramping down; the ramp from the highest speed commanded meanwhile takes
    ``peak_speed / max_decel`` (the supervisor ramps by real elapsed time).
    """
    return max_age + REACTION_S + peak_speed / BENCH.car.max_decel


def progress_along(states: Iterable[KinematicState]) -> list[Progress]:
    """rho along the route for a trajectory, as the controller's tracker computes it."""
    out: list[Progress] = []
    for s in states:
        if not out:
            out.append(ROUTE.locate(s.x, s.y))
        else:
            out.append(ROUTE.advance(out[-1], s.x, s.y, BENCH.route.search_window))
    return out


def states_since(c: Car[KinematicWorld], t_ns: int) -> list[KinematicState]:
    """The world's states from ``t_ns`` on (a snapshot: the wire's thread appends)."""
    return [s for s in list(c.world.history) if s.t_ns >= t_ns]


@contextlib.contextmanager
def car(
    directory: Path,
    command: str = "run",
    overrides: Mapping[str, str] | None = None,
    env: Mapping[str, str] | None = None,
    world: KinematicWorld | None = None,
    *,
    joystick: bool = False,
    heartbeat: bool = False,
) -> Iterator[Car[KinematicWorld]]:
    """The wire with a kinematic car at the route's start, and ``automata COMMAND`` on it
    (``joystick``, ``heartbeat``: with the fake operator links plugged in)."""
    world = world or KinematicWorld(BENCH.car, start_pose())

    def wire() -> Wire:
        return Wire(world, directory, car=BENCH.car, joystick=joystick, heartbeat=heartbeat)

    with WireThread(wire) as bench:
        settings = bench.wire.overrides() | dict(overrides or {})
        with RuntimeProcess(command, settings, env=env) as proc:  # type: ignore[arg-type]
            yield Car(bench, world, proc)
