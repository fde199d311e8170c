"""The car's configuration: YAML into frozen dataclasses.

Every field has a default, so a config file states only what differs. Unknown keys, wrong
types, out-of-range values, bad choices and missing files are errors that name the key path
(``controller.rate_hz``) and what is allowed; every problem in a file is reported at once.
Relative paths resolve against the directory of the config file.

Overrides (the bench passes its pty paths this way) name a key by its dotted path::

    load("bench.yaml", overrides={"imu.port": "/dev/pts/5", "vesc.baud": "230400"})
    automata check-config bench.yaml --set imu.port=/dev/pts/5

A string override for a non-string key is read as a YAML value (``"230400"`` -> 230400,
``"false"`` -> False, ``"null"`` -> None, ``"[a, b]"`` -> a list); relative paths in overrides
resolve against the current directory, where the command was typed.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import re
import types
import typing
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import yaml

from automata.model_contract import IMU_WINDOW_RATE_HZ
from automata.udp_sources import is_loopback, parse_address
from firmware_protocol import vn100

SHIPPED_DIR = Path(__file__).resolve().parent / "configs"
"""Where the shipped configs live (``ut_automata.yaml``, ``bench.yaml``)."""


@dataclass(frozen=True, slots=True)
class Problem:
    """One thing wrong with a config: the dotted key path ("" = the whole file) and why."""

    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.key}: {self.message}" if self.key else self.message


class ConfigError(ValueError):
    """A config that cannot be used; each problem names its key path and the rule."""

    def __init__(self, problems: Sequence[Problem], source: Path | None = None) -> None:
        self.problems = tuple(problems)
        self.source = source
        where = f"{source}: " if source is not None else ""
        if len(self.problems) == 1:
            text = f"{where}{self.problems[0]}"
        else:
            lines = "\n".join(f"  {p}" for p in self.problems)
            text = f"{where}{len(self.problems)} problems:\n{lines}"
        super().__init__(text)

    @property
    def keys(self) -> tuple[str, ...]:
        """The key paths of the problems, in the order found."""
        return tuple(p.key for p in self.problems)


def _num(default: float | None, lo: float | None = None, hi: float | None = None) -> Any:
    return field(default=default, metadata={"min": lo, "max": hi})


def _choice(default: float, choices: Iterable[float]) -> Any:
    return field(default=default, metadata={"choices": tuple(choices)})


def _text(default: str) -> Any:
    return field(default=default, metadata={"nonempty": True})


# A path that must name an existing file (checked at load, so check-config catches it).
_MUST_EXIST: Mapping[str, object] = {"must_exist": True}


# Where the sensor answers out of the box (the UST-10LX's factory address).
_LIDAR_DEFAULT_HOST = "192.168.0.10"

# What the VN-100's registers accept, as its codec states them (PROTOCOLS.md: the baud rate
# register 5, the ASCII output rate register 7; binary output is 800 Hz / a whole divisor).
_VN100_BAUDS = tuple(sorted(vn100.BAUD_RATES))
_VN100_ASCII_RATES = tuple(sorted(vn100.ASCII_OUTPUT_RATES_HZ))


@dataclass(frozen=True, slots=True)
class ImuConfig:
    """The VN-100 on a serial port."""

    port: str = _text("/dev/vn100")
    baud: int = _choice(115200, _VN100_BAUDS)
    rate_hz: int = _num(200, 1, 400)
    # binary: the driver configures binary output 1 (TimeStartup+AngularRate+Accel);
    # ascii: read VNYMR as the sensor streams it, for units that cannot be configured.
    mode: Literal["binary", "ascii"] = "binary"
    required: bool = True


# Below this the VESC firmware's 1000 ms timeout could fire between two commands after a
# couple of lost frames (DESIGN.md: ">= 20 Hz while running"); vesc.command_rate_hz's floor.
MIN_COMMAND_RATE_HZ: Final = 20.0


@dataclass(frozen=True, slots=True)
class VescConfig:
    """The VESC motor controller on a serial port (USB-CDC)."""

    port: str = _text("/dev/vesc")
    baud: int = _num(115200, 9600, 2000000)
    # The keepalive: the newest command again once none went out for 1/command_rate_hz, which
    # feeds the firmware's 1000 ms watchdog (MIN_COMMAND_RATE_HZ) when the loop is late. Under
    # the control rate it repeats nothing while the loop keeps time (see ``warnings``).
    command_rate_hz: float = _num(25.0, MIN_COMMAND_RATE_HZ, 1000.0)
    poll_rate_hz: float = _num(50.0, 1.0, 1000.0)
    brake_current_a: float = _num(20.0, 0.0, 100.0)
    required: bool = True


@dataclass(frozen=True, slots=True)
class LidarConfig:
    """The Hokuyo UST-10LX (SCIP 2.0)."""

    transport: Literal["tcp", "udp"] = "tcp"
    host: str = _text(_LIDAR_DEFAULT_HOST)  # tcp: the sensor's address
    port: int = _num(10940, 1, 65535)  # tcp: the sensor's port; udp: the local port to bind
    # udp: where the relay's datagrams arrive. Loopback by default, like the localization
    # input: bound elsewhere, anything on that network can send the car its obstacles.
    bind_host: str = _text("127.0.0.1")
    allow_sources: tuple[str, ...] = ()  # udp: relay addresses accepted; empty: any source
    first_step: int = _num(0, 0, 1080)
    last_step: int = _num(1080, 0, 1080)
    cluster: int = _num(1, 1, 99)
    # Where the sensor sits in the car's base frame (m ahead of the rear axle).
    mount_x: float = _num(0.2, -1.0, 1.0)
    required: bool = True
    # tcp only: "ip:port" to send a copy of every scan to, one SCIP MD block per datagram,
    # for ``automata.bridges.udp_scan`` to publish on ROS's /scan (the runtime owns the sensor
    # and ENML reads its scans). "" (default): no copy. An IP, not a name: a send must never
    # wait for a resolver. Loopback is the intended target (the bridge runs on this computer).
    republish: str = ""

    @property
    def republish_target(self) -> tuple[str, int] | None:
        """``republish`` as (ip, port), None when off (call on a validated config)."""
        if not self.republish:
            return None
        host, _, port = self.republish.rpartition(":")
        return host.strip("[]"), int(port)

    @property
    def topology(self) -> str:
        """Who owns the sensor (README, "The LiDAR: who owns it"): ``runtime`` (SCIP over
        TCP, ROS gets no scans), ``runtime-shares`` (TCP, every scan republished to ROS),
        ``ros`` (urg_node owns it; its scans arrive over UDP)."""
        if self.transport == "udp":
            return "ros"
        return "runtime-shares" if self.republish else "runtime"


@dataclass(frozen=True, slots=True)
class LocalizationConfig:
    """Where LOC2 pose datagrams arrive."""

    # The localizer runs on the same computer: listen on loopback only by default.
    bind_host: str = _text("127.0.0.1")
    port: int = _num(5005, 1, 65535)
    allow_sources: tuple[str, ...] = ()  # empty: any source address
    # How a pose's age is judged. stamp: by the LOC2 stamp (UNIX seconds of the pose) against
    # this computer's clock, so a localizer that lags is stale even though its datagrams come
    # on time; it needs the sender on this computer's clock. arrival: by when the datagram
    # arrived. auto: stamp when bind_host is loopback (the bridge runs here), else arrival.
    age_from: Literal["auto", "stamp", "arrival"] = "auto"
    required: bool = True

    @property
    def ages_by_stamp(self) -> bool:
        """True when a pose's age is judged by its stamp (``age_from`` resolved)."""
        if self.age_from == "auto":
            return is_loopback(self.bind_host)
        return self.age_from == "stamp"


