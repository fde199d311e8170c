"""FakeHokuyo: the SCIP 2.0 state machine byte by byte, its faults, and an independent client."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
import pytest
from hokuyolx import HokuyoLX

from automata.bench.wire.devices.fake_hokuyo import VALID_INTENSITY, FakeHokuyo
from firmware_protocol import scip
from firmware_protocol.scip import Reply, Scan

WAIT_S = 5.0
STEPS = 1081
SOURCE = (np.arange(STEPS) * 25 + 100) % 31000
SOURCE[::50] = 7  # error codes
WORKED = SOURCE.copy()
WORKED[540:543] = [1000, 1001, 30000]  # the worked exchange in PROTOCOLS.md


class RawClient:
    """A minimal SCIP client over the fake's TCP port: whole blocks, as bytes."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer

    async def block(self) -> bytes:
        return await asyncio.wait_for(self.reader.readuntil(b"\n\n"), WAIT_S)

    async def item(self) -> Reply | Scan:
        return scip.decode_block(await self.block())

    async def ask(self, line: str) -> Reply | Scan:
        """Send ``line`` and return the first block that echoes it exactly."""
        self.writer.write(line.encode("ascii") + b"\n")
        while True:
            item = await self.item()
            if item.echo == line:
                return item

    async def reply(self, line: str) -> Reply:
        item = await self.ask(line)
        assert isinstance(item, Reply)
        return item


@contextlib.asynccontextmanager
async def sensor(
    source: np.ndarray = SOURCE, **kw: Any
) -> AsyncIterator[tuple[FakeHokuyo, RawClient]]:
    fake = FakeHokuyo(lambda: source, **kw)
    await fake.start()
    try:
        reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
        try:
            yield fake, RawClient(reader, writer)
        finally:
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()
    finally:
        await fake.close()


def assert_revolutions_apart(steps_ms: np.ndarray, at_least: int) -> None:
    """Each step is a whole number (>= ``at_least``) of 25 ms revolutions, to the ms; more
    than ``at_least`` only when a loaded event loop made the fake miss revolutions."""
    revolutions = np.round(steps_ms / 25.0)
    assert np.all(revolutions >= at_least), steps_ms
    assert np.all(np.abs(steps_ms - 25.0 * revolutions) <= 1), steps_ms


def test_port_is_unknown_before_start() -> None:
    with pytest.raises(RuntimeError):
        _ = FakeHokuyo(lambda: SOURCE).port


async def test_info_replies_carry_correct_check_chars() -> None:
    async with sensor() as (_, client):
        client.writer.write(b"PP\n")
        raw = await client.block()
        # Check chars of the PP lines as PROTOCOLS.md gives them.
        assert raw.startswith(b"PP\n00P\nMODL:UST-10LX;D\nDMIN:20;4\nDMAX:30000;G\n")
        pp = scip.decode_block(raw)
        assert isinstance(pp, Reply)
        assert scip.SensorParams.from_reply(pp) == scip.UST_10LX
        vv = await client.reply("VV")
        assert vv.status == "00"
        assert vv.info["PROD"] == "UST-10LX"
        assert vv.info["PROT"] == "SCIP 2.0"
        ii = await client.reply("II;tag1")
        assert ii.tag == "tag1"
        assert ii.info["MODL"] == "UST-10LX"
        assert ii.info["LASR"] == "OFF"


async def test_laser_is_off_until_bm_and_qt_puts_it_out() -> None:
    async with sensor() as (fake, client):
        assert (await client.reply("GD0000108001")).status == "10"
        assert (await client.reply("%ST")).lines == ("000",)
        assert (await client.reply("BM")).status == "00"
        assert fake.laser_on
        assert (await client.reply("BM")).status == "02"
        assert (await client.reply("%ST")).lines == ("003",)
        shot = await client.ask("GD0000108001")
        assert isinstance(shot, Scan)
        assert shot.status == "00"
        np.testing.assert_array_equal(shot.ranges_mm, SOURCE)
        assert (await client.reply("QT")).status == "00"
        assert not fake.laser_on
        assert (await client.reply("GD0000108001")).status == "10"


