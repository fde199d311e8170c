"""The recorder: ``put`` never blocks its caller; a background thread writes MCAP files.

``put(topic, t_ns, message)`` only enqueues (a bounded queue; when it is full the record is
dropped and counted). The thread serialises, writes zstd chunks, rotates files by size and
by recorded time span, and closes a chunk at least every ``flush_interval`` seconds so that a
process killed with SIGKILL leaves a file whose records older than that are all on disk (the
reader recovers them without the summary). ``close()`` drains the queue and finishes the file.

The thread takes the queue in batches: it wakes at each flush deadline, or once
``_WAKE_RECORDS`` are waiting, never per record. A record reaches the disk no later than
before (it was written at once but flushed only at the deadline), and the car's ~550 records
a second no longer cost ~550 thread wake-ups a second: in the running process those, not the
encoding, were most of what recording cost (benchmarks/profile_runtime.py).
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import threading
import time
import uuid
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import IO, Any, Final, TypeAlias, cast

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from automata.messages import Scan
from automata.record.codec import Message, encode, encode_geometry, encode_view
from automata.record.errors import MessageTypeError, RecordWriteError, UnknownTopicError
from automata.record.schema import (
    CHANNELS,
    META_CONFIG,
    META_RECORDING,
    RECORD_SCHEMA_VERSION,
    TOPIC_SCAN_GEOMETRY,
    TOPICS,
)

log = logging.getLogger(__name__)

# A chunk is closed and handed to the OS at least this often: it bounds what a SIGKILL loses.
# Shorter chunks compress worse; 0.5 s of car data (~150 kB raw) still compresses well.
FLUSH_INTERVAL_S: Final = 0.5
# Data is forced to the storage this often: it bounds what a power cut loses. An fsync on an
# SD card or eMMC can take tens of ms, which the writer thread absorbs but need not pay per chunk.
FSYNC_INTERVAL_S: Final = 5.0
# Room for ~15 s of every topic at nominal rates (~550 records/s) should the disk stall.
QUEUE_SIZE: Final = 8192
# Upper bound of one chunk before compression; the time flush usually closes chunks first.
CHUNK_BYTES: Final = 1 << 20
# close() waits this long for the thread to drain the queue and write the summary.
CLOSE_TIMEOUT_S: Final = 30.0
# Records handled per wake-up before the thread looks at its flush deadline again.
_BATCH: Final = 512
# Records waiting that wake the thread before its flush deadline (a half-full queue sooner):
# a producer faster than the car (fast mode) is drained before the queue fills.
_WAKE_RECORDS: Final = 512

_Item: TypeAlias = tuple[str, int, Message]


@dataclass(frozen=True, slots=True)
class WriterStats:
    """Counters of a writer, safe to read from any thread at any time."""

    enqueued: int
    written: int
    dropped: int  # queue full, writer closed or failed: never written
    invalid: int  # message type did not fit its topic: never written
    files: int
    flushed_through_ns: int | None  # newest log time handed to the OS
    error: str | None  # why the writer stopped writing, if it did


def flatten_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Dotted keys to JSON-encoded values: readable in Foxglove, reversible by the reader."""
    out: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping) and value:
            out |= flatten_config(value, name)
        else:
            out[name] = json.dumps(value, default=str)
    return out


def _package_version() -> str:
    try:
        return importlib_metadata.version("automata-ikd")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


class _CountedFile:
    """A file being written from its start, whose ``tell`` is a count, not a system call.

    The writer asks for the size at every record (rotation by size) and mcap at every chunk;
    each ``tell`` on the file itself is an lseek that also lets the other threads take the
    GIL, at ~550 records a second. Nothing seeks, so the count is the file's position.
    """

    __slots__ = ("_f", "_position")

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        self._position = 0

    def write(self, data: bytes) -> int:
        n = self._f.write(data)
        self._position += n
        return n

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        self._f.flush()

    def fileno(self) -> int:
        return self._f.fileno()

    def close(self) -> None:
        self._f.close()


