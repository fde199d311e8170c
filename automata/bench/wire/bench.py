"""The mocked car's wire harness: every fake device, fed by one world, and the real process.

``Wire`` starts the fakes the car's drivers talk to, each speaking the real bytes:
FakeVn100 and FakeVesc on ptys behind stable links under ``directory``, FakeHokuyo (SCIP
over TCP) on 127.0.0.1 at an ephemeral port, a PosePublisher sending LOC2 datagrams to the
runtime's localization port, and optionally a FakeJoystick. ``overrides()`` are the
``--set`` values that point ``automata/configs/bench.yaml`` at them.

All the fakes read one ``World``. Whenever a fake needs a reading (an IMU frame is due, a
GET_VALUES is answered, a scan or a pose is sent) the world is first advanced to that
instant under what the fake VESC is doing then (its motor command, including the firmware
timeout, and its newest servo position): the loop is closed on the wire, at the devices'
own rates, with nothing to schedule besides the fakes themselves.

``RuntimeProcess`` runs the real ``automata run`` (or ``collect``) as a child
(``sys.executable -m automata.cli``) with a given environment, collects its log lines and
stops it with SIGTERM. ``WireThread`` runs a ``Wire`` on an event loop of its own thread,
so plain (synchronous) code such as a pytest module can share one harness across tests.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal, Protocol, TypeVar

import numpy.typing as npt

from automata.ackermann import Ackermann
from automata.bench.wire.devices.fake_heartbeat import FakeHeartbeat
from automata.bench.wire.devices.fake_hokuyo import FakeHokuyo
from automata.bench.wire.devices.fake_joystick import FakeJoystick
from automata.bench.wire.devices.fake_vesc import TIMEOUT_S as VESC_DEFAULT_TIMEOUT_S
from automata.bench.wire.devices.fake_vesc import FakeVesc, MotorCommand, MotorState, Received
from automata.bench.wire.devices.fake_vn100 import FakeVn100
from automata.bench.wire.devices.pose_publisher import PosePublisher
from automata.config import CarConfig
from automata.runtime.status import READY_LINE
from firmware_protocol import vesc as vesc_codec

__all__ = [
    "COMMANDS_KEPT",
    "LOCALHOST",
    "READY_LINE",
    "START_TIMEOUT_S",
    "STOP_TIMEOUT_S",
    "RuntimeProcess",
    "Wire",
    "WireCommand",
    "WireThread",
    "World",
    "free_udp_port",
]

T = TypeVar("T")
Vec3 = tuple[float, float, float]

COMMANDS_KEPT: Final = 30_000  # motor commands kept in ``Wire.commands``: 10 min at 50 Hz
LOG_LINES_KEPT: Final = 20_000  # of the child's output, in ``RuntimeProcess.lines``
# How often ``RuntimeProcess.wait_for_status`` reads the status file: the child writes it at
# its status interval (1 s on the bench) and once ready, so 10 ms adds nothing that matters.
STATUS_POLL_S: Final = 0.01
# SIGTERM ramps the car down (at most SHUTDOWN_RAMP_TIMEOUT_S = 1.5 s), brakes and flushes
# the recording; a process that has not exited well after that is hung.
STOP_TIMEOUT_S: Final = 10.0
LOCALHOST: Final = "127.0.0.1"
# Plugging in every fake takes milliseconds; this only bounds a harness that cannot start.
START_TIMEOUT_S: Final = 30.0

# The runtime's log line once every required device streams (Runtime._check_ready).


class World(Protocol):
    """What the fakes read. Times are host ``time.monotonic_ns()``; calls come in time order.

    ``advance(t_ns, motor, servo)`` moves the world to ``t_ns`` under the fake VESC's motor
    command (``MotorCommand``: kind "rpm" with the ERPM, "brake", "release" ...) and newest
    servo position (0..1, None before the first); the readings then describe that instant.
    """

    def advance(self, t_ns: int, motor: MotorCommand, servo: float | None) -> None: ...

    def imu(self) -> tuple[Vec3, Vec3]:
        """(accel m/s^2, gyro rad/s) in the VN-100 body frame (x forward, y right, z down)."""
        ...

    def motor(self) -> MotorState:
        """What the VESC's GET_VALUES reports."""
        ...

    def ranges_mm(self) -> npt.ArrayLike:
        """The 1081 UST-10LX distances in mm, beam 0 at -135 deg (non-finite: no return)."""
        ...

    def pose(self) -> tuple[float, float, float]:
        """(x, y, theta) in the map frame, as the localizer would publish it."""
        ...


