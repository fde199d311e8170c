"""Bags as the paper's stack records them, written with rosbags: ROS 1 ``.bag``, ROS 2
directories and ``.mcap`` files, from a recording (``from_recording``) or message by message.
What the import's tests and its benchmark read: no ROS install needed.

``Bag(kind)`` builds messages of that ROS generation (``imu``, ``odometry``, ``command``,
``joy``, ``vesc``, ``pose``, ``scan``, each stamped at ``t_ns``) and ``write`` puts them in a
bag at ``path`` with the log time of each. VescStateStamped is vesc_msgs' layout.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from automata.messages import Command, ImuSample, Odometry, Pose
from automata.record import schema
from automata.record.reader import read_records
from automata.rosbag_import.importer import AMRL_MSGS

Kind = Literal["ros1", "ros2", "mcap"]
IMU = "sensor_msgs/msg/Imu"
ODOM = "nav_msgs/msg/Odometry"
ACKERMANN = "amrl_msgs/msg/AckermannCurvatureDriveMsg"
LOCALIZATION = "amrl_msgs/msg/Localization2DMsg"
JOY = "sensor_msgs/msg/Joy"
LASER = "sensor_msgs/msg/LaserScan"
VESC = "vesc_msgs/msg/VescStateStamped"
VESC_MSGS = {
    "vesc_msgs/msg/VescState": (
        "float64 voltage_input\nfloat64 temperature_pcb\nfloat64 current_motor\n"
        "float64 current_input\nfloat64 speed\nfloat64 duty_cycle\nfloat64 charge_drawn\n"
        "float64 charge_regen\nfloat64 energy_drawn\nfloat64 energy_regen\n"
        "float64 displacement\nfloat64 distance_traveled\nint32 fault_code\n"
    ),
    "vesc_msgs/msg/VescStateStamped": "std_msgs/Header header\nVescState state\n",
}


class Bag:
    def __init__(self, kind: Kind) -> None:
        self.kind = kind
        self.store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
        for name, text in (AMRL_MSGS | VESC_MSGS).items():
            self.store.register(get_types_from_msg(text, name))
        self.t = self.store.types

    def _header(self, t_ns: int, frame: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        header = self.t["std_msgs/msg/Header"]
        if self.kind == "ros1":
            return header(seq=0, stamp=stamp, frame_id=frame)
        return header(stamp=stamp, frame_id=frame)

    def _vec(self, v: Iterable[float]) -> Any:
        x, y, z = v
        return self.t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def imu(self, t_ns: int, accel: Iterable[float], gyro: Iterable[float]) -> Any:
        q = self.t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        return self.t[IMU](
            header=self._header(t_ns, "vectornav"),
            orientation=q,
            orientation_covariance=np.zeros(9),
            angular_velocity=self._vec(gyro),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=self._vec(accel),
            linear_acceleration_covariance=np.zeros(9),
        )

    def odometry(self, t_ns: int, speed: float) -> Any:
        t = self.t
        point = t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0)
        q = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        pose = t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](position=point, orientation=q),
            covariance=np.zeros(36),
        )
        twist = t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](
                linear=self._vec((speed, 0.0, 0.0)), angular=self._vec((0.0, 0.0, 0.0))
            ),
            covariance=np.zeros(36),
        )
        return t[ODOM](
            header=self._header(t_ns, "odom"), child_frame_id="base_link", pose=pose, twist=twist
        )

    def command(self, t_ns: int, speed: float, curvature: float) -> Any:
        return self.t[ACKERMANN](header=self._header(t_ns, ""), velocity=speed, curvature=curvature)

    def joy(self, t_ns: int, axes: Iterable[float], buttons: Iterable[int]) -> Any:
        return self.t[JOY](
            header=self._header(t_ns, ""),
            axes=np.asarray(list(axes), dtype=np.float32),
            buttons=np.asarray(list(buttons), dtype=np.int32),
        )

    def vesc(self, t_ns: int, erpm: float) -> Any:
        state = self.t["vesc_msgs/msg/VescState"](
            voltage_input=12.0,
            temperature_pcb=30.0,
            current_motor=1.5,
            current_input=1.0,
            speed=erpm,
            duty_cycle=0.1,
            charge_drawn=0.0,
            charge_regen=0.0,
            energy_drawn=0.0,
            energy_regen=0.0,
            displacement=42.0,
            distance_traveled=42.0,
            fault_code=0,
        )
        return self.t[VESC](header=self._header(t_ns, ""), state=state)

    def pose(self, t_ns: int, x: float, y: float, theta: float, map_name: str) -> Any:
        p = self.t["amrl_msgs/msg/Pose2Df"](x=x, y=y, theta=theta)
        return self.t[LOCALIZATION](header=self._header(t_ns, "map"), pose=p, map=map_name)

    def scan(self, t_ns: int, ranges: Iterable[float]) -> Any:
        r = np.asarray(list(ranges), dtype=np.float32)
        return self.t[LASER](
            header=self._header(t_ns, "laser"),
            angle_min=-2.356194496154785,
            angle_max=2.356194496154785,
            angle_increment=0.004363323129985824,
            time_increment=1.736e-05,
            scan_time=0.025,
            range_min=0.02,
            range_max=30.0,
            ranges=r,
            intensities=np.zeros(0, dtype=np.float32),
        )

    def write(self, path: Path, messages: Iterable[tuple[str, str, int, Any]]) -> Path:
        """``messages``: (topic, msgtype, log time ns, message), in log-time order."""
        connections: dict[tuple[str, str], Any] = {}
        if self.kind == "ros1":
            writer: Any = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if self.kind == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(path, version=9, storage_plugin=plugin)
        with writer:
            for topic, msgtype, t_ns, msg in messages:
                key = (topic, msgtype)
                if key not in connections:
                    connections[key] = writer.add_connection(topic, msgtype, typestore=self.store)
                data = (
                    self.store.serialize_ros1(msg, msgtype)
                    if self.kind == "ros1"
                    else self.store.serialize_cdr(msg, msgtype)
                )
                writer.write(connections[key], t_ns, data)
        if self.kind == "mcap":
            # A ROS 2 bag directory with MCAP storage holds one .mcap file: the bag itself.
            (mcap,) = path.glob("*.mcap")
            return mcap
        return path


def from_recording(bag: Bag, files: Iterable[Path]) -> list[tuple[str, str, int, Any]]:
    """A recording's IMU, odometry, commands and poses as the paper's stack publishes them."""
    topics = {schema.TOPIC_IMU, schema.TOPIC_ODOM, schema.TOPIC_COMMAND_FINAL, schema.TOPIC_POSE}
    out: list[tuple[str, str, int, Any]] = []
    for rec in read_records(files, topics):
        m, t = rec.message, rec.log_time_ns
        if isinstance(m, ImuSample):
            out.append(("/vectornav/IMU", IMU, t, bag.imu(t, m.accel, m.gyro)))
        elif isinstance(m, Odometry):
            out.append(("/odom", ODOM, t, bag.odometry(t, m.speed)))
        elif isinstance(m, Command):
            cmd = bag.command(t, m.speed, m.curvature)
            out.append(("/ackermann_curvature_drive", ACKERMANN, t, cmd))
        elif isinstance(m, Pose):
            out.append(("/localization", LOCALIZATION, t, bag.pose(t, m.x, m.y, m.theta, "GDC1")))
    return out
