"""Fast-mode data collection: the random driver under the supervisor, recorded like the car."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from automata.bench.fast.mode import (
    CollectionResult,
    bench_config,
    collection_config,
    run_collection,
)
from automata.bench.worlds import CARROT_DISTANCE
from automata.cli import main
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


# --- collecting as a user must: on a walled track ------------------------------------------

WALLED_MINUTES = 2.0


@pytest.fixture(scope="module")
def route_collection(tmp_path_factory: pytest.TempPathFactory) -> CollectionResult:
    return run_collection(
        tmp_path_factory.mktemp("route"),
        minutes=WALLED_MINUTES,
        seed=5,
        drive="route",
        track="backyard",
        carrot_distance=CARROT_DISTANCE,
    )


def test_route_collection_on_the_walled_track_touches_no_wall(
    route_collection: CollectionResult,
) -> None:
    r = route_collection
    assert r.sim_seconds == WALLED_MINUTES * 60.0
    assert r.track == "backyard"
    assert r.drive == "route"
    assert r.failures == ()  # no wall touched (the simulator's failure check), never stuck
    assert r.collisions == 0
    assert r.counters is not None
    assert r.counters.steps == r.commands
    assert r.dropped == 0


def test_a_route_collect_recording_is_a_training_set(route_collection: CollectionResult) -> None:
    r = route_collection
    counts: dict[str, int] = {}
    for rec in read_records(r.files):
        counts[rec.topic] = counts.get(rec.topic, 0) + 1
    # Recorded like any collect recording, plus the baseline's u_B and the collector's state.
    for topic in (schema.TOPIC_COMMAND_FINAL, schema.TOPIC_COMMAND_BASELINE, schema.TOPIC_COLLECT):
        assert counts[topic] == r.commands
    assert counts[schema.TOPIC_IMU] == r.imu_samples
    data = build_dataset(r.files, split="none")
    assert len(data) > 0.6 * r.commands  # the car drove most of the time
    v, c = data.desired[:, 0], data.desired[:, 1]
    assert v.max() > 1.6  # the random target speeds were driven ...
    assert np.percentile(v, 10) < 0.8  # ... low as well as high
    assert c.min() < -0.5  # both ways, past the gentle bends
    assert c.max() > 1.0  # the track's tight turns and the perturbations on top


def test_random_collection_on_the_walled_track_touches_no_wall(tmp_path: Path) -> None:
    r = run_collection(tmp_path, minutes=1.0, seed=2, drive="random", track="indoor")
    assert r.failures == ()
    assert r.counters is not None
    assert r.counters.arc_stops > 0  # the corridor blocked random arcs, and they were stopped
    assert r.counters.geofence_returns > 0
    data = build_dataset(r.files, split="none")
    assert len(data) > 0.3 * r.commands
    assert np.abs(data.command[:, 1]).max() > 0.8  # random curvatures, not only the route's


def test_the_wall_free_field_still_collects_without_a_route() -> None:
    cfg = collection_config(bench_config(), seed=1, out_dir=Path("unused"))
    assert cfg.route.file is None  # no route, so no geofence: the shipped models' data
    assert cfg.collect.drive == "random"
    with pytest.raises(ValueError, match="needs a track"):
        collection_config(bench_config(), seed=1, out_dir=Path("unused"), drive="route")


def test_the_experiment_collects_between_the_backyards_walls_unless_told() -> None:
    from automata.bench.fast.experiment import ExperimentConfig

    default = ExperimentConfig()
    assert (default.collect_track, default.collect_drive) == ("backyard", "random")
    assert ExperimentConfig(collect_track=None).collect_track is None  # the wall-free field
    ExperimentConfig(collect_track="indoor", collect_drive="route")
    with pytest.raises(ValueError, match="needs a collect_track"):
        ExperimentConfig(collect_track=None, collect_drive="route")


def test_cli_route_collection_on_the_hall_touches_no_wall(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "hall.mcap"
    argv = ["bench", "collect", "--out", str(out), "--minutes", "0.5", "--seed", "2"]
    assert main([*argv, "--track", "hall", "--drive", "route", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["track"] == "hall"
    assert figures["collisions"] == 0
    assert figures["failures"] == []
    assert figures["samples"] > 0  # a training set (the dataset drops the standing starts)


def test_the_experiment_collection_draws_its_speeds_from_collect_speed_min(
    tmp_path: Path,
) -> None:
    from automata.bench.cli import _collect_where, configure
    from automata.bench.fast.experiment import ExperimentConfig, collect

    cfg = ExperimentConfig(collect_minutes=0.4, collect_sessions=1, collect_speed_min=1.5)
    (r,) = collect(cfg, tmp_path)
    wanted = [
        rec.message["wanted_speed"]
        for rec in read_records(r.files)
        if rec.topic == schema.TOPIC_COLLECT
    ]
    assert len(wanted) == r.commands
    assert min(wanted) >= 1.5  # never below speed_min
    assert max(wanted) <= 3.0  # the config's speed_max
    assert ExperimentConfig().collect_speed_min is None  # the bench config's own, 0
    with pytest.raises(ValueError, match="collect_speed_min"):
        ExperimentConfig(collect_speed_min=3.5)
    p = argparse.ArgumentParser()
    configure(p, "bench")
    args = p.parse_args(["experiment", "--collect-minutes", "60", "--collect-speed-min", "1"])
    chosen = _collect_where(ExperimentConfig(), args)
    assert (chosen.collect_minutes, chosen.collect_speed_min) == (60.0, 1.0)
