"""How a driver hands its samples on: the newest value, sync listeners and async subscribers.

The control loop reads ``latest``; the IMU window and the recorder are listeners called in
the driver's task for every sample (they must be quick: a ring-buffer write, a queue put);
tests and `automata devices` iterate ``subscribe()``. A slow subscriber loses its oldest
samples (counted) rather than growing memory or slowing the driver.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable
from typing import Generic, TypeVar

T = TypeVar("T")

DEFAULT_SUBSCRIBER_QUEUE = 256


class Topic(Generic[T]):
    def __init__(self, name: str) -> None:
        self.name = name
        self.latest: T | None = None
        self.published = 0
        self.subscriber_drops = 0
        self._listeners: list[Callable[[T], None]] = []
        self._queues: list[asyncio.Queue[T]] = []

    def add_listener(self, listener: Callable[[T], None]) -> None:
        self._listeners.append(listener)

    def publish(self, sample: T) -> None:
        self.latest = sample
        self.published += 1
        for listener in self._listeners:
            listener(sample)
        for q in self._queues:
            if q.full():
                q.get_nowait()
                self.subscriber_drops += 1
            q.put_nowait(sample)

    async def subscribe(self, maxsize: int = DEFAULT_SUBSCRIBER_QUEUE) -> AsyncIterator[T]:
        """Every sample published from now on, until the consumer stops iterating."""
        q: asyncio.Queue[T] = asyncio.Queue(maxsize)
        self._queues.append(q)
        try:
            while True:
                yield await q.get()
        finally:
            self._queues.remove(q)
