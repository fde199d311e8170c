"""The car's inputs, declared once: every row reaches each place derived from the table, and a
row that a typed class does not spell out stops its module's import."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from automata import car_inputs, config
from automata.bench.sim.lidar_sim import BEAM_ANGLES
from automata.car_inputs import (
    CAR_INPUTS,
    WATCHED,
    CarInput,
    Sample,
    StepInputs,
    TableMismatch,
    Watch,
    recorded_topic,
    recorded_topics,
    watch_of,
)
from automata.config import CarConfig, Config, SupervisorConfig, load, shipped
from automata.control import step, supervisor
from automata.control.supervisor import (
    Input,
    Reason,
    Supervisor,
    SupervisorInputs,
    monitored_inputs,
)
from automata.drivers import car_devices
from automata.drivers.car_devices import CarDevices
from automata.messages import (
    Command,
    ImuSample,
    JoystickState,
    Odometry,
    OperatorHeartbeat,
    Pose,
    Scan,
)
from automata.record import schema
from automata.record.reader import RecordingReader
from automata.runtime import assembly
from automata.runtime.assembly import SENSOR_TOPICS, onboard

T0 = 1_000_000_000
MS = 1_000_000


def sample(kind: type[Sample], t: int) -> Sample:
    """A valid sample of ``kind`` received at ``t``."""
    makers: dict[type, Callable[[], Sample]] = {
        ImuSample: lambda: ImuSample(t, t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)),
        Odometry: lambda: Odometry(t, 0.0, 0.0, 16.0, 0),
        Pose: lambda: Pose(t, t / 1e9, 0.0, 0.0, 0.0, "backyard", 1),
        Scan: lambda: Scan(
            t, t // MS, np.full(BEAM_ANGLES.size, 25.0, dtype=np.float32), BEAM_ANGLES
        ),
        JoystickState: lambda: JoystickState(t, (), (False,) * 11),
        OperatorHeartbeat: lambda: OperatorHeartbeat(t, 1, 1, 0.0, deadman=False),
    }
    return makers[kind]()


@pytest.fixture
def cfg(tmp_path: Path) -> Config:
    cfg = load(shipped("bench"))
    return replace(cfg, record=replace(cfg.record, directory=tmp_path))


def test_the_devices_are_the_rows_in_their_order(cfg: Config) -> None:
    devices = CarDevices.from_config(cfg)
    assert [name for name, _ in devices.items()] == [row.name for row in CAR_INPUTS]
    assert len({id(driver) for _, driver in devices.items()}) == len(CAR_INPUTS)


def name(row: CarInput) -> str:
    return row.name


# The heartbeat has no section setting of its own (its rule is the next test's).
@pytest.mark.parametrize("row", [r for r in CAR_INPUTS if r.name != "heartbeat"], ids=name)
def test_a_device_is_required_as_its_section_says(row: CarInput) -> None:
    for required in (True, False):
        cfg = config.from_dict({row.name: {"required": required}})
        assert (row.name in CarDevices.from_config(cfg).required) is required


def test_the_heartbeat_is_required_when_it_carries_the_deadman() -> None:
    on = config.from_dict({"supervisor": {"deadman_link": "heartbeat"}})
    off = config.from_dict({"supervisor": {"deadman_link": "joystick"}})
    assert "heartbeat" in CarDevices.from_config(on).required
    assert "heartbeat" not in CarDevices.from_config(off).required


def test_each_drivers_newest_sample_is_its_step_input(cfg: Config) -> None:
    devices = CarDevices.from_config(cfg)
    sent = {}
    for k, row in enumerate(CAR_INPUTS):
        sent[row.field] = sample(row.sample, T0 + k)
        devices.driver(row.name).topic.publish(sent[row.field])
    assert devices.newest(shutdown=True) == StepInputs(**sent, shutdown=True)
    assert devices.newest(shutdown=False) == StepInputs(**sent)


def fresh(now: int) -> dict[str, Sample]:
    return {row.field: sample(row.sample, now) for row in CAR_INPUTS}


@pytest.mark.parametrize("row", WATCHED, ids=name)
def test_each_watched_input_gone_stale_stops_the_car_with_its_reason(row: CarInput) -> None:
    sup_cfg = SupervisorConfig(require_deadman=False)
    watch = watch_of(row)
    max_age_ns = round(watch.max_age(sup_cfg) * 1e9)
    sup = Supervisor(sup_cfg, CarConfig())
    now = T0
    assert sup.step(SupervisorInputs.from_step(StepInputs(**fresh(now))), None, now).reasons == (
        Reason.NO_COMMAND,
    )
    now += max_age_ns  # at its max age: still fresh
    inputs = fresh(now) | {row.field: sample(row.sample, T0)}
    out = sup.step(SupervisorInputs.from_step(StepInputs(**inputs)), Command(0.5, 0.0), now)
    assert out.reasons == ()
    now += 1
    inputs = fresh(now) | {row.field: sample(row.sample, T0)}
    out = sup.step(SupervisorInputs.from_step(StepInputs(**inputs)), Command(0.5, 0.0), now)
    assert out.reasons == (Reason(watch.stale),)
    missing = StepInputs(**(fresh(now) | {row.field: None}))
    out = sup.step(SupervisorInputs.from_step(missing), Command(0.5, 0.0), now)
    assert out.reasons == (Reason(watch.stale),)


def test_the_operator_links_reach_the_supervisor_whole() -> None:
    inputs = SupervisorInputs.from_step(StepInputs(**fresh(T0)))
    for row in CAR_INPUTS:
        if row.operator_link:
            assert getattr(inputs, row.field) == sample(row.sample, T0)


def test_every_watched_input_is_monitored_unless_its_device_is_not_required() -> None:
    default = config.from_dict({})
    assert monitored_inputs(default, "run") == {watch_of(row).input for row in WATCHED}
    assert set(Input) == {watch_of(row).input for row in WATCHED}
    for row in WATCHED:
        cfg = config.from_dict({row.name: {"required": False}})
        assert watch_of(row).input not in monitored_inputs(cfg, "run")


def test_every_recorded_input_is_recorded_on_its_topic(cfg: Config) -> None:
    devices, built = onboard(cfg, "run", seed=None, clock=lambda: T0)
    for row in CAR_INPUTS:
        devices.driver(row.name).topic.publish(sample(row.sample, T0 + 1))
    assert built.recorder is not None
    built.recorder.close()
    recorded = {r.topic: r.message for r in RecordingReader(built.recorder.files)}
    assert set(recorded) == SENSOR_TOPICS == recorded_topics()
    for row in CAR_INPUTS:
        if row.topic is not None:
            assert type(recorded[row.topic]) is row.sample
            assert schema.TOPICS[row.topic].message_type is row.sample
            assert recorded_topic(row.name) == row.topic
        else:
            with pytest.raises(TableMismatch, match=row.name):
                recorded_topic(row.name)


WHEEL = CarInput(
    name="wheel",
    field="wheel",
    sample=Odometry,
    topic="/wheel",
    required=lambda cfg: True,
    feeds_step=True,
    watch=Watch(Input.VESC, lambda sup: sup.vesc_max_age, "wheel_stale"),
)


@pytest.mark.parametrize(
    "check",
    [
        car_inputs.check_table,
        step.check_table,
        supervisor.check_table,
        car_devices.check_table,
        assembly.check_table,
        schema.check_table,
    ],
    ids=lambda check: check.__module__,
)
def test_a_new_row_is_refused_where_the_inputs_are_spelled_out(
    check: Callable[[Sequence[CarInput]], None],
) -> None:
    check(CAR_INPUTS)  # the shipped table passes: the modules imported
    with pytest.raises(TableMismatch, match="wheel"):
        check((*CAR_INPUTS, WHEEL))
