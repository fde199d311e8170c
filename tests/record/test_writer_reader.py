"""The writer never blocks, rotates, finishes valid MCAP; the reader merges in time order."""

from __future__ import annotations

import json
import shutil
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader

from automata.messages import Command, ImuSample, Odometry
from automata.record import codec
from automata.record import reader as reader_mod
from automata.record import writer as writer_mod
from automata.record.codec import Message
from automata.record.errors import RecordReadError, RecordWriteError, UnknownTopicError
from automata.record.reader import RecordingReader, read_info, read_records, sessions
from automata.record.schema import CHANNELS
from automata.record.writer import RecordingWriter

MS = 1_000_000


T0 = 1_000 * MS  # monotonic clocks start at boot; any positive origin will do


def _imu(i: int) -> ImuSample:
    t = T0 + i * 5 * MS
    return ImuSample(t, t + 17, (0.001 * i, 0.0, -9.81), (0.0, 0.0, -0.01 * i))


def _drive(n_imu: int) -> list[tuple[str, int, Message]]:
    """IMU at 200 Hz, odometry at 50 Hz, commands at 40 Hz; put slightly out of order."""
    out: list[tuple[str, int, Message]] = []
    for i in range(n_imu):
        s = _imu(i)
        out.append(("/imu", s.t_host_ns, s))
        if i % 4 == 0:
            # Stamped 2 ms before the IMU sample it is put after: the runtime's real disorder.
            t = s.t_host_ns - 2 * MS
            out.append(("/odom", t, Odometry(t, 0.01 * i, 100.0 * i, 12.0, 0)))
        if i % 5 == 0:
            out.append(("/command/final", s.t_host_ns + MS, Command(0.01 * i, -0.001 * i)))
    return out


def _write(directory: Path, items: list[tuple[str, int, Message]], **kw: object) -> RecordingWriter:
    w = RecordingWriter(directory, config={"car": {"wheelbase": 0.324}, "mode": "collect"}, **kw)  # type: ignore[arg-type]
    with w:
        for topic, t, msg in items:
            assert w.put(topic, t, msg)
    return w


def test_records_come_back_typed_in_time_order(tmp_path: Path) -> None:
    items = _drive(400)
    w = _write(tmp_path, items)
    assert w.stats.written == len(items)
    assert w.stats.dropped == 0
    (path,) = w.files
    r = RecordingReader([path])
    got = [(rec.topic, rec.log_time_ns, rec.message) for rec in r]
    assert got == sorted(items, key=lambda x: x[1])
    assert r.reports[path].complete
    assert r.reports[path].stop is None


def test_topic_filter_and_metadata(tmp_path: Path) -> None:
    w = _write(tmp_path, _drive(100))
    got = list(read_records(w.files, topics={"/command/final"}))
    assert len(got) == 20
    assert {r.topic for r in got} == {"/command/final"}
    info = read_info(w.files[0])
    assert info.config == {"car": {"wheelbase": 0.324}, "mode": "collect"}
    assert info.session == w.session
    assert info.file_index == 0
    assert info.unix_minus_monotonic_ns is not None


def test_file_is_valid_indexed_mcap_with_its_schemas(tmp_path: Path) -> None:
    items = _drive(200)
    w = _write(tmp_path, items)
    with open(w.files[0], "rb") as f:
        mr = make_reader(f)
        summary = mr.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        assert summary.statistics.message_count == len(items)  # nothing here is drawn
        assert {c.topic for c in summary.channels.values()} == set(CHANNELS)
        for c in summary.channels.values():
            spec = CHANNELS[c.topic]
            schema = summary.schemas[c.schema_id]
            assert (c.message_encoding, schema.encoding) == (
                spec.message_encoding,
                spec.schema_encoding,
            )
            if schema.encoding == "jsonschema":
                assert json.loads(schema.data)["type"] == "object"
        n = sum(1 for _ in mr.iter_messages(log_time_order=True))
    assert n == len(items)


def test_rotation_by_time_span_and_by_size(tmp_path: Path) -> None:
    items = _drive(2000)  # 10 s of recorded time
    by_time = _write(tmp_path / "t", items, rotate_seconds=3.0)
    assert len(by_time.files) == 4
    by_size = _write(tmp_path / "s", items, rotate_bytes=20_000)
    assert len(by_size.files) >= 3
    for w in (by_time, by_size):
        (group,) = sessions(reversed(w.files))
        assert [i.path for i in group] == w.files
        got = [(r.topic, r.log_time_ns, r.message) for r in read_records(w.files)]
        assert got == sorted(items, key=lambda x: x[1])


