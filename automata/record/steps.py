"""What the recording keeps of one control step: u_B, the final command, the supervisor, in
collect mode the collector's status, and the plan as Foxglove draws it."""

from __future__ import annotations

from typing import Protocol

from automata.control.collect_status import CollectResult
from automata.control.step import StepResult
from automata.record import schema
from automata.record.codec import Message


class Sink(Protocol):
    """Where records go: the recorder, the live view. ``put`` never blocks."""

    def put(self, topic: str, t_ns: int, message: Message) -> bool:
        """Take one record; False if it was dropped."""


def record_step(writer: Sink, result: StepResult, now_ns: int) -> None:
    """Put the step's records (never blocks): the runtime and the bench's collection."""
    if result.decision is not None:
        writer.put(schema.TOPIC_COMMAND_BASELINE, now_ns, result.decision.command)
    writer.put(schema.TOPIC_SCENE_PLAN, now_ns, result)  # without a plan: the last one deleted
    final = result.final
    writer.put(schema.TOPIC_COMMAND_FINAL, now_ns, final.command)
    writer.put(
        schema.TOPIC_SUPERVISOR,
        now_ns,
        {
            "state": final.state.value,
            "reasons": [r.value for r in final.reasons],
            "limits": [lim.value for lim in final.limits],
            "autonomous": final.autonomous,
            "source": None if result.policy is None else result.policy.source,
            "fallback": None if result.policy is None else result.policy.fallback,
            # Ensemble models: the step's uncertainty and the baseline's weight in the command
            # (null and 0 otherwise; recordings from before these fields lack them).
            "uncertainty": None if result.policy is None else result.policy.uncertainty,
            "blend": 0.0 if result.policy is None else result.policy.blend,
        },
    )
    if isinstance(result, CollectResult) and result.collect is not None:
        writer.put(schema.TOPIC_COLLECT, now_ns, result.collect.to_record())
