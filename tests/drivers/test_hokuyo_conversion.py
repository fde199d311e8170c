"""The Hokuyo driver's pure parts: timestamp unwrapping, range conversion, datagram handling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from automata.config import LidarConfig
from automata.drivers.hokuyo import REORDER_WINDOW_MS, HokuyoDriver, TimestampUnwrapper, ranges_to_m
from automata.messages import Scan
from firmware_protocol import scip

WRAP = 1 << 24
# The worked exchange in PROTOCOLS.md: 1234567 ms, distances 1000, 1001, 30000 mm.
WORKED_SCAN = b"MD0540054201000\n99b\n4]J7B\n0?X0?Y7D`Z\n\n"


def test_unwrap_counts_across_the_wrap() -> None:
    u = TimestampUnwrapper()
    raws = [WRAP - 50, WRAP - 25, 0, 25, 50]
    assert [u.unwrap(r) for r in raws] == [WRAP - 50, WRAP - 25, WRAP, WRAP + 25, WRAP + 50]


def test_unwrap_counts_several_wraps() -> None:
    u = TimestampUnwrapper()
    out = [u.unwrap(r) for r in (10, WRAP // 2, WRAP - 1, 5, WRAP // 2, 3)]
    assert out == [10, WRAP // 2, WRAP - 1, WRAP + 5, WRAP + WRAP // 2, 2 * WRAP + 3]


def test_unwrap_drops_duplicates_and_late_scans() -> None:
    u = TimestampUnwrapper()
    assert u.unwrap(1000) == 1000
    assert u.unwrap(1000) is None
    assert u.unwrap(975) is None
    assert u.unwrap(1000 - REORDER_WINDOW_MS) is None
    assert u.unwrap(1025) == 1025  # the late ones did not move the reference


def test_unwrap_reads_a_big_step_back_as_a_wrap_and_stays_monotone() -> None:
    u = TimestampUnwrapper()
    assert u.unwrap(5_000_000) == 5_000_000
    after_reset = u.unwrap(0)  # the sensor was reset (RS): its counter restarted
    assert after_reset is not None
    assert after_reset > 5_000_000
    assert u.unwrap(25) == after_reset + 25


def test_unwrap_refuses_values_that_are_not_24_bit() -> None:
    with pytest.raises(ValueError, match="24-bit"):
        TimestampUnwrapper().unwrap(WRAP)


def test_ranges_to_m_masks_error_codes_and_beyond_dmax() -> None:
    mm = np.array([0, 1, 19, 20, 1000, 1001, 30000, 30001, 65533], dtype=np.uint32)
    out = ranges_to_m(mm, 20, 30000)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(out), [1, 1, 1, 0, 0, 0, 0, 1, 1])
    np.testing.assert_allclose(out[3:7], [0.02, 1.0, 1.001, 30.0], rtol=1e-7)
    assert not out.flags.writeable


def udp_driver(**kw: int) -> tuple[HokuyoDriver, list[Scan]]:
    driver = HokuyoDriver(LidarConfig(transport="udp", host="127.0.0.1", port=0, **kw))
    got: list[Scan] = []
    driver.topic.add_listener(got.append)
    return driver, got


def test_worked_example_datagram_becomes_a_scan() -> None:
    driver, got = udp_driver(first_step=540, last_step=542)
    assert driver.handle_datagram(WORKED_SCAN, 123)
    (scan,) = got
    assert scan.t_host_ns == 123
    assert scan.t_sensor_ms == 1234567
    np.testing.assert_allclose(scan.ranges_m, [1.0, 1.001, 30.0], rtol=1e-7)
    np.testing.assert_allclose(scan.angles, [0.0, 2 * math.pi / 1440, 4 * math.pi / 1440])
    assert driver.health.messages == 1
    assert driver.health.connected
    assert driver.health.errors == 0


def test_datagrams_that_are_not_good_scans_are_counted_not_published() -> None:
    driver, got = udp_driver(first_step=540, last_step=542)
    bad_check = WORKED_SCAN.replace(b"7D`Z", b"7D`Y")
    ack = scip.encode_reply("MD0540054201000", "00")
    gd = scip.encode_scan("GD0540054201", 1234600, [1000, 1001, 30000])
    other_range = scip.encode_scan("MD0540054101000", 1234600, [1000, 1001])
    unstable = scip.encode_scan("MD0540054201000", 1234600, [1, 1, 1], status="0M")
    for data in (b"\x00garbage\n\n", b"no blank line", bad_check, ack, gd, other_range):
        assert not driver.handle_datagram(data, 1)
    assert driver.handle_datagram(unstable, 1)  # alive, but not published
    assert driver.handle_datagram(WORKED_SCAN, 2)
    assert driver.handle_datagram(WORKED_SCAN, 3)  # a duplicate: late, dropped
    assert len(got) == 1
    assert driver.health.error_kinds == {
        "bad_block": 2,
        "bad_check": 1,
        "unexpected_reply": 1,
        "unexpected_scan": 2,
        "unstable_scan": 1,
        "out_of_order": 1,
    }


def test_after_resync_a_step_back_is_a_restart_not_a_late_scan() -> None:
    u = TimestampUnwrapper()
    assert u.unwrap(800) == 800
    assert u.unwrap(825) == 825
    u.resync()  # a new connection: the sensor rebooted, its counter is at 300
    assert u.unwrap(300) == 825 + 301
    assert u.unwrap(325) == 825 + 326
    assert u.unwrap(300) is None  # within the stream, late again


def test_after_resync_a_forward_step_counts_as_usual() -> None:
    u = TimestampUnwrapper()
    assert u.unwrap(WRAP - 10) == WRAP - 10
    u.resync()
    assert u.unwrap(40) == WRAP + 40
