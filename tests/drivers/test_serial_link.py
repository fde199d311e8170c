from __future__ import annotations

import asyncio
import contextlib
import os
import pty
import tty

import pytest

from automata.drivers.errors import DeviceNotFound, LinkLost
from automata.drivers.serial_link import SerialLink


@pytest.fixture
def pty_pair():
    master, slave = pty.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    yield master, path
    for fd in (master, slave):
        with contextlib.suppress(OSError):
            os.close(fd)


async def test_reads_and_writes_bytes(pty_pair) -> None:
    master, path = pty_pair
    async with SerialLink(path, 115200) as link:
        os.write(master, b"hello")
        got = b""
        while len(got) < 5:
            got += await asyncio.wait_for(link.read(), 5)
        assert got == b"hello"
        link.write(b"\x02\x01\x04\x40\x84\x03")
        assert os.read(master, 100) == b"\x02\x01\x04\x40\x84\x03"
        assert link.bytes_in == 5
        assert link.bytes_out == 6


async def test_missing_port_is_device_not_found(tmp_path) -> None:
    with pytest.raises(DeviceNotFound):
        SerialLink(str(tmp_path / "nope"), 115200).open()


async def test_vanished_port_raises_link_lost(pty_pair) -> None:
    master, path = pty_pair
    async with SerialLink(path, 115200) as link:
        reader = asyncio.create_task(link.read())
        await asyncio.sleep(0)
        os.close(master)  # what a USB unplug looks like from the slave side: EIO
        with pytest.raises(LinkLost):
            await asyncio.wait_for(reader, 5)


async def test_an_idle_port_waits_instead_of_reading_as_gone(pty_pair) -> None:
    master, path = pty_pair
    async with SerialLink(path, 115200) as link:
        reader = asyncio.create_task(link.read())
        await asyncio.sleep(0.05)
        assert not reader.done()  # idle is not end-of-file
        os.write(master, b"x")
        assert await asyncio.wait_for(reader, 5) == b"x"
