"""A fake Hokuyo UST-10LX: a SCIP 2.0 TCP server on loopback that speaks the real bytes.

Every reply and scan is made by ``firmware_protocol.scip``. The sensor state machine: the
laser is off at power-on; BM lights it (00, or 02 if already on); QT stops streaming and puts
it out. GD/GE with the laser off answer status 10; MD/ME light it themselves, as the SCIP
2.0 sensors do, ack with 00 and then stream on the mirror's schedule, one scan per
revolution (every ``interval + 1`` revolutions), each echo carrying the remaining count,
until the requested number of scans is sent (00: until QT). Scans are paced on an absolute
schedule (revolution k at start + k * period) and stamped with the 24-bit ms counter at
that time (``clock_start_ms`` sets its value at start, e.g. just before the wrap). TM0/TM1/
TM2 (time adjust), VV/PP/II, RS/RT (reset, counter to 0), RB (twice) and the UST's ``%ST``
(laser state, which the ``hokuyolx`` client asks for) are answered too.

``source()`` returns the distances in mm of every step ``amin..amax`` (1081 for the
UST-10LX), ints or floats; a non-finite value is no return and is sent as 0, an error code
below DMIN. ME/GE intensities are ``VALID_INTENSITY`` for a return in DMIN..DMAX, else 0.
A cluster reports its nearest valid return, as the sensor does.

Faults for the tests and the mocked car: ``stall``/``resume`` (scans stop, the connection
stays), ``inject_garbage``, ``flip_bits`` (one bit after the echo line of each of the next
scans), ``unstable`` (status 0M scans), ``drop_connection``, ``unplug``/``replug`` (stop
listening and listen again on the same port), ``blind``/``unblind`` (the steps nearest
straight ahead answer an error code, as through mud or tape on the window, until unblinded).
``relay_udp`` also sends each scan of a stream, one block per datagram, as a relay next to the
sensor would.

One client at a time (``max_clients``, default 1): how many TCP clients a real UST-10LX
serves at once is not confirmed by any source we found (firmware_protocol/PROTOCOLS-scip.md
says what was checked), so the fake takes the conservative view that a client already
holding the sensor (ENML's urg_node) leaves no room for another. A client beyond the limit
is accepted by the kernel and then, by ``busy``: ``"close"`` (default) closed at once,
before any reply, so its connect succeeds and its first read ends; ``"silent"`` held open
and never answered, whatever it sends. Either is counted in ``refused``; a served client
leaving frees its place for the next.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
import numpy.typing as npt

from firmware_protocol import scip
from firmware_protocol.errors import EncodeError

__all__ = ["BLIND_CODE", "VALID_INTENSITY", "Busy", "FakeHokuyo", "SentScan"]

SourceFn = Callable[[], npt.ArrayLike]
# What a client beyond ``max_clients`` gets: see the module docstring.
Busy = Literal["close", "silent"]

VALID_INTENSITY: Final = 1000
# What a blinded step reports: an error code below DMIN. SCIP 2.0's table for the UTM-30LX
# gives 2 as "object is too near", which is what a window covered in mud returns.
BLIND_CODE: Final = 2
# A client that stops reading must not grow our memory: past this many unsent bytes its
# scans are dropped (counted), as a real sensor's full TCP window would hold them back.
WRITE_BUFFER_CAP: Final = 256 * 1024
# SCIP commands are at most ~32 chars; this many bytes without a line end is garbage.
COMMAND_LINE_CAP: Final = 256
HISTORY: Final = 1024  # scans remembered in ``history``
READ_CHUNK: Final = 4096
_COUNTER_MODULUS: Final = scip.MAX_TIMESTAMP + 1
_MAX_TAG: Final = 16

VERSION_INFO: Final = {
    "VEND": "Hokuyo Automatic Co., Ltd.",
    "PROD": "UST-10LX",
    "FIRM": "automata fake",
    "PROT": "SCIP 2.0",
    "SERI": "FAKE0001",
}


@dataclass(frozen=True, slots=True)
class SentScan:
    """What the fake sent in one revolution (to every streaming client and the relay)."""

    timestamp_ms: int
    status: str
    corrupted: bool


@dataclass(slots=True)
class _Stream:
    echo: str  # the MD/ME command as received, with its tag
    command: str
    first: int
    last: int
    cluster: int
    interval: int
    scans: int  # 0: unlimited
    sent: int = 0
    skip: int = 0  # revolutions to let pass before the next scan


@dataclass(eq=False, slots=True)
class _Client:
    writer: asyncio.StreamWriter
    stream: _Stream | None = None
    last_was_rb: bool = False


@dataclass(eq=False, slots=True)
class _Relay:
    transport: asyncio.DatagramTransport
    stream: _Stream


class FakeHokuyo:
    def __init__(
        self,
        source: SourceFn,
        host: str = "127.0.0.1",
        port: int = 0,
        params: scip.SensorParams = scip.UST_10LX,
        scan_hz: float = 40.0,
        *,
        clock_start_ms: int = 0,
        seed: int = 0,
        max_clients: int = 1,
        busy: Busy = "close",
    ) -> None:
        if not scan_hz > 0:
            raise ValueError(f"scan_hz must be positive, got {scan_hz}")
        if max_clients < 1:
            raise ValueError(f"max_clients must be at least 1, got {max_clients}")
        if not 0 <= clock_start_ms < _COUNTER_MODULUS:
            raise ValueError(f"clock_start_ms must be a 24-bit count, got {clock_start_ms}")
        self.source = source
        self.host = host
        self.params = params
        self.scan_hz = scan_hz
        self.laser_on = False
        self.time_adjust = False
        self.max_clients = max_clients
        self.busy: Busy = busy
        self.connections = 0  # served so far (the refused are not counted here)
        self.refused = 0  # clients beyond max_clients, closed or left unanswered
        self.commands: deque[str] = deque(maxlen=HISTORY)  # every command line received
        self.history: deque[SentScan] = deque(maxlen=HISTORY)
        self.scans_dropped = 0  # to clients too slow to take them
        self.revolutions_missed = 0  # the event loop fell behind the mirror
        self._port = port
        self._rng = np.random.default_rng(seed)
        self._counter_base_ms = clock_start_ms
        self._counter_zero = 0.0  # loop time at which the counter read _counter_base_ms
        self._server: asyncio.Server | None = None
        self._clients: set[_Client] = set()
        self._held: set[asyncio.StreamWriter] = set()  # refused clients held open (silent)
        self._handlers: set[asyncio.Task[None]] = set()
        self._relay: _Relay | None = None
        self._pacer: asyncio.Task[None] | None = None
        self._stalled = False
        self._flips = 0
        self._unstable = 0
        self._blind: npt.NDArray[np.bool_] | None = None  # steps answering BLIND_CODE
        self._connected = asyncio.Condition()

    # ------------------------------------------------------------------ lifecycle

    @property
    def port(self) -> int:
        if self._port == 0:
            raise RuntimeError("FakeHokuyo has no port before start()")
        return self._port

    async def start(self) -> None:
        """Listen and start the mirror; a ``source`` of the wrong shape raises ValueError."""
        self._ranges()
        loop = asyncio.get_running_loop()
        self._counter_zero = loop.time()
        await self._listen()
        self._pacer = asyncio.create_task(self._pace(), name="fake-hokuyo-mirror")

    async def close(self) -> None:
        """Stop for good; re-raises an error the pacing task died of (a bad ``source``)."""
        self.stop_relay()
        await self.unplug()
        if self._pacer is not None:
            pacer, self._pacer = self._pacer, None
            pacer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pacer

    async def stopped(self) -> None:
        """Return once the mirror has stopped (it only does when ``source`` fails)."""
        if self._pacer is not None:
            await asyncio.wait({self._pacer})

    async def _listen(self) -> None:
        self._server = await asyncio.start_server(self._serve, self.host, self._port)
        self._port = self._server.sockets[0].getsockname()[1]

    # ------------------------------------------------------------------ faults

    def stall(self) -> None:
        """Send no more scans (replies still go out) until ``resume``."""
        self._stalled = True

    def resume(self) -> None:
        self._stalled = False

    def inject_garbage(self, nbytes: int = 256) -> bytes:
        """Send ``nbytes`` random bytes between blocks to every client and the relay."""
        junk = self._rng.integers(0, 256, nbytes, dtype=np.uint8).tobytes()
        for client in list(self._clients):
            client.writer.write(junk)
        if self._relay is not None:
            self._relay.transport.sendto(junk)
        return junk

    def flip_bits(self, scans: int = 1) -> None:
        """Flip one random bit past the echo line of each of the next ``scans`` scans."""
        self._flips += scans

    def unstable(self, scans: int = 1) -> None:
        """Send the next ``scans`` scans with status 0M (unstable)."""
        self._unstable += scans

    def blind(self, fraction: float = 1.0) -> None:
        """From the next scan on, ``fraction`` of the steps, those nearest straight ahead,
        report ``BLIND_CODE`` instead of a distance, until ``unblind``."""
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction must be in [0, 1], got {fraction!r}")
        p = self.params
        off_front = np.abs(np.arange(p.amin, p.amax + 1) - p.afrt)
        nearest = np.argsort(off_front, kind="stable")[: round(fraction * p.steps)]
        mask = np.zeros(p.steps, dtype=np.bool_)
        mask[nearest] = True
        self._blind = mask

    def unblind(self) -> None:
        """Clean window: every step reports its distance again."""
        self._blind = None

    def drop_connection(self, reset: bool = False) -> None:
        """Close every client connection (a FIN; with ``reset``, an RST)."""
        for writer in [c.writer for c in self._clients] + list(self._held):
            transport = writer.transport
            if reset:
                transport.abort()
            else:
                transport.close()

    async def unplug(self) -> None:
        """Drop every connection and stop listening (connects are refused)."""
        server, self._server = self._server, None
        if server is not None:
            server.close()
        for writer in [c.writer for c in self._clients] + list(self._held):
            writer.transport.abort()
        if self._handlers:
            await asyncio.gather(*self._handlers, return_exceptions=True)
        if server is not None:
            await server.wait_closed()
        self.laser_on = False
        self.time_adjust = False

    async def replug(self) -> None:
        """Listen again on the same port, as a sensor that was power-cycled."""
        if self._server is None:
            await self._listen()

    async def wait_connections(self, count: int) -> None:
        """Return once ``count`` connections have been served since start."""
        async with self._connected:
            await self._connected.wait_for(lambda: self.connections >= count)

    async def wait_refused(self, count: int) -> None:
        """Return once ``count`` clients have been refused since start."""
        async with self._connected:
            await self._connected.wait_for(lambda: self.refused >= count)

    # ------------------------------------------------------------------ UDP relay

    async def relay_udp(
        self,
        target: tuple[str, int],
        first_step: int | None = None,
        last_step: int | None = None,
        cluster: int = 1,
    ) -> None:
        """Also send each scan of an MD stream of these steps (default: all) to ``target``,
        one SCIP block per datagram, until ``stop_relay``."""
        self.stop_relay()
        first = self.params.amin if first_step is None else first_step
        last = self.params.amax if last_step is None else last_step
        echo = scip.md(first, last, cluster).decode("ascii").rstrip("\n")
        stream = _Stream(echo, "MD", first, last, cluster, interval=0, scans=0)
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, remote_addr=target
        )
        self._relay = _Relay(transport, stream)

    def stop_relay(self) -> None:
        relay, self._relay = self._relay, None
        if relay is not None:
            relay.transport.close()

    # ------------------------------------------------------------------ the sensor clock

    def counter_ms(self, at: float | None = None) -> int:
        """The sensor's 24-bit ms counter at loop time ``at`` (default: now)."""
        t = asyncio.get_running_loop().time() if at is None else at
        elapsed = math.floor((t - self._counter_zero) * 1000.0)
        return (self._counter_base_ms + elapsed) % _COUNTER_MODULUS

    def _reset_counter(self) -> None:
        self._counter_base_ms = 0
        self._counter_zero = asyncio.get_running_loop().time()

    async def _pace(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.scan_hz
        start = loop.time()
        k = 0
        while True:
            k += 1
            behind = loop.time() - (start + k * period)
            if behind > period:
                # The loop stalled: a mirror does not catch up, those revolutions are gone.
                missed = int(behind // period)
                k += missed
                self.revolutions_missed += missed
            due = start + k * period
            delay = due - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            self._revolution(self.counter_ms(due))

    # ------------------------------------------------------------------ scans

    def _revolution(self, timestamp_ms: int) -> None:
        if self._stalled:
            return
        due: list[tuple[_Stream, Callable[[bytes], None]]] = []
        for client in list(self._clients):
            stream = client.stream
            if stream is not None and self._take(stream):
                due.append((stream, self._writer_for(client)))
                if stream.scans and stream.sent >= stream.scans:
                    client.stream = None
        relay = self._relay
        if relay is not None and self._take(relay.stream):
            due.append((relay.stream, relay.transport.sendto))
        if not due:
            return
        ranges = self._ranges()
        status = "99"
        if self._unstable:
            self._unstable -= 1
            status = "0M"
        flip = self._flips > 0
        if flip:
            self._flips -= 1
        # Remembered before it leaves: a reader on another thread can hold the scan (through
        # the runtime, even) before this loop gets past the sends.
        self.history.append(SentScan(timestamp_ms, status, flip))
        for stream, send in due:
            remaining = stream.scans - stream.sent if stream.scans else 0
            block = self._scan_block(stream, ranges, timestamp_ms, remaining, status)
            send(self._flip(block, len(stream.echo) + 1) if flip else block)

    @staticmethod
    def _take(stream: _Stream) -> bool:
        """Whether this revolution's scan goes to ``stream`` (its interval skips others)."""
        if stream.skip:
            stream.skip -= 1
            return False
        stream.skip = stream.interval
        stream.sent += 1
        return True

    def _writer_for(self, client: _Client) -> Callable[[bytes], None]:
        def send(block: bytes) -> None:
            if client.writer.transport.get_write_buffer_size() > WRITE_BUFFER_CAP:
                self.scans_dropped += 1
            else:
                client.writer.write(block)

        return send

    def _ranges(self) -> npt.NDArray[np.uint32]:
        raw = np.asarray(self.source())
        steps = self.params.steps
        if raw.shape != (steps,):
            raise ValueError(f"source gave shape {raw.shape}; the sensor has {steps} steps")
        if raw.dtype.kind == "f":
            raw = np.where(np.isfinite(raw), np.rint(raw), 0.0)
        clipped: npt.NDArray[np.uint32] = np.clip(raw, 0, scip.MAX_DISTANCE).astype(np.uint32)
        if self._blind is not None:
            clipped[self._blind] = BLIND_CODE
        return clipped

    def _values(
        self, ranges: npt.NDArray[np.uint32], first: int, last: int, cluster: int
    ) -> npt.NDArray[np.uint32]:
        amin, dmin = self.params.amin, self.params.dmin_mm
        values = ranges[first - amin : last - amin + 1]
        group = max(cluster, 1)
        if group == 1:
            return values
        starts = np.arange(0, values.size, group)
        invalid = np.uint32(scip.MAX_DISTANCE + 1)
        nearest = np.minimum.reduceat(np.where(values >= dmin, values, invalid), starts)
        fallback = np.minimum.reduceat(values, starts)
        return np.where(nearest == invalid, fallback, nearest).astype(np.uint32)

    def _intensities(self, values: npt.NDArray[np.uint32]) -> npt.NDArray[np.uint32]:
        valid = (values >= self.params.dmin_mm) & (values <= self.params.dmax_mm)
        return np.where(valid, VALID_INTENSITY, 0).astype(np.uint32)

    def _scan_block(
        self,
        stream: _Stream,
        ranges: npt.NDArray[np.uint32],
        timestamp_ms: int,
        remaining: int | None,
        status: str | None,
    ) -> bytes:
        values = self._values(ranges, stream.first, stream.last, stream.cluster)
        levels = self._intensities(values) if stream.command in ("ME", "GE") else None
        return scip.encode_scan(stream.echo, timestamp_ms, values, levels, remaining, status)

    def _flip(self, block: bytes, start: int) -> bytes:
        corrupted = bytearray(block)
        at = int(self._rng.integers(start, len(block)))
        corrupted[at] ^= 1 << int(self._rng.integers(0, 8))
        return bytes(corrupted)

    # ------------------------------------------------------------------ commands

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:  # always, inside a coroutine the server runs as a task
            self._handlers.add(task)
        if len(self._clients) >= self.max_clients:
            try:
                await self._refuse(reader, writer)
            finally:
                if task is not None:
                    self._handlers.discard(task)
            return
        client = _Client(writer)
        self._clients.add(client)
        async with self._connected:
            self.connections += 1
            self._connected.notify_all()
        pending = bytearray()
        try:
            while True:
                try:
                    data = await reader.read(READ_CHUNK)
                except OSError:
                    break
                if not data:
                    break
                pending += data
                while (end := pending.find(b"\n")) >= 0:
                    line = bytes(pending[:end]).rstrip(b"\r")
                    del pending[: end + 1]
                    self._command(client, line)
                if len(pending) > COMMAND_LINE_CAP:
                    pending.clear()
        finally:
            self._clients.discard(client)
            writer.transport.abort()
            if task is not None:
                self._handlers.discard(task)

    async def _refuse(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """A client beyond ``max_clients``: closed at once, or held and never answered."""
        async with self._connected:
            self.refused += 1
            self._connected.notify_all()
        if self.busy == "close":
            writer.transport.close()
            return
        self._held.add(writer)
        try:
            # Read (and drop) until it leaves, so its writes never block it.
            while await reader.read(READ_CHUNK):
                pass
        except OSError:
            pass
        finally:
            self._held.discard(writer)
            writer.transport.abort()

    def _command(self, client: _Client, raw: bytes) -> None:
        if not raw or not raw.isascii():
            return
        line = raw.decode("ascii")
        if not line.isprintable():
            return
        self.commands.append(line)
        try:
            reply = self._answer(client, line)
        except EncodeError:
            return  # not something a reply can echo
        client.last_was_rb = line.startswith("RB")
        client.writer.write(reply)

    def _answer(self, client: _Client, line: str) -> bytes:
        body, sep, tag = line.partition(";")
        if sep and not 1 <= len(tag) <= _MAX_TAG:
            return scip.encode_reply(line, "0G")
        code = body[:3] if body.startswith("%") else body[:2]
        if code in ("MD", "ME", "GD", "GE"):
            return self._scan_command(client, line, body, code)
        if code == "TM":
            return self._time_adjust(line, body)
        if body != code:
            return scip.encode_reply(line, "0D")
        if code == "VV":
            return scip.encode_reply(line, "00", info={**VERSION_INFO, "PROD": self.params.model})
        if code == "PP":
            return scip.encode_reply(line, "00", info=self.params.info())
        if code == "II":
            return scip.encode_reply(line, "00", info=self._status_info(client))
        if code == "%ST":
            return scip.encode_reply(line, "00", [self._state_code(client)])
        if code == "BM":
            if self.laser_on:
                return scip.encode_reply(line, "02")
            self.laser_on = True
            return scip.encode_reply(line, "00")
        if code == "QT":
            client.stream = None
            self.laser_on = False
            return scip.encode_reply(line, "00")
        if code in ("RS", "RT"):
            self._reset(client)
            return scip.encode_reply(line, "00")
        if code == "RB":
            if not client.last_was_rb:
                return scip.encode_reply(line, "01")
            self._reset(client)
            return scip.encode_reply(line, "00")
        return scip.encode_reply(line, "0E")

    def _reset(self, client: _Client) -> None:
        client.stream = None
        self.laser_on = False
        self.time_adjust = False
        self._reset_counter()

    def _time_adjust(self, line: str, body: str) -> bytes:
        if body == "TM0":
            if self.time_adjust:
                return scip.encode_reply(line, "02")
            self.time_adjust = True
            return scip.encode_reply(line, "00")
        if body == "TM1":
            if not self.time_adjust:
                return scip.encode_reply(line, "04")
            stamp = scip.encode_number(self.counter_ms(), 4).decode("ascii")
            return scip.encode_reply(line, "00", [stamp])
        if body == "TM2":
            if not self.time_adjust:
                return scip.encode_reply(line, "03")
            self.time_adjust = False
            return scip.encode_reply(line, "00")
        return scip.encode_reply(line, "01")

    def _scan_command(self, client: _Client, line: str, body: str, code: str) -> bytes:
        continuous = code in ("MD", "ME")
        length = 15 if continuous else 12
        if len(body) < length:
            return scip.encode_reply(line, "0H")
        if len(body) > length:
            return scip.encode_reply(line, "0D")
        fields = [(body[2:6], "01"), (body[6:10], "02"), (body[10:12], "03")]
        if continuous:
            fields += [(body[12], "06"), (body[13:15], "07")]
        for text, status in fields:
            if not text.isdigit():
                return scip.encode_reply(line, status)
        first, last, cluster = int(body[2:6]), int(body[6:10]), int(body[10:12])
        params = self.params
        if not params.amin <= first <= params.amax or last > params.amax:
            return scip.encode_reply(line, "04")
        if last < first:
            return scip.encode_reply(line, "05")
        if not continuous:
            if not self.laser_on:
                return scip.encode_reply(line, "10")
            shot = _Stream(line, code, first, last, cluster, interval=0, scans=1)
            return self._scan_block(shot, self._ranges(), self.counter_ms(), None, None)
        interval, scans = int(body[12]), int(body[13:15])
        self.laser_on = True  # MD/ME light the laser themselves
        client.stream = _Stream(line, code, first, last, cluster, interval, scans)
        return scip.encode_reply(line, "00")

    def _status_info(self, client: _Client) -> dict[str, str]:
        return {
            "MODL": self.params.model,
            "LASR": "ON" if self.laser_on else "OFF",
            "SCSP": str(self.params.scan_rpm),
            "MESM": "Measuring" if client.stream is not None else "Idle",
            "SBPS": "Ethernet 100 [Mbps]",
            "TIME": f"{self.counter_ms():06X}",
            "STAT": "Stable 000 no error.",
        }

    def _state_code(self, client: _Client) -> str:
        if self.time_adjust:
            return "002"
        if client.stream is not None:
            return "004"
        return "003" if self.laser_on else "000"