@dataclass(frozen=True, slots=True)
class HeartbeatConfig:
    """Where OPHB operator heartbeats arrive (sent by ``python -m automata.bridges.heartbeat``)."""

    # Loopback only by default. A laptop on the car's network needs the car's address (or
    # 0.0.0.0) here and its own address in allow_sources: anyone else could hold the deadman.
    bind_host: str = _text("127.0.0.1")
    port: int = _num(5006, 1, 65535)
    allow_sources: tuple[str, ...] = ()  # empty: any sender (allowed on loopback only)


@dataclass(frozen=True, slots=True)
class JoystickConfig:
    """The operator's gamepad on the Linux joystick API."""

    # Defaults: a Logitech F710 in XInput mode on the Linux joystick API.
    device: str = _text("/dev/input/js0")
    throttle_axis: int = _num(1, 0, 31)  # left stick vertical; up is negative on the wire
    steering_axis: int = _num(3, 0, 31)  # right stick horizontal; right is positive
    invert_throttle: bool = True
    invert_steering: bool = True
    deadman_button: int = _num(4, 0, 31)  # LB: hold to let the car drive itself
    estop_button: int = _num(1, 0, 31)  # B
    teleop_max_speed: float = _num(3.0, 0.0, 10.0)  # m/s at full throttle in collect mode
    required: bool = False


@dataclass(frozen=True, slots=True)
class CarConfig:
    """The UT Automata car's constants (PROTOCOLS.md, current era)."""

    wheelbase: float = _num(0.324, 0.05, 2.0)
    length: float = _num(0.535, 0.05, 3.0)
    width: float = _num(0.281, 0.05, 2.0)
    rear_overhang: float = _num(0.1055, 0.0, 1.0)  # rear axle to the rear bumper
    # ERPM = gain * v + offset. The gain's sign is the motor's direction (must not be 0).
    speed_to_erpm_gain: float = _num(5356.0, -100000.0, 100000.0)
    speed_to_erpm_offset: float = _num(180.0, -10000.0, 10000.0)
    # servo = gain * steering angle (rad) + offset; must not be 0.
    steering_angle_to_servo_gain: float = _num(-0.9015, -10.0, 10.0)
    steering_angle_to_servo_offset: float = _num(0.5, 0.0, 1.0)
    servo_min: float = _num(0.05, 0.0, 1.0)
    servo_max: float = _num(0.95, 0.0, 1.0)
    erpm_limit: float = _num(53740.0, 1.0, 200000.0)
    max_speed: float = _num(3.0, 0.0, 15.0)
    max_accel: float = _num(6.0, 0.1, 50.0)
    max_decel: float = _num(6.0, 0.1, 50.0)
    # 1/m: the planner's arcs (the desired motion) and the joystick's full stick span +-this.
    max_curvature: float = _num(1.35, 0.01, 10.0)
    # 1/m: what may be commanded, the IKD model's correction included (None: all the servo
    # clamp can steer). Above max_curvature on purpose: where the ground understeers, the model
    # must steer more than the plan asks to turn the plan's curvature.
    max_command_curvature: float | None = _num(None, 0.01, 10.0)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """The autonomous control step (`automata run`)."""

    mode: Literal["baseline", "ablation", "learned"] = "baseline"
    # The ONNX file; required for ablation and learned.
    model: Path | None = field(default=None, metadata=_MUST_EXIST)
    rate_hz: float = _num(40.0, 1.0, 200.0)
    target_speed: float = _num(2.0, 0.0, 15.0)
    carrot_distance: float = _num(1.0, 0.1, 10.0)
    samples: int = _num(100, 3, 2000)
    obstacle_margin: float = _num(0.05, 0.0, 1.0)  # m added around the footprint
    stop_margin: float = _num(0.3, 0.0, 5.0)  # m kept free ahead when stopping for an obstacle
    # An ensemble model (automata train --ensemble K) says how sure it is: u, in units of its
    # own validation calibration (1: its members' spread at the validation 95th percentile, or
    # an IMU window at the edge of the training range). The baseline's weight in the command
    # rises from 0 at uncertainty_low to 1 at uncertainty_high; a plain model ignores these.
    uncertainty_low: float = _num(1.5, 0.0, 100.0)
    uncertainty_high: float = _num(3.0, 0.01, 100.0)
    # s: the shortest swing of that weight from 0 to 1 (a blend, not a jump).
    uncertainty_blend_time: float = _num(0.2, 0.2, 10.0)
    # The IMU score that counts as the edge of the known data (half-ranges of the training
    # split's window features); null: the model's own (its training split's largest, ~1).
    imu_z_max: float | None = _num(None, 0.1, 1000.0)
    # A model whose metadata holds its training inputs' (v, |c|) histogram (automata train
    # writes it): a desired motion in a cell with fewer samples than this, or beyond the
    # grid, is outside what the model knows, so its command glides to the baseline's (as an
    # uncertain ensemble's, uncertainty_blend_time) and the step is counted. 0: no check, the
    # default: the plan asks for motions the car never achieves (its top speed less the drag,
    # the sharpest arcs at speed), where a model trained on fast data still holds the pace
    # and fails fewer turns than the baseline it would glide to (benchmarks/speed_bias.py;
    # README, "Train a model").
    coverage_min_samples: int = _num(0, 0, 1_000_000)


