"""What a command needs of a valid config beyond the file's rules, and configs derived from one.

A config without a route is valid (`automata collect` with the joystick drives none, and
collect.drive 'route' without one is refused at load): what follows a route asks for it here
(`route_file`), so the rule and its message exist once.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from automata.config.convert import Invalid, convert_number, schema_fields
from automata.config.problems import ConfigError, Problem
from automata.config.schema import Config, ControllerConfig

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
        value = convert_number(
            float, speed, schema_fields(ControllerConfig)["target_speed"].metadata
        )
    except Invalid as e:
        raise ConfigError([Problem(key, str(e))], cfg.source) from None
    return dataclasses.replace(
        cfg, controller=dataclasses.replace(cfg.controller, target_speed=value)
    )


def geofenced(cfg: Config) -> bool:
    """Whether ``collect.drive: random`` has a fence: a route with geofence_m, or a polygon."""
    col = cfg.collect
    return bool(col.geofence_polygon) or (col.geofence_m is not None and cfg.route.file is not None)
