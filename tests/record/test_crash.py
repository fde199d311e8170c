"""A recorder killed with SIGKILL leaves a file whose flushed records are all readable: the
JSON channels, the scans in their LaserScan with their geometry, and what is drawn."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from automata.messages import ImuSample, Pose, Scan
from automata.record.reader import RecordingReader

# What the child's scans carry (the same expression as in CHILD).
ANGLES = (np.arange(1081, dtype=np.float64) * 0.0043633 - 2.3562).astype(np.float32)

# Generous: the child starts an interpreter and imports numpy on a shared 2-core machine.
CHILD_TIMEOUT_S = 60.0
FLUSHED_BEFORE_KILL = 400

# The child puts FLUSHED_BEFORE_KILL IMU samples (a scan and a pose after every 8th) and then
# stops producing until the writer says they are on the OS: that only happens if chunks are
# closed by time, not by size (these records are far below one chunk). Then it keeps producing
# like a live car until killed.
CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from automata.messages import ImuSample, Pose, Scan
    from automata.record.wellknown import CarBody
    from automata.record.writer import RecordingWriter

    ANGLES = (np.arange(1081, dtype=np.float64) * 0.0043633 - 2.3562).astype(np.float32)

    def sample(i):
        t = 10**9 + i * 5_000_000
        return ImuSample(t, i, (0.0, float(i), -9.81), (0.0, 0.0, -0.001 * i))

    def put(w, i):
        s = sample(i)
        w.put("/imu", s.t_host_ns, s)
        if i % 8 == 0:
            ranges = np.full(1081, 1.0 + i / 1000, dtype=np.float32)
            ranges[i % 1081] = np.nan
            w.put("/scan", s.t_host_ns + 1, Scan(s.t_host_ns + 1, i, ranges, ANGLES))
            w.put("/pose", s.t_host_ns + 2, Pose(s.t_host_ns + 2, 1.7e9, 0.01 * i, 0.0, 0.0))

    body = CarBody(0.535, 0.281, 0.1055, 0.2)
    w = RecordingWriter(
        sys.argv[1],
        flush_interval=0.2,
        config={"test": "sigkill"},
        statics=[("/tf_static", body), ("/scene/car", body)],
    )
    n = int(sys.argv[2])
    for i in range(n):
        put(w, i)
    if not w.wait_flushed(sample(n - 1).t_host_ns, timeout=30):
        print("not flushed", flush=True)
        sys.exit(3)
    print("flushed", w.files[0], flush=True)
    i = n
    while True:
        put(w, i)
        i += 1
        time.sleep(0.0005)  # paced like a sensor, not a busy loop on a shared machine
    """
)


def test_sigkill_leaves_flushed_records_readable(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path), str(FLUSHED_BEFORE_KILL)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], CHILD_TIMEOUT_S)
        assert ready, "child did not report a flush in time"
        line = proc.stdout.readline().split()
        assert line, "child printed nothing"
        assert line[0] == "flushed", line
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(CHILD_TIMEOUT_S)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    path = Path(line[1])
    reader = RecordingReader([path])
    got = list(reader)
    report = reader.reports[path]
    assert not report.complete  # no summary, no footer: the recovery path did the work
    imu = [r.message for r in got if isinstance(r.message, ImuSample)]
    assert len(imu) >= FLUSHED_BEFORE_KILL
    for i, m in enumerate(imu):
        assert m.t_sensor_ns == i  # every record, in order, none missing
        assert m.accel[1] == float(i)
    scans = [r.message for r in got if isinstance(r.message, Scan)]
    assert len(scans) >= FLUSHED_BEFORE_KILL // 8
    for k, scan in enumerate(scans):
        i = 8 * k  # every scan, none missing, exact (ranges and the geometry's angles)
        assert scan.t_sensor_ms == i
        expected = np.full(1081, 1.0 + i / 1000, dtype=np.float32)
        expected[i % 1081] = np.nan
        np.testing.assert_array_equal(scan.ranges_m, expected)
        # The exact table (the geometry record): an even spread from the first to the last
        # angle, what a reader without it would make, differs in 100-odd of them.
        np.testing.assert_array_equal(scan.angles, ANGLES)
    assert sum(isinstance(r.message, Pose) for r in got) == len(scans)
    # What Foxglove draws is recovered too: the statics and a transform per pose.
    drawn = _topics_of_recovered_messages(path)
    assert drawn["/tf_static"] == drawn["/scene/car"] == 1
    assert drawn["/tf"] == len(scans)


def _topics_of_recovered_messages(path: Path) -> dict[str, int]:
    """Messages per topic of a file without a summary, read as any MCAP tool reads one."""
    counts: dict[str, int] = {}
    topics: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics[record.channel_id]
                    counts[topic] = counts.get(topic, 0) + 1
        except (McapError, EOFError, ValueError):  # the torn tail a SIGKILL leaves
            pass
    return counts