@dataclass(frozen=True, slots=True)
class CollectConfig:
    """Data collection (`automata collect`): who drives, and the random driver's ranges."""

    # joystick: the operator drives (the paper); random: the random driver picks (v, c)
    # itself, stopped by a collision check of its arc against the LiDAR and kept inside the
    # geofence; route: the baseline follows route.file while the collector varies its target
    # speed and perturbs its curvature. The automatic drives still need the deadman held.
    drive: Literal["joystick", "random", "route"] = "joystick"
    speed_min: float = _num(0.0, 0.0, 15.0)  # m/s; the paper drove v in [0, 3]
    speed_max: float = _num(3.0, 0.0, 15.0)
    curvature_max: float = _num(1.35, 0.0, 10.0)  # 1/m; c in [-max, max], the paper's 1.35
    hold_min: float = _num(0.5, 0.05, 60.0)  # s a random (v, c) is held, drawn uniformly
    hold_max: float = _num(2.0, 0.05, 60.0)
    seed: int | None = _num(None, 0, 2**63 - 1)  # None: a fresh seed, logged at start
    # route: 1/m added to the planner's curvature, drawn uniformly in [-p, p] every hold and
    # shrunk (or dropped) whenever the perturbed arc's free path is too short to stop in.
    curvature_perturbation: float = _num(0.5, 0.0, 10.0)
    # route: the share of holds whose target speed is speed_max instead of a uniform draw, on
    # the planner's own line (no curvature offset), so the top of the range is driven on every
    # straight the free path allows (0: uniform draws only). On the bench's backyard 0.5
    # gives a median command of 1.18 m/s against 0.85 and 3.5x the samples at 2-2.4 m/s, and
    # the model trained on it holds the plan's pace (benchmarks/speed_bias.py, README).
    speed_top_share: float = _num(0.5, 0.0, 1.0)
    # route: m/s added to the planner's speed, drawn uniformly in [-p, p] every hold; a
    # faster command is lowered to what the commanded arc's free path stops from, as the
    # planner's own is. 0: none.
    speed_perturbation: float = _num(0.0, 0.0, 5.0)
    # random: how far from the route (route.file) the car may go, m; null: no such fence.
    # route: an offset pushing the car further out is dropped geofence_margin short of it.
    geofence_m: float | None = _num(2.0, 0.05, 1000.0)
    # random: a fence polygon [[x, y], ...] in the map frame (m, at least 3 corners); empty:
    # none. With geofence_m as well, the car keeps inside both.
    geofence_polygon: tuple[tuple[float, float], ...] = ()
    # random: within this many m of a fence and heading out, the car steers back towards the
    # route (or into the polygon) until it is twice as far inside again.
    geofence_margin: float = _num(0.8, 0.01, 100.0)
    # random, route: s from a brake command to the car braking at car.max_decel (the
    # command latency plus the motor's response). The collectors' stops allow for the
    # distance driven meanwhile; the bench car's is 0.09 s + a 0.2 s motor lag.
    reaction_time: float = _num(0.3, 0.0, 5.0)


@dataclass(frozen=True, slots=True)
class RouteConfig:
    """The route to follow in `automata run`."""

    # The route YAML (nodes + lap); None: no route, so no autonomous driving.
    file: Path | None = field(default=None, metadata=_MUST_EXIST)
    search_window: float = _num(3.0, 0.1, 100.0)  # m ahead of the last progress for rho(x)


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """The safety supervisor: the maximum age of each input, and the deadman."""

    imu_max_age: float = _num(0.020, 0.001, 10.0)  # s
    localization_max_age: float = _num(0.250, 0.001, 10.0)
    lidar_max_age: float = _num(0.150, 0.001, 10.0)
    # Stop when more than this share of the beams that see where the car would go before it
    # could stop fail (error codes: mud, tape, a wet window). 1.0 turns the check off.
    lidar_blind_fraction: float = _num(0.5, 0.05, 1.0)
    vesc_max_age: float = _num(0.250, 0.001, 10.0)
    # Bench only: let the car drive without an operator holding the deadman button.
    require_deadman: bool = True
    # s: the deadman counts only while its operator link proved itself alive this recently.
    # The heartbeat proves itself with every datagram (five periods at the sender's 20 Hz);
    # a js gamepad reports changes only and cannot (check-config says so).
    joystick_max_age: float = _num(0.25, 0.01, 5.0)
    # Whose deadman arms the car: joystick (the gamepad's button) or heartbeat (the OPHB
    # sender's flag). E-stops latch from either link.
    deadman_link: Literal["joystick", "heartbeat"] = "joystick"


@dataclass(frozen=True, slots=True)
class RecordConfig:
    """The MCAP recorder."""

    enabled: bool = True
    directory: Path = Path("/var/lib/automata/recordings")
    rotate_megabytes: float = _num(512.0, 1.0, 1e6)
    rotate_seconds: float = _num(600.0, 1.0, 1e6)


@dataclass(frozen=True, slots=True)
class StatusConfig:
    """The status line and the control-loop measurements it shows."""

    interval: float = _num(1.0, 0.1, 3600.0)  # s between status lines
    # Control steps over which step latency p50/p99 are computed (400 = 10 s at 40 Hz).
    latency_window: int = _num(400, 10, 1_000_000)


# A floor on every live-view rate: a rate of 0 would never send (``viz.enabled`` turns the
# view off); one message in ten seconds is the slowest rate that still shows a topic live.
_VIZ_MIN_HZ: Final = 0.1


