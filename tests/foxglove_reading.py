"""A recording read back as Foxglove reads it: protobuf channels by the FileDescriptorSet in the
file (mcap-protobuf-support, the decoder Foxglove's own Python tools use), JSON channels as one
JSON object each."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import McapReader, make_reader
from mcap.records import Schema as McapSchema
from mcap_protobuf.decoder import DecoderFactory


class _JsonDecoderFactory(McapDecoderFactory):
    """JSON channels as Foxglove reads them: the payload is one JSON object."""

    def decoder_for(
        self, message_encoding: str, schema: McapSchema | None
    ) -> Callable[[bytes], Any] | None:
        return json.loads if message_encoding == "json" else None


def reader(f: BinaryIO) -> McapReader:
    return make_reader(f, decoder_factories=[DecoderFactory(), _JsonDecoderFactory()])


def decoded(path: Path) -> tuple[dict[str, str], Counter[str], dict[str, Any]]:
    """Every message of ``path`` decoded by its schema: the schema name of each channel, the
    messages per topic, and the first decoded message of each topic. A message that does not
    decode raises, as it would fail in Foxglove."""
    names: dict[str, str] = {}
    counts: Counter[str] = Counter()
    first: dict[str, Any] = {}
    with open(path, "rb") as f:
        for schema, channel, _, message in reader(f).iter_decoded_messages(log_time_order=False):
            assert schema is not None, channel.topic
            names[channel.topic] = schema.name
            counts[channel.topic] += 1
            if channel.message_encoding == "protobuf":
                assert type(message).__name__ == schema.name.split(".")[-1], channel.topic
            else:
                assert isinstance(message, dict), channel.topic
            first.setdefault(channel.topic, message)
    return names, counts, first
