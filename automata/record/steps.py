"""What the recording keeps of one control step: u_B, the final command, the supervisor."""

from __future__ import annotations

from automata.control.controller import StepResult
from automata.record import schema
from automata.record.writer import RecordingWriter


def record_step(writer: RecordingWriter, result: StepResult, now_ns: int) -> None:
    """Enqueue the step's records (never blocks): the runtime and the bench's collection."""
    if result.decision is not None:
        writer.put(schema.TOPIC_COMMAND_BASELINE, now_ns, result.decision.command)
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
        },
    )
