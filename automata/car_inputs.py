"""The car's inputs, declared once: every sensor and operator link the car listens to.

Each row of ``CAR_INPUTS`` names the input's device (its driver in ``CarDevices``), its
``StepInputs`` field (the newest sample, None until one came), the sample type its topic
carries, the recording topic it is kept on (None: not recorded), whether the step is fed each
sample as it arrives (``ControlStep.imu``, ``.scan``, ``.pose``), how the supervisor reads it
(``Watch``: its age stops the car; ``operator_link``: the whole sample, for the deadman and the
e-stops) and when the car does not start without it (``required``).

The rest is derived from the table: the device set and which devices are required
(``CarDevices``), the step's inputs from the drivers (``CarDevices.newest``), the supervisor's
inputs, max ages, stale reasons and watched set (``control.supervisor``), the runtime's wiring
(``Assembly.attach``), the recorded topics (``SENSOR_TOPICS``) and the schema's names for them
(``record.schema.TOPIC_IMU``, ...). Where typing needs explicit fields (``StepInputs``,
``SupervisorInputs``, ``CarDevices``) or a method per input (``ControlStep``, ``Assembly``),
and where the recording says how to encode a topic (``record.schema.TOPICS``), each module
checks itself against the table when it is imported (its ``check_table``): a row it lacks
stops the import. A new sensor is a row here, its driver's field in ``CarDevices``, its
``StepInputs`` field and its topic's encoding; a watched one also its ``Input``, its
``supervisor`` max age and its stale ``Reason``. Each has its row in docs/SAFETY.md: what
stops the car when it fails.
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields
from enum import Enum
from typing import TYPE_CHECKING, Final

from automata.messages import ImuSample, JoystickState, Odometry, OperatorHeartbeat, Pose, Scan

if TYPE_CHECKING:
    from automata.config import Config, SupervisorConfig

Sample = ImuSample | Odometry | Scan | Pose | JoystickState | OperatorHeartbeat
"""What a car input's topic carries (every one has its host receive time, ``t_host_ns``)."""


class TableMismatch(TypeError):
    """A class's fields are not what the car's inputs' table says (raised at import)."""


class Input(str, Enum):
    """An input whose age the supervisor watches (a row's ``Watch``)."""

    IMU = "imu"
    LOCALIZATION = "localization"
    LIDAR = "lidar"
    VESC = "vesc"


@dataclass(frozen=True, slots=True)
class Watch:
    """The supervisor stops the car while the input is older than its max age, or never came."""

    input: Input
    max_age: Callable[[SupervisorConfig], float]  # s, the supervisor section's setting
    stale: str  # the supervisor's Reason (its value) when it is too old


@dataclass(frozen=True, slots=True)
class CarInput:
    """One input of the car: see the module's docstring for what each part reaches."""

    name: str  # its driver's field in CarDevices, its task's and its required name
    field: str  # its StepInputs field
    sample: type[Sample]
    topic: str | None  # its recording topic (None: not recorded)
    required: Callable[[Config], bool]  # the car does not start without it
    feeds_step: bool = False  # each sample goes to ControlStep.<field> as it arrives
    watch: Watch | None = None
    operator_link: bool = False  # the supervisor reads the whole sample (deadman, e-stops)


def _deadman_on_heartbeat(cfg: Config) -> bool:
    sup = cfg.supervisor
    return sup.require_deadman and sup.deadman_link == "heartbeat"


