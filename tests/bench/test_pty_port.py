from __future__ import annotations

import asyncio

import pytest

from automata.bench.wire.devices.pty_port import PtyPort
from automata.drivers.errors import LinkLost
from automata.drivers.serial_link import SerialLink


async def test_bytes_cross_and_unplug_replug_keeps_the_path(tmp_path) -> None:
    port = PtyPort(tmp_path / "vesc")
    port.open()
    try:
        link = SerialLink(str(port.path), 115200)
        await link.open()
        link.write(b"ping")
        assert await asyncio.wait_for(port.read(), 5) == b"ping"
        port.write(b"pong")
        assert await asyncio.wait_for(link.read(), 5) == b"pong"

        reading = asyncio.create_task(link.read())
        await asyncio.sleep(0)
        port.replug()
        with pytest.raises(LinkLost):
            await asyncio.wait_for(reading, 5)
        await link.close()
        assert port.path.is_symlink()
        assert port.plugged
        assert str(port.path.readlink()) == port.tty_name

        async with SerialLink(str(port.path), 115200) as again:
            port.write(b"back")
            assert await asyncio.wait_for(again.read(), 5) == b"back"
    finally:
        port.close()
    assert not port.path.exists()


async def test_writes_while_nobody_reads_are_lost_not_blocking(tmp_path) -> None:
    port = PtyPort(tmp_path / "imu")
    port.open()
    try:
        for _ in range(200):
            port.write(b"x" * 4096)  # far beyond the kernel's pty buffer
        assert port.bytes_lost > 0
    finally:
        port.close()
