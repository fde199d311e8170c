"""A fake operator heartbeat sender: OPHB datagrams over UDP at a fixed rate.

It speaks the real bytes (firmware_protocol/heartbeat.py's ``Sender``, the same one the
laptop sender runs). For fault injection: ``stall()``/``resume()`` (the laptop went out of
Wi-Fi or to sleep: nothing is sent, the session goes on), ``restart()`` (the sender process
restarted: a new session), ``send_garbage(n)`` and ``send_out_of_order(n)``. The operator's
buttons are the ``deadman`` and ``estop`` properties; a released -> held change counts a
press, so an e-stop set and cleared between two datagrams still reaches the car as a count.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import socket
import time

from firmware_protocol import heartbeat as ophb

DEFAULT_RATE_HZ = 20.0  # as the laptop sender (automata/bridges/heartbeat.py)


class FakeHeartbeat:
    def __init__(
        self,
        target: tuple[str, int],
        rate_hz: float = DEFAULT_RATE_HZ,
        *,
        deadman: bool = False,
        seed: int = 0,
    ) -> None:
        self.target = target
        self.period = 1.0 / rate_hz
        self.sent = 0
        self._rng = random.Random(seed)
        self.sender = ophb.Sender(self._rng.getrandbits(32))
        self.sender.deadman = deadman
        self._stalled = False
        self._garbage = 0
        self._reorder = 0
        self._sock: socket.socket | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._task = asyncio.create_task(self._run(), name="fake-heartbeat")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # The operator's buttons ---------------------------------------------------------------
    @property
    def deadman(self) -> bool:
        return self.sender.deadman

    @deadman.setter
    def deadman(self, held: bool) -> None:
        self.sender.deadman = held

    @property
    def estop(self) -> bool:
        return self.sender.estop

    @estop.setter
    def estop(self, held: bool) -> None:
        self.sender.estop = held

    # Fault injection ----------------------------------------------------------------------
    def stall(self) -> None:
        self._stalled = True

    def resume(self) -> None:
        self._stalled = False

    def restart(self) -> None:
        """The sender restarted: a new session, counts from zero, the buttons as they are."""
        deadman, estop = self.sender.deadman, self.sender.estop
        self.sender = ophb.Sender(self._rng.getrandbits(32))
        self.sender.deadman, self.sender.estop = deadman, estop

    def send_garbage(self, datagrams: int) -> None:
        self._garbage += datagrams

    def send_out_of_order(self, datagrams: int) -> None:
        """The next datagrams repeat an older sequence number, as a reordering network would."""
        self._reorder += datagrams

    # -----------------------------------------------------------------------------------
    def datagram(self) -> bytes:
        if self._reorder and self.sender.seq > 0:
            self._reorder -= 1
            old = ophb.decode(self.sender.datagram(time.time()))
            stale = ophb.Heartbeat(
                old.session,
                max(0, old.seq - 5),
                old.stamp,
                old.deadman,
                old.estop,
                old.deadman_presses,
                old.estop_presses,
            )
            return ophb.encode(stale)
        return self.sender.datagram(time.time())

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        start = loop.time()
        k = 0
        while True:
            k += 1
            await asyncio.sleep(max(0.0, start + k * self.period - loop.time()))
            if self._stalled or self._sock is None:
                continue
            if self._garbage:
                self._garbage -= 1
                data = bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(1, 60)))
            else:
                data = self.datagram()
            with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
                self._sock.sendto(data, self.target)
                self.sent += 1
