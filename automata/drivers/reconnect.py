"""Reconnection as a small explicit loop with capped exponential backoff.

A driver's ``session`` opens its device, configures it and streams until the device is lost,
raising a DriverError or OSError. ``keep_connected`` runs sessions forever: each loss is
recorded in the driver's health and retried after a delay that doubles up to a cap and
resets once a session has delivered data, so a flapping device is not hammered and a
recovered one is picked up within the cap.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from automata.drivers.errors import DriverError
from automata.drivers.health import Health

INITIAL_BACKOFF_S = 0.05  # a replugged USB device re-enumerates within ~50-500 ms
MAX_BACKOFF_S = 2.0  # the car must find a device again within ~2 s of it returning


@dataclass
class Backoff:
    initial: float = INITIAL_BACKOFF_S
    maximum: float = MAX_BACKOFF_S
    factor: float = 2.0
    _next: float | None = None

    def next_delay(self) -> float:
        delay = self.initial if self._next is None else self._next
        self._next = min(self.maximum, delay * self.factor)
        return delay

    def reset(self) -> None:
        self._next = None


async def keep_connected(
    session: Callable[[], Awaitable[None]],
    health: Health,
    log: logging.Logger,
    backoff: Backoff | None = None,
) -> None:
    """Run ``session`` again and again until cancelled; never raises a device error."""
    backoff = backoff or Backoff()
    failures_in_a_row = 0
    while True:
        messages_before = health.messages
        try:
            await session()
            reason = "session ended"
        except (DriverError, OSError) as e:
            reason = f"{type(e).__name__}: {e}"
            health.record_error(type(e).__name__, str(e))
        health.set_connected(False)
        if health.messages > messages_before:
            backoff.reset()  # it streamed: treat the next loss as a fresh one
            failures_in_a_row = 0
        failures_in_a_row += 1
        delay = backoff.next_delay()
        # Said once per outage, not every retry: an absent optional gamepad would otherwise
        # fill the journal. The health (and the status line) keeps saying it.
        level = logging.WARNING if failures_in_a_row == 1 else logging.DEBUG
        log.log(level, "%s lost (%s); retrying in %.2f s", health.name, reason, delay)
        await asyncio.sleep(delay)
