"""`automata collect` with the random driver: a recording the training box can read back."""

from __future__ import annotations

import bisect
import json
import signal
import statistics
from collections import Counter
from pathlib import Path

import pytest
from wire_scenarios import (
    BENCH,
    EVENT_TIMEOUT_S,
    READY_TIMEOUT_S,
    ROUTE,
    car,
    progress_along,
    states_since,
)

from automata import exit_codes
from automata.bench.wire.bench import READY_LINE
from automata.messages import Command, ImuSample, Odometry
from automata.record import schema
from automata.record.reader import read_records

pytestmark = pytest.mark.system


def test_random_collect_writes_a_readable_recording(tmp_path: Path) -> None:
    settings = {"collect.drive": "random", "collect.seed": "7"}
    with car(tmp_path / "bench", "collect", overrides=settings) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        c.proc.wait_for_line(r"collect: random driving, seed 7", 1.0)
        d0 = c.world.distance
        c.wait(lambda: c.world.distance >= d0 + 2.0, "2 m of random driving")
        c.proc.send_signal(signal.SIGTERM)
        assert c.proc.wait() == 0, c.proc.output
        files = sorted(c.wire.recordings.glob("*.mcap"))
    assert files, f"no recording in {c.wire.recordings}"
    records = list(read_records(files))
    counts = Counter(r.topic for r in records)
    assert counts[schema.TOPIC_IMU] >= 200, counts  # 200 Hz for over a second
    assert counts[schema.TOPIC_ODOM] >= 50, counts
    assert counts[schema.TOPIC_COMMAND_FINAL] >= 40, counts
    times = [r.log_time_ns for r in records]
    assert times == sorted(times)
    imu = [r.message for r in records if r.topic == schema.TOPIC_IMU]
    assert all(isinstance(m, ImuSample) for m in imu)
    odom = [r.message for r in records if r.topic == schema.TOPIC_ODOM]
    assert all(isinstance(m, Odometry) for m in odom)
    assert max(m.speed for m in odom if isinstance(m, Odometry)) > 0.3  # it drove
    finals = [r.message for r in records if r.topic == schema.TOPIC_COMMAND_FINAL]
    assert all(isinstance(m, Command) for m in finals)
    moving = [m for m in finals if isinstance(m, Command) and m.speed > 0]
    assert moving
    col = BENCH.collect
    assert all(0.0 <= m.speed <= col.speed_max for m in moving)
    assert all(abs(m.curvature) <= col.curvature_max + 1e-9 for m in moving)
    # The random driver holds a pair for 0.5-2 s: several distinct curvatures in 2 m.
    assert len({round(m.curvature, 6) for m in moving}) >= 2
    # The IMU clocks the collector too: a step starts as the packet that completes its period
    # arrives (the wake-up's fraction of a ms later), not anywhere in the 5 ms between two
    # packets as an independent timer would.
    imu_stamps = [r.log_time_ns for r in records if r.topic == schema.TOPIC_IMU]
    after_packet = [
        (r.log_time_ns - imu_stamps[i - 1]) / 1e6
        for r in records
        if r.topic == schema.TOPIC_COMMAND_FINAL
        and (i := bisect.bisect_right(imu_stamps, r.log_time_ns)) > 0
    ]
    assert statistics.median(after_packet) < 1.0, sorted(after_packet)
    # SIGTERM braked: the last final command is a stop.
    last = finals[-1]
    assert isinstance(last, Command)
    assert last.speed == 0.0


def test_route_collect_follows_the_route_and_records_the_collector(tmp_path: Path) -> None:
    settings = {"collect.drive": "route", "collect.seed": "3", "status.interval": "0.2"}
    with car(tmp_path / "bench", "collect", overrides=settings) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        c.proc.wait_for_line(r"collect: route driving, seed 3", 1.0)
        t0, d0 = c.now_ns(), c.world.distance
        c.wait(lambda: c.world.distance >= d0 + 6.0, "6 m of route collection")
        # The status line names the drive and what the collector did.
        assert c.proc.wait_for_line(r"collect armed .*\| route", EVENT_TIMEOUT_S)
        progress = progress_along(states_since(c, t0))
        c.proc.send_signal(signal.SIGTERM)
        assert c.proc.wait() == 0, c.proc.output
        files = sorted(c.wire.recordings.glob("*.mcap"))
    gained = progress[-1].distance - progress[0].distance
    assert gained >= 4.0, f"only {gained:.2f} m along {ROUTE.name}"
    # Perturbed, but it follows the route: the bench's lane is 0.3 - 0.12 m either side.
    assert max(abs(p.cross_track) for p in progress) <= 0.5
    records = list(read_records(files))
    counts = Counter(r.topic for r in records)
    assert counts[schema.TOPIC_COLLECT] == counts[schema.TOPIC_COMMAND_FINAL] > 40, counts
    assert counts[schema.TOPIC_COMMAND_BASELINE] > 40, counts  # u_B, as `automata run` records
    statuses = [r.message for r in records if r.topic == schema.TOPIC_COLLECT]
    assert all(isinstance(m, dict) and m["drive"] == "route" for m in statuses)
    assert any(isinstance(m, dict) and m["offset"] != 0.0 for m in statuses)  # perturbed


def test_wire_collect_drives_between_the_walls_and_records(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """`automata bench wire-collect`: the real process collects with drive: route between the
    simulated backyard's walls; the report counts the walls touched (none) and the files."""
    from automata.cli import main

    argv = ["bench", "wire-collect", "--drive", "route", "--minutes", "0.15", "--json"]
    argv += ["--set", "collect.speed_top_share=0.5"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    # The recordings' commands, 40 Hz over at least 9 s, and their share at the top.
    assert report["commands"] >= 0.15 * 60 * 40 * 0.9
    assert 0.0 <= report["top_share"] <= 1.0
    assert report["speed_max"] == 3.0
    assert (report["drive"], report["track"]) == ("route", "backyard")
    assert report["minutes"] >= 0.15
    assert report["distance_m"] > 5.0  # it drove the route, not stood at the start
    assert report["collisions"] == 0, report["failures"]
    assert report["recordings"] >= 1
    assert "| route" in report["last_status"]  # the collector's counters, from the process


def test_wire_collect_refuses_an_unknown_key_before_it_starts() -> None:
    from automata.cli import main

    argv = ["bench", "wire-collect", "--minutes", "0.1", "--set", "collect.no_such_key=1"]
    assert main(argv) == exit_codes.USAGE
