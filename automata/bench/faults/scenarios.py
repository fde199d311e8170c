"""The fault matrix's scenarios, as data: each fault, how it is injected and restored, what must
happen (``Expect``), the input age that bounds the reaction, and the flow the operator's script
follows after it (``operator.Follow``).

The injections act on the mocked car of a ``Run`` (``automata.bench.faults.operator``).
"""

from __future__ import annotations

import signal
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from functools import partial
from typing import Literal

from automata.bench.faults.analysis import Expect
from automata.bench.faults.models import garbage_model
from automata.bench.faults.operator import (
    FAULT_HOLD_S,
    FIRMWARE_DEFAULT,
    Follow,
    Run,
    VescSetting,
)
from automata.bench.wire.car import CarError
from automata.config import Config

ESTOP_TAP_S = 0.010  # the e-stop tap
POSE_LAG_S = 0.300  # the lagging localizer
IMU_GARBAGE_BYTES = 256  # random bytes at the start of the IMU garbage, then corrupt frames


@dataclass(frozen=True)
class Fault:
    """One fault of the matrix: how it is injected and restored, and what must happen."""

    name: str
    title: str
    expect: Expect
    # The input's max age from the config (None: no input age bounds the reaction).
    max_age: Callable[[Config], float | None]
    inject: Callable[[Run], int]  # returns the wire's clock just after the injection
    restore: Callable[[Run], int] | None = None  # returns the wire's clock just after it
    operator: bool = False  # resuming needs a fresh deadman press
    # The operator link whose deadman arms the car (supervisor.deadman_link).
    link: Literal["joystick", "heartbeat"] = "joystick"
    vesc: VescSetting | None = None  # None: the car's recommended setting
    follow: Follow = Follow.STOP  # what the operator's script does after the injection


def _call(get: Callable[[Run], Callable[[], object]]) -> Callable[[Run], int]:
    """An injection (or restoration) that is one plain call on the wire's loop."""
    return lambda run: run.car.act(get(run))


def _await(get: Callable[[Run], Callable[[], Awaitable[object]]]) -> Callable[[Run], int]:
    """One awaited call on the wire's loop (a fake unplugged or plugged back in)."""
    return lambda run: run.car.act_async(get(run))


def _imu_garbage(run: Run) -> int:
    imu = run.wire.imu
    frames = round(FAULT_HOLD_S * run.cfg.imu.rate_hz)

    def inject() -> None:
        imu.garbage(IMU_GARBAGE_BYTES)
        imu.flip_bits(frames)  # every frame of the hold fails its CRC

    t = run.car.act(inject)
    # It restores itself: the corrupt frames are spent FAULT_HOLD_S later.
    run.t_back_ns = t + round(FAULT_HOLD_S * 1e9)
    return t


def _estop_tap(run: Run) -> int:
    js = run.joystick
    button = run.cfg.joystick.estop_button

    async def tap() -> int:
        t = run.wire.clock()  # the press; tap() returns after the release
        await js.tap(button, ESTOP_TAP_S)
        return t

    t = run.car.bench.run(tap)
    run.t_back_ns = t + round(ESTOP_TAP_S * 1e9)
    return t


def _sigkill(run: Run) -> int:
    proc = run.car.proc
    return run.car.act(lambda: proc.send_signal(signal.SIGKILL))


def _garbage_restart(run: Run) -> int:
    model = run.model_path
    if model is None:  # pragma: no cover - the setup copies the model for this fault
        raise CarError("no model copy to overwrite")
    proc = run.car.proc

    def swap_and_restart() -> None:
        garbage_model(model, model, seed=run.setup.seed)
        proc.send_signal(signal.SIGTERM)  # `systemctl restart`: stop, then start

    return run.car.act(swap_and_restart)


def _mark(run: Run) -> int:
    """No action: the fault (the NaN model) is there from the start."""
    return run.car.now_ns()


def _sup(key: str) -> Callable[[Config], float | None]:
    return lambda cfg: float(getattr(cfg.supervisor, key))


def _none(cfg: Config) -> float | None:
    return None


def _zero(cfg: Config) -> float | None:
    return 0.0  # an event, not an input that ages: the reaction has only the margin


def _faults() -> tuple[Fault, ...]:

    return (
        Fault(
            "imu_stall",
            "IMU stall",
            Expect.STOP,
            _sup("imu_max_age"),
            _call(lambda r: r.wire.imu.stall),
            _call(lambda r: r.wire.imu.resume),
        ),
        Fault(
            "imu_garbage",
            "IMU garbage",
            Expect.STOP,
            _sup("imu_max_age"),
            _imu_garbage,
        ),
        Fault(
            "pose_stop",
            "pose stop",
            Expect.STOP,
            _sup("localization_max_age"),
            _call(lambda r: r.wire.poses.stall),
            _call(lambda r: r.wire.poses.resume),
        ),
        Fault(
            "pose_lag",
            "pose lag 300 ms",
            Expect.STOP,
            _sup("localization_max_age"),
            _call(lambda r: partial(r.wire.poses.lag, POSE_LAG_S)),
            _call(lambda r: partial(r.wire.poses.lag, 0.0)),
        ),
        Fault(
            "lidar_drop",
            "LiDAR drop",
            Expect.STOP,
            _sup("lidar_max_age"),
            _await(lambda r: r.wire.lidar.unplug),
            _await(lambda r: r.wire.lidar.replug),
        ),
        Fault(
            "lidar_blind",
            "LiDAR blind",
            Expect.STOP,
            _sup("lidar_max_age"),
            _call(lambda r: partial(r.wire.lidar.blind, 1.0)),
            _call(lambda r: r.wire.lidar.unblind),
        ),
        Fault(
            "vesc_unplug",
            "VESC unplug",
            Expect.SILENT,
            _none,
            _await(lambda r: r.wire.vesc.unplug),
            _await(lambda r: r.wire.vesc.replug),
            follow=Follow.SILENT,
        ),
        Fault(
            "gamepad_radio_loss",
            "gamepad radio loss",
            Expect.STOP,
            _sup("joystick_max_age"),
            _call(lambda r: r.joystick.lose_radio),
            _call(lambda r: r.joystick.restore_radio),
            operator=True,
        ),
        Fault(
            "heartbeat_loss",
            "heartbeat link loss",
            Expect.STOP,
            _sup("joystick_max_age"),
            _call(lambda r: r.heartbeat.stall),
            _call(lambda r: r.heartbeat.resume),
            operator=True,
            link="heartbeat",
        ),
        Fault(
            "estop_tap",
            "e-stop tap 10 ms",
            Expect.STOP,
            _zero,
            _estop_tap,
            operator=True,
        ),
        Fault(
            "sigkill",
            "SIGKILL",
            Expect.SILENT,
            _none,
            _sigkill,
            operator=True,
            follow=Follow.RESTART,
        ),
        Fault(
            "sigkill_default",
            "SIGKILL",
            Expect.SILENT,
            _none,
            _sigkill,
            operator=True,
            vesc=FIRMWARE_DEFAULT,
            follow=Follow.RESTART,
        ),
        Fault(
            "model_nan",
            "model output NaN",
            Expect.DRIVE_ON,
            _none,
            _mark,
            follow=Follow.WATCH,
        ),
        Fault(
            "model_garbage_restart",
            "garbage model at restart",
            Expect.REFUSE,
            _zero,
            _garbage_restart,
            follow=Follow.REFUSE,
        ),
    )


FAULTS: tuple[Fault, ...] = _faults()
