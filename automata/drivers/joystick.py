"""The operator's gamepad on the Linux joystick API (/dev/input/jsN).

Each event is 8 bytes, ``struct js_event {u32 time_ms; i16 value; u8 type; u8 number}``;
type 0x01 is a button, 0x02 an axis, and 0x80 flags the synthetic events the kernel sends on
open to report the initial state. A missing gamepad is not fatal (teleop is just off), but a
gamepad that vanishes while the car drives must read as "deadman released", so the driver
publishes a neutral state whenever it loses the device.
"""

from __future__ import annotations

import asyncio
import fcntl
import logging
import os
import struct
import time
from collections.abc import Callable

from automata.config import JoystickConfig
from automata.drivers.errors import DeviceNotFound, LinkLost
from automata.drivers.health import Health
from automata.drivers.reconnect import keep_connected
from automata.drivers.topic import Topic
from automata.messages import JoystickState

log = logging.getLogger(__name__)

EVENT = struct.Struct("<IhBB")
JS_EVENT_BUTTON = 0x01
JS_EVENT_AXIS = 0x02
JS_EVENT_INIT = 0x80
AXIS_FULL_SCALE = 32767.0
MAX_CONTROLS = 32  # js_event.number is a u8; gamepads have far fewer


def _jsiocgname(length: int) -> int:
    # _IOC(_IOC_READ, 'j', 0x13, len) from linux/joystick.h
    return (2 << 30) | (length << 16) | (ord("j") << 8) | 0x13


class JoystickMapper:
    """Raw axes/buttons -> the mapped fields of JoystickState, per the config."""

    def __init__(self, cfg: JoystickConfig) -> None:
        self.cfg = cfg
        self.axes = [0.0] * MAX_CONTROLS
        self.buttons = [False] * MAX_CONTROLS
        self.n_axes = 0
        self.n_buttons = 0

    def apply(self, data: bytes) -> int:
        """Apply whole events from ``data``; return how many bytes were used."""
        used = len(data) - len(data) % EVENT.size
        for _, value, kind, number in EVENT.iter_unpack(data[:used]):
            if number >= MAX_CONTROLS:
                continue
            kind &= ~JS_EVENT_INIT
            if kind == JS_EVENT_AXIS:
                self.axes[number] = max(-1.0, min(1.0, value / AXIS_FULL_SCALE))
                self.n_axes = max(self.n_axes, number + 1)
            elif kind == JS_EVENT_BUTTON:
                self.buttons[number] = value != 0
                self.n_buttons = max(self.n_buttons, number + 1)
        return used

    def state(self, t_host_ns: int) -> JoystickState:
        c = self.cfg
        throttle = self.axes[c.throttle_axis] * (-1.0 if c.invert_throttle else 1.0)
        steering = self.axes[c.steering_axis] * (-1.0 if c.invert_steering else 1.0)
        return JoystickState(
            t_host_ns=t_host_ns,
            axes=tuple(self.axes[: self.n_axes]),
            buttons=tuple(self.buttons[: self.n_buttons]),
            throttle=throttle,
            steering=steering,
            deadman=self.buttons[c.deadman_button],
            estop=self.buttons[c.estop_button],
        )


class JoystickDriver:
    def __init__(self, cfg: JoystickConfig, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.cfg = cfg
        self.clock = clock
        self.topic: Topic[JoystickState] = Topic("joystick")
        self.health = Health("joystick")

    async def run(self) -> None:
        """Follow the gamepad until cancelled; absent or lost, it reads as all released."""
        try:
            await keep_connected(self._session, self.health, log)
        finally:
            self._publish_released()

    def _publish_released(self) -> None:
        self.topic.publish(JoystickState(self.clock(), (), ()))

    async def _session(self) -> None:
        try:
            fd = os.open(self.cfg.device, os.O_RDONLY | os.O_NONBLOCK)
        except FileNotFoundError as e:
            raise DeviceNotFound(f"{self.cfg.device}: no gamepad") from e
        loop = asyncio.get_running_loop()
        mapper = JoystickMapper(self.cfg)
        pending = b""
        try:
            self.health.detail["name"] = _device_name(fd)
            self.health.set_connected(True)
            while True:
                data = _read(fd, self.cfg.device)
                if data is None:
                    await _readable(loop, fd)
                    continue
                pending += data
                used = mapper.apply(pending)
                pending = pending[used:]
                now = self.clock()
                self.health.record_message(now)
                self.topic.publish(mapper.state(now))
        finally:
            os.close(fd)
            self._publish_released()


def _read(fd: int, device: str) -> bytes | None:
    try:
        data = os.read(fd, EVENT.size * 64)
    except BlockingIOError:
        return None
    except OSError as e:
        raise LinkLost(f"{device}: {e.strerror}") from e
    if not data:
        raise LinkLost(f"{device}: end of file (gamepad gone)")
    return data


def _device_name(fd: int) -> str:
    buf = bytearray(128)
    try:
        fcntl.ioctl(fd, _jsiocgname(len(buf)), buf)
    except OSError:
        return "unknown (not a joystick device node)"
    return buf.split(b"\0", 1)[0].decode("utf-8", "replace")


async def _readable(loop: asyncio.AbstractEventLoop, fd: int) -> None:
    fut: asyncio.Future[None] = loop.create_future()
    loop.add_reader(fd, _wake, fut)
    try:
        await fut
    finally:
        loop.remove_reader(fd)


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
