"""The contract between an exported IKD model (automata.learn) and the policy that runs it.

An IKD model is one ONNX graph that takes raw SI units and returns raw SI units: input
normalisation and output scaling are inside the graph. Its ``metadata_props`` state what it
expects, and the policy refuses a model whose metadata does not match the configuration.

Beside `automata.messages` because both sides and the config read it: the training box
writes it, `automata.control.ikd` checks it, `automata.config` refuses an IMU rate the
window is not defined at. Constants and pure functions only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final, Literal

SCHEMA_VERSION: Final = "1"

ModelKind = Literal["learned", "ablation"]

# Input/output tensor names. Shapes: imu [B, IMU_WINDOW, 6] float32, oldest sample first;
# desired [B, 2] float32 = (v m/s, c 1/m); command [B, 2] float32 = (v m/s, c 1/m).
INPUT_IMU: Final = "imu"
INPUT_DESIRED: Final = "desired"
OUTPUT_COMMAND: Final = "command"
# An ensemble file (META_ENSEMBLE present) adds: command_std [B, 2] the members' per-output
# std (m/s, 1/m) around ``command`` (their mean), and imu_score [B, 1] the largest robust |z|
# of the window's summary features (per-channel mean and std) against the training split.
OUTPUT_COMMAND_STD: Final = "command_std"
OUTPUT_IMU_SCORE: Final = "imu_score"
ENSEMBLE_OUTPUTS: Final = (OUTPUT_COMMAND, OUTPUT_COMMAND_STD, OUTPUT_IMU_SCORE)

IMU_WINDOW: Final = 100  # samples: 0.5 s at 200 Hz, as in the paper
# The rate the window's samples are taken at: the model's IMU rate, not the sensor's
# (firmware_protocol.vn100.BINARY_BASE_RATE_HZ is what the VN-100's outputs divide).
IMU_WINDOW_RATE_HZ: Final = 200
IMU_CHANNELS: Final = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
IMU_UNITS: Final = ("m/s^2", "m/s^2", "m/s^2", "rad/s", "rad/s", "rad/s")
COMMAND_UNITS: Final = ("m/s", "1/m")

# metadata_props keys (all values are strings, as ONNX requires).
META_SCHEMA: Final = "automata.schema"
META_KIND: Final = "automata.kind"
META_IMU_WINDOW: Final = "automata.imu_window"
META_IMU_RATE_HZ: Final = "automata.imu_rate_hz"
META_IMU_CHANNELS: Final = "automata.imu_channels"  # comma-separated IMU_CHANNELS
META_IMU_UNITS: Final = "automata.imu_units"  # comma-separated IMU_UNITS
META_INPUTS: Final = "automata.inputs"  # comma-separated input names
META_OUTPUTS: Final = "automata.outputs"
META_COMMAND_UNITS: Final = "automata.command_units"
META_SCALING: Final = "automata.scaling"  # "raw-si": normalisation is inside the graph
META_DATA_HASH: Final = "automata.data_hash"
META_CREATED: Final = "automata.created"
META_PACKAGE_VERSION: Final = "automata.package_version"
# Provenance too: the latency the training data's motion was shifted by (s), how it was chosen
# ("fixed", or the estimator's method) and, when estimated, its spread (s). Models exported
# before these keys existed lack them; their card (``card_json_path``) has the value.
META_LATENCY_S: Final = "automata.latency_s"
META_LATENCY_METHOD: Final = "automata.latency_method"
META_LATENCY_SPREAD_S: Final = "automata.latency_spread_s"
# Ensemble files only (``automata train --ensemble K``): the member count, and the calibration
# the policy's uncertainty is measured in: the validation 95th percentile of command_std per
# output ("speed,curvature"; 0 when K = 1: no spread to measure) and the largest imu_score of
# the training split (z units). A plain file has none of these and runs as before.
META_ENSEMBLE: Final = "automata.ensemble"
META_STD_REF: Final = "automata.std_ref"
META_IMU_SCORE_REF: Final = "automata.imu_score_ref"
# Where the training split's inputs lie: sample counts per (speed band, |curvature| band), the
# compact JSON of ``model_coverage.SampleCoverage``. The policy treats a desired motion in a
# thin cell as uncertain. Models exported before the key existed have no such check.
META_COVERAGE: Final = "automata.coverage"


def card_json_path(model_path: Path) -> Path:
    """Where the training box writes a model's card for tools: NAME.card.json beside NAME.onnx."""
    return model_path.with_name(model_path.stem + ".card.json")


def expected_metadata(
    kind: ModelKind,
    imu_window: int = IMU_WINDOW,
    imu_rate_hz: int = IMU_WINDOW_RATE_HZ,
    ensemble: int | None = None,
) -> dict[str, str]:
    """The metadata entries a model of this kind must carry (provenance keys excluded);
    ``ensemble``: the member count of an ensemble file (learned only), None for a plain one."""
    inputs = (INPUT_IMU, INPUT_DESIRED) if kind == "learned" else (INPUT_DESIRED,)
    meta = {
        META_SCHEMA: SCHEMA_VERSION,
        META_KIND: kind,
        META_INPUTS: ",".join(inputs),
        META_OUTPUTS: OUTPUT_COMMAND,
        META_COMMAND_UNITS: ",".join(COMMAND_UNITS),
        META_SCALING: "raw-si",
    }
    if kind == "learned":
        meta |= {
            META_IMU_WINDOW: str(imu_window),
            META_IMU_RATE_HZ: str(imu_rate_hz),
            META_IMU_CHANNELS: ",".join(IMU_CHANNELS),
            META_IMU_UNITS: ",".join(IMU_UNITS),
        }
        if ensemble is not None:
            meta[META_ENSEMBLE] = str(ensemble)
            meta[META_OUTPUTS] = ",".join(ENSEMBLE_OUTPUTS)
    return meta