async def test_worked_md_exchange_bytes() -> None:
    async with sensor(WORKED) as (fake, client):
        client.writer.write(b"MD0540054201001\n")
        assert await client.block() == b"MD0540054201001\n00P\n\n"
        scan = await client.block()
        assert scan.startswith(b"MD0540054201000\n99b\n")
        assert scan.endswith(b"\n0?X0?Y7D`Z\n\n")
        assert fake.laser_on  # MD lights the laser itself
        # One scan asked for, one sent: the stream is over, the sensor measures on.
        assert (await client.reply("%ST")).lines == ("003",)


async def test_md_counts_down_remaining_then_stops() -> None:
    async with sensor() as (_, client):
        assert (await client.reply("MD0000108001003")).status == "00"
        scans = [await client.item() for _ in range(3)]
        assert [s.echo for s in scans] == [f"MD000010800100{n}" for n in (2, 1, 0)]
        assert all(isinstance(s, Scan) and s.status == "99" for s in scans)
        stamps = np.array([s.timestamp_ms for s in scans if isinstance(s, Scan)])
        assert_revolutions_apart(np.diff(stamps), 1)
        # The stream is over: the next block is the answer to the next command.
        client.writer.write(b"%ST\n")
        assert await client.item() == Reply("%ST", "00", ("003",))


async def test_interval_skips_revolutions() -> None:
    async with sensor() as (_, client):
        assert (await client.reply("MD0000108001202;every3")).status == "00"
        first, second = await client.item(), await client.item()
        assert isinstance(first, Scan)
        assert isinstance(second, Scan)
        assert (first.echo, second.echo) == ("MD0000108001201;every3", "MD0000108001200;every3")
        assert_revolutions_apart(np.array([second.timestamp_ms - first.timestamp_ms]), 3)


async def test_qt_stops_an_unlimited_stream() -> None:
    async with sensor() as (_, client):
        assert (await client.reply("MD0100020005000")).status == "00"
        scan = await client.item()
        assert isinstance(scan, Scan)
        assert scan.echo == "MD0100020005000"
        assert scan.ranges_mm.shape == (21,)
        assert (await client.reply("QT")).status == "00"
        # Right after the QT reply comes the next reply, no scan in between.
        client.writer.write(b"%ST\n")
        assert await client.item() == Reply("%ST", "00", ("000",))


async def test_clusters_report_the_nearest_valid_return() -> None:
    source = np.full(STEPS, 5000)
    source[10:13] = [3000, 2, 4000]  # an error code is not the nearest return
    source[13:16] = [1, 2, 3]  # no valid return at all: an error code
    async with sensor(source) as (_, client):
        await client.reply("BM")
        shot = await client.ask("GD0010001503")
        assert isinstance(shot, Scan)
        np.testing.assert_array_equal(shot.ranges_mm, [3000, 1])


async def test_me_sends_intensities() -> None:
    async with sensor() as (_, client):
        assert (await client.reply("ME0000001001001")).status == "00"
        scan = await client.item()
        assert isinstance(scan, Scan)
        assert scan.intensities is not None
        valid = (SOURCE[:11] >= 20) & (SOURCE[:11] <= 30000)
        np.testing.assert_array_equal(scan.intensities, np.where(valid, VALID_INTENSITY, 0))


