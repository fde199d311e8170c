"""The control step's shape: what the runtime's loop and the fast mode call every period.

Two steps implement it: ``Controller`` (`automata run`: the route, the baseline, the IKD
policy) and ``CollectStep`` (`automata collect`: the joystick, random or route driver). Both
end in the supervisor, the only path to the motor. Whoever runs a step feeds it each IMU
sample, scan and pose as they arrive (``imu``, ``scan``, ``pose``), then calls ``step`` with
the newest of everything; nothing else about the step is known to the runtime, the fast mode
or the status line. What a step computes from a scan or a pose as it arrives is what the step
would compute from them, so a step fed or not gives the same command; fed, the IMU packet
that wakes it waits only for what needs that packet.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from automata.car_inputs import CAR_INPUTS, CarInput, TableMismatch
from automata.car_inputs import StepInputs as StepInputs  # the step's inputs, beside their table
from automata.control.ikd import PolicyOutput
from automata.control.supervisor import SupervisorOutput
from automata.latency import ModelLatency
from automata.messages import ImuSample, Pose, Scan
from automata.planning.baseline import BaselineDecision
from automata.planning.route import Progress


@dataclass(frozen=True, slots=True)
class StepResult:
    final: SupervisorOutput  # what goes to the VESC
    decision: BaselineDecision | None = None  # u_B and why (None without a pose)
    policy: PolicyOutput | None = None  # u and where it came from
    progress: Progress | None = None


class ControlStep(Protocol):
    """One control period's computation, pure: the time is an argument, inputs are values."""

    def imu(self, sample: ImuSample) -> None:
        """One IMU sample, as it arrives (before the step that reads it)."""

    def scan(self, scan: Scan) -> None:
        """A scan, as it arrives (the arcs' free paths, the blindness check, a plan)."""

    def pose(self, pose: Pose) -> None:
        """A pose, as it arrives (the next step's plan, from it and the newest scan)."""

    def step(self, inputs: StepInputs, now_ns: int) -> StepResult:
        """One control period: the supervised command and how it was reached."""

    def restart(self) -> None:
        """The car was carried somewhere else (the bench's restart after a failure)."""

    def status(self, last: StepResult | None) -> str:
        """The step's part of the status line after ``last`` (its own counters); "" for none."""

    def status_data(self, last: StepResult | None) -> dict[str, Any]:
        """The same counters as plain data, for the status as a program reads it."""

    def model_latency(self) -> ModelLatency | None:
        """The latency the step's learned model was trained with (None: no model)."""


def check_table(table: Sequence[CarInput]) -> None:
    """Raise ``TableMismatch`` unless each input of ``table`` that feeds the step as it
    arrives has its ``ControlStep`` method."""
    for row in table:
        if row.feeds_step and not callable(getattr(ControlStep, row.field, None)):
            raise TableMismatch(f"ControlStep has no {row.field}() for the {row.name} input")


check_table(CAR_INPUTS)
