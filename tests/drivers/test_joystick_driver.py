from __future__ import annotations

import asyncio
import contextlib

import pytest

from automata.bench.devices.fake_joystick import FakeJoystick
from automata.config import JoystickConfig
from automata.drivers.joystick import (
    EVENT,
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    JS_EVENT_INIT,
    JoystickDriver,
    JoystickMapper,
)
from automata.messages import JoystickState


def test_mapping_inverts_axes_and_reads_buttons() -> None:
    cfg = JoystickConfig()
    m = JoystickMapper(cfg)
    data = (
        EVENT.pack(0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 7)
        + EVENT.pack(1, -32767, JS_EVENT_AXIS, cfg.throttle_axis)  # stick pushed up
        + EVENT.pack(2, 16384, JS_EVENT_AXIS, cfg.steering_axis)  # half right
        + EVENT.pack(3, 1, JS_EVENT_BUTTON, cfg.deadman_button)
        + b"\x01\x02"  # a partial event stays for the next read
    )
    assert m.apply(data) == 4 * EVENT.size
    s = m.state(10)
    assert s.throttle == 1.0
    assert s.steering == pytest.approx(-0.5, abs=1e-3)  # right is negative curvature
    assert s.deadman
    assert not s.estop
    assert len(s.axes) == 8


async def _wait(driver: JoystickDriver, pred) -> JoystickState:
    async def go() -> JoystickState:
        latest = driver.topic.latest
        if latest is not None and pred(latest):
            return latest
        async for s in driver.topic.subscribe():
            if pred(s):
                return s
        raise AssertionError

    return await asyncio.wait_for(go(), 5)


async def test_driver_follows_the_fake_and_releases_on_unplug(tmp_path) -> None:
    cfg = JoystickConfig(device=str(tmp_path / "js0"))
    driver = JoystickDriver(cfg)
    fake = FakeJoystick(cfg.device)
    task = asyncio.create_task(driver.run())
    try:
        waiting = asyncio.ensure_future(_wait(driver, lambda s: s.deadman))
        await asyncio.sleep(0.05)  # absent at first: the driver keeps retrying, not failing
        assert not driver.health.connected
        fake.open()
        await asyncio.sleep(0)
        fake.button(cfg.deadman_button, True)
        fake.axis(cfg.throttle_axis, -0.5)
        await waiting
        s = await _wait(driver, lambda s: s.throttle > 0.4)
        assert s.deadman
        released = asyncio.ensure_future(_wait(driver, lambda s: not s.deadman))
        await asyncio.sleep(0)
        fake.close()
        await released
        fake.open()
        fake.button(cfg.estop_button, True)
        s = await _wait(driver, lambda s: s.estop)
        assert driver.health.connected
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        fake.close()
