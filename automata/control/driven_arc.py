"""The arc the car is actually driving: yaw rate over wheel speed.

A commanded arc is not the arc driven: the command acts after the car's latency and the
servo's lag, and on loose ground the car understeers, so at speed it runs wide of every arc
it is told. A stop is driven along the arc the car is on, turning towards the commanded one;
the collectors therefore check the free path of every arc between the two. The yaw rate is
the IMU gyro's, left positive (-gyro z: the VN-100 body frame has z down, as the training
labels read it); the speed is the wheel odometry's.
"""

from __future__ import annotations

import math

from automata.messages import ImuSample, Odometry

# Below this wheel speed omega / v is noise over nearly nothing: no driven arc to speak of,
# and the car stops within a few centimetres anyway. The dataset's own low-speed rule.
MIN_SPEED = 0.25  # m/s


def driven_curvature(imu: ImuSample | None, odometry: Odometry | None) -> float | None:
    """1/m, left positive; None when too slow to tell, or without both readings."""
    if imu is None or odometry is None or not odometry.speed >= MIN_SPEED:
        return None
    c = -imu.gyro[2] / odometry.speed
    return c if math.isfinite(c) else None
