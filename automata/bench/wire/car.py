"""One mocked car and the real process driving it: acting on the wire's loop, waiting on it.

``Car`` bundles a running ``WireThread`` (the fakes and their world) with the
``RuntimeProcess`` driving them, for code outside the wire's loop (a pytest module, the
fault bench): ``act`` runs a fault injection on the wire's loop and returns the wire's clock
just after it, ``wait`` blocks until a predicate over the wire or the world holds (checked
after every VESC frame and world step, never by polling) and raises ``WaitTimeout`` with the
process's log tail if it does not.
"""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass
from typing import Generic, TypeVar

from automata.bench.wire.bench import RuntimeProcess, Wire, WireCommand, WireThread, World

__all__ = [
    "EVENT_TIMEOUT_S",
    "Car",
    "CarError",
    "ProcessExited",
    "WaitTimeout",
    "finite",
    "stopped",
]

W = TypeVar("W", bound=World)

# Anything the car does within seconds (arm, stop, reconnect, re-arm) on a busy machine.
EVENT_TIMEOUT_S = 15.0

# Lines of the process's output quoted when a wait fails.
LOG_TAIL_LINES = 30


class CarError(RuntimeError):
    """The mocked car did not do what was waited for."""


class WaitTimeout(CarError, TimeoutError):
    """A wait ran out of time; the message says what for and quotes the process's log."""


class ProcessExited(CarError):
    """The process driving the car exited while something was waited for."""


def stopped(cmd: WireCommand) -> bool:
    """A stop on the wire: the driver sends SET_CURRENT_BRAKE (not SET_RPM) at speed 0."""
    return cmd.kind != "rpm"


def finite(cmds: Iterable[WireCommand]) -> bool:
    """No NaN or inf in any motor or servo value."""
    return all(math.isfinite(c.erpm) and (c.servo is None or math.isfinite(c.servo)) for c in cmds)


@dataclass
class Car(Generic[W]):
    """One mocked car (the wire's fakes and their world) and the real process driving it."""

    bench: WireThread
    world: W
    proc: RuntimeProcess

    @property
    def wire(self) -> Wire:
        return self.bench.wire

    def now_ns(self) -> int:
        """The wire's clock, read on its loop."""
        return int(self.bench.call(self.wire.clock))

    def act(self, fn: Callable[[], object]) -> int:
        """``fn()`` on the wire's loop (fault injection); the wire's clock just after it."""

        def run() -> int:
            fn()
            return self.wire.clock()

        return self.bench.call(run)

    def act_async(self, fn: Callable[[], Awaitable[object]]) -> int:
        """``await fn()`` on the wire's loop; the wire's clock just after it."""

        async def run() -> int:
            await fn()
            return self.wire.clock()

        return self.bench.run(run)

    def log_tail(self, lines: int = LOG_TAIL_LINES) -> str:
        return "\n".join(list(self.proc.lines)[-lines:])

    def wait(
        self,
        predicate: Callable[[], bool],
        what: str,
        timeout: float = EVENT_TIMEOUT_S,
        *,
        alive: bool = True,
    ) -> None:
        """Block until ``predicate()`` holds; ``alive``: the process must still run then."""
        if not self.wire.wait_until(predicate, timeout):
            raise WaitTimeout(
                f"timed out after {timeout:g} s waiting for {what}; log:\n{self.log_tail()}"
            )
        if alive and self.proc.returncode is not None:
            raise ProcessExited(f"automata exited ({self.proc.returncode}):\n{self.proc.output}")

    def wait_cruising(self, speed: float, timeout: float = EVENT_TIMEOUT_S) -> None:
        """Until the newest motor command asks for at least ``speed`` m/s."""

        def cruising() -> bool:
            last = self.wire.latest
            return last is not None and last.speed >= speed

        self.wait(cruising, f"a command of at least {speed:g} m/s on the VESC wire", timeout)

    def wait_moving_after(
        self, t_ns: int, what: str, timeout: float = EVENT_TIMEOUT_S
    ) -> WireCommand:
        """Until a moving command newer than ``t_ns`` is the newest; that command."""

        def moving() -> bool:
            last = self.wire.latest
            return last is not None and last.t_ns > t_ns and not stopped(last)

        self.wait(moving, what, timeout)
        latest = self.wire.latest
        if latest is None:  # pragma: no cover - moving() saw one
            raise CarError("the wire's command log emptied")
        return latest

    def wait_stopped_after(
        self, t_ns: int, what: str, timeout: float = EVENT_TIMEOUT_S
    ) -> WireCommand:
        """Until a brake arrives at or after ``t_ns``; the first such."""

        def brake() -> bool:
            return any(stopped(c) for c in self.wire.commands_since(t_ns))

        self.wait(brake, what, timeout)
        return next(c for c in self.wire.commands_since(t_ns) if stopped(c))