@pytest.mark.parametrize(
    ("line", "status"),
    [
        ("MD0000200001000", "04"),  # end step beyond AMAX
        ("MD0100005001000", "05"),  # end before start
        ("MDx000108001000", "01"),
        ("MD0000y08001000", "02"),
        ("MD00001080z1000", "03"),
        ("MD000010800100", "0H"),
        ("MD00001080010000", "0D"),
        ("GD000010800", "0H"),
        ("XY", "0E"),
        ("VVV", "0D"),
        ("VV;" + "t" * 17, "0G"),
    ],
)
async def test_bad_commands_get_their_status(line: str, status: str) -> None:
    async with sensor() as (_, client):
        assert (await client.reply(line)).status == status


async def test_time_adjust_mode_and_reset() -> None:
    async with sensor(clock_start_ms=10_000_000) as (fake, client):
        assert (await client.reply("TM1")).status == "04"
        assert (await client.reply("TM2")).status == "03"
        assert (await client.reply("TM0")).status == "00"
        assert (await client.reply("TM0")).status == "02"
        assert (await client.reply("%ST")).lines == ("002",)
        before = fake.counter_ms()
        tm1 = await client.reply("TM1")
        assert tm1.timestamp_ms is not None
        assert before <= tm1.timestamp_ms <= fake.counter_ms()
        assert tm1.timestamp_ms >= 10_000_000
        assert (await client.reply("TM3")).status == "01"
        assert (await client.reply("TM2")).status == "00"
        assert (await client.reply("RS")).status == "00"
        await client.reply("TM0")
        tm1 = await client.reply("TM1")
        assert tm1.timestamp_ms is not None
        assert tm1.timestamp_ms < 5_000  # RS zeroes the counter


async def test_rb_needs_to_be_sent_twice() -> None:
    async with sensor() as (fake, client):
        await client.reply("BM")
        assert (await client.reply("RB")).status == "01"
        assert fake.laser_on
        assert (await client.reply("RB")).status == "00"
        assert not fake.laser_on


async def test_counter_wraps_at_24_bits() -> None:
    async with sensor(clock_start_ms=(1 << 24) - 100) as (_, client):
        assert (await client.reply("MD0000000101000")).status == "00"
        stamps = []
        for _ in range(8):
            scan = await client.item()
            assert isinstance(scan, Scan)
            stamps.append(scan.timestamp_ms)
        assert max(stamps) < 1 << 24
        assert stamps[-1] < stamps[0]  # wrapped


# ---------------------------------------------------------------------------- faults


async def test_faults_corrupt_only_what_they_say() -> None:
    async with sensor() as (fake, client):
        decoder = scip.Decoder()
        client.writer.write(b"MD0000108001000\n")
        fake.unstable(2)
        items: list[Reply | Scan] = []
        while len(items) < 4:
            items += decoder.feed(await client.block())
        assert [getattr(i, "status", None) for i in items] == ["00", "0M", "0M", "99"]
        assert decoder.stats.dropped_bytes == 0
        fake.flip_bits(1)
        while decoder.stats.messages < 6:  # the MD ack and 5 scans
            decoder.feed(await client.block())
        assert decoder.stats.rejects.total() == 1
        assert [s.corrupted for s in fake.history][:5] == [False, False, False, True, False]
        fake.inject_garbage(100)
        while decoder.stats.messages < 8:
            decoder.feed(await client.block())
        assert decoder.stats.rejects.total() == 2


async def test_stall_stops_scans_but_not_replies() -> None:
    async with sensor() as (fake, client):
        assert (await client.reply("MD0000108001000")).status == "00"
        await client.item()
        fake.stall()
        sent = len(fake.history)
        assert (await client.reply("%ST")).lines == ("004",)  # still streaming, silently
        await asyncio.sleep(0.15)  # a window of six scan periods, to see that none come
        assert len(fake.history) == sent
        assert (await client.reply("PP")).status == "00"
        fake.resume()
        scan = await client.item()
        assert isinstance(scan, Scan)
        assert len(fake.history) > sent