# In the order of the devices (the status line's, the driver tasks', readiness's).
CAR_INPUTS: Final[tuple[CarInput, ...]] = (
    CarInput(
        name="imu",
        field="imu",
        sample=ImuSample,
        topic="/imu",
        required=lambda cfg: cfg.imu.required,
        feeds_step=True,
        watch=Watch(Input.IMU, lambda sup: sup.imu_max_age, "imu_stale"),
    ),
    CarInput(
        name="vesc",
        field="odometry",
        sample=Odometry,
        topic="/odom",
        required=lambda cfg: cfg.vesc.required,
        watch=Watch(Input.VESC, lambda sup: sup.vesc_max_age, "vesc_stale"),
    ),
    CarInput(
        name="lidar",
        field="scan",
        sample=Scan,
        topic="/scan",
        required=lambda cfg: cfg.lidar.required,
        feeds_step=True,
        watch=Watch(Input.LIDAR, lambda sup: sup.lidar_max_age, "lidar_stale"),
    ),
    CarInput(
        name="localization",
        field="pose",
        sample=Pose,
        topic="/pose",
        required=lambda cfg: cfg.localization.required,
        feeds_step=True,
        watch=Watch(Input.LOCALIZATION, lambda sup: sup.localization_max_age, "localization_stale"),
    ),
    CarInput(
        name="joystick",
        field="joystick",
        sample=JoystickState,
        topic="/joystick",
        required=lambda cfg: cfg.joystick.required,
        operator_link=True,
    ),
    CarInput(
        name="heartbeat",
        field="heartbeat",
        sample=OperatorHeartbeat,
        topic=None,
        # No setting of its own: required when it carries the deadman.
        required=_deadman_on_heartbeat,
        operator_link=True,
    ),
)

WATCHED: Final = tuple(row for row in CAR_INPUTS if row.watch is not None)


def watch_of(row: CarInput) -> Watch:
    """The row's ``Watch`` (a row of ``WATCHED``)."""
    if row.watch is None:
        raise TableMismatch(f"{row.name} is not watched by the supervisor")
    return row.watch


def recorded_topic(name: str, table: Iterable[CarInput] = CAR_INPUTS) -> str:
    """The recording topic of the input ``name`` (``TableMismatch``: no such input, or not
    recorded)."""
    for row in table:
        if row.name == name and row.topic is not None:
            return row.topic
    raise TableMismatch(f"no recorded car input {name!r}")


def recorded_topics(table: Iterable[CarInput] = CAR_INPUTS) -> frozenset[str]:
    """The recording topics of the inputs that are recorded."""
    return frozenset(row.topic for row in table if row.topic is not None)


def match_fields(cls: type, wanted: Iterable[str]) -> None:
    """Raise ``TableMismatch`` unless the dataclass ``cls`` has exactly the fields ``wanted``."""
    have = {f.name for f in fields(cls)}
    want = set(wanted)
    if have != want:
        raise TableMismatch(
            f"{cls.__name__}'s fields differ from the car's inputs: "
            f"missing {sorted(want - have)}, not in the table {sorted(have - want)}"
        )


@dataclass(frozen=True, slots=True)
class StepInputs:
    """The newest sample of each input (None: never received) and the process's state."""

    imu: ImuSample | None = None
    pose: Pose | None = None
    scan: Scan | None = None
    odometry: Odometry | None = None
    joystick: JoystickState | None = None
    heartbeat: OperatorHeartbeat | None = None
    shutdown: bool = False


def step_fields(table: Sequence[CarInput] = CAR_INPUTS) -> list[str]:
    """``StepInputs``' fields: one per input, and the shutdown request."""
    return [row.field for row in table] + ["shutdown"]


def check_table(table: Sequence[CarInput]) -> None:
    """Raise ``TableMismatch`` unless ``table``'s rows are distinct, its watched rows are
    ``Input``'s members, and ``StepInputs`` has one field of each row's sample type."""
    for what, values in (
        ("name", [row.name for row in table]),
        ("field", [row.field for row in table]),
        ("topic", [row.topic for row in table if row.topic is not None]),
    ):
        if len(set(values)) != len(values):
            raise TableMismatch(f"two car inputs share a {what}: {values}")
    watched = {row.name: watch_of(row).input.value for row in table if row.watch is not None}
    if sorted(watched.values()) != sorted(i.value for i in Input):
        raise TableMismatch(
            f"the watched rows' inputs {watched} are not Input's {[i.value for i in Input]}"
        )
    match_fields(StepInputs, step_fields(table))
    hints = typing.get_type_hints(StepInputs)
    for row in table:
        if hints[row.field] != row.sample | None:
            raise TableMismatch(f"StepInputs.{row.field} is {hints[row.field]}, not {row.sample}")


check_table(CAR_INPUTS)
