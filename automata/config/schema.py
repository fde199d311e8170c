"""The config's schema: one frozen dataclass per section, each key with its default and range.

A key's range, choices, "must not be empty" and "must name an existing file" are stated here,
on its field, and checked as the file is read (`convert`). A rule that ties a key to another
lives in `rules`; a value that is allowed but weakens the safety case is warned about in
`safety`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

from automata.udp_sources import is_loopback
from firmware_protocol import vn100


def _num(default: float | None, lo: float | None = None, hi: float | None = None) -> Any:
    return field(default=default, metadata={"min": lo, "max": hi})


def _choice(default: float, choices: Iterable[float]) -> Any:
    return field(default=default, metadata={"choices": tuple(choices)})


def _text(default: str) -> Any:
    return field(default=default, metadata={"nonempty": True})


# A path that must name an existing file (checked at load, so check-config catches it).
_MUST_EXIST: Mapping[str, object] = {"must_exist": True}


# Where the sensor answers out of the box (the UST-10LX's factory address).
LIDAR_DEFAULT_HOST = "192.168.0.10"

# What the VN-100's registers accept, as its codec states them (PROTOCOLS.md: the baud rate
# register 5, the ASCII output rate register 7; binary output is 800 Hz / a whole divisor).
_VN100_BAUDS = tuple(sorted(vn100.BAUD_RATES))
VN100_ASCII_RATES = tuple(sorted(vn100.ASCII_OUTPUT_RATES_HZ))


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
    host: str = _text(LIDAR_DEFAULT_HOST)  # tcp: the sensor's address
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
        """Who owns the sensor (docs/lidar.md): ``runtime`` (SCIP over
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
    # docs/guide.md, "Train a model").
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
    # the model trained on it holds the plan's pace (benchmarks/speed_bias.py).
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
    # Loopback: watch from a laptop through an ssh tunnel (docs/guide.md, "Watch it in
    # Foxglove"). Any other address lets anyone on the car's network connect and watch what
    # the car sees and where it is, and add to its CPU load with every viewer (the view is
    # read-only: nobody can publish).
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
