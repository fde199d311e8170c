"""The last step of `automata train` and `automata export`: the verified ONNX file(s) + card."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from torch import nn

from automata import model_contract as mi
from automata.learn.card import build_card, write_card
from automata.learn.export import PARITY_TOLERANCE, ExportReport, export

if TYPE_CHECKING:
    from automata.learn.dataset import Dataset
    from automata.learn.ensemble import Calibration, ImuFeatureRange
    from automata.learn.nets import LearnedIKD
    from automata.learn.train import TrainResult


@dataclass(frozen=True, slots=True)
class Release:
    export: ExportReport
    card_json: Path
    card_md: Path


def _latency(data: dict[str, Any]) -> dict[str, Any]:
    """The data's latency record; checkpoints from before it existed have the value only."""
    lat = data.get("latency")
    if isinstance(lat, dict) and "value_s" in lat:
        return lat
    return {"value_s": data["config"]["latency_s"], "method": "fixed"}


def release(
    model: nn.Module,
    kind: mi.ModelKind,
    out: Path,
    *,
    data: dict[str, Any],
    training: dict[str, Any],
    validation_rmse: dict[str, dict[str, float]],
    val_imu: npt.NDArray[np.float32],
    val_desired: npt.NDArray[np.float32],
    dynamic_batch: bool = True,
) -> Release:
    """Export ``model`` with parity on the validation samples, then write its card."""
    report = export(
        model,
        kind,
        out,
        data_hash=data["content_hash"],
        imu=val_imu,
        desired=val_desired,
        dynamic_batch=dynamic_batch,
        latency=_latency(data),
        coverage=data.get("coverage"),
    )
    inputs = [mi.INPUT_IMU, mi.INPUT_DESIRED] if kind == "learned" else [mi.INPUT_DESIRED]
    card = _card(report, kind, inputs, mi.OUTPUT_COMMAND, data, training, validation_rmse)
    card_json, card_md = write_card(report.path, card)
    return Release(report, card_json, card_md)


def _card(
    report: ExportReport,
    kind: mi.ModelKind,
    inputs: list[str],
    output: str,
    data: dict[str, Any],
    training: dict[str, Any],
    validation_rmse: dict[str, dict[str, float]],
) -> dict[str, Any]:
    """The card of an exported file: what it is, its data, its training and its parity."""
    return build_card(
        model_path=report.path,
        model_sha256=hashlib.sha256(report.path.read_bytes()).hexdigest(),
        kind=kind,
        metadata=report.metadata,
        inputs=inputs,
        output=output,
        data=data,
        training=training,
        validation_rmse=validation_rmse,
        export={
            "opset": report.opset,
            "parity_samples": report.parity_samples,
            "parity_max_abs": report.parity_max_abs,
            "parity_dynamic_max_abs": report.parity_dynamic_max_abs,
            "parity_tolerance": PARITY_TOLERANCE,
            "dynamic_file": report.dynamic_path.name if report.dynamic_path else None,
        },
    )


def release_ensemble(
    members: list[LearnedIKD],
    features: ImuFeatureRange,
    calibration: Calibration,
    out: Path,
    *,
    data: dict[str, Any],
    training: dict[str, Any],
    validation_rmse: dict[str, dict[str, float]],
    val_imu: npt.NDArray[np.float32],
    val_desired: npt.NDArray[np.float32],
    dynamic_batch: bool = True,
) -> Release:
    """Export the members as one ensemble graph with parity, then write its card (with the
    calibration table)."""
    from automata.learn.ensemble import export_ensemble

    report = export_ensemble(
        members,
        features,
        calibration,
        out,
        data_hash=data["content_hash"],
        imu=val_imu,
        desired=val_desired,
        dynamic_batch=dynamic_batch,
        latency=_latency(data),
        coverage=data.get("coverage"),
    )
    inputs = [mi.INPUT_IMU, mi.INPUT_DESIRED]
    output = ", ".join(mi.ENSEMBLE_OUTPUTS)
    card = _card(report, "learned", inputs, output, data, training, validation_rmse)
    card["calibration"] = calibration.table
    card_json, card_md = write_card(report.path, card)
    return Release(report, card_json, card_md)


def release_members(
    members: list[TrainResult],
    ds: Dataset,
    out: Path,
    *,
    share: str,
    validation_rmse: dict[str, dict[str, float]],
    dynamic_batch: bool = True,
) -> tuple[Release, Calibration]:
    """Members trained by ``train_ensemble`` on ``ds``: the IMU range of the training split,
    the calibration on validation (at the policy's default thresholds), the file and its card.
    What `automata train --ensemble` and the bench's experiment share."""
    from automata.config import ControllerConfig
    from automata.learn import checkpoint
    from automata.learn.ensemble import ImuFeatureRange, calibrate
    from automata.learn.nets import LearnedIKD

    tr, va = ds.train_index, ds.val_index
    features = ImuFeatureRange.fit(ds.imu[tr], members[0].norm.imu_mean)
    models = [m.model for m in members if isinstance(m.model, LearnedIKD)]
    defaults = ControllerConfig()
    cal = calibrate(
        models,
        features,
        ds.imu[va],
        ds.desired[va],
        ds.command[va],
        low=defaults.uncertainty_low,
        high=defaults.uncertainty_high,
    )
    training = checkpoint.training_record(members[0])
    training["ensemble"] = {
        "members": len(members),
        "shared": share,
        "seeds": [m.config.seed for m in members],
        "best_epochs": [m.best_epoch for m in members],
        "seconds": sum(m.seconds for m in members),
    }
    rel = release_ensemble(
        models,
        features,
        cal,
        out,
        data=ds.summary(),
        training=training,
        validation_rmse=validation_rmse,
        val_imu=ds.imu[va],
        val_desired=ds.desired[va],
        dynamic_batch=dynamic_batch,
    )
    return rel, cal
