"""Which bag topic feeds which recording topic, and how: UT Automata's stack by default.

The defaults are the topics of the paper's car (ROS 1): the VectorNav driver's
``/vectornav/IMU``, the VESC driver's ``/odom`` and ``/vesc/sensors/core``, the navigation
stack's ``/ackermann_curvature_drive``, the joystick node's ``/joystick``, ENML's
``/localization``, urg_node's ``/scan``. A ``--topics FILE`` (YAML, the field names below)
and the command's flags change them; an unknown key is an error naming it.

Commands come from ``/ackermann_curvature_drive`` (``command_from: ackermann``) or from the
joystick (``joystick``): as UT Automata's VESC driver reads a ``sensor_msgs/Joy``, the
deadman (button 4) held drives at ``-axes[4]`` times ``full_speed`` and steers ``-axes[0]``
times ``full_steer`` (rad, made a curvature by the car config's wheelbase); released, the
command is a stop. ``auto`` takes the Ackermann topic when the bag has it, else the joystick.
Odometry comes from ``/odom`` (``nav_msgs/Odometry``: twist.linear.x) or from
``/vesc/sensors/core`` (ERPM, made m/s by the car config's gain and offset, as the runtime's
VESC driver does); ``auto`` prefers ``/odom``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import yaml

__all__ = ["ImuFrame", "JoystickMapping", "TopicMap", "TopicMapError", "load"]

# The frames a bag's IMU may be in, and how each is made the VN-100's (x forward, y right,
# z down), the frame of the runtime's recordings and of the model's input:
# - frd: that frame already (the VectorNav ROS driver's default, tf_ned_to_enu false);
# - flu: REP 103's body frame (x forward, y left, z up): y and z negated;
# - vectornav_enu: the VectorNav driver's tf_ned_to_enu: x and y swapped, z negated.
ImuFrame = Literal["frd", "flu", "vectornav_enu"]
IMU_FRAMES: Final[tuple[str, ...]] = ("frd", "flu", "vectornav_enu")


class TopicMapError(ValueError):
    """A topic map file or flag that cannot be used; names the key."""


@dataclass(frozen=True, slots=True)
class JoystickMapping:
    """A ``sensor_msgs/Joy`` as a command, after UT Automata's VESC driver (its axes and
    button), at the paper's full scale: 3 m/s and 0.417 rad."""

    speed_axis: int = 4
    steer_axis: int = 0
    deadman_button: int = 4
    invert: bool = True  # the Linux joystick axes: stick forward and left are negative
    full_speed: float = 3.0  # m/s at full stick
    full_steer: float = 0.417  # rad of steering at full stick


@dataclass(frozen=True, slots=True)
class TopicMap:
    imu: str = "/vectornav/IMU"
    odom: str = "/odom"
    vesc: str = "/vesc/sensors/core"
    ackermann: str = "/ackermann_curvature_drive"
    joystick: str = "/joystick"
    pose: str = "/localization"
    scan: str = "/scan"
    command_from: Literal["auto", "ackermann", "joystick"] = "auto"
    odom_from: Literal["auto", "odom", "vesc"] = "auto"
    imu_frame: ImuFrame = "frd"
    joystick_mapping: JoystickMapping = field(default_factory=JoystickMapping)

    def replace(self, **changes: Any) -> TopicMap:
        """This map with ``changes`` (None values left out: a flag not given)."""
        given = {k: v for k, v in changes.items() if v is not None}
        try:
            out = dataclasses.replace(self, **given)
        except TypeError as e:
            raise TopicMapError(str(e)) from e
        out.check()
        return out

    def check(self) -> None:
        if self.command_from not in ("auto", "ackermann", "joystick"):
            raise TopicMapError(
                f"command_from: {self.command_from!r} is not auto|ackermann|joystick"
            )
        if self.odom_from not in ("auto", "odom", "vesc"):
            raise TopicMapError(f"odom_from: {self.odom_from!r} is not auto|odom|vesc")
        if self.imu_frame not in IMU_FRAMES:
            raise TopicMapError(f"imu_frame: {self.imu_frame!r} is not {'|'.join(IMU_FRAMES)}")


def _fields(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def load(path: Path, base: TopicMap | None = None) -> TopicMap:
    """``base`` (the defaults) with the keys of the YAML mapping in ``path``."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as e:
        raise TopicMapError(f"{path}: cannot read the topic map: {e}") from e
    if not isinstance(data, dict):
        raise TopicMapError(
            f"{path}: a topic map is a mapping of the keys {sorted(_fields(TopicMap))}"
        )
    known = _fields(TopicMap)
    unknown = sorted(set(data) - known)
    if unknown:
        raise TopicMapError(f"{path}: unknown key(s) {unknown}; known: {sorted(known)}")
    joystick = data.pop("joystick_mapping", None)
    out = (base or TopicMap()).replace(**data)
    if joystick is not None:
        if not isinstance(joystick, dict) or set(joystick) - _fields(JoystickMapping):
            raise TopicMapError(
                f"{path}: joystick_mapping: the keys are {sorted(_fields(JoystickMapping))}"
            )
        out = dataclasses.replace(
            out, joystick_mapping=dataclasses.replace(out.joystick_mapping, **joystick)
        )
    return out
