"""A Foxglove WebSocket viewer for the tests: the protocol the foxglove SDK's server speaks.

The client asks for the SDK's subprotocol (``foxglove.sdk.v1``; the SDK refuses a handshake
without it); the server's first text message is ``serverInfo``, then ``advertise`` lists the
channels (id, topic, message encoding, schema name, schema encoding, schema: the JSON Schema's
text, or a protobuf FileDescriptorSet in base64). The client subscribes with
``{"op": "subscribe", "subscriptions": [{"id": SUB, "channelId": CH}]}``; each message then
comes as a binary frame: opcode 1, the subscription id (u32 LE), the log time (u64 LE, ns),
the payload. Payloads are decoded by the advertised schema: protobuf with a message class
built from the FileDescriptorSet, JSON with ``json.loads``.

The benchmark's viewer uses it too (``decode=False``: it only counts what arrives).
"""

from __future__ import annotations

import base64
import json
import socket
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Final

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.asyncio.client import ClientConnection, connect

SUBPROTOCOL: Final = "foxglove.sdk.v1"
OP_MESSAGE_DATA: Final = 0x01
_HEADER: Final = struct.Struct("<BIQ")  # opcode, subscription id, log time


@dataclass(frozen=True, slots=True)
class Advertised:
    """A channel as the server advertised it."""

    id: int
    topic: str
    encoding: str  # the message encoding: json, protobuf
    schema_name: str
    schema_encoding: str  # jsonschema, protobuf
    schema: str  # a JSON Schema's text, or a FileDescriptorSet in base64

    @classmethod
    def of(cls, d: dict[str, Any]) -> Advertised:
        return cls(
            int(d["id"]),
            str(d["topic"]),
            str(d["encoding"]),
            str(d["schemaName"]),
            str(d.get("schemaEncoding", "")),
            str(d["schema"]),
        )


@dataclass(frozen=True, slots=True)
class Received:
    """One message: its channel's topic, log time, payload, and the payload decoded."""

    topic: str
    log_time_ns: int
    payload: bytes
    message: Any  # a protobuf message or a JSON value; None with decode=False


def protobuf_class(schema_name: str, schema_b64: str) -> Callable[[], Any]:
    """The message class of ``schema_name`` in an advertised FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    cls: Callable[[], Any] = message_factory.GetMessageClass(
        pool.FindMessageTypeByName(schema_name)
    )
    return cls


class FoxgloveClient:
    """One viewer. ``receive`` reads the next message, handling what the server says between
    (advertise, unadvertise, status)."""

    def __init__(self, ws: ClientConnection, *, decode: bool = True) -> None:
        self.ws = ws
        self.decode = decode
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, Advertised] = {}  # by topic
        self.statuses: list[dict[str, Any]] = []
        self._by_subscription: dict[int, Advertised] = {}
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._next_subscription = 1

    @classmethod
    async def connect(
        cls,
        url: str,
        *,
        decode: bool = True,
        receive_buffer: int | None = None,
        max_queue: int | None = None,
    ) -> FoxgloveClient:
        """Connect and read the server's info. ``receive_buffer``: the socket's SO_RCVBUF
        (a small one makes a viewer that never reads stall the server's sends sooner);
        ``max_queue``: the frames websockets reads ahead of ``receive`` (None: all there are,
        so the socket is always read and a close handshake never waits behind data)."""
        sock = None
        if receive_buffer is not None:
            host, _, port = url.removeprefix("ws://").rpartition(":")
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
            sock.connect((host, int(port)))
            sock.setblocking(False)
        ws = await connect(
            url, subprotocols=[SUBPROTOCOL], sock=sock, max_queue=max_queue, max_size=None
        )
        client = cls(ws, decode=decode)
        first = await ws.recv()
        if not isinstance(first, str) or json.loads(first).get("op") != "serverInfo":
            await ws.close()
            raise ConnectionError(f"expected serverInfo first, got {first!r:.200}")
        client.server_info = json.loads(first)
        return client

    async def close(self) -> None:
        await self.ws.close()

    async def abort(self) -> None:
        """Drop the connection without the close handshake (a viewer that does not read)."""
        self.ws.transport.abort()
        await self.ws.wait_closed()

    async def __aenter__(self) -> FoxgloveClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def wait_advertised(self, topics: Iterable[str]) -> None:
        """Read until every topic in ``topics`` is advertised (data before it is an error)."""
        wanted = set(topics)
        while not wanted <= self.channels.keys():
            frame = await self.ws.recv()
            if not isinstance(frame, str):
                raise ConnectionError("a data frame before any subscription")
            self._control(json.loads(frame))

    async def subscribe(self, topics: Iterable[str] | None = None) -> None:
        """Subscribe to ``topics`` (default: every channel advertised so far), in one message."""
        chosen = [self.channels[t] for t in (self.channels if topics is None else topics)]
        subs = []
        for channel in chosen:
            sub = self._next_subscription
            self._next_subscription += 1
            self._by_subscription[sub] = channel
            self._decoders[sub] = self._decoder(channel)
            subs.append({"id": sub, "channelId": channel.id})
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def receive(self) -> Received:
        """The next message on a subscribed channel."""
        while True:
            frame = await self.ws.recv()
            if isinstance(frame, str):
                self._control(json.loads(frame))
                continue
            if len(frame) < _HEADER.size or frame[0] != OP_MESSAGE_DATA:
                continue  # another binary op (time, service responses): not for a viewer
            _, sub, log_time = _HEADER.unpack_from(frame)
            channel = self._by_subscription.get(sub)
            if channel is None:
                raise ConnectionError(f"a message for subscription {sub}, never made")
            payload = bytes(frame[_HEADER.size :])
            message = self._decoders[sub](payload) if self.decode else None
            return Received(channel.topic, log_time, payload, message)

    def _control(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        if op == "advertise":
            for c in msg["channels"]:
                adv = Advertised.of(c)
                self.channels[adv.topic] = adv
        elif op == "unadvertise":
            gone = set(msg["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c.id not in gone}
        elif op == "status":
            self.statuses.append(msg)

    @staticmethod
    def _decoder(channel: Advertised) -> Callable[[bytes], Any]:
        if channel.encoding == "json":
            return json.loads
        if channel.encoding == "protobuf" and channel.schema_encoding == "protobuf":
            cls = protobuf_class(channel.schema_name, channel.schema)

            def parse(payload: bytes) -> Any:
                msg = cls()
                msg.ParseFromString(payload)
                return msg

            return parse
        raise ValueError(f"{channel.topic}: no decoder for {channel.encoding!r}")
