"""Read recordings back: typed messages in log-time order, across files, tolerating a cut tail.

The reader never needs the summary: it walks the file record by record (the recovery path is
the only path), so a file whose writer was killed yields every record in its complete chunks
and stops cleanly at the torn one. Each file's outcome is in ``RecordingReader.reports``.
"""

from __future__ import annotations

import heapq
import itertools
import json
import logging
import os
import struct
import zlib
from collections.abc import Collection, Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO, Any, Final, Literal

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from automata.record.codec import LaserScanDecoder, decode, decode_geometry, decode_scan_v1
from automata.record.codec import Message as Payload
from automata.record.errors import DecodeError, RecordReadError
from automata.record.schema import (
    CHANNELS,
    DATA_TOPICS,
    META_CONFIG,
    META_RECORDING,
    SCAN_V1_SCHEMA,
    TOPIC_SCAN,
    TOPIC_SCAN_GEOMETRY,
)

log = logging.getLogger(__name__)

MCAP_MAGIC: Final = b"\x89MCAP0\r\n"
# Records are stamped on receipt and put within one control period, so a file's disorder is
# milliseconds; one second of reordering is ample. A record later than that is dropped and
# counted (``FileReport.late``) rather than yielded out of order.
REORDER_WINDOW_NS: Final = 1_000_000_000
_HEAD: Final = struct.Struct("<BQ")
_MESSAGE: Final = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
# What a torn or damaged record can raise while being parsed.
_PARSE_ERRORS: Final = (McapError, struct.error, ValueError, zstandard.ZstdError, EOFError)


@dataclass(frozen=True, slots=True)
class Record:
    """One recorded message: its topic, log time (host monotonic ns) and typed payload."""

    topic: str
    log_time_ns: int
    message: Payload


@dataclass(slots=True)
class FileReport:
    """What reading one file found."""

    path: Path
    complete: bool = False  # the footer was reached: the writer closed the file
    messages: int = 0  # yielded
    late: int = 0  # dropped: out of order by more than REORDER_WINDOW_NS
    undecodable: int = 0  # dropped: payload did not decode to its topic's type
    unknown_topic: int = 0  # skipped: a channel this version does not know
    stop: str | None = None  # why reading ended before a footer (torn tail, damage)


@dataclass(frozen=True, slots=True)
class RecordingInfo:
    """The metadata a file starts with."""

    path: Path
    session: str
    file_index: int
    schema_version: str
    unix_minus_monotonic_ns: int | None
    config: dict[str, Any] = field(repr=False)
    metadata: dict[str, dict[str, str]] = field(repr=False)


def _open(path: Path) -> IO[bytes]:
    try:
        f = open(path, "rb")  # noqa: SIM115 -- closed by the caller's with-block
    except OSError as e:
        raise RecordReadError(f"{path}: cannot open: {e.strerror}") from e
    if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        f.close()
        raise RecordReadError(f"{path}: not an MCAP file (bad magic)")
    return f


def _records(f: IO[bytes], report: FileReport) -> Iterator[McapRecord]:
    """Top-level records in file order, chunks opened; stops at the first torn record."""
    size = os.fstat(f.fileno()).st_size
    while True:
        offset = f.tell()
        head = f.read(_HEAD.size)
        if len(head) < _HEAD.size:
            report.stop = f"truncated at byte {offset} (no footer)"
            return
        opcode, length = _HEAD.unpack(head)
        if length > size - offset - _HEAD.size:
            report.stop = f"truncated record at byte {offset}"
            return
        body = f.read(length)
        stream = ReadDataStream(BytesIO(body))
        try:
            if opcode == Opcode.CHUNK:
                yield from _chunk_records(Chunk.read(stream))
            elif opcode == Opcode.CHANNEL:
                yield Channel.read(stream)
            elif opcode == Opcode.SCHEMA:
                yield Schema.read(stream)
            elif opcode == Opcode.MESSAGE:
                yield Message.read(stream, length)
            elif opcode == Opcode.METADATA:
                yield Metadata.read(stream)
            elif opcode == Opcode.FOOTER:
                report.complete = True
                return
            elif opcode == 0 or opcode > 0x7F:
                # Opcode 0 is reserved: zeros at the tail are what a power cut leaves.
                report.stop = f"invalid opcode {opcode:#x} at byte {offset}"
                return
        except _PARSE_ERRORS as e:
            report.stop = f"damaged record at byte {offset}: {e}"
            return


