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

The package, one module a thing (a new key: its field and default in ``schema``, a rule that
ties it to another key in its section's function of ``rules``, a warning in ``safety``):

- ``schema``: the sections as frozen dataclasses, each key's default, range and choices;
- ``problems``: `Problem` and `ConfigError`, what every refusal is made of;
- ``load``: the file (strict YAML), the shipped configs by name, and the way back to YAML;
- ``convert``: plain data into the dataclasses, each key's type and range, the did-you-mean;
- ``overrides``: ``--set KEY=VALUE`` and its merge into the file's data;
- ``rules``: what ties keys together, one function per section and the cross-section rules;
- ``safety``: the warnings, for a config that can be used but weakens the safety case;
- ``derived``: what a command needs of a valid config, and configs derived from one.
"""

from automata.config.derived import (
    ROUTE_REQUIRED,
    geofenced,
    imu_divisor,
    route_file,
    with_target_speed,
)
from automata.config.load import SHIPPED_DIR, from_dict, load, locate, shipped, to_dict, to_yaml
from automata.config.overrides import add_override_argument, overrides_from, parse_override
from automata.config.problems import ConfigError, Problem
from automata.config.safety import (
    GAMEPAD_LIVENESS_WARNING,
    UdpInput,
    collect_warnings,
    off_loopback_warnings,
    operator_link_warnings,
    udp_inputs,
    warnings,
)
from automata.config.schema import (
    MIN_COMMAND_RATE_HZ,
    CarConfig,
    CollectConfig,
    Config,
    ControllerConfig,
    HeartbeatConfig,
    ImuConfig,
    JoystickConfig,
    LidarConfig,
    LocalizationConfig,
    RecordConfig,
    RouteConfig,
    StatusConfig,
    SupervisorConfig,
    VescConfig,
    VizConfig,
)

__all__ = [
    "GAMEPAD_LIVENESS_WARNING",
    "MIN_COMMAND_RATE_HZ",
    "ROUTE_REQUIRED",
    "SHIPPED_DIR",
    "CarConfig",
    "CollectConfig",
    "Config",
    "ConfigError",
    "ControllerConfig",
    "HeartbeatConfig",
    "ImuConfig",
    "JoystickConfig",
    "LidarConfig",
    "LocalizationConfig",
    "Problem",
    "RecordConfig",
    "RouteConfig",
    "StatusConfig",
    "SupervisorConfig",
    "UdpInput",
    "VescConfig",
    "VizConfig",
    "add_override_argument",
    "collect_warnings",
    "from_dict",
    "geofenced",
    "imu_divisor",
    "load",
    "locate",
    "off_loopback_warnings",
    "operator_link_warnings",
    "overrides_from",
    "parse_override",
    "route_file",
    "shipped",
    "to_dict",
    "to_yaml",
    "udp_inputs",
    "warnings",
    "with_target_speed",
]
