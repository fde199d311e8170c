"""A fake gamepad: js_event bytes through a FIFO at the device path the driver opens.

Besides plugging and unplugging (``open``/``close``), it plays what a wireless pad does to
the car's operator link (automata/drivers/joystick.py says what is known about the F710):

- ``lose_radio()``: the pad went out of range or its batteries died. The receiver stays
  enumerated and sends nothing more, so the driver keeps the last state (a held deadman
  stays held). Presses made meanwhile change the pad, not the wire.
- ``restore_radio()``: the pad is back; the receiver reports what changed while it was gone
  (the kernel passes changes only, so only buttons and axes that differ are sent).
- ``tap(button, duration_s)``: a press and its release ``duration_s`` later (a 10 ms e-stop
  tap falls between two 40 Hz control steps).

The kernel sends every reader the controls' state as JS_EVENT_INIT events when it opens the
device; a FIFO has one stream for all readers, so ``open`` sends them once and ``reopened``
sends them again for a process that opens the device after the previous one went away (a
restarted runtime sees the deadman still held, as it would on the car).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from pathlib import Path

from automata.drivers.joystick import (
    AXIS_FULL_SCALE,
    EVENT,
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    JS_EVENT_INIT,
)

F710_AXES = 8
F710_BUTTONS = 11


class FakeJoystick:
    def __init__(self, path: str | Path, axes: int = F710_AXES, buttons: int = F710_BUTTONS):
        self.path = Path(path)
        self.n_axes = axes
        self.n_buttons = buttons
        self._fd = -1
        self._t0 = time.monotonic()
        self._radio = True
        # What the pad holds now, and what the wire last said (they differ while the radio
        # is lost): raw wire values by control number.
        self._pad_buttons = [0] * buttons
        self._pad_axes = [0] * axes
        self._wire_buttons = [0] * buttons
        self._wire_axes = [0] * axes

    def open(self) -> None:
        os.mkfifo(self.path)
        # O_RDWR on a FIFO never blocks and keeps it open with or without a reader.
        self._fd = os.open(self.path, os.O_RDWR | os.O_NONBLOCK)
        self.reopened()

    def reopened(self) -> None:
        """A new reader opened the device: the current state as JS_EVENT_INIT events."""
        # The kernel's initial state on open: what the pad holds (if the radio is up).
        source_axes = self._pad_axes if self._radio else self._wire_axes
        source_buttons = self._pad_buttons if self._radio else self._wire_buttons
        for n in range(self.n_axes):
            self._write(source_axes[n], JS_EVENT_AXIS | JS_EVENT_INIT, n)
        for n in range(self.n_buttons):
            self._write(source_buttons[n], JS_EVENT_BUTTON | JS_EVENT_INIT, n)

    def close(self) -> None:
        """Unplug: the driver reads end of file."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def button(self, number: int, pressed: bool) -> None:
        self._pad_buttons[number] = 1 if pressed else 0
        if self._radio:
            self._event(self._pad_buttons[number], JS_EVENT_BUTTON, number)

    def axis(self, number: int, value: float) -> None:
        """``value`` in [-1, 1], as the stick's raw wire value (before the driver's inversion)."""
        self._pad_axes[number] = round(max(-1.0, min(1.0, value)) * AXIS_FULL_SCALE)
        if self._radio:
            self._event(self._pad_axes[number], JS_EVENT_AXIS, number)

    async def tap(self, button: int, duration_s: float) -> None:
        """Press ``button`` and release it ``duration_s`` later."""
        self.button(button, True)
        await asyncio.sleep(duration_s)
        self.button(button, False)

    def lose_radio(self) -> None:
        """The pad is out of range: the receiver stays plugged in and goes silent."""
        self._radio = False

    def restore_radio(self) -> None:
        """The pad is back: the receiver reports what changed while it was away."""
        self._radio = True
        for n, value in enumerate(self._pad_axes):
            if value != self._wire_axes[n]:
                self._event(value, JS_EVENT_AXIS, n)
        for n, value in enumerate(self._pad_buttons):
            if value != self._wire_buttons[n]:
                self._event(value, JS_EVENT_BUTTON, n)

    @property
    def radio(self) -> bool:
        return self._radio

    def _event(self, value: int, kind: int, number: int) -> None:
        wire = self._wire_buttons if kind == JS_EVENT_BUTTON else self._wire_axes
        wire[number] = value
        self._write(value, kind, number)

    def _write(self, value: int, kind: int, number: int) -> None:
        if self._fd < 0:
            return  # unplugged: nothing reaches the car
        ms = int((time.monotonic() - self._t0) * 1000) & 0xFFFF_FFFF
        os.write(self._fd, EVENT.pack(ms, value, kind, number))