async def test_drop_connection_then_a_new_client_is_served() -> None:
    async with sensor() as (fake, client):
        fake.drop_connection()
        assert await asyncio.wait_for(client.reader.read(), WAIT_S) == b""
        reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
        try:
            again = RawClient(reader, writer)
            assert (await again.reply("QT")).status == "00"
            assert fake.connections == 2
        finally:
            writer.close()
            await writer.wait_closed()


async def test_a_second_client_is_closed_before_any_reply_and_the_first_is_still_served() -> None:
    async with sensor() as (fake, client):
        assert (await client.reply("QT")).status == "00"  # the first client holds the sensor
        reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
        try:
            # Closed before it could send (had it sent, the close would be an RST).
            await asyncio.wait_for(fake.wait_refused(1), WAIT_S)
            assert await asyncio.wait_for(reader.read(), WAIT_S) == b""
        finally:
            writer.close()
        assert (fake.connections, fake.refused) == (1, 1)
        assert (await client.reply("PP")).status == "00"
        assert list(fake.commands) == ["QT", "PP"]


async def test_a_silent_busy_sensor_holds_a_second_client_and_answers_nothing() -> None:
    async with sensor(busy="silent") as (fake, client):
        assert (await client.reply("QT")).status == "00"
        reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
        try:
            writer.write(b"QT\nPP\n")
            await asyncio.wait_for(fake.wait_refused(1), WAIT_S)
            assert (await client.reply("BM")).status == "00"  # the holder is still served
            # A window of eight scan periods, to see that nothing comes (nor an end).
            with pytest.raises(TimeoutError):
                await asyncio.wait_for(reader.read(1), 0.2)
            assert list(fake.commands) == ["QT", "BM"]
            fake.drop_connection()  # every connection, the held one too
            assert await asyncio.wait_for(reader.read(), WAIT_S) == b""
        finally:
            writer.close()


async def test_the_next_client_is_served_once_the_holder_leaves() -> None:
    async with sensor() as (fake, client):
        assert (await client.reply("QT")).status == "00"
        client.writer.close()
        await client.writer.wait_closed()
        assert await asyncio.wait_for(client.reader.read(), WAIT_S) == b""
        reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
        try:
            again = RawClient(reader, writer)
            assert (await again.reply("QT")).status == "00"
            assert (fake.connections, fake.refused) == (2, 0)
        finally:
            writer.close()
            await writer.wait_closed()


async def test_more_clients_when_allowed() -> None:
    async with sensor(max_clients=2) as (fake, client):
        assert (await client.reply("QT")).status == "00"
        reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
        try:
            assert (await RawClient(reader, writer).reply("PP")).status == "00"
            assert (fake.connections, fake.refused) == (2, 0)
        finally:
            writer.close()
            await writer.wait_closed()


def test_max_clients_must_be_at_least_one() -> None:
    with pytest.raises(ValueError, match="max_clients"):
        FakeHokuyo(lambda: SOURCE, max_clients=0)


async def test_unplug_refuses_connections_until_replug_on_the_same_port() -> None:
    async with sensor() as (fake, client):
        port = fake.port
        await fake.unplug()
        assert await asyncio.wait_for(client.reader.read(), WAIT_S) == b""
        with pytest.raises(ConnectionRefusedError):
            await asyncio.open_connection("127.0.0.1", port)
        await fake.replug()
        assert fake.port == port
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        try:
            assert (await RawClient(reader, writer).reply("BM")).status == "00"
        finally:
            writer.close()
            await writer.wait_closed()


async def test_relay_sends_one_block_per_datagram() -> None:
    loop = asyncio.get_running_loop()
    got: asyncio.Queue[bytes] = asyncio.Queue()

    class Receiver(asyncio.DatagramProtocol):
        def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
            got.put_nowait(data)

    transport, _ = await loop.create_datagram_endpoint(Receiver, local_addr=("127.0.0.1", 0))
    fake = FakeHokuyo(lambda: SOURCE)
    await fake.start()
    try:
        await fake.relay_udp(transport.get_extra_info("sockname"), 100, 199, 2)
        for _ in range(3):
            item = scip.decode_block(await asyncio.wait_for(got.get(), WAIT_S))
            assert isinstance(item, Scan)
            assert (item.echo, item.ranges_mm.shape) == ("MD0100019902000", (50,))
        fake.stop_relay()
    finally:
        transport.close()
        await fake.close()


