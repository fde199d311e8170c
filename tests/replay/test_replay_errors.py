"""Recordings, models and configs that cannot be replayed: exit 2 and a message naming the
cause, never a traceback; and what is usable despite a flaw (a cut tail, a later file)."""

from __future__ import annotations

from pathlib import Path

import pytest
from onnx_models import constant_weights, metadata_for, write_model
from recorded_drive import LEARNED, drive_config, record_drive, rewrite

from automata import exit_codes
from automata import model_contract as mi
from automata.bench.fast.mode import run_collection
from automata.cli import main
from automata.config import ROUTE_REQUIRED
from automata.record import schema
from automata.record.reader import read_info
from automata.replay.replayer import replay


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return record_drive(tmp_path_factory.mktemp("drive"), seconds=3.0)


def _replay(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str]:
    status = main(["replay", *map(str, argv)])
    return status, capsys.readouterr().err


@pytest.mark.parametrize(
    ("topic", "cause"),
    [
        (schema.TOPIC_COMMAND_FINAL, "no control steps recorded: nothing to replay"),
        (schema.TOPIC_IMU, "no IMU samples"),
        (schema.TOPIC_POSE, "no poses: the control step plans from the pose"),
        (schema.TOPIC_ODOM, "no odometry"),
        (schema.TOPIC_SCAN, "no scans while lidar.required is true"),
    ],
)
def test_a_recording_without_an_input_names_it(
    drive: list[Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    topic: str,
    cause: str,
) -> None:
    files = rewrite(drive, tmp_path / "rec", without={topic})
    status, err = _replay(capsys, *files, "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert cause in err
    assert f"(no {topic} records)" in err
    assert str(files[0]) in err
    assert "Traceback" not in err


def test_a_collect_recording_without_poses_cannot_be_replayed_as_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    collected = run_collection(tmp_path / "c", minutes=0.05, seed=1).files
    info = read_info(collected[0])
    config = info.config | {"route": info.config["route"] | {"file": str(drive_route())}}
    files = rewrite(list(collected), tmp_path / "rec", without={schema.TOPIC_POSE}, config=config)
    status, err = _replay(capsys, *files, "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert "a collect-mode recording made without localization" in err


def test_a_collect_recording_with_poses_replays_without_the_lidar(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The bench's fast-mode collection records poses but no scans: usable once the config
    says the LiDAR is not watched, and the summary says it was collect mode."""
    collected = run_collection(tmp_path / "c", minutes=0.05, seed=2).files
    info = read_info(collected[0])
    config = info.config | {"route": info.config["route"] | {"file": str(drive_route())}}
    files = rewrite(list(collected), tmp_path / "rec", config=config)
    status, err = _replay(capsys, *files, "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert "--set lidar.required=false" in err
    assert "--set collect.drive=joystick" in err  # the field collection drove 'random'
    unwatched = ["--set", "lidar.required=false", "--set", "collect.drive=joystick"]
    status = main(["replay", *map(str, files), "--model", str(LEARNED), *unwatched])
    assert status == 0
    assert "recorded in collect mode" in capsys.readouterr().out


def drive_route() -> Path:
    route = drive_config().route.file
    assert route is not None
    return route


def test_a_file_cut_short_replays_up_to_the_cut_with_a_note(
    drive: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = tmp_path / "cut.mcap"
    data = drive[0].read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    status = main(["replay", str(cut), "--model", str(LEARNED)])
    out = capsys.readouterr().out
    assert status == 0
    assert "note: " in out
    assert "truncated" in out or "damaged" in out


@pytest.mark.parametrize("keep", [0, 20, 200])
def test_a_file_cut_beyond_reading_is_an_error(
    drive: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], keep: int
) -> None:
    """Nothing but the magic, a torn metadata record, or metadata but not one step."""
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(drive[0].read_bytes()[:keep])
    status, err = _replay(capsys, cut, "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert str(cut) in err
    assert "not a readable recording" in err or "no control steps recorded" in err


def test_not_a_recording_at_all(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    status, err = _replay(capsys, junk, "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert "not an MCAP file" in err
    status, err = _replay(capsys, tmp_path / "missing.mcap", "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert "cannot open" in err


def test_two_sessions_at_once_are_refused(
    drive: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = rewrite(drive, tmp_path / "other")  # a new writer: a new session
    status, err = _replay(capsys, *drive, *other, "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert "files of 2 recording sessions" in err


def test_a_model_that_does_not_fit_the_car_names_the_field(
    drive: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The policy's own check (automata.control.ikd), as `automata run` would refuse it."""
    weights = constant_weights("learned", 1.0, 0.0)
    bad = write_model(
        tmp_path / "rate.onnx", weights, metadata=metadata_for("learned", imu_rate_hz="100")
    )
    status, err = _replay(capsys, *drive, "--model", bad)
    assert status == exit_codes.USAGE
    assert "model does not match the configuration" in err
    assert "automata.imu_rate_hz: expected '200', got '100'" in err
    meta = metadata_for("learned")
    del meta[mi.META_KIND]
    no_kind = write_model(tmp_path / "kind.onnx", weights, metadata=meta)
    status, err = _replay(capsys, *drive, "--model", no_kind)
    assert status == exit_codes.USAGE
    assert "automata.kind: missing" in err


def test_a_model_file_that_is_not_one(
    drive: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"junk")
    status, err = _replay(capsys, *drive, "--model", junk)
    assert status == exit_codes.USAGE
    assert "onnxruntime cannot load it" in err
    status, err = _replay(capsys, *drive, "--model", tmp_path / "missing.onnx")
    assert status == exit_codes.USAGE
    assert "cannot read" in err


def test_a_recorded_config_that_does_not_load_here_says_what_to_give(
    drive: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A recording from another machine: its route file is not here."""
    info = read_info(drive[0])
    config = info.config | {"route": info.config["route"] | {"file": "/nowhere/route.yaml"}}
    files = rewrite(drive, tmp_path / "rec", config=config)
    status, err = _replay(capsys, *files, "--model", LEARNED)
    assert status == exit_codes.USAGE
    assert "route.file" in err
    assert "give --config" in err
    status, _ = _replay(capsys, *files, "--model", LEARNED, "--set", f"route.file={drive_route()}")
    assert status == exit_codes.OK
    # No route at all: the rule every route follower asks config for, named by its key.
    status, err = _replay(capsys, *files, "--model", LEARNED, "--set", "route.file=null")
    assert status == exit_codes.USAGE
    assert f"route.file: {ROUTE_REQUIRED}" in err


def test_rotated_files_replay_as_one_and_a_later_one_alone_with_a_note(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = record_drive(tmp_path / "rec", seconds=3.5, rotate_seconds=1.0)
    assert len(files) >= 3
    # Given in any order, the session's files replay as the runtime wrote them: exactly.
    result = replay(list(reversed(files)), model=LEARNED)
    assert all(s.result.final.command == s.recorded.final for s in result.steps)
    assert not result.recording.notes
    later = replay(files[1:], model=LEARNED)
    assert "starts at file 1 of its session" in later.recording.notes[0]
    gap = replay([files[0], files[2]], model=LEARNED)
    assert any("files 1 of the session are missing" in n for n in gap.recording.notes)


def test_a_bad_latency_argument(drive: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    status, err = _replay(capsys, *drive, "--latency", "soon")
    assert status == exit_codes.USAGE
    assert "--latency: expected seconds, 'auto' or 'model'" in err
    status, err = _replay(capsys, *drive, "--latency", "-1")
    assert status == exit_codes.USAGE