@dataclass(frozen=True, slots=True)
class VizConfig:
    """The live view: a Foxglove WebSocket server in `automata run` and `automata collect`."""

    enabled: bool = False
    # Loopback: watch from a laptop through an ssh tunnel (README). Any other address lets
    # anyone on the car's network connect and watch what the car sees and where it is, and
    # add to its CPU load with every viewer (the view is read-only: nobody can publish).
    host: str = _text("127.0.0.1")
    port: int = _num(8765, 0, 65535)  # 0: any free port, logged at start (the bench, tests)
    # The most messages a second a viewer gets of a topic (its views included: /pose gives
    # /tf and /pose/map); what comes faster is skipped and counted, never queued.
    scan_hz: float = _num(10.0, _VIZ_MIN_HZ, 1000.0)  # plenty for a person
    imu_hz: float = _num(50.0, _VIZ_MIN_HZ, 1000.0)
    max_hz: float = _num(40.0, _VIZ_MIN_HZ, 1000.0)  # every other topic
    # Messages the SDK holds per viewer before it drops that viewer's oldest (its
    # message_backlog_size): 1024 is about 2 s of every topic at the rates above. At least
    # one send of every channel, which the view hands over at once after a control step.
    backlog: int = _num(1024, 32, 1_000_000)


@dataclass(frozen=True, slots=True)
class Config:
    """The whole configuration; ``source`` is the file it came from (not a key)."""

    imu: ImuConfig = ImuConfig()
    vesc: VescConfig = VescConfig()
    lidar: LidarConfig = LidarConfig()
    localization: LocalizationConfig = LocalizationConfig()
    joystick: JoystickConfig = JoystickConfig()
    heartbeat: HeartbeatConfig = HeartbeatConfig()
    car: CarConfig = CarConfig()
    controller: ControllerConfig = ControllerConfig()
    collect: CollectConfig = CollectConfig()
    route: RouteConfig = RouteConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    record: RecordConfig = RecordConfig()
    status: StatusConfig = StatusConfig()
    viz: VizConfig = VizConfig()
    source: Path | None = field(default=None, metadata={"internal": True})


def shipped(name: str) -> Path:
    """The path of a shipped config by name: ``shipped("bench")`` -> .../configs/bench.yaml."""
    return SHIPPED_DIR / (name if name.endswith(".yaml") else f"{name}.yaml")


def locate(name: str | Path) -> Path:
    """A config path as given, or a shipped config when the name matches one and no file does."""
    path = Path(name)
    if not path.exists() and "/" not in str(name) and shipped(str(name)).is_file():
        return shipped(str(name))
    return path


def load(path: str | Path, overrides: Mapping[str, object] | None = None) -> Config:
    """Read, validate and resolve a config file, then apply ``overrides`` (dotted keys)."""
    path = Path(path).expanduser()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError([Problem("", f"cannot read: {e.strerror}")], path) from e
    try:
        raw = yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as e:
        raise ConfigError([Problem("", f"not valid YAML: {e}")], path) from e
    source = path.resolve()
    try:
        cfg = from_dict({} if raw is None else raw, source.parent, overrides)
    except ConfigError as e:
        raise ConfigError(e.problems, path) from None
    return dataclasses.replace(cfg, source=source)


def from_dict(
    raw: object, base_dir: Path | None = None, overrides: Mapping[str, object] | None = None
) -> Config:
    """Build a Config from plain data (as YAML gives it); paths resolve against ``base_dir``."""
    ctx = _Context(base_dir or Path.cwd())
    if overrides:
        raw = _merge_overrides(raw, overrides, ctx)
    cfg: Config = _build(Config, raw, "", ctx)
    if not ctx.problems:
        _check_cross_fields(cfg, ctx)
    if ctx.problems:
        raise ConfigError(ctx.problems)
    return cfg


# --- what a command needs beyond a valid file, and configs derived from a valid one -------

# A config without a route is valid (`automata collect` with the joystick drives none, and
# collect.drive 'route' without one is refused at load): what follows a route asks for it
# here, so the rule and its message exist once.
ROUTE_REQUIRED = "required to drive autonomously (the route to follow)"


def imu_divisor(cfg: Config) -> int:
    """IMU packets per control period: the IMU clocks the control step (5 at 200 Hz for 40 Hz).

    Whole by the check that loads a config (``imu.rate_hz`` a multiple of
    ``controller.rate_hz``)."""
    return round(cfg.imu.rate_hz / cfg.controller.rate_hz)


def route_file(cfg: Config) -> Path:
    """``route.file``; a ConfigError naming the key when the config has none."""
    if cfg.route.file is None:
        raise ConfigError([Problem("route.file", ROUTE_REQUIRED)], cfg.source)
    return cfg.route.file


def with_target_speed(cfg: Config, speed: float) -> Config:
    """The config with another ``controller.target_speed`` (the experiment sweeps it), held to
    that key's range as a loaded value is: a ConfigError naming the key when outside it."""
    key = "controller.target_speed"
    try:
        value = _convert_number(float, speed, _fields(ControllerConfig)["target_speed"].metadata)
    except _Invalid as e:
        raise ConfigError([Problem(key, str(e))], cfg.source) from None
    return dataclasses.replace(
        cfg, controller=dataclasses.replace(cfg.controller, target_speed=value)
    )


# --- warnings: a config that can be used, but weakens the safety case ---------------------


@dataclass(frozen=True, slots=True)
class UdpInput:
    """An input that listens for datagrams: where it binds and whom it accepts, with the keys
    that set them (for the warning's key path)."""

    bind_key: str  # e.g. "localization.bind_host"
    bind_host: str
    allow_key: str  # e.g. "localization.allow_sources"
    allow_sources: tuple[str, ...] = ()

    @classmethod
    def of(cls, section: str, cfg: Any) -> UdpInput:
        """The input of a config section with ``bind_host`` and ``allow_sources`` keys."""
        return cls(
            f"{section}.bind_host", cfg.bind_host, f"{section}.allow_sources", cfg.allow_sources
        )


def udp_inputs(cfg: Config) -> tuple[UdpInput, ...]:
    """Every input of ``cfg`` that binds a UDP socket; a new datagram input adds one line."""
    inputs = [UdpInput.of("localization", cfg.localization)]
    if cfg.lidar.transport == "udp":
        inputs.append(UdpInput.of("lidar", cfg.lidar))
    inputs.append(UdpInput.of("heartbeat", cfg.heartbeat))  # always bound (operator link)
    return tuple(inputs)


