"""A drive of the simulated car whose wheels slip, with its true ground speed beside it.

Open loop over the backyard's free field: random speeds and curvatures held 0.5-2 s, one
hold in five a brake to rest. The sensors are read at the car's rates (IMU 200 Hz, odometry
50 Hz, poses and commands 40 Hz), the true ground speed at every odometry reading.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import backyard
from automata.bench.sim.wheel_slip import WheelSlipParams
from automata.messages import Command, ImuSample, Odometry, Pose
from automata.record.codec import Message
from automata.record.schema import TOPIC_COMMAND_FINAL, TOPIC_IMU, TOPIC_ODOM, TOPIC_POSE
from automata.record.writer import RecordingWriter

F64 = npt.NDArray[np.float64]
TICK_S = 0.005


@dataclass
class SlipDrive:
    imu: list[ImuSample]
    odom: list[Odometry]
    truth: list[float]  # the true ground speed at each odometry reading
    pose: list[Pose]
    cmd: list[tuple[int, Command]]

    def arrays(self) -> tuple[F64, F64, F64, F64, F64, F64, F64]:
        """(odom t, wheel speed, true speed, pose t, pose [n, 3], imu t, forward accel), s."""
        return (
            np.array([o.t_host_ns for o in self.odom]) * 1e-9,
            np.array([o.speed for o in self.odom]),
            np.array(self.truth),
            np.array([p.t_host_ns for p in self.pose]) * 1e-9,
            np.array([(p.x, p.y, p.theta) for p in self.pose]),
            np.array([s.t_host_ns for s in self.imu]) * 1e-9,
            np.array([s.accel[0] for s in self.imu]),
        )

    def write(self, directory: Path, *, poses: bool = True) -> list[Path]:
        records: list[tuple[str, int, Message]] = [(TOPIC_IMU, s.t_host_ns, s) for s in self.imu]
        records += [(TOPIC_ODOM, o.t_host_ns, o) for o in self.odom]
        records += [(TOPIC_COMMAND_FINAL, t, c) for t, c in self.cmd]
        if poses:
            records += [(TOPIC_POSE, p.t_host_ns, p) for p in self.pose]
        records.sort(key=lambda r: r[1])
        w = RecordingWriter(directory, config={"slip_drive": True}, queue_size=len(records) + 1)
        with w:
            for topic, t, msg in records:
                w.put(topic, t, msg)
        return list(w.files)


def slip_drive(seconds: float, seed: int, *, slip: bool = True) -> SlipDrive:
    config = SimConfig(wheel_slip=WheelSlipParams() if slip else None)
    sim = Simulator(None, backyard(0), seed=seed, config=config)
    rng = np.random.default_rng(seed)
    out = SlipDrive([], [], [], [], [])
    command, brake, hold = Command(0.0, 0.0), None, 0.0
    tick = 0
    while sim.time < seconds:
        if hold <= 0.0:
            hold = float(rng.uniform(0.5, 2.0))
            if rng.random() < 0.2:
                command, brake = Command(0.0, float(rng.uniform(-0.5, 0.5))), 6.0
            else:
                command = Command(float(rng.uniform(0.5, 3.5)), float(rng.uniform(-1.2, 1.2)))
                brake = None
        if tick % 5 == 0:
            out.cmd.append((sim.now_ns, command))
        sim.step(command, TICK_S, brake=brake)
        hold -= TICK_S
        tick += 1
        out.imu += sim.imu_samples()
        if tick % 4 == 0:
            out.odom.append(sim.odometry())
            out.truth.append(sim.state.speed)
        if tick % 5 == 0:
            out.pose.append(sim.pose())
    return out
