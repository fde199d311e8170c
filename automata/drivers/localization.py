"""Localization input: LOC2 pose datagrams over UDP (from the ENML bridge).

UDP has no connection to lose, so "reconnect" here means re-binding after a socket error;
a silent localizer is reported through health (its age grows, the supervisor stops the
car) while the socket stays bound and picks the stream up the moment it resumes.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from automata.config import LocalizationConfig
from automata.drivers.errors import LinkLost
from automata.drivers.health import Health
from automata.drivers.reconnect import keep_connected
from automata.drivers.topic import Topic
from automata.messages import Pose
from firmware_protocol import ProtocolError
from firmware_protocol import localization as loc2

log = logging.getLogger(__name__)

# A bridge (re)started from zero sends seq 0, 1, ...: a seq this far below the last one is a
# restart, not a late datagram, and must not be dropped forever as "out of order".
SEQ_RESTART_GAP = 1000


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, driver: LocalizationDriver, lost: asyncio.Future[None]) -> None:
        self._driver = driver
        self._lost = lost

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        self._driver.handle_datagram(data, str(addr[0]))

    def error_received(self, exc: Exception) -> None:
        self._driver.health.record_error("socket", str(exc))

    def connection_lost(self, exc: Exception | None) -> None:
        if not self._lost.done():
            self._lost.set_result(None)


class LocalizationDriver:
    def __init__(
        self, cfg: LocalizationConfig, clock: Callable[[], int] = time.monotonic_ns
    ) -> None:
        self.cfg = cfg
        self.clock = clock
        self.topic: Topic[Pose] = Topic("pose")
        self.health = Health("localization")
        self._last_seq: int | None = None
        self._allowed = frozenset(cfg.allow_sources)
        self.bound_port: int | None = None

    async def run(self) -> None:
        """Receive poses until cancelled; socket errors are reported and the socket re-bound."""
        await keep_connected(self._session, self.health, log)

    async def _session(self) -> None:
        loop = asyncio.get_running_loop()
        lost: asyncio.Future[None] = loop.create_future()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(self, lost), local_addr=(self.cfg.bind_host, self.cfg.port)
        )
        self.bound_port = transport.get_extra_info("sockname")[1]
        self.health.set_connected(True)
        self.health.detail["bind"] = f"{self.cfg.bind_host}:{self.bound_port}"
        try:
            await lost
        finally:
            transport.close()
        raise LinkLost("localization socket closed")

    def handle_datagram(self, data: bytes, source: str) -> None:
        """One datagram as received; public so the bench and tests can inject exact bytes."""
        now = self.clock()
        if self._allowed and source not in self._allowed:
            self.health.record_error("source_not_allowed", source)
            return
        if len(data) > loc2.MAX_DATAGRAM:
            self.health.record_error("oversize", f"{len(data)} bytes from {source}")
            return
        try:
            p = loc2.decode(data)
        except ProtocolError as e:
            self.health.record_error(type(e).__name__, str(e))
            return
        last = self._last_seq
        if last is not None and p.seq <= last and last - p.seq < SEQ_RESTART_GAP:
            self.health.record_error("out_of_order", f"seq {p.seq} after {last}")
            return
        self._last_seq = p.seq
        self.health.detail["source"] = source
        self.health.detail["map"] = p.map_name
        self.health.record_message(now)
        self.topic.publish(Pose(now, p.stamp, p.x, p.y, p.theta, p.map_name, p.seq))