class RecordingWriter:
    """Write recordings into ``directory``; see the module docstring for the guarantees."""

    def __init__(
        self,
        directory: str | Path,
        *,
        config: Mapping[str, Any] | None = None,
        prefix: str = "automata",
        rotate_bytes: int = 512 << 20,
        rotate_seconds: float = 600.0,
        queue_size: int = QUEUE_SIZE,
        flush_interval: float = FLUSH_INTERVAL_S,
        fsync_interval: float = FSYNC_INTERVAL_S,
        statics: Sequence[tuple[str, Message]] = (),
        unix_minus_monotonic_ns: int | None = None,
    ) -> None:
        """``unix_minus_monotonic_ns``: what log times are off UNIX time, when they are not
        this host's monotonic clock (an import stamped with ROS time: 0); None: measured."""
        if not hasattr(McapWriter, "flush"):  # closes the open chunk: mcap >= 1.6
            raise RecordWriteError("the recorder needs mcap >= 1.6 (Writer.flush)")
        if rotate_bytes <= 0 or rotate_seconds <= 0 or queue_size <= 0 or flush_interval <= 0:
            raise ValueError(
                "rotate_bytes, rotate_seconds, queue_size, flush_interval: must be > 0"
            )
        self.directory = Path(directory)
        self.session = uuid.uuid4().hex
        self._prefix = prefix
        self._config = flatten_config(config or {})
        # What holds for the whole recording (the laser mount, the car, the route): at the
        # top of every file, so that each file alone shows them.
        self._statics = tuple(statics)
        self._clock_offset = unix_minus_monotonic_ns
        for topic, _ in self._statics:
            if topic not in TOPICS:
                raise UnknownTopicError(f"{topic!r} is not a recording topic")
        self._rotate_bytes = rotate_bytes
        self._rotate_ns = int(rotate_seconds * 1e9)
        self._flush_interval = flush_interval
        self._fsync_interval = fsync_interval
        # put appends, the thread pops from the left: both atomic, no lock on the caller's side.
        self._queue: deque[_Item] = deque()
        self._queue_size = queue_size
        self._wake_records = max(1, min(_WAKE_RECORDS, queue_size // 2))
        self._wake = threading.Event()
        self._close_requested = False
        self._cond = threading.Condition()
        self._enqueued = 0
        self._dropped = 0  # by put (caller's thread)
        self._discarded = 0  # queued, then thrown away by the thread when it stopped
        self._written = 0
        self._invalid = 0
        self._flushed_through: int | None = None
        self._error: str | None = None
        self._closed = False
        self._stopped = False  # the thread no longer writes (closed or failed)
        self.files: list[Path] = []
        self._file: _CountedFile | None = None
        self._mcap: McapWriter | None = None
        self._channels: dict[str, int] = {}
        self._geometry: np.ndarray | None = None  # the angle table the open file has
        self._file_start_ns: int | None = None
        self._max_written_ns: int | None = None
        self._pending_bytes = 0  # payload bytes in the open chunk
        self._last_size = 0
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._open_next()
        except OSError as e:
            raise RecordWriteError(f"{self.directory}: cannot start a recording: {e}") from e
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # --- the caller's side -------------------------------------------------------------

    def put(self, topic: str, t_ns: int, message: Message) -> bool:
        """Enqueue one record; False if it was dropped. Never blocks, never does I/O."""
        if topic not in TOPICS:
            raise UnknownTopicError(
                f"{topic!r} is not a recording topic (known: {', '.join(TOPICS)})"
            )
        if not 0 <= t_ns < 1 << 64:
            raise ValueError(f"t_ns: {t_ns} is not a monotonic time in ns (0 <= t_ns < 2**64)")
        if self._stopped or self._closed or len(self._queue) >= self._queue_size:
            self._dropped += 1
            return False
        self._queue.append((topic, t_ns, message))
        self._enqueued += 1
        if len(self._queue) == self._wake_records:
            self._wake.set()
        return True

    @property
    def stats(self) -> WriterStats:
        return WriterStats(
            enqueued=self._enqueued,
            written=self._written,
            dropped=self._dropped + self._discarded,
            invalid=self._invalid,
            files=len(self.files),
            flushed_through_ns=self._flushed_through,
            error=self._error,
        )

    def wait_flushed(self, t_ns: int, timeout: float) -> bool:
        """Wait until every record with log time <= ``t_ns`` is handed to the OS."""
        with self._cond:
            return self._cond.wait_for(
                lambda: (
                    self._stopped
                    or (self._flushed_through is not None and self._flushed_through >= t_ns)
                ),
                timeout,
            ) and (self._error is None)

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Write everything queued, finish the file (summary, index) and stop. Idempotent."""
        # After _closed, put takes nothing more: all that was queued is before the request.
        self._closed = True
        self._close_requested = True
        self._wake.set()
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise RecordWriteError(f"recorder did not finish within {timeout} s")
        if self._error is not None:
            log.warning("recording stopped early: %s", self._error)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the thread's side -------------------------------------------------------------

    def _run(self) -> None:
        now = time.monotonic()
        next_flush = now + self._flush_interval
        next_fsync = now + self._fsync_interval
        finished = False
        pending = self._queue
        try:
            while True:
                if len(pending) < self._wake_records and not self._close_requested:
                    self._wake.wait(max(0.0, next_flush - time.monotonic()))
                # Cleared before the queue is read: a put's wake-up from now on is kept.
                self._wake.clear()
                closing = self._close_requested
                for _ in range(min(len(pending), _BATCH)):
                    self._write(pending.popleft())
                if closing and not pending:
                    break
                now = time.monotonic()
                if now >= next_flush:
                    self._flush(fsync=now >= next_fsync)
                    next_flush = now + self._flush_interval
                    if now >= next_fsync:
                        next_fsync = now + self._fsync_interval
            self._finish_file()
            finished = True
        except OSError as e:
            self._fail(f"{self.files[-1] if self.files else self.directory}: {e}")
            self._abandon_file()
        finally:
            if not finished and self._error is None:
                self._error = "the recorder thread died (see the log)"
            self._stopped = True
            self._discard_queue()
            with self._cond:
                self._stopped = True
                self._cond.notify_all()

    def _discard_queue(self) -> None:
        while self._queue:
            self._queue.popleft()
            self._discarded += 1

    def _fail(self, why: str) -> None:
        log.error("recorder stopped: %s", why)
        self._error = why

    def _write(self, item: _Item) -> None:
        topic, t_ns, message = item
        try:
            data = encode(topic, message, t_ns)
            views = [(v, encode_view(v, message, t_ns)) for v in TOPICS[topic].views]
        except MessageTypeError as e:
            self._invalid += 1
            if self._invalid == 1:
                log.error("record not written (further ones counted only): %s", e)
            return
        if self._needs_rotation(t_ns):
            self._finish_file()
            self._open_next()
        if self._file_start_ns is None:
            self._file_start_ns = t_ns
            for static_topic, static in self._statics:
                self._add(static_topic, t_ns, encode(static_topic, static, t_ns))
        publish_ns = t_ns
        if isinstance(message, Scan):
            self._note_geometry(message, t_ns)
            publish_ns = max(0, message.t_sensor_ms * 1_000_000)  # the sensor's stamp
        self._add(topic, t_ns, data, publish_ns)
        for view, view_data in views:
            self._add(view, t_ns, view_data)
        self._written += 1
        if self._max_written_ns is None or t_ns > self._max_written_ns:
            self._max_written_ns = t_ns

    def _note_geometry(self, scan: Scan, t_ns: int) -> None:
        """The scan's angle table, before the scan, if the open file does not have it yet."""
        angles = scan.angles
        if self._geometry is angles:  # the driver shares one table per sensor session
            return
        if self._geometry is None or not np.array_equal(self._geometry, angles):
            self._add(TOPIC_SCAN_GEOMETRY, t_ns, encode_geometry(angles))
        self._geometry = angles

    def _add(self, channel: str, t_ns: int, data: bytes | None, publish_ns: int = -1) -> None:
        if data is None:  # nothing to draw
            return
        mcap = self._mcap
        if mcap is None:
            raise RecordWriteError("no recording file is open")
        publish = t_ns if publish_ns < 0 else publish_ns
        mcap.add_message(self._channels[channel], log_time=t_ns, data=data, publish_time=publish)
        self._pending_bytes += len(data)

    def _needs_rotation(self, t_ns: int) -> bool:
        if self._file is None or self._file_start_ns is None:
            return False
        size = self._file.tell()
        if size != self._last_size:  # the mcap writer closed a full chunk on its own
            self._last_size, self._pending_bytes = size, 0
        # The open chunk counts uncompressed: a file ends at most a chunk above the limit.
        return (
            t_ns - self._file_start_ns >= self._rotate_ns
            or size + self._pending_bytes >= self._rotate_bytes
        )

    def _flush(self, fsync: bool) -> None:
        if self._mcap is None or self._file is None:
            return
        self._mcap.flush()  # type: ignore[no-untyped-call]
        self._pending_bytes, self._last_size = 0, self._file.tell()
        if fsync:
            os.fsync(self._file.fileno())
        with self._cond:
            self._flushed_through = self._max_written_ns
            self._cond.notify_all()

    def _open_next(self) -> None:
        stamp = dt.datetime.now(dt.timezone.utc)
        index = len(self.files)
        path = self.directory / (
            f"{self._prefix}_{stamp:%Y%m%dT%H%M%SZ}_{self.session[:8]}_{index:04d}.mcap"
        )
        f = _CountedFile(open(path, "xb"))  # noqa: SIM115 -- lives until rotation or close
        try:
            # mcap's writer only writes, tells and flushes a stream it did not open.
            stream = cast(IO[bytes], f)
            w = McapWriter(stream, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
            w.start(profile="", library=f"automata/{_package_version()}")
            w.add_metadata(
                META_RECORDING,
                {
                    "schema_version": RECORD_SCHEMA_VERSION,
                    "session": self.session,
                    "file_index": str(index),
                    "package_version": _package_version(),
                    "created_utc": stamp.isoformat(),
                    # UNIX ns = log time + this: log times are host monotonic ns.
                    "unix_minus_monotonic_ns": str(
                        time.time_ns() - time.monotonic_ns()
                        if self._clock_offset is None
                        else self._clock_offset
                    ),
                },
            )
            w.add_metadata(META_CONFIG, self._config)
            channels = {}
            schemas: dict[tuple[str, str], int] = {}
            for topic, spec in CHANNELS.items():
                key = (spec.schema_name, spec.schema_encoding)
                if key not in schemas:
                    schemas[key] = w.register_schema(
                        name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
                    )
                channels[topic] = w.register_channel(
                    topic=topic, message_encoding=spec.message_encoding, schema_id=schemas[key]
                )
            f.flush()
        except BaseException:
            f.close()
            raise
        self._file, self._mcap, self._channels = f, w, channels
        self._file_start_ns = None
        self._geometry = None
        self._pending_bytes, self._last_size = 0, f.tell()
        self.files.append(path)

    def _finish_file(self) -> None:
        if self._mcap is None or self._file is None:
            return
        f, w = self._file, self._mcap
        self._file = self._mcap = None
        try:
            w.finish()  # type: ignore[no-untyped-call]
            f.flush()
            os.fsync(f.fileno())
        finally:
            f.close()
        with self._cond:
            self._flushed_through = self._max_written_ns
            self._cond.notify_all()

    def _abandon_file(self) -> None:
        if self._file is not None:
            try:
                self._file.close()
            except OSError as e:
                log.debug("closing a failed recording file: %s", e)
            self._file = self._mcap = None
