"""The car's own latency, estimated from what the process commanded and measured.

A ring of the last ``LATENCY_WINDOW_S`` of commands and measurements, estimated every
``LATENCY_INTERVAL_S`` (off the control loop, in a worker thread: tens of ms of numpy) and
once at shutdown, logged beside the latency the learned model was trained with.
"""

from __future__ import annotations

import asyncio
import logging

from automata.config import Config
from automata.drivers.car_devices import CarDevices
from automata.latency import (
    LatencyError,
    ModelLatency,
    MotionHistory,
    MotionLog,
    estimate_latency,
)

log = logging.getLogger("automata.runtime")  # the process's lines, one logger name as before

# A minute holds enough command changes; half a minute between estimates is often enough to
# see a change and costs well under 0.1 % of a core.
LATENCY_WINDOW_S = 60.0
LATENCY_INTERVAL_S = 30.0


class CarLatency:
    """The motion history of one process and the latency line made from it."""

    def __init__(self, cfg: Config, model: ModelLatency | None, *, closed_loop: bool) -> None:
        """``closed_loop``: the car drives itself (`automata run`), which biases the estimate:
        the controller answers the motion it sees, so commands follow the motion as well as
        lead it; under the operator or the random driver they do not."""
        self.motion = MotionHistory(
            LATENCY_WINDOW_S,
            command_hz=cfg.controller.rate_hz,
            odom_hz=cfg.vesc.poll_rate_hz,
            imu_hz=cfg.imu.rate_hz,
        )
        self.model = model
        self.closed_loop = closed_loop
        if model is not None:
            log.info("model latency %s", model.line())

    def attach(self, devices: CarDevices) -> None:
        devices.vesc.topic.add_listener(self.motion.odometry)
        devices.imu.topic.add_listener(self.motion.imu)

    def command(self, now_ns: int, speed: float, curvature: float) -> None:
        self.motion.command(now_ns, speed, curvature)

    def line(self, history: MotionLog | None = None) -> str:
        """The car's latency over the last LATENCY_WINDOW_S beside the model's.

        ``history``: a copy of the rings (``self.motion.log()``, taken on the loop's thread);
        given one, this may run in any thread.
        """
        loop = " (closed loop)" if self.closed_loop else ""
        try:
            car = estimate_latency([self.motion.log() if history is None else history])
            text = f"car{loop} {car.line()}"
        except LatencyError as e:
            text = f"car{loop} not measured: {e}"
        if self.model is not None:
            text += f" | model {self.model.line()}"
        return text

    async def run(self) -> None:
        """Log the line every LATENCY_INTERVAL_S while the car moves (parked: nothing)."""
        while True:
            await asyncio.sleep(LATENCY_INTERVAL_S)
            line = await asyncio.to_thread(self.line, self.motion.log())
            if "not measured" not in line.split("|")[0]:
                log.info("latency: %s", line)