def off_loopback_warnings(inputs: Iterable[UdpInput]) -> list[Problem]:
    """One warning per input bound to an address other hosts can reach."""
    out = []
    for i in inputs:
        if is_loopback(i.bind_host):
            continue
        if i.allow_sources:
            who = f"only {i.allow_key} ({', '.join(i.allow_sources)}) are accepted"
            why = "but a source address is easy to forge on a shared network"
        else:
            who = f"{i.allow_key} is empty, so any host on that network"
            why = "can send this input (list the sender there, or bind 127.0.0.1)"
        out.append(Problem(i.bind_key, f"{i.bind_host!r} is not loopback: {who} {why}"))
    return out


def warnings(cfg: Config) -> tuple[Problem, ...]:
    """What `check-config` warns about (and `automata run` logs): allowed, but worth a look."""
    out = off_loopback_warnings(udp_inputs(cfg))
    loc = cfg.localization
    loopback = is_loopback(loc.bind_host)
    if loc.age_from == "arrival" and loopback:
        out.append(
            Problem(
                "localization.age_from",
                "'arrival' with a loopback bind: a localizer that lags still looks fresh "
                "while its datagrams arrive on time (auto judges by the pose's stamp here)",
            )
        )
    if loc.age_from == "stamp" and not loopback:
        out.append(
            Problem(
                "localization.age_from",
                f"'stamp' with localization.bind_host {loc.bind_host!r}: the sender's clock "
                "must agree with this computer's (NTP or PTP), or every pose is stale or "
                "from the future",
            )
        )
    target = cfg.lidar.republish_target
    if target is not None and not is_loopback(target[0]):
        out.append(
            Problem(
                "lidar.republish",
                f"{target[0]} is not loopback: every scan goes onto that network (the bridge "
                "is meant to run on this computer)",
            )
        )
    viz = cfg.viz
    if viz.enabled and not is_loopback(viz.host):
        out.append(
            Problem(
                "viz.host",
                f"{viz.host!r} is not loopback: anyone on that network can open the live view "
                "and watch the car (read-only), and every viewer adds to the car's CPU load "
                "(watch through an ssh tunnel to 127.0.0.1 instead)",
            )
        )
    if cfg.vesc.command_rate_hz > cfg.controller.rate_hz:
        out.append(
            Problem(
                "vesc.command_rate_hz",
                f"{cfg.vesc.command_rate_hz:g} Hz is over controller.rate_hz "
                f"{cfg.controller.rate_hz:g}: the keepalive repeats every command before the "
                "next step writes its own (twice the frames, nothing gained); at or under the "
                "control rate it fires only when the loop is late",
            )
        )
    out.extend(operator_link_warnings(cfg))
    out.extend(collect_warnings(cfg))
    return tuple(out)


def _republish_problem(lidar: LidarConfig) -> str:
    """Why ``lidar.republish`` cannot be used ("" when it can)."""
    if lidar.transport != "tcp":
        return (
            "needs lidar.transport 'tcp': with 'udp' ROS owns the sensor and already has "
            "its scans (README, 'The LiDAR: who owns it')"
        )
    host, sep, port = lidar.republish.rpartition(":")
    if not sep or not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"{lidar.republish!r} is not 'ip:port' with a port in 1..65535"
    try:
        parse_address(host.strip("[]"))
    except ValueError:
        return (
            f"{host!r} is not an IP address (a name would make each send wait for a "
            "resolver; loopback is 127.0.0.1)"
        )
    return ""


def to_dict(cfg: object) -> dict[str, Any]:
    """Plain data of a config (for printing and for the recording's metadata)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        if f.metadata.get("internal"):
            continue
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, Path):
            out[f.name] = str(value)
        elif isinstance(value, tuple):
            out[f.name] = [list(v) if isinstance(v, tuple) else v for v in value]
        else:
            out[f.name] = value
    return out


def to_yaml(cfg: Config) -> str:
    """The resolved config as YAML, in schema order."""
    return yaml.safe_dump(to_dict(cfg), sort_keys=False, default_flow_style=False)


# --- overrides from the command line ----------------------------------------------------

_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


def parse_override(text: str) -> tuple[str, str]:
    """``"imu.port=/dev/pts/5"`` -> ``("imu.port", "/dev/pts/5")``; an argparse ``type``."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not _KEY_RE.fullmatch(key):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected KEY=VALUE with a dotted key, e.g. imu.port=/dev/pts/5"
        )
    return key, value


