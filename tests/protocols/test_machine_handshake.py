"""The declared handshake of ``automata.protocols.machine``: phases asked in order, each asked
again at its timeout until its attempts are spent, then Lost (or, optional, skipped); a reply
that is not the phase's own changes nothing. On virtual time (ns), whole and byte by byte."""

from __future__ import annotations

import pytest

from automata.protocols import vesc
from automata.protocols.machine import (
    Handshake,
    Lost,
    LostReason,
    Output,
    Phase,
    Skipped,
    s_to_ns,
)

MS = 1_000_000
SETTINGS = vesc.SessionSettings("/dev/vesc", command_rate_hz=50, poll_rate_hz=50, brake_current_a=5)


def _echo(word: str) -> Phase[str, str]:
    """A phase asking ``word``, answered by the line ``ok <word>``."""

    def answer(line: str) -> str | None:
        return line if line == f"ok {word}" else None

    return Phase(word, f"{word}\n".encode(), answer, 0.2, f"no ok to {word} within 0.2 s")


HELLO, MODE = _echo("hello"), _echo("mode")


def test_the_phases_are_asked_in_order_each_once_its_predecessor_is_answered() -> None:
    hs = Handshake((HELLO, MODE))
    assert hs.phase is HELLO
    assert hs.start(0) == b"hello\n"
    assert hs.next_deadline() == 200 * MS
    assert hs.answer("ok mode") is None  # not this phase's reply
    assert hs.answer("ok hello") == "ok hello"
    assert hs.next(5 * MS) == b"mode\n"
    assert (hs.phase, hs.next_deadline()) == (MODE, 205 * MS)
    assert hs.next(7 * MS) == b""  # the last one answered
    assert (hs.phase, hs.next_deadline()) == (None, None)
    assert hs.answer("ok mode") is None
    assert hs.tick(10_000 * MS) == b""


def test_an_unanswered_ask_is_sent_again_from_the_late_tick_then_the_handshake_is_lost() -> None:
    phase = Phase("hello", b"hello\n", HELLO.answer, 0.2, "no ok in 3 attempts", attempts=3)
    hs = Handshake((phase, MODE), device="/dev/x")
    assert hs.start(0) == b"hello\n"
    assert hs.tick(200 * MS - 1) == b""  # not due yet
    assert hs.tick(200 * MS) == b"hello\n"
    assert (hs.asks, hs.next_deadline()) == (2, 400 * MS)
    assert hs.tick(430 * MS) == b"hello\n"  # a late tick: the next deadline counts from it
    assert (hs.asks, hs.next_deadline()) == (3, 630 * MS)
    assert hs.tick(630 * MS) == Lost(LostReason.TIMEOUT, "/dev/x: no ok in 3 attempts")
    assert (hs.phase, hs.next_deadline()) == (None, None)
    assert hs.tick(10_000 * MS) == b""  # lost once


def test_a_wrong_reply_neither_answers_nor_moves_the_deadline() -> None:
    hs = Handshake((HELLO,))
    hs.start(0)
    for line in ("ok mode", "ok hello!", "hello", ""):
        assert hs.answer(line) is None
    assert (hs.phase, hs.asks, hs.next_deadline()) == (HELLO, 1, 200 * MS)
    assert hs.tick(200 * MS) == Lost(LostReason.TIMEOUT, "no ok to hello within 0.2 s")


def test_an_optional_phase_unanswered_is_skipped_and_the_next_one_asked() -> None:
    optional = Phase("probe", b"probe\n", lambda _: None, 0.1, "no probe reply", optional=True)
    hs: Handshake[str, str] = Handshake((optional, MODE))
    assert hs.start(0) == b"probe\n"
    assert hs.tick(100 * MS) == Skipped(optional, b"mode\n")
    assert (hs.phase, hs.next_deadline()) == (MODE, 300 * MS)


def test_an_optional_last_phase_unanswered_ends_the_handshake() -> None:
    optional = Phase("probe", b"probe\n", lambda _: None, 0.1, "no probe reply", optional=True)
    hs: Handshake[str, str] = Handshake((HELLO, optional))
    hs.start(0)
    hs.next(1 * MS)
    assert hs.tick(101 * MS) == Skipped(optional, b"")
    assert (hs.phase, hs.next_deadline()) == (None, None)


