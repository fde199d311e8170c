"""FakeVn100 over a real pty, checked with the codec alone (no driver)."""

from __future__ import annotations

import asyncio
import itertools
import math
import os
import struct
import time
import tty
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path

import pytest

from automata.bench.wire.devices.fake_vn100 import FakeVn100, HeldReading
from firmware_protocol import vn100 as vn
from firmware_protocol.vn100 import (
    AsciiOutput,
    AsyncMode,
    BinaryOutput,
    BinaryPacket,
    CommonField,
    Message,
    RegisterReply,
    Sentence,
    VnError,
    Ymr,
)

GOLDEN_WRITE = b"$VNWRG,75,1,4,01,0121*72\r\n"
OUTPUT_200HZ = BinaryOutput.at_rate(
    200,
    AsyncMode.PORT1,
    common={CommonField.TIME_STARTUP, CommonField.ANGULAR_RATE, CommonField.ACCEL},
)
PERIOD_200HZ = 5_000_000
TIMEOUT = 5.0


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


class Client:
    """The host side of the pty: raw, non-blocking, decoding with the codec."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)  # VMIN=1: an idle read raises EAGAIN, a hangup reads b""
        self.decoder = vn.Decoder()
        self.lost = False
        self._pending: list[Message] = []

    def close(self) -> None:
        os.close(self.fd)

    def send(self, data: bytes) -> None:
        os.write(self.fd, data)

    async def _read(self) -> bytes:
        loop = asyncio.get_running_loop()
        while True:
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                fut: asyncio.Future[None] = loop.create_future()
                loop.add_reader(self.fd, _wake, fut)
                try:
                    await fut
                finally:
                    loop.remove_reader(self.fd)
                continue
            except OSError:
                data = b""
            if not data:
                self.lost = True
            return data

    async def next(self, pred: Callable[[Message], bool], timeout: float = TIMEOUT) -> Message:
        """The next message matching ``pred`` (others are discarded)."""

        async def go() -> Message:
            while True:
                while self._pending:
                    msg = self._pending.pop(0)
                    if pred(msg):
                        return msg
                data = await self._read()
                if not data:
                    raise ConnectionError("port hung up")
                self._pending.extend(self.decoder.feed(data))

        return await asyncio.wait_for(go(), timeout)

    async def reply(self, request: bytes) -> Message:
        """Send a command; its reply (the first non-output message)."""
        self.send(request)
        return await self.next(lambda m: isinstance(m, (RegisterReply, Sentence, VnError)))

    async def collect(self, seconds: float) -> list[Message]:
        """Every message received over ``seconds``."""
        out = list(self._pending)
        self._pending.clear()
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                data = await asyncio.wait_for(self._read(), left)
            except asyncio.TimeoutError:
                break
            if not data:
                break
            out.extend(self.decoder.feed(data))
        return out

    async def configure_binary(self) -> None:
        assert await self.reply(vn.pause_async()) == Sentence("VNASY", ("0",))
        assert await self.reply(vn.write_ascii_output_type(AsciiOutput.OFF)) == RegisterReply(
            "WRG", 6, ("0",)
        )
        assert await self.reply(GOLDEN_WRITE) == RegisterReply("WRG", 75, ("1", "4", "01", "0121"))
        assert await self.reply(vn.resume_async()) == Sentence("VNASY", ("1",))


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


@asynccontextmanager
async def sensor(tmp_path: Path, **kwargs: object) -> AsyncIterator[tuple[FakeVn100, Client]]:
    fake = FakeVn100(tmp_path / "vn100", **kwargs)  # type: ignore[arg-type]
    await fake.start()
    client = Client(fake.path)
    try:
        yield fake, client
    finally:
        client.close()
        await fake.close()


def packets(messages: list[Message]) -> list[BinaryPacket]:
    return [m for m in messages if isinstance(m, BinaryPacket)]


async def test_boots_streaming_ymr_at_40hz_at_rest(tmp_path: Path) -> None:
    async with sensor(tmp_path) as (fake, client):
        got = await client.collect(0.5)
        ymr = [m for m in got if isinstance(m, Ymr)]
        assert 10 <= len(ymr) <= 30  # 40 Hz for 0.5 s, generously
        assert not packets(got)  # binary only after being configured
        for m in ymr:
            assert m.accel[2] == pytest.approx(-9.81, abs=0.1)  # z down: gravity reads -g
            assert m.accel[0] == pytest.approx(0.0, abs=0.1)
            assert m.accel[1] == pytest.approx(0.0, abs=0.1)
            assert max(map(abs, m.gyro)) < 0.02
            assert abs(m.pitch) < 1.0
            assert abs(m.roll) < 1.0
        assert fake.boots == 1
        assert fake.path.is_symlink()


async def test_register_reads_writes_and_errors(tmp_path: Path) -> None:
    async with sensor(tmp_path, model="VN-100S") as (fake, client):
        assert await client.reply(vn.pause_async()) == Sentence("VNASY", ("0",))
        assert await client.reply(vn.read_register(1)) == RegisterReply("RRG", 1, ("VN-100S",))
        assert await client.reply(vn.read_register(6)) == RegisterReply("RRG", 6, ("14",))
        assert await client.reply(vn.read_register(7)) == RegisterReply("RRG", 7, ("40",))
        assert await client.reply(vn.read_register(5)) == RegisterReply("RRG", 5, ("115200",))
        assert await client.reply(vn.read_register(75)) == RegisterReply(
            "RRG", 75, ("0", "0", "00")
        )
        # Accepted writes are echoed and read back.
        assert await client.reply(vn.write_ascii_output_rate(10)) == RegisterReply(
            "WRG", 7, ("10",)
        )
        assert await client.reply(vn.read_register(7)) == RegisterReply("RRG", 7, ("10",))
        errors = {
            b"$VNRRG,01*00\r\n": 3,  # bad checksum
            vn.command("VNXYZ,1"): 4,  # no such command
            vn.write_register(7): 5,  # no value
            vn.write_register(6, 0, 1): 6,  # one value too many
            vn.write_register(7, 3): 7,  # not an ASCII rate
            vn.write_register(6, 99): 7,  # not an output type
            vn.write_register(75, 1, 0, "01", "0121"): 7,  # divisor 0
            vn.read_register(200): 8,  # no such register
            vn.write_register(1, "VN-200"): 9,  # the model is read-only
            vn.command("VNASY,2"): 7,
        }
        for request, code in errors.items():
            reply = await client.reply(request)
            assert reply == VnError(code), request
        assert fake.errors_sent == list(errors.values())
        # Nothing was streamed while paused, and a rejected write changed nothing.
        assert fake.settings.ascii_rate_hz == 10
        assert fake.settings.ascii_type == AsciiOutput.YMR
        assert list(fake.received)[:2] == [vn.pause_async(), vn.read_register(1)]


async def test_binary_stream_only_after_configuration_at_the_configured_rate(
    tmp_path: Path,
) -> None:
    async with sensor(tmp_path, start_offset_ns=7_000_000_000) as (fake, client):
        await client.configure_binary()
        assert await client.reply(vn.read_register(75)) == RegisterReply(
            "RRG", 75, ("1", "4", "01", "0121")
        )
        got = await client.collect(0.5)
        assert not [m for m in got if isinstance(m, Ymr)]  # ASCII output is off
        ps = packets(got)
        assert 60 <= len(ps) <= 140  # 200 Hz for 0.5 s, generously
        times = [p.time_startup_ns for p in ps]
        assert all(t is not None and t >= 7_000_000_000 for t in times)
        steps = {b - a for a, b in itertools.pairwise(times)}  # type: ignore[operator]
        assert steps == {PERIOD_200HZ}  # an absolute schedule: no frame lost, none doubled
        assert fake.settings.binary[0] == OUTPUT_200HZ


async def test_values_come_from_the_source_at_the_sample_time(tmp_path: Path) -> None:
    def source(t_ns: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        s = t_ns * 1e-9
        return (math.sin(s), 0.5, -9.81 + 0.1 * math.cos(3 * s)), (0.01, -0.02, math.sin(2 * s))

    async with sensor(tmp_path, source=source) as (fake, client):
        await client.configure_binary()
        ps = packets(await client.collect(0.2))
        assert ps
        for p in ps:
            assert p.time_startup_ns is not None
            accel, gyro = source(fake.host_time_ns(p.time_startup_ns))
            assert p.accel == tuple(map(f32, accel))
            assert p.angular_rate == tuple(map(f32, gyro))


async def test_held_reading_is_what_the_mocked_car_sets(tmp_path: Path) -> None:
    held = HeldReading()
    async with sensor(tmp_path, source=held) as (_, client):
        held.set((1.0, 2.0, -9.0), (0.1, 0.2, 0.3))
        m = await client.next(lambda m: isinstance(m, Ymr))
        assert isinstance(m, Ymr)
        assert m.accel == (1.0, 2.0, -9.0)
        assert m.gyro == (0.1, 0.2, 0.3)


async def test_pause_resume_drop_flip_garbage_and_slow(tmp_path: Path) -> None:
    async with sensor(tmp_path) as (fake, client):
        await client.configure_binary()
        first = await client.next(lambda m: isinstance(m, BinaryPacket))
        fake.drop(5)
        fake.flip_bits(3)
        fake.garbage(100)
        ps = [first, *packets(await client.collect(0.3))]
        times = [p.time_startup_ns or 0 for p in ps if isinstance(p, BinaryPacket)]
        steps = [b - a for a, b in itertools.pairwise(times)]
        assert fake.frames_dropped == 5
        assert fake.bits_flipped == 3
        # The 5 dropped and 3 damaged frames are all missing; nothing else is.
        assert sum(s // PERIOD_200HZ - 1 for s in steps) == 8
        # The garbage and every byte of the three damaged 38-byte frames were dropped.
        assert client.decoder.stats.dropped_bytes >= 100 + 3 * 38

        assert await client.reply(vn.pause_async()) == Sentence("VNASY", ("0",))
        assert not packets(await client.collect(0.1))
        assert await client.reply(vn.resume_async()) == Sentence("VNASY", ("1",))

        fake.slow(2.0)
        ps = packets(await client.collect(0.5))
        assert 25 <= len(ps) <= 75  # 100 Hz for 0.5 s
        times = [p.time_startup_ns or 0 for p in ps]
        assert {b - a for a, b in itertools.pairwise(times)} == {PERIOD_200HZ}
        with pytest.raises(ValueError, match="slow factor"):
            fake.slow(0.5)


async def test_stall_silences_output_and_replies_until_resumed(tmp_path: Path) -> None:
    async with sensor(tmp_path) as (fake, client):
        await client.configure_binary()
        fake.stall()
        await client.collect(0.02)  # whatever was already in flight
        client.send(vn.read_register(1))
        assert await client.collect(0.2) == []
        fake.resume()
        assert await client.reply(vn.read_register(1)) == RegisterReply("RRG", 1, ("VN-100T-CR",))
        assert await client.next(lambda m: isinstance(m, BinaryPacket))


async def test_unplug_hangs_up_and_replug_boots_with_saved_settings(tmp_path: Path) -> None:
    async with sensor(tmp_path) as (fake, client):
        await client.configure_binary()
        await fake.unplug()
        assert not fake.path.exists()
        assert await client.collect(1.0) == []
        assert client.lost
        await fake.replug()
        assert fake.path.is_symlink()
        assert fake.boots == 2
        again = Client(fake.path)
        try:
            got = await again.collect(0.3)
            assert [m for m in got if isinstance(m, Ymr)]  # factory defaults: VNYMR again
            assert not packets(got)  # the binary configuration was not saved
            assert fake.settings.binary[0] is None
            # What VNWNV saves survives the next power cycle.
            assert await again.reply(vn.write_ascii_output_rate(10)) == RegisterReply(
                "WRG", 7, ("10",)
            )
            assert await again.reply(vn.save_settings()) == Sentence("VNWNV")
        finally:
            again.close()
        await fake.replug()
        assert fake.boots == 3
        assert fake.settings.ascii_rate_hz == 10
