"""Per-device health: connected, rate over the last second, counts, last-message age.

The driver updates a mutable ``Health`` on its own task; readers (status line, supervisor,
`automata devices`) take an immutable ``HealthSnapshot``, so nothing reads half an update.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

_RATE_WINDOW_NS = 1_000_000_000  # "rate over the last second"
_MAX_STAMPS = 4096  # bounds memory even for a device far faster than any on the car


@dataclass(frozen=True, slots=True)
class HealthSnapshot:
    name: str
    connected: bool
    rate_hz: float
    messages: int
    errors: int
    reconnects: int
    age_s: float | None  # since the last message; None before the first
    last_error: str | None
    error_kinds: dict[str, int]
    detail: dict[str, object]

    def line(self) -> str:
        """A compact status fragment: ``vn100 200Hz age 3ms``."""
        if not self.connected:
            return f"{self.name} DOWN ({self.last_error or 'not connected'})"
        age = "-" if self.age_s is None else f"{self.age_s * 1000:.0f}ms"
        return f"{self.name} {self.rate_hz:.0f}Hz age {age}"


@dataclass
class Health:
    name: str
    connected: bool = False
    messages: int = 0
    errors: int = 0
    reconnects: int = 0
    last_message_ns: int | None = None
    last_error: str | None = None
    error_kinds: Counter[str] = field(default_factory=Counter)
    # Device-specific facts for reports (firmware version, model, measured scan rate ...).
    detail: dict[str, object] = field(default_factory=dict)
    _stamps: deque[int] = field(default_factory=lambda: deque(maxlen=_MAX_STAMPS))

    def record_message(self, now_ns: int) -> None:
        self.messages += 1
        self.last_message_ns = now_ns
        self._stamps.append(now_ns)

    def record_error(self, kind: str, message: str | None = None) -> None:
        self.errors += 1
        self.error_kinds[kind] += 1
        self.last_error = f"{kind}: {message}" if message else kind

    def set_connected(self, connected: bool) -> None:
        if connected and not self.connected and self.messages:
            self.reconnects += 1
        self.connected = connected

    def rate_hz(self, now_ns: int) -> float:
        stamps = self._stamps
        while stamps and now_ns - stamps[0] > _RATE_WINDOW_NS:
            stamps.popleft()
        return len(stamps) * 1e9 / _RATE_WINDOW_NS

    def age_s(self, now_ns: int) -> float | None:
        return None if self.last_message_ns is None else (now_ns - self.last_message_ns) / 1e9

    def snapshot(self, now_ns: int) -> HealthSnapshot:
        return HealthSnapshot(
            name=self.name,
            connected=self.connected,
            rate_hz=self.rate_hz(now_ns),
            messages=self.messages,
            errors=self.errors,
            reconnects=self.reconnects,
            age_s=self.age_s(now_ns),
            last_error=self.last_error,
            error_kinds=dict(self.error_kinds),
            detail=dict(self.detail),
        )
