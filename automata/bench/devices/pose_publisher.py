"""A fake localizer: sends LOC2 datagrams of a source's pose over UDP at a fixed rate.

There is no bit-flip fault: LOC2 carries no checksum of its own because UDP's checksum
already rejects corrupted datagrams before they reach the listener.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import socket
import time
from collections.abc import Callable

from firmware_protocol import localization as loc2

PoseSource = Callable[[], tuple[float, float, float]]  # (x, y, theta) in the map frame


class PosePublisher:
    def __init__(
        self,
        source: PoseSource,
        target: tuple[str, int],
        rate_hz: float = 40.0,
        map_name: str = "backyard",
        seed: int = 0,
    ) -> None:
        self.source = source
        self.target = target
        self.period = 1.0 / rate_hz
        self.map_name = map_name
        self.sent = 0
        self.seq = 0
        self._rng = random.Random(seed)
        self._stalled = False
        self._garbage = 0
        self._reorder = 0
        self._sock: socket.socket | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._task = asyncio.create_task(self._run(), name="pose-publisher")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # Fault injection -----------------------------------------------------------------
    def stall(self) -> None:
        self._stalled = True

    def resume(self) -> None:
        self._stalled = False

    def send_garbage(self, datagrams: int) -> None:
        self._garbage += datagrams

    def send_out_of_order(self, datagrams: int) -> None:
        """The next datagrams carry an old sequence number, as a reordering network would."""
        self._reorder += datagrams

    def restart(self) -> None:
        """The bridge restarted: its sequence numbers begin again at zero."""
        self.seq = 0

    # -----------------------------------------------------------------------------------
    def datagram(self) -> bytes:
        x, y, theta = self.source()
        seq = self.seq
        if self._reorder:
            self._reorder -= 1
            seq = max(0, seq - 5)
        else:
            self.seq += 1
        theta = math.atan2(math.sin(theta), math.cos(theta))
        return loc2.encode(loc2.Pose2D(seq, time.time(), x, y, theta, self.map_name))

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        start = loop.time()
        k = 0
        while True:
            k += 1
            await asyncio.sleep(max(0.0, start + k * self.period - loop.time()))
            if self._stalled or self._sock is None:
                continue
            data = self.datagram()
            if self._garbage:
                self._garbage -= 1
                data = bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(1, 120)))
            with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
                self._sock.sendto(data, self.target)
                self.sent += 1