def test_a_refused_reply_is_a_handshake_loss_headed_by_the_device() -> None:
    hs = Handshake((HELLO, MODE), device="10.0.0.1:10940")
    hs.start(0)
    assert hs.refuse("hello: bad version") == Lost(
        LostReason.HANDSHAKE, "10.0.0.1:10940: hello: bad version"
    )
    assert (hs.phase, hs.next_deadline()) == (None, None)
    assert Handshake((HELLO,)).refuse("why") == Lost(LostReason.HANDSHAKE, "why")


def test_end_leaves_the_phases_left_unasked() -> None:
    hs = Handshake((HELLO, MODE))
    hs.start(0)
    hs.end()
    assert (hs.phase, hs.next_deadline(), hs.next(1 * MS)) == (None, None, b"")


def test_a_request_computed_when_its_phase_begins_uses_what_the_earlier_reply_said() -> None:
    said: list[str] = []
    mode = Phase(
        "mode", lambda: f"mode {said[-1]}\n".encode(), MODE.answer, 0.2, "no mode", attempts=2
    )
    hs = Handshake((HELLO, mode))
    hs.start(0)
    said.append("v2")  # the hello reply's content, known only now
    assert hs.next(1 * MS) == b"mode v2\n"
    said.append("v3")
    assert hs.tick(201 * MS) == b"mode v2\n"  # the same bytes asked again


def test_a_handshake_of_no_phases_is_over_at_once() -> None:
    hs: Handshake[str, str] = Handshake(())
    assert (hs.start(0), hs.phase, hs.next_deadline()) == (b"", None, None)


@pytest.mark.parametrize(("attempts", "timeout_s"), [(0, 0.2), (1, 0.0), (1, -1.0)])
def test_a_phase_needs_an_attempt_and_a_positive_timeout(attempts: int, timeout_s: float) -> None:
    with pytest.raises(ValueError, match="hello"):
        Phase("hello", b"hello\n", HELLO.answer, timeout_s, "never", attempts=attempts)


class _LineDevice:
    """A toy session over a line protocol: its handshake is the declared table, then it
    streams; what it sends is all that matters here."""

    def __init__(self) -> None:
        self.buffer = b""
        self.handshake = Handshake((HELLO, MODE), device="toy")
        self.streaming = False

    def receive(self, data: bytes, now: int) -> bytes:
        self.buffer += data
        send = b""
        while b"\n" in self.buffer:
            line, self.buffer = self.buffer.split(b"\n", 1)
            if self.handshake.answer(line.decode()) is not None:
                send += self.handshake.next(now)
                self.streaming = self.handshake.phase is None
        return send


REPLIES = b"noise\nok hello\nok hello\nok mode\nsample 1\n"


@pytest.mark.parametrize("chunk", [len(REPLIES), 1, 3])
def test_fed_whole_or_byte_by_byte_a_machine_sends_the_same_asks(chunk: int) -> None:
    device = _LineDevice()
    sent = device.handshake.start(0)
    for i in range(0, len(REPLIES), chunk):
        sent += device.receive(REPLIES[i : i + chunk], s_to_ns(0.001) * (i + 1))
    # The second "ok hello" came while MODE was in flight: not its reply, nothing asked.
    assert sent == b"hello\nmode\n"
    assert device.streaming


def test_a_vesc_whose_handshake_was_lost_stays_lost() -> None:
    # The session loop ends a session at its Lost; the machine says the same: no deadline.
    m = vesc.VescSession(SETTINGS, vesc.Commands(0.5))
    now = 0
    sent = [m.start(now).send]
    while (deadline := m.next_deadline()) is not None:
        now = deadline
        out = m.tick(now)
        sent.append(out.send)
        if out.events:
            break
    assert len(sent) == vesc.FW_VERSION_ATTEMPTS + 1  # the asks, then the tick that gave up
    assert out.events == (
        Lost(LostReason.TIMEOUT, "/dev/vesc: no FW_VERSION reply in 5 attempts of 0.2 s"),
    )
    assert (m.next_deadline(), m.tick(now + 10**9)) == (None, Output())
