"""The real `automata run` on the wire bench: IMU-to-VESC latency, the command's period on the
wire, what clocks the loop, step time, jitter, CPU; quiet and beside a CPU hog.

    .venv/bin/python benchmarks/runtime_latency.py [--seconds N] [--quick] [--hog both|off|only]
        [--before CHECKOUT | --viewer] [--nice N] [--fifo PRIO] [--json]

The process runs in learned mode at the car's rates (200 Hz IMU, 40 Hz scans and poses,
40 Hz control, the VESC keepalive at 50 Hz, recording on) against the fakes of
``automata.bench.wire.bench``, on a treadmill: the pose stays at the start of the route, so the
baseline always asks to drive, and the VESC's ERPM follows its command.

- imu_to_command: from an IMU packet written into the pty to the first VESC command read on
  the other pty that used it. Each packet is marked: its gyro z walks through ``MARKERS``
  distinct values and the model (built here, with the real learned interface) answers the
  baseline's speed with the newest sample's gyro z as curvature, so a SET_SERVO_POS says
  which packet its step read. The latency is the time to the first such frame.
- the same in two legs, from the runtime's recording (its host receive time of each IMU
  sample, on the same monotonic clock): written -> runtime read (the kernel's pty and the
  runtime's wake-up), and runtime read -> VESC, the command read on the VESC's pty (the step,
  its write, the pty back and the fake's wake-up). On the car the second pty hop is a USB
  write to the VESC instead, which no process of this machine has to wake up for.
- motor frame interval: the time between successive motor frames (SET_RPM or the brake) read
  on the VESC's pty, commands and keepalives alike; command period: the time between frames
  that carry a new step's command (the servo changed: each step's marker differs), and its
  jitter, |interval - period|. What the firmware and the car see of the loop's timing.
- imu_share: the share of the measured steps the IMU woke (the rest: the timer), from the
  runtime's ``--stats-json`` (none from a runtime that steps on a timer only).
- step: the compute time of a control step; jitter: how late a step started after what
  woke it (the IMU packet, else the timer's tick). From the runtime's ``--stats-json``.
- CPU hog: the same with a busy-looping subprocess competing for the CPU (``--hog``).
- cpu: the process's user + system time over the measured span (/proc/PID/stat), as a
  percentage of one core.
- nice: the process runs at the niceness of the car's unit (``Nice=`` in
  systemd/automata.service, -5), as systemd starts it on the car; ``--nice N`` to change it
  (negative needs root: the table shows the niceness the process got); ``--fifo PRIO`` runs
  it at that real-time priority instead (``chrt -f``: what the unit's commented
  ``CPUSchedulingPolicy=fifo`` drop-in would do; the table shows the priority it got). The
  hog and the fakes run at this process's own (0).

``--before CHECKOUT`` runs the same phases first with the runtime of another checkout (its
``automata`` package on PYTHONPATH, e.g. /work/main; the fakes stay this checkout's) and
prints both, each figure also as a share of the control period (25 ms).

``--viewer`` runs the same phases twice, both with the live view on (bench.yaml): first with
no viewer, then with a Foxglove WebSocket client (``tests/viz/foxglove_client.py``) connected
and subscribed to every channel, reading everything (it counts, it does not decode: a real
viewer's CPU is on another computer). It prints both and the step p99, jitter p99 and CPU of
the second as a ratio of the first's. The client runs in a process of its own (this one runs
the fakes, whose timing its Python must not disturb), on the same 2 cores.

Figures, not a test. Targets on this 2-core machine: IMU -> command p50 <= 1 ms
and p99 <= 2 ms, quiet and under the hog; step p99 <= 1.25 ms; jitter p99 <= 1 ms under the
hog. With --json: one JSON object (this checkout's figures; ``before_`` keys with --before).
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import contextlib
import itertools
import json
import math
import os
import re
import select
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper

from automata import config
from automata import model_contract as mi
from automata.ackermann import Ackermann
from automata.bench.sim.lidar_sim import N_BEAMS
from automata.bench.wire.bench import READY_LINE, RuntimeProcess, Wire, WireThread
from automata.bench.wire.devices.fake_vesc import MotorCommand, MotorState, Received
from automata.bench.wire.kinematic_world import MAX_RANGE_MM
from automata.bench.wire.lap import VIZ_LINE
from automata.messages import ImuSample
from automata.planning.route import load_route
from automata.record import schema
from automata.record.reader import read_records
from automata.viz.live import CHANNELS
from firmware_protocol import vesc as vesc_codec

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "automata.service"
sys.path.insert(0, str(ROOT / "tests" / "viz"))  # the Foxglove WebSocket client the tests use
from foxglove_client import FoxgloveClient  # noqa: E402

KEYS = (
    "imu_to_command_p50_ms",
    "imu_to_command_p99_ms",
    "imu_to_command_loaded_p50_ms",
    "imu_to_command_loaded_p99_ms",
    "motor_interval_p50_ms",
    "motor_interval_p99_ms",
    "command_period_jitter_p99_ms",
    "command_period_jitter_loaded_p99_ms",
    "imu_share",
    "imu_share_loaded",
    "step_p99_ms",
    "jitter_p99_ms",
    "jitter_loaded_p99_ms",
    "cpu_percent",
    "imu_delivery_p99_ms",
    "imu_delivery_loaded_p99_ms",
    "onward_p99_ms",
    "onward_loaded_p99_ms",
)
MARKERS = 40  # distinct gyro z values: one cycle is 200 ms at 200 Hz, far above any latency
MARKER_LOW = -1.2  # 1/m: the markers span +-1.2, inside the car's 1.35 curvature limit
MARKER_STEP = 2.4 / (MARKERS - 1)
READY_TIMEOUT_S = 60.0
VIEWER_TIMEOUT_S = 30.0  # to connect, subscribe to every channel and get a first message
# Past the start the IMU window must fill (0.5 s) before the model drives.
SETTLE_S = 2.0
BENCH = config.load(config.shipped("bench"))


def marker(n: int) -> float:
    return MARKER_LOW + (n % MARKERS) * MARKER_STEP


def marker_model(path: Path) -> Path:
    """A learned-interface model: command = (desired speed, newest IMU sample's gyro z)."""
    ints = TensorProto.INT64
    init = [
        helper.make_tensor("imu_starts", ints, [2], [-1, 5]),
        helper.make_tensor("imu_ends", ints, [2], [mi.IMU_WINDOW, 6]),
        helper.make_tensor("imu_axes", ints, [2], [1, 2]),
        helper.make_tensor("v_starts", ints, [1], [0]),
        helper.make_tensor("v_ends", ints, [1], [1]),
        helper.make_tensor("v_axes", ints, [1], [1]),
        helper.make_tensor("column", ints, [2], [1, 1]),
    ]
    nodes = [
        helper.make_node("Slice", [mi.INPUT_IMU, "imu_starts", "imu_ends", "imu_axes"], ["gz3"]),
        helper.make_node("Reshape", ["gz3", "column"], ["gz"]),
        helper.make_node("Slice", [mi.INPUT_DESIRED, "v_starts", "v_ends", "v_axes"], ["v"]),
        helper.make_node("Concat", ["v", "gz"], [mi.OUTPUT_COMMAND], axis=1),
    ]
    graph = helper.make_graph(
        nodes,
        "imu_marker",
        [
            helper.make_tensor_value_info(
                mi.INPUT_IMU, TensorProto.FLOAT, [1, mi.IMU_WINDOW, len(mi.IMU_CHANNELS)]
            ),
            helper.make_tensor_value_info(mi.INPUT_DESIRED, TensorProto.FLOAT, [1, 2]),
        ],
        [helper.make_tensor_value_info(mi.OUTPUT_COMMAND, TensorProto.FLOAT, [1, 2])],
        init,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    meta = mi.expected_metadata("learned") | {
        mi.META_DATA_HASH: "sha256:none",
        mi.META_CREATED: "1970-01-01T00:00:00Z",
        mi.META_PACKAGE_VERSION: "benchmark",
    }
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model)
    onnx.save_model(model, str(path))
    return path


@dataclass
class TreadmillWorld:
    """The car held at one pose; each IMU packet carries the next marker on gyro z."""

    pose_xyt: tuple[float, float, float]
    writes_ns: list[int] = field(default_factory=list)  # when packet n was made (= written)
    erpm: float = 0.0

    def advance(self, t_ns: int, motor: MotorCommand, servo: float | None) -> None:
        self.erpm = motor.value if motor.kind == "rpm" else 0.0

    def imu(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        n = len(self.writes_ns)
        self.writes_ns.append(time.monotonic_ns())
        return (0.0, 0.0, -9.81), (0.0, 0.0, marker(n))

    def motor(self) -> MotorState:
        return MotorState(erpm=self.erpm)

    def ranges_mm(self) -> np.ndarray:
        return np.full(N_BEAMS, MAX_RANGE_MM, dtype=np.float64)

    def pose(self) -> tuple[float, float, float]:
        return self.pose_xyt


@dataclass(frozen=True)
class Scheduling:
    """How the runtime is started: its niceness, or a real-time priority (SCHED_FIFO)."""

    nice: int = 0
    fifo: int | None = None


@dataclass
class Phase:
    latencies_ms: list[float]
    delivery_ms: list[float]  # of the matched packets: written -> read by the runtime
    onward_ms: list[float]  # of the same: read by the runtime -> its command on the VESC pty
    stats: dict[str, float | int | None]
    cpu_percent: float
    unmatched: int  # servo frames in the span that carried no marker (baseline steps)
    motor_intervals_ms: list[float]  # between successive motor frames on the wire
    command_intervals_ms: list[float]  # between frames carrying a new step's command
    nice: int = 0  # the runtime's niceness, as the kernel had it
    rt_priority: int = 0  # its real-time priority, as the kernel had it (0: none)
    viewer_rate: float = math.nan  # messages a second the viewer got
    viewer_cpu_percent: float = math.nan  # the viewer's process, once it is subscribed


VIEWER_READY = "subscribed"  # what the viewer's process prints at its first message


class Viewer:
    """A Foxglove viewer of every channel in a process of its own (this one runs the fakes:
    the viewer's Python must not take their GIL), counting what arrives."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.rate = math.nan  # messages a second, from its first message to its last
        self.cpu_percent = math.nan  # its process's CPU, on the same cores as the runtime's
        self._proc: subprocess.Popen[str] | None = None
        self._started_ns = 0
        self._started_cpu = 0.0

    def __enter__(self) -> Viewer:
        here = Path(__file__).resolve()
        self._proc = subprocess.Popen(
            [sys.executable, str(here), "--viewer-of", self.url],
            stdout=subprocess.PIPE,
            text=True,
        )
        stdout = self._proc.stdout
        assert stdout is not None  # stdout=PIPE
        ready, _, _ = select.select([stdout], [], [], VIEWER_TIMEOUT_S)
        if not ready or stdout.readline().strip() != VIEWER_READY:
            self.close()
            raise SystemExit(f"viewer: nothing from {self.url} in {VIEWER_TIMEOUT_S:g} s")
        self._started_ns, self._started_cpu = time.monotonic_ns(), cpu_seconds(self._proc.pid)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        if self._started_ns:
            cpu = cpu_seconds(proc.pid) - self._started_cpu
            self.cpu_percent = 100.0 * cpu / ((time.monotonic_ns() - self._started_ns) / 1e9)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=VIEWER_TIMEOUT_S)
        count, seconds = (float(x) for x in out.split()[-2:])
        self.rate = count / seconds if seconds > 0 else math.nan


def cpu_seconds(pid: int) -> float:
    """A process's user + system CPU time so far (Linux: /proc/PID/stat)."""
    stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii")
    fields = stat[stat.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def view_everything(url: str) -> None:
    """The viewer's process: subscribe to every channel, count until SIGTERM, then print
    the count and the seconds from the first message to the last."""
    stop = asyncio.Event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
    count, first, last = 0, 0.0, 0.0
    async with await FoxgloveClient.connect(url, decode=False) as client:
        await client.wait_advertised(CHANNELS)
        await client.subscribe()

        async def read() -> None:
            nonlocal count, first, last
            while True:
                await client.receive()
                last = time.monotonic()
                if count == 0:
                    first = last
                    print(VIEWER_READY, flush=True)
                count += 1

        reader = asyncio.create_task(read())
        await stop.wait()
        reader.cancel()
        await asyncio.gather(reader, return_exceptions=True)
    print(count - 1, last - first, flush=True)


def wire_intervals(
    frames: list[tuple[int, vesc_codec.Message]], span: tuple[int, int]
) -> tuple[list[float], list[float]]:
    """(ms between successive motor frames, ms between those that carry a new command).

    A motor frame is followed by its servo frame; a new command is one whose servo differs
    from the frame before it (a keepalive repeats the newest command exactly)."""
    motor: list[int] = []
    new: list[int] = []
    servo: float | None = None
    pending: int | None = None  # the motor frame whose servo frame comes next
    for t, msg in frames:
        if not span[0] <= t <= span[1]:
            continue
        if isinstance(msg, vesc_codec.SetRpm | vesc_codec.SetCurrentBrake):
            motor.append(t)
            pending = t
        elif isinstance(msg, vesc_codec.SetServoPos) and pending is not None:
            if msg.position != servo:
                new.append(pending)
            servo, pending = msg.position, None

    def gaps(stamps: list[int]) -> list[float]:
        return [(b - a) / 1e6 for a, b in itertools.pairwise(stamps)]

    return gaps(motor), gaps(new)


def match_latencies(
    writes_ns: list[int], frames: list[tuple[int, float]], ack: Ackermann, span: tuple[int, int]
) -> tuple[dict[int, int], int]:
    """Per IMU packet that a step used (its index in ``writes_ns``), the time of the first
    servo frame carrying its marker; and the servo frames in the span that carried none."""
    first: dict[int, int] = {}
    unmatched = 0
    for t_v, servo in frames:
        if not span[0] <= t_v <= span[1]:
            continue
        c = ack.curvature_from_servo(servo)
        m = round((c - MARKER_LOW) / MARKER_STEP)
        if not 0 <= m < MARKERS or abs(c - (MARKER_LOW + m * MARKER_STEP)) > MARKER_STEP / 4:
            unmatched += 1
            continue
        i = bisect.bisect_left(writes_ns, t_v) - 1  # the newest packet written before
        while i >= 0 and i % MARKERS != m:
            i -= 1
        if i < 0:
            unmatched += 1
            continue
        first.setdefault(i, t_v)
    return dict(sorted(first.items())), unmatched


def received_ns(writes_ns: list[int], samples: list[tuple[int, float]], index: int) -> int | None:
    """When the runtime read packet ``index``: the first recorded sample (host receive time,
    gyro z) at or after its write that carries its marker; None if the recording has none
    within a marker cycle (a packet the runtime dropped, or one outside the recording)."""
    t_w = writes_ns[index]
    j = bisect.bisect_left(samples, (t_w, -math.inf))
    for t_rx, gyro_z in samples[j : j + MARKERS]:
        if abs(gyro_z - marker(index)) < MARKER_STEP / 4:
            return t_rx
    return None


def legs(
    writes_ns: list[int], first: dict[int, int], samples: list[tuple[int, float]]
) -> tuple[list[float], list[float]]:
    """(written -> read by the runtime, read -> command on the VESC pty) in ms, per matched
    packet the recording holds."""
    delivery: list[float] = []
    onward: list[float] = []
    for i, t_v in first.items():
        t_rx = received_ns(writes_ns, samples, i)
        if t_rx is not None:
            delivery.append((t_rx - writes_ns[i]) / 1e6)
            onward.append((t_v - t_rx) / 1e6)
    return delivery, onward


def recorded_imu(directory: Path) -> list[tuple[int, float]]:
    """(host receive time, gyro z) of every IMU sample the runtime recorded, in time order."""
    files = sorted(directory.rglob("*.mcap"))
    return sorted(
        (r.message.t_host_ns, r.message.gyro[2])
        for r in read_records(files)
        if r.topic == schema.TOPIC_IMU and isinstance(r.message, ImuSample)
    )


def run_phase(
    seconds: float,
    model: Path,
    directory: Path,
    hog: bool,
    extra: dict[str, str],
    runtime_from: Path | None = None,
    viewer: bool = False,
    sched: Scheduling = Scheduling(),
) -> Phase:
    """One measured span; ``runtime_from``: run that checkout's runtime (PYTHONPATH);
    ``viewer``: with a viewer of every channel connected to the live view meanwhile."""
    route = load_route(BENCH.route.file) if BENCH.route.file else None
    if route is None:
        raise SystemExit("bench.yaml names no route")
    start = route.point_at(0.0)
    world = TreadmillWorld((start.x, start.y, start.heading))
    frames: list[tuple[int, vesc_codec.Message]] = []

    def on_frame(frame: Received) -> None:
        frames.append((frame.t_ns, frame.message))

    stats_path = directory / "stats.json"
    settings = {
        "controller.mode": "learned",
        "controller.model": str(model),
        # The ring holds the measured span (and the shutdown ramp): not the start-up.
        "status.latency_window": str(max(10, round(seconds * BENCH.controller.rate_hz))),
    } | extra
    hogger = None
    with WireThread(lambda: Wire(world, directory / "wire", car=BENCH.car)) as bench:
        bench.call(bench.wire.vesc.add_listener, on_frame)
        overrides = bench.wire.overrides() | settings
        args = ["--stats-json", str(stats_path)]
        # From the other checkout's directory too: ``-m`` puts the working directory first.
        env = None if runtime_from is None else {"PYTHONPATH": str(runtime_from)}
        with (
            RuntimeProcess(
                "run",
                overrides,
                args=args,
                env=env,
                cwd=runtime_from,
                nice=sched.nice,
                fifo=sched.fifo,
            ) as proc,
            contextlib.ExitStack() as watching,
        ):
            url = proc.wait_for_line(VIZ_LINE, READY_TIMEOUT_S).group("url") if viewer else None
            proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
            if viewer:
                if url is None:
                    raise SystemExit(f"--viewer: the live view did not start:\n{proc.output}")
                watcher = watching.enter_context(Viewer(url))
            if hog:
                hogger = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            time.sleep(SETTLE_S)
            t0, cpu0, niceness = time.monotonic_ns(), proc.cpu_seconds(), proc.niceness()
            rt_priority = proc.rt_priority()
            time.sleep(seconds)
            t1, cpu1 = time.monotonic_ns(), proc.cpu_seconds()
            watching.close()  # the viewer leaves before the process stops
            proc.send_signal(signal.SIGTERM)
            code = proc.wait()
            if hogger is not None:
                hogger.kill()
                hogger.wait()
            if code != 0:
                raise SystemExit(f"automata run exited {code}:\n{proc.output}")
        writes = list(world.writes_ns)
    servos = [(t, m.position) for t, m in frames if isinstance(m, vesc_codec.SetServoPos)]
    first, unmatched = match_latencies(writes, servos, Ackermann(BENCH.car), (t0, t1))
    latencies = [(t_v - writes[i]) / 1e6 for i, t_v in first.items()]
    delivery, onward = legs(writes, first, recorded_imu(Path(overrides["record.directory"])))
    motor, commands = wire_intervals(frames, (t0, t1))
    stats = json.loads(stats_path.read_text(encoding="utf-8"))
    cpu = 100.0 * (cpu1 - cpu0) / ((t1 - t0) / 1e9)
    rate, viewer_cpu = (watcher.rate, watcher.cpu_percent) if viewer else (math.nan, math.nan)
    return Phase(
        latencies_ms=latencies,
        delivery_ms=delivery,
        onward_ms=onward,
        stats=stats,
        cpu_percent=cpu,
        unmatched=unmatched,
        motor_intervals_ms=motor,
        command_intervals_ms=commands,
        nice=niceness,
        rt_priority=rt_priority,
        viewer_rate=rate,
        viewer_cpu_percent=viewer_cpu,
    )


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


PERIOD_MS = 1000.0 / BENCH.controller.rate_hz


@dataclass
class Run:
    """The phases of one runtime: quiet and beside the hog (None where not run)."""

    quiet: Phase | None
    loaded: Phase | None


def stat(phase: Phase | None, key: str) -> float:
    v = None if phase is None else phase.stats.get(key)
    return math.nan if v is None else float(v)


def rows(phase: Phase | None) -> list[tuple[str, float, bool]]:
    """(name, value, a time to show as a share of the period too) of one phase."""
    if phase is None:
        return []
    jitter = [abs(x - PERIOD_MS) for x in phase.command_intervals_ms]
    share = stat(phase, "imu_share")
    return [
        ("IMU -> command p50 (ms)", pct(phase.latencies_ms, 50), True),
        ("IMU -> command p99 (ms)", pct(phase.latencies_ms, 99), True),
        ("  written -> runtime read p50 (ms)", pct(phase.delivery_ms, 50), True),
        ("  written -> runtime read p99 (ms)", pct(phase.delivery_ms, 99), True),
        ("  runtime read -> VESC p50 (ms)", pct(phase.onward_ms, 50), True),
        ("  runtime read -> VESC p99 (ms)", pct(phase.onward_ms, 99), True),
        ("packets matched", len(phase.latencies_ms), False),
        ("frames without a marker", phase.unmatched, False),
        ("motor frame interval p50 (ms)", pct(phase.motor_intervals_ms, 50), True),
        ("motor frame interval p99 (ms)", pct(phase.motor_intervals_ms, 99), True),
        ("motor frame interval max (ms)", max(phase.motor_intervals_ms, default=math.nan), True),
        ("command period p50 (ms)", pct(phase.command_intervals_ms, 50), True),
        ("command period jitter p50 (ms)", pct(jitter, 50), True),
        ("command period jitter p99 (ms)", pct(jitter, 99), True),
        ("steps woken by the IMU (%)", 100.0 * share, False),
        ("step p50 (ms)", stat(phase, "step_p50_ms"), True),
        ("step p99 (ms)", stat(phase, "step_p99_ms"), True),
        ("jitter p50 (ms)", stat(phase, "jitter_p50_ms"), True),
        ("jitter p99 (ms)", stat(phase, "jitter_p99_ms"), True),
        ("overruns", stat(phase, "overruns"), False),
        ("timer takeovers (switches)", stat(phase, "clock_switches"), False),
        ("CPU (% of one core)", phase.cpu_percent, False),
        ("runtime niceness", phase.nice, False),
        ("runtime real-time priority", phase.rt_priority, False),
        ("viewer messages/s", phase.viewer_rate, False),
        ("viewer process CPU (%)", phase.viewer_cpu_percent, False),
    ]


def figures(run: Run, prefix: str = "") -> dict[str, float]:
    q, h = run.quiet, run.loaded
    jitter = {
        name: [abs(x - PERIOD_MS) for x in p.command_intervals_ms] if p else []
        for name, p in (("quiet", q), ("loaded", h))
    }
    values = {
        "imu_to_command_p50_ms": pct(q.latencies_ms, 50) if q else math.nan,
        "imu_to_command_p99_ms": pct(q.latencies_ms, 99) if q else math.nan,
        "imu_to_command_loaded_p50_ms": pct(h.latencies_ms, 50) if h else math.nan,
        "imu_to_command_loaded_p99_ms": pct(h.latencies_ms, 99) if h else math.nan,
        "motor_interval_p50_ms": pct(q.motor_intervals_ms, 50) if q else math.nan,
        "motor_interval_p99_ms": pct(q.motor_intervals_ms, 99) if q else math.nan,
        "command_period_jitter_p99_ms": pct(jitter["quiet"], 99),
        "command_period_jitter_loaded_p99_ms": pct(jitter["loaded"], 99),
        "imu_share": stat(q, "imu_share"),
        "imu_share_loaded": stat(h, "imu_share"),
        "step_p99_ms": stat(q, "step_p99_ms"),
        "jitter_p99_ms": stat(q, "jitter_p99_ms"),
        "jitter_loaded_p99_ms": stat(h, "jitter_p99_ms"),
        "cpu_percent": q.cpu_percent if q else math.nan,
        "imu_delivery_p99_ms": pct(q.delivery_ms, 99) if q else math.nan,
        "imu_delivery_loaded_p99_ms": pct(h.delivery_ms, 99) if h else math.nan,
        "onward_p99_ms": pct(q.onward_ms, 99) if q else math.nan,
        "onward_loaded_p99_ms": pct(h.onward_ms, 99) if h else math.nan,
    }
    return {prefix + k: values[k] for k in KEYS}


def unit_nice() -> int:
    """The ``Nice=`` of the car's systemd unit (0 if it sets none)."""
    text = UNIT.read_text(encoding="utf-8")
    found = re.search(r"^Nice=(-?\d+)\s*$", text, re.MULTILINE)
    return 0 if found is None else int(found.group(1))


def measure(
    seconds: float,
    model: Path,
    d: Path,
    hog: str,
    extra: dict[str, str],
    runtime_from: Path | None,
    viewer: bool = False,
    sched: Scheduling = Scheduling(),
) -> Run:
    def phase(name: str, loaded: bool) -> Phase:
        return run_phase(seconds, model, d / name, loaded, extra, runtime_from, viewer, sched)

    quiet = None if hog == "only" else phase("quiet", False)
    loaded = None if hog == "off" else phase("loaded", True)
    return Run(quiet, loaded)


# With --viewer: each figure with a viewer connected, as a ratio of the same without one.
RATIOS = (("step p99", "step_p99_ms"), ("jitter p99", "jitter_p99_ms"), ("CPU", "cpu_percent"))


def ratios(none: Run, viewer: Run) -> list[tuple[str, str, str, float, float]]:
    """(phase, figure, key, without a viewer, with one) for each phase both runs have."""
    out = []
    phases = (("quiet", none.quiet, viewer.quiet), ("CPU hog", none.loaded, viewer.loaded))
    for label, a, b in phases:
        if a is None or b is None:
            continue
        for name, key in RATIOS:
            if key == "cpu_percent":
                out.append((label, name, key, a.cpu_percent, b.cpu_percent))
            else:
                out.append((label, name, key, stat(a, key), stat(b, key)))
    return out


def ratio_lines(none: Run, viewer: Run) -> list[str]:
    lines = []
    for label, name, key, x, y in ratios(none, viewer):
        unit = "%" if key == "cpu_percent" else " ms"
        lines.append(
            f"  {label:8} {name:11} viewer / none = {y:.3f}{unit} / {x:.3f}{unit} = "
            f"{y / x if x else math.nan:.2f}"
        )
    return lines


def ratio_figures(none: Run, viewer: Run) -> dict[str, float]:
    out = {}
    for label, _, key, x, y in ratios(none, viewer):
        prefix = "viewer_" if label == "quiet" else "viewer_loaded_"
        base = key.removesuffix("_ms").removesuffix("_percent")
        out[prefix + key] = y
        out[f"{prefix}{base}_ratio"] = y / x if x else math.nan
    return out


def cell(value: float, timed: bool) -> str:
    if not math.isfinite(value):
        return f"{'-':>17}"
    if timed:
        return f"{value:9.3f} ({100.0 * value / PERIOD_MS:4.1f}%)"
    return f"{value:17.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="measured span per phase")
    parser.add_argument("--quick", action="store_true", help="5 s per phase (a smoke run)")
    parser.add_argument(
        "--hog",
        choices=("both", "off", "only"),
        default="both",
        help="the phase beside a busy-looping process: as well (default), not, or alone",
    )
    against = parser.add_mutually_exclusive_group()
    against.add_argument(
        "--before",
        type=Path,
        default=None,
        metavar="CHECKOUT",
        help="first run the runtime of this checkout (e.g. /work/main) and print both",
    )
    against.add_argument(
        "--viewer",
        action="store_true",
        help="run each phase with no viewer and with one subscribed to everything; the ratio",
    )
    parser.add_argument(
        "--nice",
        type=int,
        default=unit_nice(),
        metavar="N",
        help=f"the runtime's niceness (default: the unit's Nice=, {unit_nice()})",
    )
    parser.add_argument(
        "--fifo",
        type=int,
        default=None,
        metavar="PRIO",
        help="run the runtime at this SCHED_FIFO priority instead (1-99; needs root)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--viewer-of", metavar="URL", help=argparse.SUPPRESS)  # its process
    config.add_override_argument(parser)  # --set KEY=VALUE for the runtime, e.g. record.enabled
    args = parser.parse_args()
    if args.viewer_of is not None:
        asyncio.run(view_everything(args.viewer_of))
        return
    extra = {k: str(v) for k, v in config.overrides_from(args.overrides).items()}
    seconds = 5.0 if args.quick else args.seconds
    sched = Scheduling(args.nice, args.fifo)
    runs: list[tuple[str, Run]] = []
    with tempfile.TemporaryDirectory(prefix="runtime-latency-") as tmp:
        d = Path(tmp)
        model = marker_model(d / "marker.onnx")
        if args.before is not None:
            before = measure(
                seconds, model, d / "before", args.hog, extra, args.before.resolve(), False, sched
            )
            runs.append(("before", before))
        if args.viewer:
            none = measure(seconds, model, d / "none", args.hog, extra, None, False, sched)
            runs.append(("no viewer", none))
        runs.append(
            (
                "after" if args.before else "viewer" if args.viewer else "",
                measure(seconds, model, d / "after", args.hog, extra, None, args.viewer, sched),
            )
        )

    if args.json:
        out: dict[str, float] = {}
        for name, run in runs:
            out |= figures(run, "before_" if name == "before" else "")
        if args.viewer:
            out = figures(runs[0][1]) | ratio_figures(runs[0][1], runs[1][1])
        print(json.dumps({k: round(v, 3) for k, v in out.items()}))
        return
    print(
        f"automata run on the wire bench, learned mode, {seconds:g} s per phase; "
        f"times also as a share of the {PERIOD_MS:g} ms control period"
    )
    columns: list[tuple[str, Phase | None]] = []
    for name, run in runs:
        label = f"{name} " if name else ""
        if run.quiet is not None:
            columns.append((f"{label}quiet", run.quiet))
        if run.loaded is not None:
            columns.append((f"{label}CPU hog", run.loaded))
    print(f"{'':34}" + "".join(f"{title:>18}" for title, _ in columns))
    table = [rows(phase) for _, phase in columns]
    for i, (name, _, timed) in enumerate(table[0]):
        print(f"{name:<34}" + "".join(" " + cell(t[i][1], timed) for t in table))
    if args.viewer:
        print("with a viewer of every channel against none (the live view on in both):")
        print("\n".join(ratio_lines(runs[0][1], runs[1][1])))


if __name__ == "__main__":
    main()
