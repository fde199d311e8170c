"""The fused ground truth: it tracks the simulator's ground speed better than slipping wheels,
survives gaps and bad samples, refuses what it cannot use, and reaches the dataset and card."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from slip_drive import SlipDrive, slip_drive

from automata.cli import main
from automata.learn import cli as learn_cli
from automata.learn.dataset import (
    DATASET_VERSION,
    DatasetConfig,
    build_dataset,
    content_hash,
)
from automata.learn.errors import DataError
from automata.learn.ground_truth import (
    GroundTruthError,
    SmootherConfig,
    fuse_speed,
    pose_speeds,
)

F64 = npt.NDArray[np.float64]


@pytest.fixture(scope="module")
def drive() -> SlipDrive:
    return slip_drive(90.0, seed=4)


@pytest.fixture(scope="module")
def files(drive: SlipDrive, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return drive.write(tmp_path_factory.mktemp("slip_drive"))


def rmse(x: F64, truth: F64) -> float:
    return float(np.sqrt(np.mean((x - truth) ** 2)))


def test_fused_tracks_the_ground_speed_better_than_slipping_wheels(drive: SlipDrive) -> None:
    ot, ov, truth, pt, pose, it, ax = drive.arrays()
    fused = fuse_speed(ot, ov, pt, pose, it, ax)
    wheel_err, fused_err = rmse(ov, truth), rmse(fused.speed, truth)
    # The wheels lie by their slip: a few percent always, much more spinning or braking.
    assert wheel_err > 0.05
    assert fused_err < 0.6 * wheel_err, (fused_err, wheel_err)
    moving = truth > 0.25
    wheel_bias = float(np.mean((ov - truth)[moving]))
    fused_bias = float(np.mean((fused.speed - truth)[moving]))
    assert wheel_bias > 0.03  # they read fast on the whole
    assert abs(fused_bias) < 0.3 * wheel_bias
    # Where the wheels spin or lock (> 10 % off the ground speed), the fused speed is nearer.
    slipping = moving & (np.abs(ov / np.maximum(truth, 1e-9) - 1.0) > 0.10)
    assert slipping.sum() > 50
    assert rmse(fused.speed[slipping], truth[slipping]) < 0.6 * rmse(ov[slipping], truth[slipping])
    assert fused.wheel_used == len(ov)
    assert fused.pose_speeds > 0.9 * len(pt)


def test_without_the_dynamic_slip_still_closer_than_the_wheels() -> None:
    ot, ov, truth, pt, pose, it, ax = slip_drive(60.0, seed=5, slip=False).arrays()
    assert rmse(fuse_speed(ot, ov, pt, pose, it, ax).speed, truth) < 0.8 * rmse(ov, truth)


def test_a_pose_gap_and_an_imu_gap_are_bridged(drive: SlipDrive) -> None:
    ot, ov, truth, pt, pose, it, ax = drive.arrays()
    pose_gap = (pt > 30.0) & (pt < 36.0)
    imu_gap = (it > 50.0) & (it < 51.0)
    fused = fuse_speed(ot, ov, pt[~pose_gap], pose[~pose_gap], it[~imu_gap], ax[~imu_gap])
    assert np.isfinite(fused.speed).all()
    assert fused.imu_gaps > 0
    for lo, hi in ((30.0, 36.0), (50.0, 51.0)):
        m = (ot > lo) & (ot < hi)
        # Without the poses (or the IMU) for a while: no worse than the wheels alone.
        assert rmse(fused.speed[m], truth[m]) <= rmse(ov[m], truth[m])
    assert rmse(fused.speed, truth) < 0.7 * rmse(ov, truth)


def test_non_finite_readings_are_left_out(drive: SlipDrive) -> None:
    ot, ov, truth, pt, pose, it, ax = drive.arrays()
    ov, pose, ax = ov.copy(), pose.copy(), ax.copy()
    ov[::7] = math.nan
    pose[::5, 0] = math.nan
    ax[::11] = math.inf
    fused = fuse_speed(ot, ov, pt, pose, it, ax)
    assert np.isfinite(fused.speed).all()
    assert fused.wheel_used == int(np.isfinite(ov).sum())
    good = np.isfinite(ov)
    assert rmse(fused.speed[good], truth[good]) < 0.7 * rmse(ov[good], truth[good])


@pytest.mark.parametrize("stream", ["odometry", "pose", "IMU"])
def test_time_going_backwards_is_refused(drive: SlipDrive, stream: str) -> None:
    ot, ov, _, pt, pose, it, ax = drive.arrays()
    t = {"odometry": ot, "pose": pt, "IMU": it}[stream].copy()
    t[100], t[101] = t[101], t[100]
    args = {"odometry": (t, ov, pt, pose, it, ax), "pose": (ot, ov, t, pose, it, ax)}
    args["IMU"] = (ot, ov, pt, pose, t, ax)
    with pytest.raises(GroundTruthError, match=f"{stream} times go backwards at sample 101"):
        fuse_speed(*args[stream])


def test_equal_times_are_not_backwards(drive: SlipDrive) -> None:
    ot, ov, _, pt, pose, it, ax = drive.arrays()
    it = it.copy()
    it[1::2] = it[::2][: it[1::2].shape[0]]  # pairs of IMU samples read in one go
    ot = ot.copy()
    ot[1] = ot[0]
    fused = fuse_speed(ot, ov, pt, pose, it, ax)
    assert np.isfinite(fused.speed).all()
    assert fused.speed[0] == fused.speed[1]


def test_without_poses_there_is_nothing_to_fuse(drive: SlipDrive) -> None:
    ot, ov, _, pt, pose, it, ax = drive.arrays()
    with pytest.raises(GroundTruthError, match="needs localization"):
        fuse_speed(ot, ov, pt[:0], pose[:0], it, ax)
    with pytest.raises(GroundTruthError, match="needs localization"):
        fuse_speed(ot, ov, pt, pose * math.nan, it, ax)
    with pytest.raises(GroundTruthError, match="no odometry"):
        fuse_speed(ot[:0], ov[:0], pt, pose, it, ax)
    with pytest.raises(GroundTruthError, match="values for"):
        fuse_speed(ot, ov[:-1], pt, pose, it, ax)
    with pytest.raises(GroundTruthError, match="pose: expected"):
        fuse_speed(ot, ov, pt, pose[:, :2], it, ax)


def test_pose_speed_is_the_arc_along_a_circle_forwards_and_backwards() -> None:
    t = np.arange(0.0, 3.0, 0.025)
    radius, speed = 0.8, 2.0
    a = speed / radius * t
    forward = np.stack([radius * np.sin(a), radius * (1 - np.cos(a)), a], axis=1)
    mid, v = pose_speeds(t, forward, 0.2)
    assert v == pytest.approx(np.full(v.shape, speed), rel=1e-6)  # a chord would be 1.4 % short
    assert mid[0] == pytest.approx(0.1)
    # The same path with the car facing the other way: it was reversing.
    backward = np.stack([forward[:, 0], forward[:, 1], a + math.pi], axis=1)
    _, vb = pose_speeds(t, backward, 0.2)
    assert vb == pytest.approx(np.full(vb.shape, -speed), rel=1e-6)


def test_pose_pairs_across_a_gap_are_skipped() -> None:
    t = np.concatenate([np.arange(0.0, 1.0, 0.025), np.arange(3.0, 4.0, 0.025)])
    p = np.stack([t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    mid, v = pose_speeds(t, p, 0.2)
    assert not ((mid > 1.0) & (mid < 3.0)).any()
    assert v == pytest.approx(np.ones(v.shape))


@pytest.mark.parametrize("field", ["accel_noise", "wheel_noise", "pose_span_s", "huber"])
def test_bad_smoother_settings_are_refused(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SmootherConfig(**{field: 0.0})


# The dataset and the command line.


def test_odometry_keeps_the_hash_of_the_datasets_before_the_choice(files: list[Path]) -> None:
    ds = build_dataset(files, DatasetConfig())
    # The recipe as it was: the rules' parameters without ground_truth, then the arrays.
    h = hashlib.sha256(f"automata.dataset/{DATASET_VERSION}".encode())
    old = dataclasses.asdict(ds.config)
    del old["ground_truth"]
    h.update(json.dumps(old, sort_keys=True).encode())
    for a in (ds.desired, ds.imu, ds.command, ds.t_ns, ds.val):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    assert ds.content_hash == "sha256:" + h.hexdigest()
    fused_cfg = DatasetConfig(ground_truth="fused")
    args = (ds.desired, ds.imu, ds.command, ds.t_ns, ds.val)
    assert content_hash(*args, fused_cfg) != ds.content_hash


def test_the_dataset_takes_v_r_from_the_fused_speed(drive: SlipDrive, files: list[Path]) -> None:
    wheels = build_dataset(files, split="none")
    fused = build_dataset(files, DatasetConfig(ground_truth="fused"), split="none")
    assert fused.content_hash != wheels.content_hash
    assert wheels.ground_truth == {"method": "odometry"}
    assert fused.ground_truth["method"] == "fused"
    assert fused.ground_truth["wheel_used"] == len(drive.odom)
    assert fused.summary()["ground_truth"] == fused.ground_truth
    assert fused.summary()["config"]["ground_truth"] == "fused"
    # The same rules drop the same commands, but near min_speed: the samples mostly agree.
    common, iw, ifu = np.intersect1d(wheels.t_ns, fused.t_ns, return_indices=True)
    assert len(common) > 0.98 * len(wheels)
    # The same IMU windows and labels; only v_r moved, and it reads slower (no slip).
    assert np.array_equal(wheels.command[iw], fused.command[ifu])
    dv = fused.desired[ifu, 0] - wheels.desired[iw, 0]
    assert float(np.mean(dv)) < -0.02


def test_fused_without_poses_names_the_file_and_rule(drive: SlipDrive, tmp_path: Path) -> None:
    files = drive.write(tmp_path / "rec", poses=False)
    with pytest.raises(DataError, match=r"needs localization.*\(rule: ground_truth\)") as e:
        build_dataset(files, DatasetConfig(ground_truth="fused"))
    assert str(files[0]) in str(e.value)


def test_ground_truth_is_validated() -> None:
    with pytest.raises(ValueError, match="ground_truth: must be one of odometry, fused"):
        DatasetConfig(ground_truth="gps")  # type: ignore[arg-type]


def test_the_option_parses_and_is_refused_when_unknown(capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("train", "evaluate-model"):
        p = argparse.ArgumentParser()
        learn_cli.configure(p, name)
        head = ["m.onnx"] if name == "evaluate-model" else []
        base = [*head, "--data", "x.mcap"] + (["--out", "m.onnx"] if name == "train" else [])
        assert learn_cli._dataset_config(p.parse_args(base)).ground_truth == "odometry"
        given = p.parse_args([*base, "--ground-truth", "fused"])
        assert learn_cli._dataset_config(given).ground_truth == "fused"
    with pytest.raises(SystemExit) as e:
        main(["train", "--data", "x.mcap", "--out", "m.onnx", "--ground-truth", "gps"])
    assert e.value.code == 2
    assert "invalid choice: 'gps'" in capsys.readouterr().err


def test_train_writes_the_ground_truth_in_the_card(
    files: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m.onnx"
    argv = ["train", "--data", *map(str, files), "--out", str(out), "--ground-truth", "fused"]
    assert main([*argv, "--epochs", "1", "--no-progress", "--no-dynamic", "--block", "5"]) == 0
    capsys.readouterr()
    card = json.loads(out.with_name("m.card.json").read_text())
    assert card["data"]["config"]["ground_truth"] == "fused"
    assert card["data"]["ground_truth"]["method"] == "fused"
    md = out.with_name("m.card.md").read_text()
    assert "v_r from the wheels fused with the poses and the IMU" in md
    expected = build_dataset(files, DatasetConfig(ground_truth="fused", block_s=5.0))
    assert card["data"]["content_hash"] == expected.content_hash
