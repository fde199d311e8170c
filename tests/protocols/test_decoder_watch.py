"""DecoderWatch: a decoder's rejects since the last look, each once, none hidden by another."""

from __future__ import annotations

from automata.protocols.machine import DecoderWatch, Fault
from firmware_protocol.stream import DecoderStats


def test_a_clean_feed_gives_no_fault() -> None:
    stats = DecoderStats()
    watch = DecoderWatch(stats, dropped="garbage")
    stats.received_bytes += 40
    stats.frame_bytes += 40
    stats.messages += 1
    assert watch.faults(stats) == []


def test_each_reject_is_reported_once_by_kind_with_the_dropped_bytes() -> None:
    stats = DecoderStats()
    watch = DecoderWatch(stats, dropped="garbage")
    stats.rejects["bad_crc"] += 2
    stats.dropped_bytes += 5
    assert watch.faults(stats) == [
        Fault("bad_crc"),
        Fault("bad_crc"),
        Fault("garbage", "5 bytes dropped"),
    ]
    assert watch.faults(stats) == []  # already told
    stats.rejects["bad_checksum"] += 1
    stats.rejects["bad_crc"] += 1
    assert watch.faults(stats) == [Fault("bad_checksum"), Fault("bad_crc")]


def test_a_reject_that_drops_no_byte_is_still_reported() -> None:
    # The VESC decoder yields an unknown reply as a Packet (no byte dropped) and counts it.
    stats = DecoderStats()
    watch = DecoderWatch(stats, dropped="dropped_bytes")
    stats.rejects["unknown_reply"] += 1
    assert watch.faults(stats) == [Fault("unknown_reply")]


def test_what_came_before_the_watch_is_not_reported() -> None:
    stats = DecoderStats(dropped_bytes=7)
    stats.rejects["bad_block"] += 3
    watch = DecoderWatch(stats, dropped=None)
    stats.dropped_bytes += 2  # a stray blank line: dropped, not an error on this link
    assert watch.faults(stats) == []
    stats.rejects["bad_block"] += 1
    assert watch.faults(stats) == [Fault("bad_block")]