async def test_a_source_of_the_wrong_shape_is_refused_at_start() -> None:
    fake = FakeHokuyo(lambda: np.zeros(10))
    with pytest.raises(ValueError, match="1081 steps"):
        await fake.start()


async def test_a_source_going_bad_later_surfaces_on_close() -> None:
    shapes = iter([STEPS])
    fake = FakeHokuyo(lambda: np.zeros(next(shapes, 10)))
    await fake.start()
    reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
    try:
        writer.write(b"MD0000108001000\n")
        await asyncio.wait_for(reader.readuntil(b"\n\n"), WAIT_S)  # the ack; no scan follows
        await asyncio.wait_for(fake.stopped(), WAIT_S)
    finally:
        writer.close()
        await writer.wait_closed()
    with pytest.raises(ValueError, match="1081 steps"):
        await fake.close()


# ---------------------------------------------------------------------------- hokuyolx


def _hokuyolx_session(port: int) -> dict[str, Any]:
    """A blocking session with the PyPI client: time sync, PP, BM, VV, II, GD, MD, QT."""
    # Scan times left raw: converting them needs the host to answer within 300 ms of
    # each scan, which a loaded test machine does not promise.
    laser = HokuyoLX(addr=("127.0.0.1", port), timeout=WAIT_S, convert_time=False)
    try:
        wall_ms_at_zero = laser.tzero  # from TM1: wall time when the sensor counter was 0
        out: dict[str, Any] = {
            "model": laser.model,
            "scan_freq": laser.scan_freq,
            "aforw": laser.aforw,
            "version": laser.version(),
            "state": laser.sensor_state(),
        }
        out["gd_ts"], out["gd"] = laser.get_dist()
        out["gd_wall_ms"] = time.time() * 1000
        out["tzero"] = wall_ms_at_zero
        # Scans 150 ms apart: hokuyolx reads until a recv ends in a blank line and cannot
        # split two blocks that arrive together (a slow thread may lose the first scan to
        # the MD ack that way; the ones after it are far enough apart).
        out["md"] = list(laser.iter_dist(scans=3, skips=5))
        laser.standby()
        out["laser_state"] = laser.laser_state()
        return out
    finally:
        laser.close()


async def test_hokuyolx_reads_scans_from_the_fake() -> None:
    fake = FakeHokuyo(lambda: SOURCE, clock_start_ms=123_456)
    await fake.start()
    try:
        out = await asyncio.wait_for(asyncio.to_thread(_hokuyolx_session, fake.port), 20)
    finally:
        await fake.close()
    assert (out["model"], out["scan_freq"], out["aforw"]) == ("UST-10LX", 40, 540)
    assert out["version"]["PROT"] == "SCIP 2.0"
    assert out["state"]["LASR"] == "ON"
    np.testing.assert_array_equal(out["gd"], SOURCE)
    # Its time sync agrees with the scan stamps: the GD stamp is close to wall time.
    assert abs(out["tzero"] + out["gd_ts"] - out["gd_wall_ms"]) < 2000
    pending = [p for _, _, p in out["md"]]
    assert pending in ([2, 1, 0], [1, 0])
    for dist, _, _ in out["md"]:
        np.testing.assert_array_equal(dist, SOURCE)
    steps = np.diff([ts for _, ts, _ in out["md"]])
    assert np.all(steps >= 149)  # every sixth revolution (more if the loop missed some)
    assert out["laser_state"] == (0, "Standby state")
    assert list(fake.commands)[:3] == ["%ST", "TM0", "TM1"]
