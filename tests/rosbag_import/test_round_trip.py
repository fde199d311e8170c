"""A mocked-car drive, written as the paper's stack's bags (ROS 1, ROS 2, MCAP) and imported:
the recording trains the same model as the drive's own (dataset hash, validation RMSE)."""

from __future__ import annotations

from pathlib import Path

import pytest

from automata.bench.fast.mode import run_collection
from automata.learn.dataset import Dataset, DatasetConfig, build_dataset
from automata.learn.metrics import Rmse
from automata.learn.train import TrainConfig, train, validation_table
from automata.record import schema
from automata.record.reader import read_info, read_records
from automata.rosbag_import.bag_writer import Bag, Kind, from_recording
from automata.rosbag_import.importer import import_bags

MINUTES = 0.5
# 30 s of driving: blocks short enough that both splits get some.
DATA = DatasetConfig(block_s=2.0)
TRAIN = TrainConfig(max_epochs=1, seed=3)


def _rmse(ds: Dataset) -> Rmse:
    return validation_table(ds, {"learned": train("learned", ds, TRAIN)})["learned"]


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[tuple[Path, ...], Dataset, Rmse]:
    result = run_collection(tmp_path_factory.mktemp("drive"), minutes=MINUTES, seed=11)
    ds = build_dataset(result.files, DATA)
    return result.files, ds, _rmse(ds)


@pytest.mark.parametrize("kind", ["ros1", "ros2", "mcap"])
def test_a_bag_of_the_drive_trains_the_model_of_the_drive(
    kind: Kind, drive: tuple[tuple[Path, ...], Dataset, Rmse], tmp_path: Path
) -> None:
    files, original, original_rmse = drive
    bag = Bag(kind)
    path = bag.write(
        tmp_path / ("drive.bag" if kind == "ros1" else "drive"), from_recording(bag, files)
    )
    (summary,) = import_bags([path], tmp_path / "imported")
    assert summary.imu_rate_hz == pytest.approx(200.0)
    assert summary.sources[schema.TOPIC_COMMAND_FINAL] == "/ackermann_curvature_drive"
    info = read_info(summary.files[0])
    assert info.unix_minus_monotonic_ns == 0  # the log times are ROS (UNIX) time
    assert info.config["mode"] == "import"
    ds = build_dataset(summary.files, DATA)
    assert len(ds) == len(original)
    assert ds.content_hash == original.content_hash
    if kind != "mcap":  # the same bytes of the same dataset as ros2's: the hash says enough
        got = _rmse(ds)
        assert got.speed == pytest.approx(original_rmse.speed, abs=1e-6)
        assert got.curvature == pytest.approx(original_rmse.curvature, abs=1e-6)
    # The poses come along for replay and Foxglove (ENML's Pose2Df is float32).
    poses = [r.message for r in read_records(summary.files, {schema.TOPIC_POSE})]
    want = [r.message for r in read_records(files, {schema.TOPIC_POSE})]
    assert len(poses) == len(want)
    assert max(abs(p.x - w.x) for p, w in zip(poses, want, strict=True)) < 1e-5