def add_override_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--set KEY=VALUE`` (repeatable) to a command; read it with `overrides_from`."""
    parser.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        type=parse_override,
        default=[],
        help="override a config key, e.g. --set imu.port=/dev/pts/5 (repeatable)",
    )


def overrides_from(pairs: Iterable[tuple[str, str]]) -> dict[str, object]:
    """The overrides mapping from parsed ``--set`` pairs; a later pair wins."""
    return dict(pairs)


# --- the loader ---------------------------------------------------------------------------


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    # Only the mapping's own keys: a key that overrides one merged in with `<<` is fine.
    seen: set[object] = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node)
        if isinstance(key, Hashable):
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
    loader.flatten_mapping(node)
    return loader.construct_mapping(node)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


@dataclass(slots=True)
class _Context:
    base_dir: Path
    problems: list[Problem] = field(default_factory=list)

    def report(self, key: str, message: str) -> None:
        self.problems.append(Problem(key, message))


class _OverrideSection(dict[str, Any]):
    """A section that exists only because an override named a key inside it."""


@dataclass(frozen=True, slots=True)
class _Override:
    """A value set by an override rather than the file (converted with the cwd as base)."""

    value: object


class _Invalid(Exception):
    """A leaf value that cannot be used (caught by `_build`, which records the key)."""


def _join(prefix: str, name: object) -> str:
    return f"{prefix}.{name}" if prefix else str(name)


def _suggestion(word: str, allowed: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(allowed), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _describe(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, int | float):
        return f"{value!r} (a number)"
    if isinstance(value, str):
        return f"{value!r} (a string)"
    if isinstance(value, list | tuple):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def _fields(cls: type) -> dict[str, dataclasses.Field[Any]]:
    return {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}


def _merge_overrides(raw: object, overrides: Mapping[str, object], ctx: _Context) -> object:
    merged = _copy_tree(raw)
    for key, value in overrides.items():
        if not isinstance(key, str) or not _KEY_RE.fullmatch(key):
            ctx.report(str(key), "not a dotted key path (override keys look like imu.port)")
            continue
        node = merged
        *parents, leaf = key.split(".")
        for part in parents:
            if not isinstance(node, dict):
                break
            child = node.get(part)
            if child is None:
                child = node[part] = _OverrideSection()
            node = child
        if isinstance(node, dict):
            node[leaf] = _Override(value)
        # Otherwise the file itself has a non-mapping where a section belongs: that is
        # reported by _build, and this override has nothing to land in.
    return merged


def _copy_tree(raw: object) -> object:
    if isinstance(raw, dict):
        return {k: _copy_tree(v) for k, v in raw.items()}
    return raw


def _build(cls: type, raw: object, prefix: str, ctx: _Context) -> Any:
    fields = _fields(cls)
    allowed = ", ".join(fields)
    if raw is None:
        raw = {}  # a section with every line commented out: all defaults
    if not isinstance(raw, dict):
        where = "must be" if prefix else "the top level must be"
        ctx.report(prefix, f"{where} a mapping of keys ({allowed}), got {_describe(raw)}")
        return cls()
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in raw.items():
        key = _join(prefix, name)
        if not isinstance(name, str) or name not in fields:
            by_override = isinstance(value, _Override | _OverrideSection)
            origin = " (set by an override)" if by_override else ""
            ctx.report(
                key,
                f"unknown key{origin}{_suggestion(str(name), fields)} (allowed here: {allowed})",
            )
            continue
        try:
            values[name] = _convert(hints[name], value, key, fields[name].metadata, ctx)
        except _Invalid as e:
            ctx.report(key, str(e))
    return cls(**values)


def _is_text_type(tp: Any) -> bool:
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return len(inner) == 1 and _is_text_type(inner[0])
    if typing.get_origin(tp) is Literal:
        return all(isinstance(a, str) for a in args)
    return tp in (str, Path)


def _from_override(tp: Any, value: object) -> object:
    if not isinstance(value, str):
        return value
    optional = typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in (
        typing.get_args(tp)
    )
    if optional and value.strip() in ("null", "~"):
        return None
    if _is_text_type(tp):
        return value
    try:
        return yaml.safe_load(value)
    except yaml.YAMLError as e:
        raise _Invalid(f"override value {value!r} is not a valid YAML value: {e}") from e


def _convert(tp: Any, value: object, key: str, meta: Any, ctx: _Context) -> Any:
    if isinstance(value, _Override):
        if dataclasses.is_dataclass(tp):
            raise _Invalid(f"an override must name one key inside the section (e.g. {key}.port)")
        value = _from_override(tp, value.value)
        return _convert(tp, value, key, meta, _Context(Path.cwd(), ctx.problems))
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key, ctx)  # type: ignore[arg-type]
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(inner, value, key, meta, ctx)
    if origin is Literal:
        allowed = ", ".join(repr(a) for a in args)
        if not isinstance(value, str) or value not in args:
            hint = _suggestion(value, map(str, args)) if isinstance(value, str) else ""
            raise _Invalid(f"{_describe(value)} is not allowed{hint} (allowed: {allowed})")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise _Invalid(f"expected a list, got {_describe(value)}")
        items = []
        for i, v in enumerate(value):
            try:
                items.append(_convert(args[0], v, f"{key}[{i}]", {}, ctx))
            except _Invalid as e:
                ctx.report(f"{key}[{i}]", str(e))
        return tuple(items)
    if tp is Path:
        return _convert_path(value, meta, ctx)
    if tp is bool:
        if not isinstance(value, bool):
            raise _Invalid(f"expected true or false, got {_describe(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise _Invalid(f"expected a string, got {_describe(value)}")
        if meta.get("nonempty") and not value.strip():
            raise _Invalid("must not be empty")
        return value
    if tp in (int, float):
        return _convert_number(tp, value, meta)
    raise TypeError(f"{key}: config type {tp!r} is not supported by the loader")


def _convert_path(value: object, meta: Any, ctx: _Context) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise _Invalid(f"expected a path (a non-empty string), got {_describe(value)}")
    p = Path(value).expanduser()
    resolved = p if p.is_absolute() else (ctx.base_dir / p).resolve()
    if meta.get("must_exist") and not resolved.is_file():
        how = "" if p.is_absolute() else f" ({value!r} resolved against {ctx.base_dir})"
        state = "is not a file" if resolved.exists() else "does not exist"
        raise _Invalid(f"{resolved} {state}{how}")
    return resolved


def _convert_number(tp: type, value: object, meta: Any) -> float | int:
    whole = tp is int
    # bool is an int in Python; `rate_hz: yes` is a mistake, not 1.
    if isinstance(value, bool) or not isinstance(value, int | float):
        wanted = "a whole number" if whole else "a number"
        raise _Invalid(f"expected {wanted}, got {_describe(value)}")
    if value != value or value in (float("inf"), float("-inf")):
        raise _Invalid(f"must be finite, got {value!r}")
    if whole and not float(value).is_integer():
        raise _Invalid(f"expected a whole number, got {value!r}")
    number: float | int = int(value) if whole else float(value)
    choices = meta.get("choices")
    if choices is not None and number not in choices:
        raise _Invalid(f"{value!r} is not allowed (allowed: {', '.join(str(c) for c in choices)})")
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        if lo is not None and hi is not None:
            rule = f"allowed: {lo:g} to {hi:g}"
        elif lo is not None:
            rule = f"allowed: at least {lo:g}"
        else:
            rule = f"allowed: at most {hi:g}"
        raise _Invalid(f"{value!r} is out of range ({rule})")
    return number


def _check_cross_fields(cfg: Config, ctx: _Context) -> None:
    """Rules that involve more than one key; each names the key to change."""
    report = ctx.report
    c = cfg.controller
    if c.mode != "baseline" and c.model is None:
        report("controller.model", f"required when controller.mode is {c.mode!r} (an ONNX file)")
    if c.mode == "learned" and cfg.imu.rate_hz != IMU_WINDOW_RATE_HZ:
        report(
            "imu.rate_hz",
            f"{cfg.imu.rate_hz} is not allowed with controller.mode 'learned' "
            f"(allowed: {IMU_WINDOW_RATE_HZ}, the rate the IKD model's IMU window is "
            "defined at)",
        )
    # The IMU clocks the control step: each step is woken by the packet that completes its
    # period, so a period must be a whole number of IMU packets.
    packets = cfg.imu.rate_hz / c.rate_hz
    if abs(packets - round(packets)) > 1e-9 or round(packets) < 1:
        whole = [r for r in range(1, 201) if cfg.imu.rate_hz % r == 0]
        report(
            "controller.rate_hz",
            f"{c.rate_hz:g} is not imu.rate_hz {cfg.imu.rate_hz} divided by a whole number "
            "(the IMU packet that completes a control period wakes the step; allowed, in "
            f"whole Hz: {', '.join(map(str, whole))}; or change imu.rate_hz)",
        )
    # target_speed and the collect ranges may exceed car.max_speed: lowering the car's
    # limit for a cautious first run must not need three edits; the supervisor clips.

    imu = cfg.imu
    if imu.mode == "binary" and vn100.BINARY_BASE_RATE_HZ % imu.rate_hz:
        rates = [r for r in range(1, 401) if vn100.BINARY_BASE_RATE_HZ % r == 0]
        report(
            "imu.rate_hz",
            f"{imu.rate_hz} is not 800 Hz divided by a whole number in binary mode "
            f"(allowed: {', '.join(map(str, rates))})",
        )
    if imu.mode == "ascii" and imu.rate_hz not in _VN100_ASCII_RATES:
        report(
            "imu.rate_hz",
            f"{imu.rate_hz} is not an ASCII output rate of the VN-100 "
            f"(allowed: {', '.join(map(str, _VN100_ASCII_RATES))})",
        )

    car = cfg.car
    if car.speed_to_erpm_gain == 0:
        report("car.speed_to_erpm_gain", "must not be 0 (speed could not be commanded)")
    if car.steering_angle_to_servo_gain == 0:
        report("car.steering_angle_to_servo_gain", "must not be 0 (steering could not move)")
    if car.servo_min >= car.servo_max:
        report("car.servo_min", f"{car.servo_min:g} must be below car.servo_max {car.servo_max:g}")
    elif not car.servo_min <= car.steering_angle_to_servo_offset <= car.servo_max:
        report(
            "car.steering_angle_to_servo_offset",
            f"{car.steering_angle_to_servo_offset:g} is outside the servo clamp "
            f"(allowed: car.servo_min {car.servo_min:g} to car.servo_max {car.servo_max:g})",
        )
    if abs(car.speed_to_erpm_offset) >= car.erpm_limit:
        report(
            "car.speed_to_erpm_offset",
            f"{car.speed_to_erpm_offset:g} must be smaller in size than car.erpm_limit "
            f"{car.erpm_limit:g}",
        )

    if cfg.lidar.first_step > cfg.lidar.last_step:
        report("lidar.first_step", "must not exceed lidar.last_step")
    lidar = cfg.lidar
    if lidar.transport == "udp" and lidar.host not in (_LIDAR_DEFAULT_HOST, lidar.bind_host):
        # lidar.host was the UDP bind address before lidar.bind_host existed: a config that
        # still says so must not silently bind loopback instead.
        report(
            "lidar.host",
            f"{lidar.host!r} is not used with lidar.transport 'udp' (the sensor's address is "
            f"for tcp); the relay's datagrams arrive at lidar.bind_host ({lidar.bind_host!r})",
        )
    if lidar.republish and (problem := _republish_problem(lidar)):
        report("lidar.republish", problem)
    for section, allowed in (
        ("localization", cfg.localization.allow_sources),
        ("lidar", lidar.allow_sources),
        ("heartbeat", cfg.heartbeat.allow_sources),
    ):
        for i, source in enumerate(allowed):
            try:
                parse_address(source)
            except ValueError:
                report(
                    f"{section}.allow_sources[{i}]",
                    f"{source!r} is not an IP address (senders are matched by address)",
                )

    js = cfg.joystick
    if js.deadman_button == js.estop_button:
        report("joystick.estop_button", "must differ from joystick.deadman_button")
    if js.throttle_axis == js.steering_axis:
        report("joystick.steering_axis", "must differ from joystick.throttle_axis")

    hb = cfg.heartbeat
    if not is_loopback(hb.bind_host) and not hb.allow_sources:
        report(
            "heartbeat.allow_sources",
            f"must name the senders when heartbeat.bind_host {hb.bind_host!r} is not loopback "
            "(anyone on that network could otherwise hold the deadman)",
        )

    viz = cfg.viz
    if not is_loopback(viz.host):  # loopback names are fine: nothing to look up off-board
        try:
            parse_address(viz.host)
        except ValueError:
            report(
                "viz.host",
                f"{viz.host!r} is not an IP address (the address the live view listens on; "
                "loopback is 127.0.0.1, every interface 0.0.0.0)",
            )

    car = cfg.car
    if car.max_command_curvature is not None and car.max_command_curvature < car.max_curvature:
        report(
            "car.max_command_curvature",
            f"{car.max_command_curvature:g} must not be below car.max_curvature "
            f"{car.max_curvature:g}: the supervisor would cut the plan's own arcs",
        )

    ctl = cfg.controller
    if ctl.uncertainty_low >= ctl.uncertainty_high:
        report(
            "controller.uncertainty_low",
            f"{ctl.uncertainty_low:g} must be below controller.uncertainty_high "
            f"{ctl.uncertainty_high:g}",
        )

    col = cfg.collect
    if col.speed_min > col.speed_max:
        report("collect.speed_min", f"{col.speed_min:g} must not exceed collect.speed_max")
    if col.hold_min > col.hold_max:
        report("collect.hold_min", f"{col.hold_min:g} must not exceed collect.hold_max")
    _check_collect_drive(cfg, ctx)

    # An age shorter than two sample periods makes a healthy device look stale between
    # two samples (jitter of a single period is normal on a serial line).
    sup = cfg.supervisor
    if sup.imu_max_age < 2.0 / imu.rate_hz:
        report(
            "supervisor.imu_max_age",
            f"{sup.imu_max_age:g} s is under two IMU periods at imu.rate_hz {imu.rate_hz} "
            f"(allowed: at least {2.0 / imu.rate_hz:g})",
        )
    if sup.vesc_max_age < 2.0 / cfg.vesc.poll_rate_hz:
        report(
            "supervisor.vesc_max_age",
            f"{sup.vesc_max_age:g} s is under two telemetry periods at vesc.poll_rate_hz "
            f"{cfg.vesc.poll_rate_hz:g} (allowed: at least {2.0 / cfg.vesc.poll_rate_hz:g})",
        )


# What check-config prints for a config that loads but leaves a hazard to the operator.
GAMEPAD_LIVENESS_WARNING = (
    "the deadman is the gamepad's button (supervisor.deadman_link: joystick), and a gamepad on "
    "the Linux joystick API cannot prove it is alive: it reports changes only, and the F710's "
    "receiver stays plugged in when the pad goes out of range or its batteries die. A deadman "
    "held at that moment stays held: the car drives on, and the pad's own e-stop no longer "
    "reaches it. Keep the pad close with fresh batteries and a hand ready to stop the car "
    "another way, or use supervisor.deadman_link: heartbeat (python -m "
    "automata.bridges.heartbeat), whose silence stops the car within "
    "supervisor.joystick_max_age"
)


def operator_link_warnings(cfg: Config) -> tuple[Problem, ...]:
    """What the operator must know about the deadman's link, naming the key that decides it.

    (``require_deadman: false`` is the bench's choice, logged loudly by the runtime.)
    """
    sup = cfg.supervisor
    if sup.require_deadman and sup.deadman_link == "joystick":
        return (Problem("supervisor.deadman_link", GAMEPAD_LIVENESS_WARNING),)
    return ()


def _check_collect_drive(cfg: Config, ctx: _Context) -> None:
    """What the automatic collect drives need: the sensors their checks read, a sane fence."""
    report = ctx.report
    col = cfg.collect
    if col.drive in ("random", "route") and not cfg.lidar.required:
        report(
            "lidar.required",
            f"must be true when collect.drive is {col.drive!r} (its collision check reads the "
            "scans: without them the car would drive blind)",
        )
    if col.drive == "route":
        if cfg.route.file is None:
            report("route.file", "required when collect.drive is 'route' (the route to follow)")
        if not cfg.localization.required:
            report(
                "localization.required",
                "must be true when collect.drive is 'route' (the route is followed on the pose)",
            )
    if col.drive == "random" and geofenced(cfg) and not cfg.localization.required:
        report(
            "localization.required",
            "must be true when collect.drive is 'random' with a geofence (the fence is "
            "checked on the pose); or drop collect.geofence_m and collect.geofence_polygon",
        )
    if col.geofence_m is not None and 2.0 * col.geofence_margin >= col.geofence_m:
        report(
            "collect.geofence_margin",
            f"{col.geofence_margin:g} must be less than half of collect.geofence_m "
            f"{col.geofence_m:g} (the car steers back until it is twice the margin inside)",
        )
    _check_polygon(col.geofence_polygon, "collect.geofence_polygon", ctx)


def _check_polygon(polygon: Sequence[Sequence[float]], key: str, ctx: _Context) -> None:
    if not polygon:
        return
    bad = [i for i, corner in enumerate(polygon) if len(corner) != 2]
    for i in bad:
        ctx.report(f"{key}[{i}]", f"expected [x, y], got {len(polygon[i])} numbers")
    if bad:
        return
    if len(polygon) < 3:
        ctx.report(key, f"needs at least 3 corners [x, y], got {len(polygon)}")
        return
    n = len(polygon)
    twice_area = sum(
        polygon[i][0] * polygon[(i + 1) % n][1] - polygon[(i + 1) % n][0] * polygon[i][1]
        for i in range(n)
    )
    if abs(twice_area) < 1e-6:
        ctx.report(key, "encloses no area (its corners lie on one line)")
        return
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # neighbours through the closing edge
            if _segments_cross(polygon[i], polygon[(i + 1) % n], polygon[j], polygon[(j + 1) % n]):
                ctx.report(
                    key,
                    f"edge {i}-{(i + 1) % n} crosses edge {j}-{(j + 1) % n}: the fence must "
                    "not cross itself (inside would be ambiguous)",
                )
                return


def _segments_cross(
    a: Sequence[float], b: Sequence[float], c: Sequence[float], d: Sequence[float]
) -> bool:
    def side(p: Sequence[float], q: Sequence[float], r: Sequence[float]) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2 = side(c, d, a), side(c, d, b)
    d3, d4 = side(a, b, c), side(a, b, d)
    return ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0.0 not in (d1, d2, d3, d4)


def geofenced(cfg: Config) -> bool:
    """Whether ``collect.drive: random`` has a fence: a route with geofence_m, or a polygon."""
    col = cfg.collect
    return bool(col.geofence_polygon) or (col.geofence_m is not None and cfg.route.file is not None)


def collect_warnings(cfg: Config) -> tuple[Problem, ...]:
    """What the collect drives leave to the operator (part of ``warnings``)."""
    out: list[Problem] = []
    col = cfg.collect
    if col.drive == "random":
        if not geofenced(cfg):
            out.append(
                Problem(
                    "collect.geofence_m",
                    "collect.drive is 'random' with no geofence: only the LiDAR collision "
                    "check keeps the car off obstacles, and nothing keeps it in the area "
                    "(set route.file with collect.geofence_m, or collect.geofence_polygon)",
                )
            )
        else:
            radius = 1.0 / max(min(col.curvature_max, cfg.car.max_curvature), 1e-9)
            if col.geofence_margin < radius:
                out.append(
                    Problem(
                        "collect.geofence_margin",
                        f"{col.geofence_margin:g} m is less than the tightest turning radius "
                        f"{radius:.2f} m: heading straight out, the car can cross the fence by "
                        f"up to {radius - col.geofence_margin:.2f} m before it has turned back",
                    )
                )
    return tuple(out)
