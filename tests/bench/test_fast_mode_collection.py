"""Fast-mode data collection: the random driver under the supervisor, recorded like the car."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from automata.bench.fast import run_collection
from automata.learn.dataset import build_dataset
from automata.record import schema
from automata.record.reader import read_records

MINUTES = 0.5


def test_collection_records_every_topic_at_its_rate(tmp_path: Path) -> None:
    reports: list[float] = []
    r = run_collection(tmp_path, minutes=MINUTES, seed=4, progress=reports.append)
    assert len(r.files) == 1
    assert r.files[0].suffix == ".mcap"
    assert r.dropped == 0
    seconds = MINUTES * 60.0
    assert r.sim_seconds == seconds
    assert r.commands == 40 * seconds
    assert r.imu_samples == 200 * seconds
    assert reports[-1] == seconds
    assert len(reports) >= seconds - 1
    counts: dict[str, int] = {}
    speeds = []
    for rec in read_records(r.files):
        counts[rec.topic] = counts.get(rec.topic, 0) + 1
        if rec.topic == schema.TOPIC_COMMAND_FINAL:
            speeds.append((rec.message.speed, rec.message.curvature))
    assert counts[schema.TOPIC_IMU] == r.imu_samples
    assert counts[schema.TOPIC_COMMAND_FINAL] == r.commands
    assert counts[schema.TOPIC_ODOM] == 50 * seconds
    assert counts[schema.TOPIC_POSE] == 40 * seconds
    assert counts[schema.TOPIC_SUPERVISOR] == r.commands
    cmd = np.array(speeds)
    # The paper's ranges, held for 0.5-2 s each: many distinct commands, all inside them.
    assert cmd[:, 0].min() >= 0.0
    assert cmd[:, 0].max() <= 3.0
    assert np.abs(cmd[:, 1]).max() <= 1.35
    assert len(np.unique(cmd[:, 1])) > 10
    assert cmd[:, 0].max() > 2.0  # the supervisor armed: the car drove, not only stood


def test_collection_is_a_training_set_and_the_same_for_a_seed(tmp_path: Path) -> None:
    a = run_collection(tmp_path / "a", minutes=MINUTES, seed=7)
    b = run_collection(tmp_path / "b", minutes=MINUTES, seed=7)
    c = run_collection(tmp_path / "c", minutes=MINUTES, seed=8)
    da, db, dc = (build_dataset(x.files, split="none") for x in (a, b, c))
    assert len(da) > 0.7 * a.commands  # most commands make a sample (not standing still)
    assert da.content_hash == db.content_hash  # the models can be rebuilt exactly
    assert da.content_hash != dc.content_hash
    # The terrain shows: the achieved speed falls short of the commanded one on average.
    assert float(np.mean(da.command[:, 0] - da.desired[:, 0])) > 0.02
