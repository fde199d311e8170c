"""The device side of a pseudo-terminal, behind a stable path like udev's /dev/vesc.

A fake serial device owns the pty master; the driver opens the slave through ``path``, a
symlink that survives an unplug: ``unplug()`` closes the pty (the driver's reads fail with
EIO, as on a USB unplug) and removes the link; ``replug()`` makes a new pty and points the
same link at it, as udev does when the device re-enumerates. Like a UART, bytes written while
nobody reads are lost once the kernel's buffer is full, rather than blocking the device.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import pty
import tty
from pathlib import Path

READ_CHUNK = 4096


class PtyPort:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.bytes_lost = 0
        self._master = -1
        self._slave = -1
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def plugged(self) -> bool:
        return self._master >= 0

    @property
    def tty_name(self) -> str:
        return os.ttyname(self._slave)

    def open(self) -> None:
        """Create the pty and the link. Call from the event loop that will run the device."""
        self._loop = asyncio.get_running_loop()
        master, slave = pty.openpty()
        # Raw from birth: a cooked pty would echo the device's own output back to it
        # before the driver has opened the port and set raw mode itself.
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self.path.with_name(self.path.name + ".tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(self.tty_name)
        tmp.replace(self.path)  # atomic: the driver never sees a missing or dangling link

    def close(self) -> None:
        """Unplug for good: close the pty and remove the link."""
        if self._master >= 0:
            if self._loop is not None:
                self._loop.remove_reader(self._master)
            os.close(self._master)
            os.close(self._slave)
            self._master = self._slave = -1
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    unplug = close

    def replug(self) -> None:
        self.close()
        self.open()

    def write(self, data: bytes) -> None:
        if self._master < 0:
            self.bytes_lost += len(data)
            return
        try:
            n = os.write(self._master, data)
        except (BlockingIOError, OSError):
            n = 0
        self.bytes_lost += len(data) - n

    async def read(self) -> bytes:
        """The next bytes the driver wrote; b"" once unplugged."""
        while self._master >= 0:
            try:
                data = os.read(self._master, READ_CHUNK)
            except BlockingIOError:
                data = b""
            except OSError:
                # EIO: no slave open (the driver closed the port). The device stays
                # plugged; it just hears nothing until the driver opens it again.
                data = b""
            if data:
                return data
            await self._readable()
        return b""

    async def _readable(self) -> None:
        assert self._loop is not None
        fut = self._loop.create_future()
        fd = self._master
        self._loop.add_reader(fd, _wake, fut)
        try:
            await fut
        finally:
            if self._master == fd:
                self._loop.remove_reader(fd)


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
