"""One serial port as an asyncio byte link.

pyserial opens and configures the port (baud, 8N1, raw mode, exclusive lock, low latency);
the I/O itself is non-blocking ``os.read``/``os.write`` on its file descriptor driven by the
event loop's reader/writer callbacks. We chose this over pyserial-asyncio because that
package adds a transport/protocol layer (and a dependency) for what is a dozen lines here,
and its behaviour on a vanished port (EIO) is what we most need to control: here a USB
unplug surfaces as ``LinkLost`` from ``read()``/``write()``, and the driver's reconnect loop
opens the same stable path (/dev/vesc, a udev symlink) again when it returns.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import os
import termios

import serial

from automata.drivers.errors import DeviceNotFound, LinkLost

log = logging.getLogger(__name__)

READ_CHUNK = 4096
# Bytes we hold for a port that cannot take them: a stuck adapter must not grow memory.
# 8 KiB is far more than a control step's worth of VESC frames (tens of bytes).
WRITE_BUFFER_CAP = 8192

_LOST_ERRNOS = {errno.EIO, errno.ENXIO, errno.ENODEV, errno.EBADF, errno.EPIPE}


class SerialLink:
    def __init__(self, port: str, baud: int, *, low_latency: bool = True) -> None:
        self.port = port
        self.baud = baud
        self.low_latency = low_latency
        self.bytes_in = 0
        self.bytes_out = 0
        self.dropped_writes = 0
        self._serial: serial.Serial | None = None
        self._fd = -1
        self._out = bytearray()
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        """Open and configure the port. Opening a tty is non-blocking (O_NONBLOCK)."""
        if not os.path.exists(self.port):
            raise DeviceNotFound(f"{self.port}: no such device")
        ser = serial.Serial()
        ser.port = self.port
        ser.baudrate = self.baud
        ser.timeout = 0
        ser.write_timeout = 0
        ser.exclusive = True  # a second process on the VESC port would interleave frames
        try:
            ser.open()
        except serial.SerialException as e:
            if e.errno == errno.ENOENT:
                raise DeviceNotFound(f"{self.port}: {e}") from e
            raise LinkLost(f"{self.port}: cannot open: {e}") from e
        if self.low_latency:
            try:
                ser.set_low_latency_mode(True)
            except (OSError, ValueError) as e:
                # ptys and some adapters lack ASYNC_LOW_LATENCY; FTDI adapters get the
                # same effect from the udev rule's latency_timer=1.
                log.debug("%s: low-latency mode not available: %s", self.port, e)
        try:
            # pyserial's timeout=0 leaves VMIN=0, under which a non-blocking read of an idle
            # tty returns b"" instead of EAGAIN, indistinguishable from a hangup. VMIN=1 makes
            # idle mean EAGAIN, so b"" can only mean the device is gone.
            attrs = termios.tcgetattr(ser.fileno())
            attrs[6][termios.VMIN] = 1
            attrs[6][termios.VTIME] = 0
            termios.tcsetattr(ser.fileno(), termios.TCSANOW, attrs)
        except termios.error as e:
            ser.close()
            raise LinkLost(f"{self.port}: cannot configure the tty: {e}") from e
        self._serial = ser
        self._fd = ser.fileno()
        self._loop = asyncio.get_running_loop()

    def close(self) -> None:
        if self._serial is None:
            return
        assert self._loop is not None
        self._loop.remove_reader(self._fd)
        self._loop.remove_writer(self._fd)
        try:
            self._serial.close()
        except (OSError, serial.SerialException) as e:
            log.debug("%s: error on close (port already gone?): %s", self.port, e)
        self._serial = None
        self._fd = -1
        self._out.clear()

    async def __aenter__(self) -> SerialLink:
        self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    async def read(self) -> bytes:
        """Wait for and return the next bytes (at least one). Raises LinkLost."""
        while True:
            data = self._read_now()
            if data:
                return data
            await self._wait_readable()

    async def read_within(self, timeout_s: float) -> bytes | None:
        """The next bytes, or None if none arrive within ``timeout_s``. Raises LinkLost.

        A timer on the same future the fd reader completes, not asyncio.wait_for (which on
        Python 3.10/3.11 can swallow a cancellation that lands as the read completes) and
        not a task per read (the VN-100 reads 200 times a second).
        """
        assert self._loop is not None
        deadline = self._loop.time() + timeout_s
        while True:
            data = self._read_now()
            if data:
                return data
            remaining = deadline - self._loop.time()
            if remaining <= 0:
                return None
            await self._wait_readable(remaining)

    def _read_now(self) -> bytes:
        if self._serial is None:
            raise LinkLost(f"{self.port}: not open")
        try:
            data = os.read(self._fd, READ_CHUNK)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno in _LOST_ERRNOS:
                raise LinkLost(f"{self.port}: {os.strerror(e.errno or 0)}") from e
            raise
        if not data:
            raise LinkLost(f"{self.port}: end of file (device gone)")
        self.bytes_in += len(data)
        return data

    async def _wait_readable(self, timeout_s: float | None = None) -> None:
        """Until the port is readable (or ``timeout_s`` has passed)."""
        assert self._loop is not None
        fut = self._loop.create_future()
        self._loop.add_reader(self._fd, _set_done, fut)
        timer = None if timeout_s is None else self._loop.call_later(timeout_s, _set_done, fut)
        try:
            await fut
        finally:
            if timer is not None:
                timer.cancel()
            if self._serial is not None:
                self._loop.remove_reader(self._fd)

    def write(self, data: bytes) -> None:
        """Queue bytes for the port without blocking; what the port refuses is kept, capped."""
        if self._serial is None:
            raise LinkLost(f"{self.port}: not open")
        if self._out:
            self._buffer(data)
            return
        try:
            n = os.write(self._fd, data)
        except BlockingIOError:
            n = 0
        except OSError as e:
            if e.errno in _LOST_ERRNOS:
                raise LinkLost(f"{self.port}: {os.strerror(e.errno or 0)}") from e
            raise
        self.bytes_out += n
        if n < len(data):
            self._buffer(data[n:])

    def _buffer(self, data: bytes) -> None:
        if len(self._out) + len(data) > WRITE_BUFFER_CAP:
            # Stale commands are worse than none: drop the backlog, keep the newest.
            self.dropped_writes += 1
            self._out.clear()
        self._out += data
        assert self._loop is not None
        self._loop.add_writer(self._fd, self._flush)

    def _flush(self) -> None:
        assert self._loop is not None
        try:
            n = os.write(self._fd, self._out)
        except BlockingIOError:
            return
        except OSError:
            # The reader side sees the same loss and raises LinkLost for the driver.
            self._out.clear()
            n = 0
        self.bytes_out += n
        del self._out[:n]
        if not self._out:
            self._loop.remove_writer(self._fd)


def _set_done(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