def _chunk_records(chunk: Chunk) -> Iterator[McapRecord]:
    """The records of a chunk; messages parsed with one struct call each (the hot path)."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    else:  # lz4 and anything newer: the library's own path
        yield from breakup_chunk(chunk, validate_crc=True)
        return
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    view = memoryview(data)
    pos, end = 0, len(data)
    while pos < end:
        opcode, length = _HEAD.unpack_from(data, pos)
        body = pos + _HEAD.size
        pos = body + length
        if pos > end:
            raise ValueError("record overruns its chunk")
        if opcode == Opcode.MESSAGE:
            channel_id, sequence, log_time, publish_time = _MESSAGE.unpack_from(data, body)
            yield Message(
                channel_id=channel_id,
                sequence=sequence,
                log_time=log_time,
                publish_time=publish_time,
                data=bytes(view[body + _MESSAGE.size : pos]),
            )
        elif opcode == Opcode.CHANNEL:
            yield Channel.read(ReadDataStream(BytesIO(data[body:pos])))
        elif opcode == Opcode.SCHEMA:
            yield Schema.read(ReadDataStream(BytesIO(data[body:pos])))


def _unflatten(flat: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, text in flat.items():
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        try:
            node[leaf] = json.loads(text)
        except json.JSONDecodeError:
            node[leaf] = text
    return out


def read_info(path: str | Path) -> RecordingInfo:
    """The metadata at the start of a recording file (written before any chunk)."""
    path = Path(path)
    metadata: dict[str, dict[str, str]] = {}
    report = FileReport(path)
    with _open(path) as f:
        for rec in _records(f, report):
            if isinstance(rec, Metadata):
                metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Channel | Message):
                break
    rec_meta = metadata.get(META_RECORDING)
    if rec_meta is None:
        raise RecordReadError(f"{path}: no {META_RECORDING} metadata: not an automata recording")
    offset = rec_meta.get("unix_minus_monotonic_ns")
    return RecordingInfo(
        path=path,
        session=rec_meta.get("session", str(path)),
        file_index=int(rec_meta.get("file_index", "0")),
        schema_version=rec_meta.get("schema_version", ""),
        unix_minus_monotonic_ns=int(offset) if offset is not None else None,
        config=_unflatten(metadata.get(META_CONFIG, {})),
        metadata=metadata,
    )


def sessions(paths: Iterable[str | Path]) -> list[list[RecordingInfo]]:
    """Files grouped by recording session (one process run), each group in rotation order.

    Log times are per-boot monotonic clocks, so two sessions must never be merged in time.
    """
    groups: dict[str, list[RecordingInfo]] = {}
    for p in paths:
        info = read_info(p)
        groups.setdefault(info.session, []).append(info)
    ordered = [sorted(g, key=lambda i: i.file_index) for g in groups.values()]
    return sorted(ordered, key=lambda g: (str(g[0].path.name), g[0].session))


class RecordingReader:
    """Iterate the records of one or more files in log-time order.

    ``topics`` restricts what is decoded (decoding scans costs the most). Reading several
    files merges them by log time: pass the files of one session (see ``sessions``).

    ``order="written"`` yields every record in the order it was written instead, the files one
    after the other as given (one session's, in rotation order): the order in which the runtime
    put them, which is the order things happened in the process. Log times are sample stamps
    and may run backwards a little in it (the IMU driver back-dates packets read together);
    nothing is dropped as late.
    """

    def __init__(
        self,
        paths: Iterable[str | Path],
        topics: Collection[str] | None = None,
        order: Literal["log_time", "written"] = "log_time",
    ):
        if order not in ("log_time", "written"):
            raise ValueError(f"order: 'log_time' or 'written', got {order!r}")
        self.order = order
        self.paths = [Path(p) for p in paths]
        unknown = set(topics or ()) - DATA_TOPICS
        if unknown:
            known = ", ".join(sorted(DATA_TOPICS))
            raise ValueError(f"unknown topics {sorted(unknown)} (known: {known})")
        self.topics = frozenset(topics) if topics is not None else DATA_TOPICS
        self.reports: dict[Path, FileReport] = {p: FileReport(p) for p in self.paths}

    def __iter__(self) -> Iterator[Record]:
        iters = [self._read_file(p) for p in self.paths]
        if len(iters) == 1:
            return iters[0]
        if self.order == "written":
            return itertools.chain.from_iterable(iters)
        return heapq.merge(*iters, key=lambda r: r.log_time_ns)

    def _read_file(self, path: Path) -> Iterator[Record]:
        report = self.reports[path]
        with _open(path) as f:
            schemas: dict[int, Schema] = {}
            channels: dict[int, _Channel] = {}
            scans = _Scans()
            pending: list[tuple[int, int, Record]] = []
            last_out: int | None = None
            seq = 0
            for rec in _records(f, report):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                    continue
                if isinstance(rec, Channel):
                    reading = _channel(rec, schemas.get(rec.schema_id), scans)
                    if reading is not None:
                        channels[rec.id] = reading
                    continue
                if not isinstance(rec, Message):
                    continue
                channel = channels.get(rec.channel_id)
                if channel is None:
                    report.unknown_topic += 1
                    continue
                if channel.kind == "drawn" or channel.topic not in self.topics:
                    # The geometry whenever the scans are read, before any order check: it is
                    # not data, and the scans after it need it however late it is.
                    if channel.kind == "geometry" and TOPIC_SCAN in self.topics:
                        channel.decode_or_count(rec, report, path)
                    continue
                written = self.order == "written"
                if not written and last_out is not None and rec.log_time < last_out:
                    report.late += 1
                    continue
                payload = channel.decode_or_count(rec, report, path)
                if payload is None:
                    continue
                record = Record(channel.topic, rec.log_time, payload)
                if written:
                    report.messages += 1
                    yield record
                    continue
                heapq.heappush(pending, (rec.log_time, seq, record))
                seq += 1
                horizon = rec.log_time - REORDER_WINDOW_NS
                while pending and pending[0][0] <= horizon:
                    last_out = pending[0][0]
                    report.messages += 1
                    yield heapq.heappop(pending)[2]
            while pending:
                report.messages += 1
                yield heapq.heappop(pending)[2]
        if report.stop is not None:
            log.info("%s: %s; %d records recovered", path, report.stop, report.messages)
        if report.late:
            log.warning("%s: %d records out of order by > 1 s were dropped", path, report.late)


@dataclass(slots=True)
class _Scans:
    """A file's scans: the exact angle table its ``/scan/geometry`` last gave."""

    geometry: np.ndarray[Any, np.dtype[np.float32]] | None = None


@dataclass(slots=True)
class _Channel:
    """How one channel of a file is read: its topic and what its records become."""

    topic: str
    kind: Literal["json", "scan_v1", "laserscan", "geometry", "drawn"]
    scans: _Scans
    laserscan: LaserScanDecoder | None = None

    def decode_or_count(self, rec: Message, report: FileReport, path: Path) -> Payload | None:
        """The record's payload; None for the geometry (applied) or a record that does not
        decode (counted in ``report``, the first one logged)."""
        try:
            return self.decode(rec)
        except DecodeError as e:
            report.undecodable += 1
            if report.undecodable == 1:
                log.warning("%s: undecodable record (further ones counted): %s", path, e)
            return None

    def decode(self, rec: Message) -> Payload | None:
        if self.kind == "json":
            return decode(self.topic, rec.data)
        if self.kind == "scan_v1":
            return decode_scan_v1(rec.data)
        if self.kind == "geometry":
            self.scans.geometry = decode_geometry(rec.data)
            return None
        if self.laserscan is None:
            raise DecodeError(f"{self.topic}: no decoder for this channel")
        return self.laserscan.decode(rec.data, rec.log_time, rec.publish_time, self.scans.geometry)


def _channel(channel: Channel, schema: Schema | None, scans: _Scans) -> _Channel | None:
    """How to read ``channel`` (None: a topic this version does not know)."""
    topic = channel.topic
    name = "" if schema is None else schema.name
    if topic == TOPIC_SCAN_GEOMETRY:
        return _Channel(topic, "geometry", scans)
    if topic == TOPIC_SCAN and name == SCAN_V1_SCHEMA:
        return _Channel(topic, "scan_v1", scans)
    if topic == TOPIC_SCAN and schema is not None and schema.encoding == "protobuf":
        try:
            decoder = LaserScanDecoder(name, schema.data)
        except DecodeError as e:
            log.warning("%s: scans not readable: %s", topic, e)
            return None
        return _Channel(topic, "laserscan", scans, decoder)
    if topic in DATA_TOPICS and channel.message_encoding == "json":
        return _Channel(topic, "json", scans)
    if topic in CHANNELS:
        return _Channel(topic, "drawn", scans)
    return None


def read_records(
    paths: Iterable[str | Path], topics: Collection[str] | None = None
) -> Iterator[Record]:
    """Shorthand for ``iter(RecordingReader(paths, topics))``."""
    return iter(RecordingReader(paths, topics))
