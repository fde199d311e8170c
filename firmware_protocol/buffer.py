"""A capped receive buffer for stream decoders.

The decoders append what arrives and consume from the front. Consumed bytes are dropped
lazily (compacting only once more than half the storage is dead) so consuming is O(1)
amortised and nothing is ever rescanned. The cap bounds memory against a peer that sends
endless bytes without a frame end: past the cap the oldest bytes are discarded and counted.
"""

from __future__ import annotations


class ReceiveBuffer:
    __slots__ = ("_data", "_start", "cap")

    def __init__(self, cap: int) -> None:
        if cap <= 0:
            raise ValueError(f"cap must be positive, got {cap}")
        self.cap = cap
        self._data = bytearray()
        self._start = 0

    def __len__(self) -> int:
        return len(self._data) - self._start

    def __bool__(self) -> bool:
        return len(self._data) > self._start

    def append(self, data: bytes | bytearray | memoryview) -> int:
        """Add bytes; return how many of the oldest bytes were discarded to honour the cap."""
        self._data += data
        overflow = len(self) - self.cap
        if overflow > 0:
            self.consume(overflow)
            return overflow
        return 0

    def view(self) -> memoryview:
        """The unconsumed bytes, without copying. Do not hold it across ``append``."""
        return memoryview(self._data)[self._start :]

    def peek(self, n: int | None = None) -> bytes:
        end = len(self._data) if n is None else min(len(self._data), self._start + n)
        return bytes(self._data[self._start : end])

    def find(self, sub: bytes | int, start: int = 0) -> int:
        """Index (relative to the unconsumed bytes) of ``sub`` at or after ``start``, or -1."""
        i = self._data.find(sub, self._start + start)
        return -1 if i < 0 else i - self._start

    def __getitem__(self, i: int) -> int:
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        return self._data[self._start + i]

    def consume(self, n: int) -> bytes:
        """Remove and return the first ``n`` bytes."""
        n = min(n, len(self))
        out = bytes(self._data[self._start : self._start + n])
        self._start += n
        if self._start > len(self._data) // 2:
            del self._data[: self._start]
            self._start = 0
        return out

    def clear(self) -> None:
        self._data.clear()
        self._start = 0
