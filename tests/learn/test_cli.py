"""`automata train | export | evaluate-model`: one command from a recording to a verified model."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import onnx
import pytest

from automata import exit_codes
from automata import model_contract as mi
from automata.cli import main
from automata.learn import cli as learn_cli
from automata.learn import synthetic
from automata.learn.dataset import DatasetConfig, build_dataset
from automata.learn.train import TrainConfig
from automata.messages import ImuSample
from automata.record.writer import RecordingWriter


def test_train_export_evaluate(
    synthetic_files: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "models" / "grass.onnx"
    data = [str(p) for p in synthetic_files]
    argv = ["train", "--data", *data, "--out", str(out), "--epochs", "2", "--no-progress"]
    assert main([*argv, "--no-dynamic"]) == 0
    printed = capsys.readouterr().out
    assert "ideal kinematics" in printed
    assert "parity onnxruntime vs torch" in printed
    for suffix in (".onnx", ".pt", ".card.md", ".card.json", ".loss.png"):
        assert (out.parent / f"grass{suffix}").is_file(), suffix
    card = json.loads((out.parent / "grass.card.json").read_text())
    assert card["model"]["kind"] == "learned"
    assert set(card["metrics"]["validation_rmse"]) == {"learned", "ablation", "ideal kinematics"}
    assert card["export"]["parity_max_abs"] <= card["export"]["parity_tolerance"]
    assert card["data"]["sources"][0]["path"] == data[0]
    assert "| low_speed |" in (out.parent / "grass.card.md").read_text()
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta[mi.META_DATA_HASH] == card["data"]["content_hash"]
    # The default latency: used as given, recorded as fixed (no spread: nothing estimated).
    assert card["data"]["latency"] == {"value_s": 0.08, "method": "fixed"}
    assert "latency from the data" not in printed
    assert (meta[mi.META_LATENCY_S], meta[mi.META_LATENCY_METHOD]) == ("0.08", "fixed")
    assert mi.META_LATENCY_SPREAD_S not in meta

    again = tmp_path / "again.onnx"
    assert main(["export", str(out.with_suffix(".pt")), "--out", str(again), "--no-dynamic"]) == 0
    assert again.is_file()
    assert (tmp_path / "again.card.json").is_file()
    meta2 = {p.key: p.value for p in onnx.load(str(again)).metadata_props}
    assert meta2[mi.META_DATA_HASH] == meta[mi.META_DATA_HASH]
    capsys.readouterr()

    assert main(["evaluate-model", str(out), "--data", *data, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["kind"] == "learned"
    assert result["samples"] > 1000
    assert set(result["rmse"]) == {"model (learned)", "ideal kinematics"}


def test_unusable_data_names_the_file_and_rule(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with RecordingWriter(tmp_path / "rec") as w:
        for i in range(300):
            t = 10**9 + i * 5_000_000
            w.put("/imu", t, ImuSample(t, None, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)))
    status = main(["train", "--data", str(w.files[0]), "--out", str(tmp_path / "m.onnx")])
    assert status == exit_codes.USAGE
    err = capsys.readouterr().err
    assert str(w.files[0]) in err
    assert "needs /command/final" in err
    assert not (tmp_path / "m.onnx").exists()


def test_bad_arguments_exit_non_zero(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"junk")
    assert main(["evaluate-model", str(junk), "--data", str(junk)]) == exit_codes.USAGE
    assert "cannot load as ONNX" in capsys.readouterr().err
    assert (
        main(["export", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "x.onnx")])
        == exit_codes.USAGE
    )
    assert "no such checkpoint" in capsys.readouterr().err
    assert (
        main(["train", "--data", str(junk), "--out", str(tmp_path / "x.txt")]) == exit_codes.USAGE
    )
    assert "must name an .onnx file" in capsys.readouterr().err


def test_parser_defaults_are_the_training_defaults() -> None:
    p = argparse.ArgumentParser()
    learn_cli.configure(p, "train")
    args = p.parse_args(["--data", "x.mcap", "--out", "m.onnx"])
    cfg = TrainConfig()
    assert (args.epochs, args.patience, args.seed) == (cfg.max_epochs, cfg.patience, cfg.seed)
    assert (args.h_speed, args.h_curvature, args.threads) == (
        cfg.h_speed,
        cfg.h_curvature,
        cfg.threads,
    )
    assert dataclasses.fields(TrainConfig)  # a frozen dataclass, as the CLI restates it


def test_building_the_commands_does_not_import_torch() -> None:
    code = textwrap.dedent(
        """
        import argparse, sys
        import automata.learn.cli as c
        for name in ("train", "export", "evaluate-model"):
            c.configure(argparse.ArgumentParser(), name)
        import automata.learn.dataset, automata.learn.evaluate
        sys.exit(1 if "torch" in sys.modules else 0)
        """
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_train_latency_auto_estimates_uses_and_records_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A synthetic drive whose motion follows the commands 130 ms later (not the default
    80 ms): `--latency auto` finds it, prints it with its spread, shifts the samples by it and
    writes it in the card and in the model's metadata."""
    latency = 0.13
    drive = synthetic.drive(120.0, seed=5, latency_s=latency)
    files = synthetic.write_recording(tmp_path / "rec", drive)
    out = tmp_path / "m.onnx"
    argv = ["train", "--data", *map(str, files), "--out", str(out), "--latency", "auto"]
    assert main([*argv, "--epochs", "1", "--no-progress", "--no-dynamic"]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    line = next(x for x in printed.splitlines() if x.startswith("latency from the data: "))
    # What the figure is not: the dead time the README advises training at.
    assert "the lag behind the dead time included" in captured.err
    assert re.search(r"latency from the data: \d+\.\d ± \d+\.\d ms \(speed ", line), line
    card = json.loads(out.with_name("m.card.json").read_text())
    used = card["data"]["config"]["latency_s"]
    rec = card["data"]["latency"]
    assert rec["method"] == "xcorr"
    assert rec["value_s"] == used
    # This drive's smooth commands give a broad peak (the dataset's error hardly changes
    # within +-20 ms of the truth), and the spread says so: the truth lies within it.
    assert 0.0 < rec["spread_s"] < 0.02
    assert used == pytest.approx(latency, abs=3 * rec["spread_s"])
    assert used != DatasetConfig().latency_s
    assert "estimated from the data by xcorr" in out.with_name("m.card.md").read_text()
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert float(meta[mi.META_LATENCY_S]) == used
    assert meta[mi.META_LATENCY_METHOD] == "xcorr"
    assert float(meta[mi.META_LATENCY_SPREAD_S]) == rec["spread_s"]
    # The samples were shifted by it: the same data at the default shift hash differently.
    fixed = build_dataset(files, DatasetConfig(latency_s=used))
    assert card["data"]["content_hash"] == fixed.content_hash


def test_a_numeric_latency_and_the_default_reach_the_dataset_unchanged() -> None:
    p = argparse.ArgumentParser()
    learn_cli.configure(p, "train")
    given = p.parse_args(["--data", "x.mcap", "--out", "m.onnx", "--latency", "0.07"])
    assert given.latency == 0.07
    assert learn_cli._dataset_config(given).latency_s == 0.07
    default = p.parse_args(["--data", "x.mcap", "--out", "m.onnx"])
    assert learn_cli._dataset_config(default) == DatasetConfig()


def test_latency_auto_on_data_without_driving_names_the_rule(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    drive = synthetic.drive(60.0, seed=6)
    still = dataclasses.replace(
        drive,
        cmd=drive.cmd * 0.0,
        odom_v=drive.odom_v * 0.0,
        imu=drive.imu * [1, 1, 1, 1, 1, 0],
    )
    files = synthetic.write_recording(tmp_path / "rec", still)
    argv = ["train", "--data", *map(str, files), "--out", str(tmp_path / "m.onnx")]
    assert main([*argv, "--latency", "auto"]) == exit_codes.USAGE
    err = capsys.readouterr().err
    assert "(rule: latency)" in err
    assert "too little driving" in err
    assert str(files[0]) in err


def test_a_latency_that_is_neither_seconds_nor_auto_is_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as e:
        main(["train", "--data", "x.mcap", "--out", "m.onnx", "--latency", "soon"])
    assert e.value.code == exit_codes.USAGE  # argparse's own
    assert "expected seconds or 'auto'" in capsys.readouterr().err
