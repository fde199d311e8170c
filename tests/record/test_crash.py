"""A recorder killed with SIGKILL leaves a file whose flushed records are all readable."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from automata.messages import ImuSample
from automata.record.reader import RecordingReader

# Generous: the child starts an interpreter and imports numpy on a shared 2-core machine.
CHILD_TIMEOUT_S = 60.0
FLUSHED_BEFORE_KILL = 400

# The child puts FLUSHED_BEFORE_KILL samples and then stops producing until the writer says
# they are on the OS: that only happens if chunks are closed by time, not by size (400 IMU
# records are far below one chunk). Then it keeps producing like a live car until killed.
CHILD = textwrap.dedent(
    """
    import sys, time
    from automata.messages import ImuSample
    from automata.record.writer import RecordingWriter

    def sample(i):
        t = 10**9 + i * 5_000_000
        return ImuSample(t, i, (0.0, float(i), -9.81), (0.0, 0.0, -0.001 * i))

    w = RecordingWriter(sys.argv[1], flush_interval=0.2, config={"test": "sigkill"})
    n = int(sys.argv[2])
    for i in range(n):
        w.put("/imu", sample(i).t_host_ns, sample(i))
    if not w.wait_flushed(sample(n - 1).t_host_ns, timeout=30):
        print("not flushed", flush=True)
        sys.exit(3)
    print("flushed", w.files[0], flush=True)
    i = n
    while True:
        w.put("/imu", sample(i).t_host_ns, sample(i))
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
    assert len(got) >= FLUSHED_BEFORE_KILL
    for i, rec in enumerate(got):
        assert isinstance(rec.message, ImuSample)
        assert rec.message.t_sensor_ns == i  # every record, in order, none missing
        assert rec.message.accel[1] == float(i)
