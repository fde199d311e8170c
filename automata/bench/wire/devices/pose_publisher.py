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
from collections import deque
from collections.abc import Callable

from firmware_protocol import localization as loc2

PoseSource = Callable[[], tuple[float, float, float]]  # (x, y, theta) in the map frame

# How far back a reordered datagram comes from (in datagrams), as a late one on a real network.
REORDER_DEPTH = 5
# Poses kept for a lagging localizer to report from: a few seconds at 40 Hz.
HISTORY = 256


class PosePublisher:
    def __init__(
        self,
        source: PoseSource,
        target: tuple[str, int],
        rate_hz: float = 40.0,
        map_name: str = "backyard",
        seed: int = 0,
        wall_clock: Callable[[], float] = time.time,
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
        self._lag_s = 0.0
        self._wall_clock = wall_clock
        # (stamp, x, y, theta) of the source, newest last: what a lagging localizer reports.
        self._history: deque[tuple[float, float, float, float]] = deque(maxlen=HISTORY)
        self._sent_datagrams: deque[bytes] = deque(maxlen=REORDER_DEPTH)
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
        """The next datagrams are old ones sent again (old seq, old stamp), as a reordering
        network delivers a late datagram."""
        self._reorder += datagrams

    def lag(self, seconds: float) -> None:
        """From now on report the pose of ``seconds`` ago with its stamp, as a localizer that
        lags behind its sensors does; the datagrams still leave on time. ``lag(0)`` ends it."""
        if not seconds >= 0.0:
            raise ValueError(f"lag must be >= 0 s, got {seconds!r}")
        self._lag_s = seconds

    def restart(self) -> None:
        """The bridge restarted: its sequence numbers begin again at zero."""
        self.seq = 0

    # -----------------------------------------------------------------------------------
    def datagram(self) -> bytes:
        now = self._wall_clock()
        x, y, theta = self.source()
        self._history.append((now, x, y, theta))
        if self._reorder and self._sent_datagrams:
            self._reorder -= 1
            return self._sent_datagrams[0]  # the oldest kept: REORDER_DEPTH datagrams late
        stamp, x, y, theta = self._pose_at(now - self._lag_s)
        theta = math.atan2(math.sin(theta), math.cos(theta))
        data = loc2.encode(loc2.Pose2D(self.seq, stamp, x, y, theta, self.map_name))
        self.seq += 1
        self._sent_datagrams.append(data)
        return data

    def _pose_at(self, t: float) -> tuple[float, float, float, float]:
        """The newest recorded pose taken at or before ``t`` (the oldest kept if none is)."""
        if self._lag_s == 0.0:
            return self._history[-1]
        for sample in reversed(self._history):
            if sample[0] <= t:
                return sample
        oldest = self._history[0]
        return (min(oldest[0], t), *oldest[1:])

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