@dataclass(frozen=True, slots=True)
class WireCommand:
    """One motor command as the fake VESC received it, with the servo position then."""

    t_ns: int  # the fake's receive time (host monotonic)
    kind: str  # MotorCommand.kind: "rpm", "brake", "release" (timeout) ...
    erpm: float  # the SET_RPM value; 0 for any other command
    # The SET_SERVO_POS that followed it (the driver writes one behind each motor command);
    # None when none did, as after the final brakes of a session.
    servo: float | None
    speed: float  # m/s the ERPM asks for (Ackermann.speed_from_erpm); 0 unless "rpm"

    @property
    def moving(self) -> bool:
        return self.speed != 0.0


def free_udp_port(host: str = LOCALHOST) -> int:
    """A UDP port that was free a moment ago (for the runtime to bind: it cannot say 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        port: int = s.getsockname()[1]
    return port


class Wire:
    """The fake devices of one mocked car under ``directory``, all reading ``world``.

    Use in one event loop: ``await wire.start()`` ... ``await wire.close()`` (or ``async
    with``). The fakes are attributes (``imu``, ``vesc``, ``lidar``, ``poses``,
    ``joystick``, ``heartbeat``) for fault injection; ``commands`` is the motor-command log
    of the VESC wire. ``wait_until`` may be called from any other thread, ``until`` from the
    loop.
    """

    def __init__(
        self,
        world: World,
        directory: str | Path,
        *,
        car: CarConfig | None = None,
        joystick: bool = False,
        heartbeat: bool = False,
        localization_port: int | None = None,
        pose_rate_hz: float = 40.0,
        scan_hz: float = 40.0,
        vesc_firmware: vesc_codec.Firmware = (6, 2),
        vesc_timeout_s: float = VESC_DEFAULT_TIMEOUT_S,
        vesc_timeout_brake_current: float = 0.0,
        seed: int = 0,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.world = world
        self.directory = Path(directory)
        self.clock = clock
        self.ackermann = Ackermann(car or CarConfig())
        self.localization_port = localization_port or free_udp_port()
        self.imu = FakeVn100(self.directory / "vn100", self._imu_reading, seed=seed, clock=clock)
        # The app config timeout VESC Tool would set (the firmware defaults unless a fault run
        # sets them): what the fake enforces once commands stop, and reports in GET_APPCONF.
        self.vesc = FakeVesc(
            self.directory / "vesc",
            vesc_firmware,
            self._motor_state,
            timeout_s=vesc_timeout_s,
            timeout_brake_current=vesc_timeout_brake_current,
            clock=clock,
            seed=seed,
        )
        self.lidar = FakeHokuyo(self._ranges, LOCALHOST, 0, scan_hz=scan_hz, seed=seed)
        self.poses = PosePublisher(
            self._pose, (LOCALHOST, self.localization_port), pose_rate_hz, seed=seed
        )
        self.joystick = FakeJoystick(self.directory / "js0") if joystick else None
        # The runtime binds this port whether or not a fake sends to it.
        self.heartbeat_port = free_udp_port()
        self.heartbeat = (
            FakeHeartbeat((LOCALHOST, self.heartbeat_port), seed=seed) if heartbeat else None
        )
        self.commands: deque[WireCommand] = deque(maxlen=COMMANDS_KEPT)
        self.vesc.add_listener(self._on_frame)
        self._world_t_ns: int | None = None
        self._changed = threading.Condition()
        self._async_changed: asyncio.Event | None = None
        self._started = False

    # --- lifetime -------------------------------------------------------------------------

    async def start(self) -> None:
        """Plug every fake in; the car's processes can connect once this returns."""
        self.directory.mkdir(parents=True, exist_ok=True)
        self._async_changed = asyncio.Event()
        self._started = True
        await self.imu.start()
        await self.vesc.start()
        await self.lidar.start()
        await self.poses.start()
        if self.joystick is not None:
            self.joystick.open()
        if self.heartbeat is not None:
            await self.heartbeat.start()

    async def close(self) -> None:
        """Unplug everything for good."""
        if not self._started:
            return
        self._started = False
        if self.heartbeat is not None:
            await self.heartbeat.close()
        if self.joystick is not None:
            self.joystick.close()
        await self.poses.close()
        await self.lidar.close()
        await self.vesc.close()
        await self.imu.close()

    async def __aenter__(self) -> Wire:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # --- what the car's config must say ---------------------------------------------------

    def overrides(self) -> dict[str, str]:
        """``--set`` values pointing bench.yaml at these fakes (recordings under directory)."""
        out = {
            "imu.port": str(self.imu.path),
            "vesc.port": str(self.vesc.path),
            "lidar.transport": "tcp",
            "lidar.host": LOCALHOST,
            "lidar.port": str(self.lidar.port),
            "localization.bind_host": LOCALHOST,
            "localization.port": str(self.localization_port),
            "heartbeat.bind_host": LOCALHOST,
            "heartbeat.port": str(self.heartbeat_port),
            "record.directory": str(self.recordings),
        }
        # Without a fake gamepad the path names nothing, as on a car without one.
        out["joystick.device"] = str(self.directory / "js0")
        return out

    @property
    def recordings(self) -> Path:
        return self.directory / "recordings"

    # --- observing the wire ---------------------------------------------------------------

    @property
    def latest(self) -> WireCommand | None:
        """The newest motor command on the VESC wire."""
        return self.commands[-1] if self.commands else None

    def commands_since(self, t_ns: int) -> list[WireCommand]:
        """The motor commands received at or after ``t_ns``, oldest first (any thread)."""
        out = []
        with self._changed:
            for c in reversed(self.commands):
                if c.t_ns < t_ns:
                    break
                out.append(c)
        out.reverse()
        return out

    def wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Block (in another thread than the wire's loop) until ``predicate()`` holds.

        Checked after every VESC frame and world step; False after ``timeout`` seconds.
        """
        with self._changed:
            return self._changed.wait_for(predicate, timeout)

    async def until(self, predicate: Callable[[], bool], timeout: float) -> None:
        """``wait_until`` for code on the wire's own loop; raises asyncio.TimeoutError."""
        event = self._async_changed
        if event is None:
            raise RuntimeError("Wire.until before start()")

        async def check() -> None:
            while not predicate():
                event.clear()
                await event.wait()

        await asyncio.wait_for(check(), timeout)

    def _notify(self) -> None:
        with self._changed:
            self._changed.notify_all()
        if self._async_changed is not None:
            self._async_changed.set()

    # --- the world behind the fakes -------------------------------------------------------

    def _advance(self, t_ns: int) -> None:
        last = self._world_t_ns
        if last is not None and t_ns <= last:
            return  # a reading for an instant already passed: the world's present stands
        self._world_t_ns = t_ns
        self.world.advance(t_ns, self.vesc.command, self.vesc.servo)
        self._notify()

    def _imu_reading(self, t_ns: int) -> tuple[Vec3, Vec3]:
        self._advance(t_ns)
        return self.world.imu()

    def _motor_state(self, now_ns: int, command: MotorCommand) -> MotorState:
        self._advance(now_ns)
        return self.world.motor()

    def _ranges(self) -> npt.ArrayLike:
        self._advance(self.clock())
        return self.world.ranges_mm()

    def _pose(self) -> tuple[float, float, float]:
        self._advance(self.clock())
        return self.world.pose()

    def _on_frame(self, frame: Received) -> None:
        msg = frame.message
        with self._changed:  # readers of ``commands`` in other threads hold it too
            if isinstance(msg, vesc_codec.SetServoPos):
                last = self.latest
                if last is not None and last.servo is None:
                    # The driver writes the servo right behind each motor command: pair them.
                    self.commands[-1] = WireCommand(
                        last.t_ns, last.kind, last.erpm, msg.position, last.speed
                    )
            elif isinstance(msg, vesc_codec.SetRpm):
                self._record(frame.t_ns, "rpm", float(msg.erpm))
            elif isinstance(msg, vesc_codec.SetCurrentBrake):
                self._record(frame.t_ns, "brake", 0.0)
            elif isinstance(msg, vesc_codec.SetDuty | vesc_codec.SetCurrent | vesc_codec.SetPos):
                self._record(frame.t_ns, type(msg).__name__, 0.0)
        self._notify()

    def _record(self, t_ns: int, kind: str, erpm: float) -> None:
        speed = self.ackermann.speed_from_erpm(erpm) if kind == "rpm" else 0.0
        # The servo is filled in when its frame follows (None until then).
        self.commands.append(WireCommand(t_ns, kind, erpm, None, speed))


class WireThread:
    """A ``Wire`` running on its own event loop in a background thread.

    ``with WireThread(lambda: Wire(world, tmp)) as bench:`` starts it; ``bench.wire`` is the
    harness; ``bench.call(fn, *args)`` runs a plain function on the wire's loop (fault
    injection: ``bench.call(bench.wire.imu.stall)``) and ``bench.run(coro_fn)`` an async one
    (``bench.run(bench.wire.vesc.unplug)``), each returning its result.
    """

    def __init__(self, make: Callable[[], Wire]) -> None:
        self._make = make
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._wire: Wire | None = None

    @property
    def wire(self) -> Wire:
        if self._wire is None:
            raise RuntimeError("WireThread is not started")
        return self._wire

    def start(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(target=loop.run_forever, name="wire", daemon=True)
        self._thread.start()

        async def boot() -> Wire:
            wire = self._make()
            await wire.start()
            return wire

        ok = False
        try:
            self._wire = asyncio.run_coroutine_threadsafe(boot(), loop).result(START_TIMEOUT_S)
            ok = True
        finally:
            if not ok:
                self._stop_loop()

    def close(self) -> None:
        if self._loop is None:
            return
        try:
            if self._wire is not None:
                self.run(self._wire.close)
        finally:
            self._stop_loop()

    def _stop_loop(self) -> None:
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return
        loop.call_soon_threadsafe(loop.stop)
        thread.join()
        loop.run_until_complete(loop.shutdown_asyncgens())
        loop.close()
        self._loop = self._thread = self._wire = None

    def __enter__(self) -> WireThread:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def call(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` on the wire's loop; its result (or its exception) here."""

        async def invoke() -> T:
            return fn(*args)

        return self.run(invoke)

    def run(self, fn: Callable[..., Awaitable[T]], *args: Any, timeout: float = 30.0) -> T:
        """``await fn(*args)`` on the wire's loop; its result here."""
        if self._loop is None:
            raise RuntimeError("WireThread is not started")

        async def invoke() -> T:
            return await fn(*args)

        return asyncio.run_coroutine_threadsafe(invoke(), self._loop).result(timeout)


class RuntimeProcess:
    """The real ``automata run|collect`` as a child process, its output kept line by line.

    ``overrides`` become ``--set KEY=VALUE``; ``env`` is added to this process's environment
    (from which any systemd notification variables are removed first, so only ``env`` can
    supervise the child). Output (stdout and stderr, where the log goes) is read by a thread
    into ``lines``; ``wait_for_line`` waits for a pattern without polling. ``program`` is what
    the interpreter runs in place of ``-m automata.cli`` (a benchmark's profiling wrapper that
    takes the same arguments). ``nice``: the niceness to run it at (``nice -n``; negative needs
    the privilege, as systemd's ``Nice=`` has), as the car's unit runs it; ``fifo``: a
    real-time priority to run it at instead (``chrt -f``, as the unit's
    ``CPUSchedulingPolicy=fifo`` drop-in would; needs the privilege too). ``status``: the
    child writes its status as data (``--status-file``, a file of this object's own), which
    ``statuses`` reads: a bench reads the process's state there, never its log's text.
    """

    def __init__(
        self,
        command: Literal["run", "collect", "devices"],
        overrides: Mapping[str, str],
        *,
        config: str | Path = "bench",
        env: Mapping[str, str] | None = None,
        args: Sequence[str] = (),
        cwd: str | Path | None = None,
        program: Sequence[str] = ("-m", "automata.cli"),
        nice: int = 0,
        fifo: int | None = None,
        status: bool = False,
    ) -> None:
        self.argv = [sys.executable, *program, command, "--config", str(config)]
        if nice:
            self.argv = ["nice", "-n", str(nice), *self.argv]
        if fifo is not None:
            self.argv = ["chrt", "--fifo", str(fifo), *self.argv]
        for key, value in overrides.items():
            self.argv += ["--set", f"{key}={value}"]
        self.argv += list(args)
        self._status_dir: tempfile.TemporaryDirectory[str] | None = None
        self.status_path: Path | None = None
        if status and command != "devices":
            self._status_dir = tempfile.TemporaryDirectory(prefix="automata-status-")
            self.status_path = Path(self._status_dir.name) / "status.jsonl"
            self.argv += ["--status-file", str(self.status_path)]
        base = {
            k: v
            for k, v in os.environ.items()
            if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")
        }
        self.env = base | {"PYTHONUNBUFFERED": "1"} | dict(env or {})
        self.cwd = cwd
        self.lines: deque[str] = deque(maxlen=LOG_LINES_KEPT)
        self._seen = 0  # lines ever read (``lines`` forgets the oldest)
        self._proc: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._changed = threading.Condition()

    @property
    def pid(self) -> int:
        return self._process().pid

    @property
    def returncode(self) -> int | None:
        return self._process().poll()

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def cpu_seconds(self) -> float:
        """The child's user + system CPU time so far (Linux: /proc/PID/stat)."""
        fields = self._stat()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def niceness(self) -> int:
        """The child's niceness as the kernel has it (Linux: /proc/PID/stat)."""
        return int(self._stat()[16])

    def rt_priority(self) -> int:
        """The child's real-time priority as the kernel has it (0: not real-time)."""
        return int(self._stat()[37])

    def _stat(self) -> list[str]:
        stat = Path(f"/proc/{self.pid}/stat").read_text(encoding="ascii")
        return stat[stat.rindex(")") + 2 :].split()  # after the command name, which may hold ")"

    def start(self) -> RuntimeProcess:
        self._proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=self.env,
            cwd=self.cwd,
        )
        self._reader = threading.Thread(target=self._read, name="runtime-output", daemon=True)
        self._reader.start()
        return self

    def __enter__(self) -> RuntimeProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _process(self) -> subprocess.Popen[str]:
        if self._proc is None:
            raise RuntimeError("RuntimeProcess is not started")
        return self._proc

    def _read(self) -> None:
        stream = self._process().stdout
        if stream is None:  # pragma: no cover - Popen was given stdout=PIPE
            return
        for line in stream:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._seen += 1
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def mark(self) -> int:
        """A position in the output: pass it to ``wait_for_line(after=...)``."""
        with self._changed:
            return self._seen

    def wait_for_line(self, pattern: str, timeout: float, *, after: int = 0) -> re.Match[str]:
        """The first output line (from position ``after`` on) that ``pattern`` searches.

        Raises TimeoutError after ``timeout`` seconds, or once the process has exited
        without printing one; the message carries the output's tail.
        """
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for match in self._matches(regex, after):
                    return match
                remaining = deadline - time.monotonic()
                reader_done = self._reader is not None and not self._reader.is_alive()
                if remaining <= 0 or reader_done:
                    tail = "\n".join(list(self.lines)[-40:])
                    why = "exited" if reader_done else f"nothing in {timeout:g} s"
                    raise TimeoutError(f"no line matching {pattern!r} ({why}); output:\n{tail}")
                self._changed.wait(remaining)

    def _matches(self, regex: re.Pattern[str], after: int) -> Iterator[re.Match[str]]:
        first_kept = self._seen - len(self.lines)
        for line in list(self.lines)[max(0, after - first_kept) :]:
            match = regex.search(line)
            if match is not None:
                yield match

    def statuses(self, after: int = 0) -> list[dict[str, Any]]:
        """The child's status snapshots (``StatusSnapshot.to_json``) from the ``after``-th on,
        oldest first; [] before the first. Needs ``status=True``."""
        if self.status_path is None:
            raise RuntimeError("RuntimeProcess(status=True) writes the status as data")
        try:
            text = self.status_path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return []
        # Each line is written whole and flushed; a line still being written has no newline.
        lines = text.split("\n")[:-1]
        return [json.loads(line) for line in lines[after:]]

    def wait_for_status(
        self, predicate: Callable[[dict[str, Any]], bool], timeout: float, *, after: int = 0
    ) -> dict[str, Any] | None:
        """The first status snapshot (from the ``after``-th on) for which ``predicate`` holds;
        None once the child has exited without one. A file tells no one it grew: it is read
        every ``STATUS_POLL_S``. TimeoutError after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            exited = self._process().poll() is not None
            for snap in self.statuses(after):
                if predicate(snap):
                    return snap
            if exited:
                return None
            if time.monotonic() > deadline:
                tail = "\n".join(list(self.lines)[-40:])
                raise TimeoutError(f"no such status in {timeout:g} s; output:\n{tail}")
            time.sleep(STATUS_POLL_S)

    def wait_ready(self, timeout: float) -> dict[str, Any]:
        """The child's first status that says it is ready (every required device streams);
        TimeoutError after ``timeout`` seconds or once it has exited without one."""
        snap = self.wait_for_status(lambda s: bool(s["ready"]), timeout)
        if snap is None:
            tail = "\n".join(list(self.lines)[-40:])
            raise TimeoutError(f"automata exited before it was ready; output:\n{tail}")
        return snap

    def last_status_line(self) -> str:
        """The newest periodic status as the journal has it ("" before the first)."""
        periodic = [s for s in self.statuses() if s["kind"] == "interval"]
        return periodic[-1]["line"] if periodic else ""

    def status_mark(self) -> int:
        """A position in the status snapshots: pass it to ``statuses(after=...)``."""
        return len(self.statuses()) if self.status_path is not None else 0

    def send_signal(self, sig: int) -> None:
        self._process().send_signal(sig)

    def terminate(self, timeout: float = STOP_TIMEOUT_S) -> int:
        """SIGTERM, then the exit status; a child still running after ``timeout`` is killed
        and TimeoutError raised."""
        proc = self._process()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        return self.wait(timeout)

    def wait(self, timeout: float = STOP_TIMEOUT_S) -> int:
        """The exit status once the child exits; killed and TimeoutError after ``timeout``."""
        proc = self._process()
        try:
            code = proc.wait(timeout)
        except subprocess.TimeoutExpired as e:
            proc.kill()
            proc.wait()
            raise TimeoutError(f"automata did not exit within {timeout:g} s") from e
        if self._reader is not None:
            self._reader.join(timeout)
        return code

    def close(self) -> None:
        """Make sure the child is gone (SIGTERM, then SIGKILL) and its pipe closed."""
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            with contextlib.suppress(TimeoutError):
                self.terminate()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if self._reader is not None:
            self._reader.join(STOP_TIMEOUT_S)
        if proc.stdout is not None:
            proc.stdout.close()
        if self._status_dir is not None:
            self._status_dir.cleanup()
            self._status_dir = None
