"""The recorder alone at the car's rates: CPU of the writer fed as the running process feeds it,
and the bytes a minute of recording takes.

    .venv/bin/python benchmarks/recorder_cost.py [--seconds N] [--against DIR] [--json]

Every 5 ms (200 Hz) one IMU sample is put; every 25 ms (40 Hz) also a 1081-beam scan, a
pose, an odometry reading and a control step's records (each tree's own ``record_step``, as
the runtime puts them: both commands, the supervisor's state and, since schema version 2, the
plan drawn): the mix `automata run` records, put one by one from a thread that sleeps between
them, as the event loop does. The CPU figure is this process's CPU (both threads) over the
span, less the same feed without a recorder, as % of one core; the size figure is the files'
bytes (closed, with their summary) per minute of the span. The scan is a room's walls in whole
millimetres, as the sensor reports them, with a few beams without a return: its compression is
a real one.

``--against DIR`` measures a checkout of the code before a change too (each in a child with
``PYTHONPATH`` at its tree, alternating, three rounds): the machine is shared, so only
figures from one run compare. Figures, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from automata.control.step import StepResult
from automata.control.supervisor import State, SupervisorOutput
from automata.messages import Command, ImuSample, Odometry, Pose, Scan
from automata.planning.baseline import BaselineDecision
from automata.record import schema
from automata.record.codec import Message
from automata.record.steps import record_step
from automata.record.writer import RecordingWriter

ROOT = Path(__file__).resolve().parents[1]
IMU_PERIOD_S = 0.005
IMU_PER_STEP = 5  # 200 Hz IMU, 40 Hz everything else
ROUNDS = 3


ANGLES = ((np.arange(1081) - 540) * (2 * np.pi / 1440)).astype(np.float32)
# A 6 x 4 m room seen from 1 m off its centre, in mm as the sensor gives it; 2 % no return.
_WALL = np.minimum(np.abs(3.0 / np.cos(ANGLES)), np.abs(2.0 / np.sin(ANGLES + 1e-9)))
_ROOM = np.round(_WALL - 1.0 * np.cos(ANGLES), 3).astype(np.float32)
_ROOM[::50] = np.nan


def _scan(i: int, t: int) -> Scan:
    shift = np.float32(0.001 * (i % 100))  # the car moves: the ranges change every scan
    return Scan(t_host_ns=t, t_sensor_ms=i, ranges_m=_ROOM + shift, angles=ANGLES)


def _step_records(i: int, t: int) -> list[tuple[str, Message]]:
    return [
        (schema.TOPIC_SCAN, _scan(i, t)),
        (schema.TOPIC_POSE, Pose(t, 1.5 + i, 1.0, 2.0, 0.3, "backyard", i)),
        (schema.TOPIC_ODOM, Odometry(t, 1.0, 1000.0, 12.0, 0, 0.1, 1.0, i, 30.0)),
    ]


def _put_step(writer: RecordingWriter, i: int, t: int) -> None:
    command = Command(1.0, 0.2 + 0.001 * (i % 50))
    decision = BaselineDecision(command, 40, command.curvature, 3.0, 2.0, 0.4, 2.04, 0.01, "track")
    final = SupervisorOutput(command, State.ARMED, autonomous=True)
    record_step(writer, StepResult(final=final, decision=decision), t)


def feed(seconds: float, record: bool) -> tuple[float, float]:
    """CPU % of one core of this process while it feeds the car's mix for ``seconds``, and
    the recording's bytes per minute (0 without a recorder)."""
    size = 0
    with tempfile.TemporaryDirectory(prefix="recorder-cost-") as tmp:
        writer = RecordingWriter(tmp) if record else None
        t0_cpu, t0 = time.process_time(), time.monotonic()
        i = 0
        while time.monotonic() - t0 < seconds:
            t = time.monotonic_ns()
            imu = ImuSample(t, t, (0.1, 0.2, -9.81), (0.01, 0.02, 0.3))
            records: list[tuple[str, Message]] = [(schema.TOPIC_IMU, imu)]
            if i % IMU_PER_STEP == 0:
                records += _step_records(i, t)
            if writer is not None:
                for topic, message in records:
                    writer.put(topic, t, message)
                if i % IMU_PER_STEP == 0:
                    _put_step(writer, i, t)
            i += 1
            time.sleep(IMU_PERIOD_S)
        cpu, span = time.process_time() - t0_cpu, time.monotonic() - t0
        if writer is not None:
            writer.close()
            size = sum(p.stat().st_size for p in writer.files)
    return 100.0 * cpu / span, size * 60.0 / span


def cost(seconds: float) -> tuple[float, float]:
    """The recorder's share of a core (the feed with it, less the feed alone) and its bytes
    per minute."""
    with_recorder, per_minute = feed(seconds, True)
    alone, _ = feed(seconds, False)
    return with_recorder - alone, per_minute


def _child(tree: Path, seconds: float) -> tuple[float, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--seconds", str(seconds), "--json"],
        env=os.environ | {"PYTHONPATH": str(tree)},
        capture_output=True,
        text=True,
        check=True,
    )
    figures = json.loads(out.stdout)
    return float(figures["recorder_cpu_percent"]), float(figures["bytes_per_minute"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="span of each feed")
    parser.add_argument("--against", type=Path, help="a checkout of the code before a change")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if args.against is None:
        value, per_minute = cost(args.seconds)
        if args.json:
            print(
                json.dumps(
                    {"recorder_cpu_percent": round(value, 3), "bytes_per_minute": round(per_minute)}
                )
            )
        else:
            print(f"the recorder at the car's rates: {value:.1f} % of one core")
            print(f"a minute of recording: {per_minute / 1e6:.2f} MB")
        return
    trees = {"before": args.against.resolve(), "this": ROOT}
    rounds = []
    for k in range(ROUNDS):
        names = list(trees) if k % 2 == 0 else list(trees)[::-1]
        rounds.append({name: _child(trees[name], args.seconds) for name in names})
    print(f"the recorder at the car's rates ({ROUNDS} rounds of {args.seconds:g} s)")
    figures = ((0, "CPU", 1.0, "% of one core"), (1, "size", 1e-6, "MB/min"))
    for index, label, scale, unit in figures:
        print(f"  {label} ({unit}):")
        for name in trees:
            values = [r[name][index] * scale for r in rounds]
            runs = ", ".join(f"{v:.2f}" for v in values)
            print(f"    {name:<7} median {statistics.median(values):.2f}  ({runs})")
        ratio = statistics.median(r["this"][index] / r["before"][index] for r in rounds)
        print(f"    this / before: {ratio:.2f}")


if __name__ == "__main__":
    main()
