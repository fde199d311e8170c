"""Hand-made recordings with known answers for the dataset tests (imported by the tests)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from automata.messages import Command, ImuSample, Odometry
from automata.record.writer import RecordingWriter

T0_NS = 1_000_000_000  # the session's monotonic origin; any positive value
IMU_DT = 0.005
ODOM_DT = 0.02
CMD_DT = 0.025
CMD_OFFSET = 0.0125  # commands fall between IMU samples: no rule sits on a boundary


def ns(t: float) -> int:
    return T0_NS + round(t * 1e9)


@dataclass
class Scenario:
    """Signals in seconds from the session start; edit the arrays, then ``write``."""

    duration: float = 30.0
    speed: float = 2.0
    yaw_rate: float = 1.0  # rad/s, left positive (the IMU reads -yaw_rate on z)
    imu_t: npt.NDArray[np.float64] = field(init=False)
    accel: npt.NDArray[np.float64] = field(init=False)
    gyro: npt.NDArray[np.float64] = field(init=False)
    odom_t: npt.NDArray[np.float64] = field(init=False)
    odom_v: npt.NDArray[np.float64] = field(init=False)
    cmd_t: npt.NDArray[np.float64] = field(init=False)
    cmd: npt.NDArray[np.float64] = field(init=False)
    # When set: the IMU's host stamps (else imu_t) and the sensor clock (imu_t) are recorded.
    imu_host_t: npt.NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        self.imu_t = np.arange(round(self.duration / IMU_DT)) * IMU_DT
        n = self.imu_t.shape[0]
        self.accel = np.tile([0.0, 0.0, -9.81], (n, 1))
        self.gyro = np.tile([0.0, 0.0, -self.yaw_rate], (n, 1))
        self.odom_t = np.arange(round(self.duration / ODOM_DT)) * ODOM_DT
        self.odom_v = np.full(self.odom_t.shape, self.speed)
        self.cmd_t = CMD_OFFSET + np.arange(round((self.duration - 1.0) / CMD_DT)) * CMD_DT
        self.cmd = np.tile([self.speed, self.yaw_rate / self.speed], (self.cmd_t.shape[0], 1))

    def cmd_at(self, lo: float, hi: float) -> npt.NDArray[np.bool_]:
        return (self.cmd_t >= lo) & (self.cmd_t < hi)

    def write(self, directory: Path) -> list[Path]:
        records = [
            (ns(h), "/imu", ImuSample(ns(h), sensor, tuple(a), tuple(g)))  # type: ignore[arg-type]
            for h, sensor, a, g in zip(
                self.imu_t if self.imu_host_t is None else self.imu_host_t,
                [None] * len(self.imu_t)
                if self.imu_host_t is None
                else [ns(t) for t in self.imu_t],
                self.accel,
                self.gyro,
                strict=True,
            )
        ]
        records += [
            (ns(t), "/odom", Odometry(ns(t), float(v), 0.0, 12.0, 0))
            for t, v in zip(self.odom_t, self.odom_v, strict=True)
        ]
        records += [
            (ns(t), "/command/final", Command(float(c[0]), float(c[1])))
            for t, c in zip(self.cmd_t, self.cmd, strict=True)
        ]
        records.sort(key=lambda r: r[0])
        w = RecordingWriter(directory, queue_size=len(records) + 1)
        with w:
            for t, topic, msg in records:
                assert w.put(topic, t, msg)
        return list(w.files)
