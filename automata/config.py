"""The car's configuration: YAML into frozen dataclasses.

Every field has a default, so a config file states only what differs. Unknown keys, wrong
types and out-of-range values are errors that name the key path (``controller.rate_hz``) and
what is allowed. Relative paths resolve against the directory of the config file.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml


class ConfigError(ValueError):
    """A config file that cannot be used; the message names the key path and the rule."""


def _limits(lo: float | None = None, hi: float | None = None) -> dict[str, float | None]:
    return {"min": lo, "max": hi}


def _num(default: float, lo: float | None = None, hi: float | None = None) -> Any:
    return field(default=default, metadata=_limits(lo, hi))


@dataclass(frozen=True, slots=True)
class ImuConfig:
    port: str = "/dev/vn100"
    baud: int = _num(115200, 9600, 921600)
    rate_hz: int = _num(200, 1, 400)
    # binary: the driver configures binary output 1 (TimeStartup+AngularRate+Accel);
    # ascii: read VNYMR as the sensor streams it, for units that cannot be configured.
    mode: Literal["binary", "ascii"] = "binary"
    required: bool = True


@dataclass(frozen=True, slots=True)
class VescConfig:
    port: str = "/dev/vesc"
    baud: int = _num(115200, 9600, 2000000)
    # >= 20 Hz while running: the setters also feed the firmware's 1000 ms watchdog.
    command_rate_hz: float = _num(50.0, 20.0, 1000.0)
    poll_rate_hz: float = _num(50.0, 1.0, 1000.0)
    brake_current_a: float = _num(20.0, 0.0, 100.0)
    required: bool = True


@dataclass(frozen=True, slots=True)
class LidarConfig:
    transport: Literal["tcp", "udp"] = "tcp"
    host: str = "192.168.0.10"
    port: int = _num(10940, 1, 65535)
    first_step: int = _num(0, 0, 1080)
    last_step: int = _num(1080, 0, 1080)
    cluster: int = _num(1, 1, 99)
    # Where the sensor sits in the car's base frame (m ahead of the rear axle).
    mount_x: float = _num(0.2, -1.0, 1.0)
    required: bool = True


@dataclass(frozen=True, slots=True)
class LocalizationConfig:
    # The localizer runs on the same computer: listen on loopback only by default.
    bind_host: str = "127.0.0.1"
    port: int = _num(5005, 1, 65535)
    allow_sources: tuple[str, ...] = ()  # empty: any source address
    required: bool = True


@dataclass(frozen=True, slots=True)
class JoystickConfig:
    # Defaults: a Logitech F710 in XInput mode on the Linux joystick API.
    device: str = "/dev/input/js0"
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
    speed_to_erpm_gain: float = _num(5356.0)
    speed_to_erpm_offset: float = _num(180.0)
    steering_angle_to_servo_gain: float = _num(-0.9015)
    steering_angle_to_servo_offset: float = _num(0.5, 0.0, 1.0)
    servo_min: float = _num(0.05, 0.0, 1.0)
    servo_max: float = _num(0.95, 0.0, 1.0)
    erpm_limit: float = _num(53740.0, 0.0, 200000.0)
    max_speed: float = _num(3.0, 0.0, 15.0)
    max_accel: float = _num(6.0, 0.1, 50.0)
    max_decel: float = _num(6.0, 0.1, 50.0)
    max_curvature: float = _num(1.35, 0.01, 10.0)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    mode: Literal["baseline", "ablation", "learned"] = "baseline"
    model: Path | None = None  # ONNX file; required for ablation and learned
    rate_hz: float = _num(40.0, 1.0, 200.0)
    target_speed: float = _num(2.0, 0.0, 15.0)
    carrot_distance: float = _num(1.0, 0.1, 10.0)
    samples: int = _num(100, 3, 2000)
    obstacle_margin: float = _num(0.05, 0.0, 1.0)  # m added around the footprint
    stop_margin: float = _num(0.3, 0.0, 5.0)  # m kept free ahead when stopping for an obstacle


@dataclass(frozen=True, slots=True)
class RouteConfig:
    file: Path | None = None  # route YAML (nodes + lap); None: no autonomous driving
    search_window: float = _num(3.0, 0.1, 100.0)  # m ahead of the last progress for rho(x)


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    imu_max_age: float = _num(0.020, 0.001, 10.0)  # s
    localization_max_age: float = _num(0.250, 0.001, 10.0)
    lidar_max_age: float = _num(0.150, 0.001, 10.0)
    vesc_max_age: float = _num(0.250, 0.001, 10.0)
    # Bench only: let the car drive without an operator holding the deadman button.
    require_deadman: bool = True


@dataclass(frozen=True, slots=True)
class RecordConfig:
    enabled: bool = True
    directory: Path = Path("/var/lib/automata/recordings")
    rotate_megabytes: float = _num(512.0, 1.0, 1e6)
    rotate_seconds: float = _num(600.0, 1.0, 1e6)


@dataclass(frozen=True, slots=True)
class Config:
    imu: ImuConfig = ImuConfig()
    vesc: VescConfig = VescConfig()
    lidar: LidarConfig = LidarConfig()
    localization: LocalizationConfig = LocalizationConfig()
    joystick: JoystickConfig = JoystickConfig()
    car: CarConfig = CarConfig()
    controller: ControllerConfig = ControllerConfig()
    route: RouteConfig = RouteConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    record: RecordConfig = RecordConfig()
    source: Path | None = field(default=None, metadata={"internal": True})


def load(path: str | Path) -> Config:
    """Read, validate and resolve a config file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from e
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from e
    cfg = from_dict({} if raw is None else raw, base_dir=path.resolve().parent)
    return dataclasses.replace(cfg, source=path.resolve())


