"""One ROS message as one of ``automata.messages``: pure, duck-typed on the fields, so the
same code reads ROS 1 and ROS 2 messages (rosbags gives both the same field names).

Times: every converted message is stamped ``t_ns``, which the importer takes from the
message's ``header.stamp`` (the driver's time of the reading, nearest to what the runtime
records as the host's receive time), or from the bag's log time when the stamp is zero.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from automata.ackermann import Ackermann
from automata.messages import Command, ImuSample, JoystickState, Odometry, Pose, Scan, Vec3
from automata.rosbag_import.topic_map import ImuFrame, JoystickMapping

__all__ = [
    "ackermann_command",
    "header_ns",
    "imu_sample",
    "joystick_command",
    "joystick_state",
    "odometry",
    "pose",
    "scan",
    "to_vn100_frame",
    "vesc_odometry",
]

_NS: Final = 1_000_000_000
_NAN: Final = math.nan


def header_ns(msg: Any, fallback_ns: int) -> int:
    """``msg.header.stamp`` in ns; ``fallback_ns`` (the log time) when it is zero (unset)."""
    stamp = msg.header.stamp
    ns = int(stamp.sec) * _NS + int(stamp.nanosec)
    return ns if ns > 0 else fallback_ns


def to_vn100_frame(v: Any, frame: ImuFrame) -> Vec3:
    """A ROS vector (x, y, z) in ``frame`` as the VN-100's body frame (x fwd, y right, z down)."""
    x, y, z = float(v.x), float(v.y), float(v.z)
    if frame == "frd":
        return (x, y, z)
    if frame == "flu":
        return (x, -y, -z)
    return (y, x, -z)  # vectornav_enu: the driver swapped x and y and negated z


def imu_sample(msg: Any, t_ns: int, frame: ImuFrame) -> ImuSample:
    """A ``sensor_msgs/Imu``: its acceleration and angular velocity (the orientation is not
    recorded: the runtime's recordings have none and the model does not read it)."""
    return ImuSample(
        t_host_ns=t_ns,
        t_sensor_ns=None,  # a ROS Imu carries no sensor clock beside its stamp
        accel=to_vn100_frame(msg.linear_acceleration, frame),
        gyro=to_vn100_frame(msg.angular_velocity, frame),
    )


def odometry(msg: Any, t_ns: int, ackermann: Ackermann) -> Odometry:
    """A ``nav_msgs/Odometry``: the forward speed is ``twist.twist.linear.x``; the ERPM the
    VESC would report for it is kept beside (what it does not say is NaN)."""
    speed = float(msg.twist.twist.linear.x)
    car = ackermann.car
    return Odometry(
        t_host_ns=t_ns,
        speed=speed,
        erpm=car.speed_to_erpm_gain * speed + car.speed_to_erpm_offset,
        v_in=_NAN,
        fault=0,
        duty=_NAN,
        motor_current=_NAN,
        temp_fet=_NAN,
    )


def vesc_odometry(msg: Any, t_ns: int, ackermann: Ackermann) -> Odometry:
    """A ``VescStateStamped`` (UT Automata's, or vesc_msgs'): ``state.speed`` is ERPM, made
    m/s as the runtime's VESC driver makes it."""
    s = msg.state
    erpm = float(s.speed)
    return Odometry(
        t_host_ns=t_ns,
        speed=ackermann.speed_from_erpm(erpm) if math.isfinite(erpm) else _NAN,
        erpm=erpm,
        v_in=float(s.voltage_input),
        fault=int(s.fault_code),
        duty=float(s.duty_cycle),
        motor_current=float(s.current_motor),
        tachometer=int(s.displacement) if math.isfinite(s.displacement) else 0,
        temp_fet=float(s.temperature_pcb),
    )


def ackermann_command(msg: Any) -> Command:
    """An ``amrl_msgs/AckermannCurvatureDriveMsg``: velocity m/s, curvature 1/m (left +)."""
    return Command(float(msg.velocity), float(msg.curvature))


def _axis(msg: Any, index: int) -> float:
    axes = msg.axes
    return float(axes[index]) if 0 <= index < len(axes) else 0.0


def _button(msg: Any, index: int) -> bool:
    buttons = msg.buttons
    return bool(buttons[index]) if 0 <= index < len(buttons) else False


def joystick_command(msg: Any, mapping: JoystickMapping, ackermann: Ackermann) -> Command:
    """A ``sensor_msgs/Joy`` as UT Automata's VESC driver drives it: with the deadman held,
    the sticks at ``mapping``'s full scale; released, a stop."""
    if not _button(msg, mapping.deadman_button):
        return Command(0.0, 0.0)
    sign = -1.0 if mapping.invert else 1.0
    speed = sign * _axis(msg, mapping.speed_axis) * mapping.full_speed
    angle = sign * _axis(msg, mapping.steer_axis) * mapping.full_steer
    return Command(speed, ackermann.curvature_from_steering_angle(angle))


def joystick_state(msg: Any, t_ns: int, mapping: JoystickMapping) -> JoystickState:
    sign = -1.0 if mapping.invert else 1.0
    return JoystickState(
        t_host_ns=t_ns,
        axes=tuple(float(a) for a in msg.axes),
        buttons=tuple(bool(b) for b in msg.buttons),
        throttle=sign * _axis(msg, mapping.speed_axis),
        steering=sign * _axis(msg, mapping.steer_axis),
        deadman=_button(msg, mapping.deadman_button),
    )


def pose(msg: Any, t_ns: int, seq: int) -> Pose:
    """An ``amrl_msgs/Localization2DMsg`` (ENML's): pose x, y, theta in the map ``map``."""
    stamp = msg.header.stamp
    return Pose(
        t_host_ns=t_ns,
        stamp=int(stamp.sec) + int(stamp.nanosec) * 1e-9,
        x=float(msg.pose.x),
        y=float(msg.pose.y),
        theta=float(msg.pose.theta),
        map_name=str(msg.map),
        seq=int(getattr(msg.header, "seq", seq)),
    )


def scan(msg: Any, t_ns: int) -> Scan:
    """A ``sensor_msgs/LaserScan``: its ranges (NaN outside [range_min, range_max]) at
    ``angle_min + i * angle_increment``, stamped ``t_ns`` (also as the sensor's ms)."""
    ranges = np.asarray(msg.ranges, dtype=np.float32)
    valid = np.isfinite(ranges) & (ranges >= msg.range_min) & (ranges <= msg.range_max)
    ranges = np.where(valid, ranges, np.float32(np.nan)).astype(np.float32)
    angles = (msg.angle_min + np.arange(ranges.size) * msg.angle_increment).astype(np.float32)
    return Scan(t_host_ns=t_ns, t_sensor_ms=t_ns // 1_000_000, ranges_m=ranges, angles=angles)
