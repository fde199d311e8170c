"""What a collect step reports besides the final command: why it changed the driver's pick.

The random and the route collectors each step propose a command to the supervisor; when a
check changed what the driver wanted (a blocked arc, the geofence, a perturbation too wide for
the free path) the step says so here, so the status line and the recording (``/collect``)
show why the car braked or turned. Counters say how often, over the whole session.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import Enum

from automata.control.step import StepResult
from automata.messages import Command


class CollectEvent(str, Enum):
    """Why this step's proposal is not simply the driver's own pick."""

    # random: the commanded arc's free path is shorter than the stop needs: braking to zero
    ARC_BLOCKED = "arc_blocked"
    # random: near the fence and heading out (or outside): steering back towards the route
    GEOFENCE_RETURN = "geofence_return"
    OUTSIDE_FENCE = "outside_fence"  # random: the car is beyond the fence
    # route: the curvature perturbation was shrunk to fit the free path
    PERTURBATION_SHRUNK = "perturbation_shrunk"
    # route: no perturbed arc fits the free path: the planner's own arc
    PLANNER_ARC = "planner_arc"
    # route: the speed perturbation would have left less free path than the stop needs: the
    # faster command was lowered to the arc's stoppable speed
    SPEED_CAPPED = "speed_capped"
    # route: no arc holds the stop: braking along the freest arc
    PLANNER_BLOCKED = "planner_blocked"
    # route: the car is collect.geofence_m - geofence_margin off the route and the offset
    # pushes it further: the offset is dropped until the next hold
    LANE_EDGE = "lane_edge"
    NO_POSE = "no_pose"  # a pose is needed (route, geofence) and none has arrived


@dataclass(frozen=True, slots=True)
class CollectStatus:
    """One collect step: what the driver wanted and what the checks made of it."""

    drive: str  # "random" or "route"
    wanted: Command  # random: the drawn (v, c); route: the target speed and planner + offset
    offset: float = 0.0  # route: the perturbation added to the planner's curvature, 1/m
    speed_offset: float = 0.0  # route: m/s added to the planner's speed (after the stop's cap)
    free_path: float | None = None  # m along the proposed arc (None: not evaluated)
    events: tuple[CollectEvent, ...] = ()

    def to_record(self) -> dict[str, object]:
        """The ``/collect`` record."""
        return {
            "drive": self.drive,
            "wanted_speed": self.wanted.speed,
            "wanted_curvature": self.wanted.curvature,
            "offset": self.offset,
            "speed_offset": self.speed_offset,
            "free_path": self.free_path,
            "events": [e.value for e in self.events],
        }


@dataclass(frozen=True, slots=True)
class CollectCounters:
    """Event counts since the collector was made (status line, bench report)."""

    steps: int = 0
    arc_stops: int = 0  # random: moving, then braked for a blocked arc
    blocked_draws: int = 0  # random: at rest, a drawn pair was blocked and drawn again
    geofence_returns: int = 0  # random: times it started steering back
    fence_exits: int = 0  # random: times it crossed the fence outwards anyway
    perturbations_shrunk: int = 0  # route: steps whose perturbation was shrunk
    planner_arcs: int = 0  # route: steps driven on the planner's arc instead
    lane_drops: int = 0  # route: holds whose offset was dropped at the lane's edge
    speed_caps: int = 0  # route: steps whose faster speed was lowered to the stop's

    def line(self) -> str:
        """The counters for the status line (the non-zero ones, steps excepted)."""
        parts = [
            f"{f.name} {getattr(self, f.name)}"
            for f in fields(self)
            if f.name != "steps" and getattr(self, f.name)
        ]
        return ", ".join(parts) or "no interventions"


@dataclass(frozen=True, slots=True)
class CollectResult(StepResult):
    """A collect step's result: the control step's, plus the collector's status."""

    collect: CollectStatus | None = None  # None: joystick drive