def from_dict(raw: object, base_dir: Path | None = None) -> Config:
    """Build a Config from plain data (as YAML gives it); paths resolve against ``base_dir``."""
    cfg: Config = _build(Config, raw, "", base_dir or Path.cwd())
    _check_cross_fields(cfg)
    return cfg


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
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def _check_cross_fields(cfg: Config) -> None:
    if cfg.controller.mode != "baseline" and cfg.controller.model is None:
        raise ConfigError(
            f"controller.model: required when controller.mode is {cfg.controller.mode!r}"
        )
    if cfg.car.servo_min >= cfg.car.servo_max:
        raise ConfigError("car.servo_min: must be below car.servo_max")
    if cfg.lidar.first_step > cfg.lidar.last_step:
        raise ConfigError("lidar.first_step: must not exceed lidar.last_step")


def _build(cls: type, raw: object, prefix: str, base_dir: Path) -> Any:
    where = prefix or "the top level"
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(raw).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(map(str, raw)) - set(fields))
    if unknown:
        raise ConfigError(
            f"{prefix + '.' if prefix else ''}{unknown[0]}: unknown key "
            f"(allowed: {', '.join(fields)})"
        )
    values = {}
    for name, value in raw.items():
        key = f"{prefix}.{name}" if prefix else name
        values[name] = _convert(hints[name], value, key, fields[name].metadata, base_dir)
    return cls(**values)


def _convert(tp: Any, value: object, key: str, meta: Any, base_dir: Path) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key, base_dir)  # type: ignore[arg-type]
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(inner, value, key, meta, base_dir)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: {', '.join(args)})")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__}")
        return tuple(_convert(args[0], v, f"{key}[{i}]", {}, base_dir) for i, v in enumerate(value))
    if tp is Path:
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{key}: expected a path (a non-empty string)")
        p = Path(value).expanduser()
        return p if p.is_absolute() else (base_dir / p).resolve()
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if tp in (int, float):
        # bool is an int in Python; `rate_hz: yes` is a mistake, not 1.
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if tp is int and not float(value).is_integer():
            raise ConfigError(f"{key}: expected a whole number, got {value!r}")
        number = tp(value)
        if number != number or number in (float("inf"), float("-inf")):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        lo, hi = meta.get("min"), meta.get("max")
        if (lo is not None and number < lo) or (hi is not None and number > hi):
            raise ConfigError(f"{key}: {value!r} is out of range (allowed: {lo} to {hi})")
        return number
    raise TypeError(f"{key}: config type {tp!r} is not supported by the loader")
