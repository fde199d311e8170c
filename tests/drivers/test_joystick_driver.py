from __future__ import annotations

import asyncio
import contextlib

import pytest

from automata.bench.wire.devices.fake_joystick import FakeJoystick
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


# --- press edges latched as counts (a tap between two control steps is not lost) -------------


def test_a_press_and_release_in_one_read_still_counts_the_press() -> None:
    cfg = JoystickConfig()
    m = JoystickMapper(cfg)
    m.apply(
        EVENT.pack(0, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, cfg.estop_button)
        + EVENT.pack(0, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, cfg.deadman_button)
    )
    m.apply(
        EVENT.pack(1, 1, JS_EVENT_BUTTON, cfg.estop_button)
        + EVENT.pack(11, 0, JS_EVENT_BUTTON, cfg.estop_button)
        + EVENT.pack(12, 1, JS_EVENT_BUTTON, cfg.deadman_button)
        + EVENT.pack(13, 1, JS_EVENT_BUTTON, cfg.deadman_button)  # a repeat is no new press
        + EVENT.pack(14, 1, JS_EVENT_BUTTON, 0)  # another button: not counted
    )
    s = m.state(20)
    assert not s.estop
    assert s.estop_presses == 1
    assert s.deadman
    assert s.deadman_presses == 1


def test_the_initial_state_on_open_is_not_a_press() -> None:
    cfg = JoystickConfig()
    m = JoystickMapper(cfg, session=3, deadman_presses=5, estop_presses=2)
    m.apply(
        EVENT.pack(0, 1, JS_EVENT_BUTTON | JS_EVENT_INIT, cfg.deadman_button)
        + EVENT.pack(0, 1, JS_EVENT_BUTTON | JS_EVENT_INIT, cfg.estop_button)
    )
    s = m.state(1)
    assert s.deadman
    assert s.estop
    assert (s.deadman_presses, s.estop_presses, s.session) == (5, 2, 3)


def test_the_same_events_byte_by_byte_count_the_same() -> None:
    cfg = JoystickConfig()
    data = (
        EVENT.pack(1, 1, JS_EVENT_BUTTON, cfg.estop_button)
        + EVENT.pack(2, 0, JS_EVENT_BUTTON, cfg.estop_button)
        + EVENT.pack(3, 1, JS_EVENT_BUTTON, cfg.estop_button)
    )
    m = JoystickMapper(cfg)
    pending = b""
    for i in range(len(data)):
        pending += data[i : i + 1]
        pending = pending[m.apply(pending) :]
    assert m.state(0).estop_presses == 2
    assert m.state(0).estop


async def test_counts_and_session_survive_a_reconnect_and_a_lost_radio(tmp_path) -> None:
    cfg = JoystickConfig(device=str(tmp_path / "js0"))
    driver = JoystickDriver(cfg)
    fake = FakeJoystick(cfg.device)
    fake.open()
    task = asyncio.create_task(driver.run())
    try:
        await _wait(driver, lambda s: s.present and s.session == 1)
        await fake.tap(cfg.estop_button, 0.0)  # quicker than any control period
        s = await _wait(driver, lambda s: s.estop_presses == 1 and not s.estop)
        fake.button(cfg.deadman_button, True)
        await _wait(driver, lambda s: s.deadman and s.deadman_presses == 1)
        # Out of range: the receiver goes silent, the driver keeps the held deadman.
        fake.lose_radio()
        fake.button(cfg.deadman_button, False)
        fake.button(cfg.estop_button, True)
        published = driver.topic.published
        await asyncio.sleep(0.05)
        assert driver.topic.published == published
        assert driver.topic.latest is not None
        assert driver.topic.latest.deadman
        fake.restore_radio()  # back: what changed meanwhile arrives
        s = await _wait(driver, lambda s: s.estop and not s.deadman)
        assert s.estop_presses == 2
        # Unplugged and replugged with the deadman held: no press, a new session.
        fake.close()
        s = await _wait(driver, lambda s: not s.present)
        assert (s.session, s.estop_presses, s.deadman_presses) == (1, 2, 1)
        fake.button(cfg.deadman_button, True)  # held while unplugged
        fake.open()
        s = await _wait(driver, lambda s: s.present and s.deadman)
        assert (s.session, s.estop_presses, s.deadman_presses) == (2, 2, 1)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        fake.close()
