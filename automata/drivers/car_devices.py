"""The car's devices and operator links, built from one config: what the runtime and
`automata devices` run. One driver per row of the car's inputs (``automata.car_inputs``), in
its order; which are required, and the step's inputs from them, follow from the table."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from automata.car_inputs import CAR_INPUTS, CarInput, StepInputs, match_fields
from automata.config import Config
from automata.drivers.health import Health
from automata.drivers.heartbeat import HeartbeatDriver
from automata.drivers.hokuyo import HokuyoDriver
from automata.drivers.joystick import JoystickDriver
from automata.drivers.localization import LocalizationDriver
from automata.drivers.topic import Topic
from automata.drivers.vesc import VescDriver
from automata.drivers.vn100 import Vn100Driver


class Driver(Protocol):
    health: Health

    @property
    def topic(self) -> Topic[Any]: ...

    async def run(self) -> None: ...


@dataclass(frozen=True)
class CarDevices:
    imu: Vn100Driver
    vesc: VescDriver
    lidar: HokuyoDriver
    localization: LocalizationDriver
    joystick: JoystickDriver
    heartbeat: HeartbeatDriver
    required: frozenset[str]

    @classmethod
    def from_config(cls, cfg: Config, clock: Callable[[], int] = time.monotonic_ns) -> CarDevices:
        return cls(
            imu=Vn100Driver(cfg.imu, clock=clock),
            vesc=VescDriver(cfg.vesc, cfg.car, clock=clock),
            lidar=HokuyoDriver(cfg.lidar, clock=clock),
            localization=LocalizationDriver(cfg.localization, clock=clock),
            joystick=JoystickDriver(cfg.joystick, clock=clock),
            heartbeat=HeartbeatDriver(cfg.heartbeat, clock=clock),
            required=frozenset(row.name for row in CAR_INPUTS if row.required(cfg)),
        )

    def driver(self, name: str) -> Driver:
        """The driver of the input ``name`` (a row's ``name``)."""
        driver: Driver = getattr(self, name)
        return driver

    def items(self) -> Iterator[tuple[str, Driver]]:
        """Every input's name and driver, in the table's order."""
        for row in CAR_INPUTS:
            yield row.name, self.driver(row.name)

    def newest(self, *, shutdown: bool) -> StepInputs:
        """The step's inputs: each driver's newest sample, and the shutdown request."""
        latest = {row.field: self.driver(row.name).topic.latest for row in CAR_INPUTS}
        return StepInputs(**latest, shutdown=shutdown)


def check_table(table: Sequence[CarInput]) -> None:
    """Raise ``TableMismatch`` unless ``CarDevices`` has one driver per input of ``table``."""
    match_fields(CarDevices, [row.name for row in table] + ["required"])


check_table(CAR_INPUTS)
