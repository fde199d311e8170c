"""A recording opens in Foxglove: every channel in its schema, every message decodable by the
schema in the file (as Foxglove decodes it), what is drawn present in every rotated file, and
the version-1 recordings still read."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from automata.bench.sim.lidar_sim import BEAM_ANGLES
from automata.messages import ImuSample, Pose, Scan
from automata.record.reader import RecordingReader, read_info
from automata.record.schema import CHANNELS, DATA_TOPICS
from firmware_protocol.scip import UST_10LX
from tests import foxglove_reading
from tests.replay.recorded_drive import record_drive

V1 = sorted((Path(__file__).resolve().parents[1] / "data" / "recording_v1").glob("*.mcap"))

STATICS = ("/tf_static", "/scene/car", "/scene/route")


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Four seconds of the runtime's controller on the backyard, rotated every 1.5 s."""
    return record_drive(tmp_path_factory.mktemp("drive"), seconds=4.0, rotate_seconds=1.5)


def test_every_channel_has_its_schema_and_every_message_decodes(drive: list[Path]) -> None:
    assert len(drive) == 3
    with open(drive[0], "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert names == {topic: spec.schema_name for topic, spec in CHANNELS.items()}
    for path in drive:
        _, counts, _ = foxglove_reading.decoded(path)
        # Each file alone shows the car, its laser and the route, and has its scans' geometry.
        for topic in STATICS:
            assert counts[topic] == 1, (path.name, topic)
        assert counts["/scan/geometry"] == 1
        for drawn in ("/scan", "/tf", "/pose/map", "/scene/plan"):
            assert counts[drawn] > 10, (path.name, drawn)
        assert counts["/tf"] == counts["/pose/map"] == counts["/pose"]


def test_the_drawn_messages_are_what_foxglove_draws(drive: list[Path]) -> None:
    _, _, first = foxglove_reading.decoded(drive[0])
    scan = first["/scan"]
    assert scan.frame_id == "laser"
    assert len(scan.ranges) == 1081
    assert scan.start_angle == pytest.approx(-3 * np.pi / 4, abs=1e-6)
    tf = first["/tf"]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("map", "base_link")
    mount = first["/tf_static"]
    assert (mount.parent_frame_id, mount.child_frame_id) == ("base_link", "laser")
    assert mount.translation.x == pytest.approx(0.2)
    assert [e.id for e in first["/scene/car"].entities] == ["car"]
    route = first["/scene/route"].entities[0]
    assert route.frame_id == "map"
    assert len(route.lines[0].points) > 10
    plan = first["/scene/plan"].entities[0]
    assert (plan.id, plan.frame_id) == ("plan", "base_link")
    assert len(plan.spheres) == 1  # the carrot
    assert len(plan.lines) == 2  # u_B's arc and the commanded one


def test_scans_come_back_exact_from_each_file_alone(drive: list[Path]) -> None:
    whole = [r.message for r in RecordingReader(drive) if r.topic == "/scan"]
    assert whole
    for path in drive:
        alone = [r.message for r in RecordingReader([path]) if r.topic == "/scan"]
        assert alone
        for scan in alone:
            assert isinstance(scan, Scan)
            match = next(s for s in whole if s.t_host_ns == scan.t_host_ns)
            np.testing.assert_array_equal(scan.ranges_m, match.ranges_m)
            np.testing.assert_array_equal(scan.angles, match.angles)
    np.testing.assert_array_equal(whole[0].angles, BEAM_ANGLES)


def test_the_reader_yields_the_data_and_skips_what_is_drawn(drive: list[Path]) -> None:
    reader = RecordingReader(drive)
    topics = Counter(r.topic for r in reader)
    assert set(topics) <= DATA_TOPICS
    assert {"/imu", "/scan", "/pose", "/odom", "/command/final", "/supervisor"} <= set(topics)
    for report in reader.reports.values():
        assert report.unknown_topic == 0
        assert report.undecodable == 0
    assert read_info(drive[0]).schema_version == "2"


def test_a_version_1_recording_still_reads() -> None:
    (path,) = V1
    assert read_info(path).schema_version == "1"
    reader = RecordingReader([path])
    records = list(reader)
    counts = Counter(r.topic for r in records)
    assert counts == {
        "/imu": 200,
        "/scan": 40,
        "/pose": 40,
        "/odom": 40,
        "/joystick": 40,
        "/command/baseline": 40,
        "/command/final": 40,
        "/supervisor": 40,
    }
    assert reader.reports[path].complete
    scans = [r.message for r in records if isinstance(r.message, Scan)]
    angles = UST_10LX.angles(UST_10LX.amin, UST_10LX.amax, 1).astype(np.float32)
    for k, scan in enumerate(scans):
        assert scan.t_sensor_ms == 5000 + 25 * k
        np.testing.assert_array_equal(scan.angles, angles)
        assert np.isnan(scan.ranges_m[::97]).all()
    imu = [r.message for r in records if isinstance(r.message, ImuSample)]
    assert imu[0].accel == (0.1, -0.2, -9.81)
    poses = [r.message for r in records if isinstance(r.message, Pose)]
    assert poses[3].seq == 3