def test_written_order_gives_the_records_as_put_across_rotated_files(tmp_path: Path) -> None:
    """What replay reads: the order things happened in the process, not the stamps' order."""
    items = _drive(2000)
    w = _write(tmp_path, items, rotate_seconds=3.0)
    assert len(w.files) == 4
    got = [(r.topic, r.log_time_ns, r.message) for r in RecordingReader(w.files, order="written")]
    assert got == items
    assert got != sorted(items, key=lambda x: x[1])  # the odometry is stamped before its place
    with pytest.raises(ValueError, match="order"):
        RecordingReader(w.files, order="stamp")  # type: ignore[arg-type]


def test_two_sessions_are_kept_apart(tmp_path: Path) -> None:
    a = _write(tmp_path, _drive(10))
    b = _write(tmp_path, _drive(10))
    groups = sessions([*a.files, *b.files])
    assert sorted(g[0].session for g in groups) == sorted([a.session, b.session])


def test_put_never_blocks_and_counts_drops(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    release = threading.Event()
    real_encode = codec.encode

    def stalled_encode(topic: str, message: Message, t_ns: int) -> bytes | None:
        release.wait(30)  # the disk (here: the encoder) stalls until the test lets it go
        return real_encode(topic, message, t_ns)

    monkeypatch.setattr("automata.record.writer.encode", stalled_encode)
    w = RecordingWriter(tmp_path, queue_size=8)
    results = [w.put("/imu", i, _imu(i)) for i in range(100)]
    release.set()
    w.close()
    s = w.stats
    assert s.enqueued + s.dropped == 100
    assert s.dropped >= 100 - 8 - 1  # the queue, plus the one the thread holds
    assert results.count(False) == s.dropped
    assert s.written == s.enqueued
    assert len(list(read_records(w.files))) == s.written


def test_unknown_topic_raises_and_wrong_type_is_counted(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path) as w:
        with pytest.raises(UnknownTopicError, match="/nope"):
            w.put("/nope", 0, Command(0.0, 0.0))
        assert w.put("/imu", 0, Command(0.0, 0.0))  # type checked in the thread
        assert w.put("/imu", 1, _imu(0))
    assert w.stats.invalid == 1
    assert w.stats.written == 1
    assert w.put("/imu", 2, _imu(0)) is False  # closed: dropped, counted
    assert w.stats.dropped == 1


def test_unwritable_directory_is_a_typed_error(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(RecordWriteError, match="cannot start a recording"):
        RecordingWriter(tmp_path / "file" / "sub")


def test_not_a_recording(tmp_path: Path) -> None:
    (tmp_path / "x.mcap").write_bytes(b"hello world")
    with pytest.raises(RecordReadError, match="not an MCAP file"):
        list(read_records([tmp_path / "x.mcap"]))
    with pytest.raises(RecordReadError, match="cannot open"):
        read_info(tmp_path / "missing.mcap")


def test_truncated_at_any_byte_yields_a_prefix(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(writer_mod, "CHUNK_BYTES", 2048)  # many chunks in a small file
    items = sorted(_drive(600), key=lambda x: x[1])
    w = _write(tmp_path, items)
    full = w.files[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    previous = 0
    # ~100 cuts: every kind of record gets torn somewhere (odd stride: not chunk-aligned).
    for size in range(600, len(full), len(full) // 100 | 1):
        cut.write_bytes(full[:size])
        r = RecordingReader([cut])
        got = [(rec.topic, rec.log_time_ns, rec.message) for rec in r]
        # Records come in whole chunks, reordered within a second: compare as time-ordered sets.
        assert got == sorted(got, key=lambda x: x[1])
        assert all(g in items for g in got)
        assert len(got) >= previous
        previous = len(got)
        assert not r.reports[cut].complete
        assert r.reports[cut].stop is not None
    assert previous > len(items) * 0.9  # the last cut loses at most the summary and a chunk


def test_power_cut_zeros_at_the_tail_stop_cleanly(tmp_path: Path) -> None:
    w = _write(tmp_path, _drive(300))
    damaged = tmp_path / "zeros.mcap"
    shutil.copy(w.files[0], damaged)
    data = damaged.read_bytes()
    damaged.write_bytes(data[: len(data) // 2 + 100] + b"\0" * 4096)
    r = RecordingReader([damaged])
    got = list(r)
    assert got
    assert r.reports[damaged].stop is not None


def test_reader_drops_records_later_than_the_window(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path) as w:
        for i in range(0, 1000):
            w.put("/imu", T0 + i * 5 * MS, _imu(i))
        w.put("/imu", T0 + 100 * MS, _imu(20))  # 4.9 s late
    r = RecordingReader(w.files)
    got = list(r)
    assert len(got) == 1000
    assert r.reports[w.files[0]].late == 1
    assert reader_mod.REORDER_WINDOW_NS < 4_900 * MS
