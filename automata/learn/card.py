"""The model card: what a model was trained on, how, how well, and that its export is exact.

Written next to the model as ``NAME.card.json`` (for tools) and ``NAME.card.md`` (for people),
from the same dictionary.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path
from typing import Any

from automata.model_contract import META_COVERAGE, card_json_path


def card_paths(model_path: Path) -> tuple[Path, Path]:
    return card_json_path(model_path), model_path.with_name(model_path.stem + ".card.md")


def write_card(model_path: Path, card: dict[str, Any]) -> tuple[Path, Path]:
    json_path, md_path = card_paths(model_path)
    json_path.write_text(json.dumps(card, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    md_path.write_text(render_markdown(card), encoding="utf-8")
    return json_path, md_path


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|")  # a bare | would end the table cell


def _rmse_rows(table: dict[str, dict[str, float]]) -> list[str]:
    rows = ["| model | speed RMSE (m/s) | curvature RMSE (1/m) |", "|---|---:|---:|"]
    rows += [f"| {k} | {v['speed']:.4f} | {v['curvature']:.4f} |" for k, v in table.items()]
    return rows


def _ms(x: object) -> str:
    return f"{x * 1e3:.1f}" if isinstance(x, int | float) and math.isfinite(x) else "-"


def _latency_text(data: dict[str, Any]) -> str:
    lat = data.get("latency") or {"method": "fixed"}
    if lat.get("method") == "fixed":
        return "fixed"
    chans = ", ".join(
        f"{k.replace('_', ' ')} {_ms(v)} ms" for k, v in (lat.get("channels_s") or {}).items()
    )
    sessions = lat.get("sessions_s") or []
    sess = f"; sessions {' '.join(_ms(s) for s in sessions)} ms" if len(sessions) > 1 else ""
    boot = lat.get("bootstrap") or {}
    return (
        f"estimated from the data by {lat.get('method')}: {_ms(lat.get('estimate_s'))} "
        f"± {_ms(lat.get('spread_s'))} ms ({chans}{sess}; block bootstrap "
        f"{boot.get('resamples', '?')} x {boot.get('block_s', '?')} s)"
    )


def _ground_truth_text(data: dict[str, Any]) -> str:
    gt = data.get("ground_truth") or {"method": data["config"].get("ground_truth", "odometry")}
    if gt.get("method") != "fused":
        return "the wheel odometry"
    return (
        "the wheels fused with the poses and the IMU (forward-backward smoother): "
        f"{gt.get('wheel_used', '?')} wheel readings, {gt.get('wheel_inflated', '?')} of them "
        f"down-weighted for disagreeing; {gt.get('pose_speeds', '?')} pose speeds, "
        f"{gt.get('imu_gaps', '?')} IMU gaps"
    )


def _calibration_rows(cal: dict[str, Any] | None) -> list[str]:
    """The ensemble's calibration: predicted std against the real error of the mean."""
    if not cal:
        return []
    ref = cal["std_ref"]
    rows = [
        "## Uncertainty calibration",
        "",
        f"- {cal['members']} members; u = the larger of command_std / its validation "
        f"p{cal['std_ref_quantile']:g} (speed {ref['speed']:.4f} m/s, curvature "
        f"{ref['curvature']:.4f} 1/m) and imu_score / {cal['imu_score_ref']:.3f} (the training "
        f"split's largest); {cal['samples']} validation samples",
        "",
    ]
    units = {"speed": "m/s", "curvature": "1/m"}
    for output, bins in cal["bins"].items():
        u = units.get(output, "")
        rows += [
            f"| {output}: predicted std ({u}) | mean std | RMSE of the mean ({u}) | samples |",
            "|---|---:|---:|---:|",
            *(
                f"| {b['std_lo']:.4f} - {b['std_hi']:.4f} | {b['mean_std']:.4f} | "
                f"{b['rmse']:.4f} | {b['samples']} |"
                for b in bins
            ),
            "",
        ]
    th = cal["thresholds"]
    rows += [
        f"| share of validation samples over | low ({th['low']:g}) | high ({th['high']:g}) |",
        "|---|---:|---:|",
        *(
            f"| {name} | {v['low'] * 100:.1f} % | {v['high'] * 100:.1f} % |"
            for name, v in cal["over"].items()
        ),
        "",
    ]
    return rows


def _coverage_rows(coverage: dict[str, Any] | None) -> list[str]:
    """The training inputs' (v_r, |c_r|) histogram: where the model knows the car."""
    if not coverage:
        return []
    v_edges, c_edges = coverage["speed_edges"], coverage["abs_curvature_edges"]
    bands = [f"{a:g}-{b:g}" for a, b in itertools.pairwise(c_edges)]
    rows = [
        "Training samples by achieved speed v_r (m/s, rows) and |c_r| (1/m, columns): the "
        "policy treats a desired motion in a thin cell as uncertain",
        "",
        "| v_r, abs c_r | " + " | ".join(bands) + " |",
        "|---|" + "---:|" * len(bands),
    ]
    for (a, b), counts in zip(itertools.pairwise(v_edges), coverage["counts"], strict=True):
        rows.append(f"| {a:g}-{b:g} | " + " | ".join(str(n) for n in counts) + " |")
    return [*rows, ""]


def render_markdown(card: dict[str, Any]) -> str:
    model, data, training, export = card["model"], card["data"], card["training"], card["export"]
    stop = "stopped early" if training["stopped_early"] else "all epochs"
    lines = [
        f"# IKD model card: {model['file']}",
        "",
        f"- kind: **{model['kind']}**; created {card['created']} by automata "
        f"{card['package_version']} (torch {training.get('torch_version', '?')})",
        f"- inputs: {', '.join(model['inputs'])}; output: {model['output']} (raw SI units; "
        "normalisation inside the graph)",
        f"- ONNX opset {export['opset']}, sha256 `{model['sha256']}`",
        "",
        "## Data",
        "",
        f"- content hash `{data['content_hash']}`",
        f"- {data['samples']} samples ({data['train_samples']} training, {data['val_samples']} "
        f"validation, split by {data['config']['block_s']} s blocks) from {data['candidates']} "
        "commands",
        f"- latency shift {data['config']['latency_s']} s ({_latency_text(data)}); "
        f"|v_r| >= {data['config']['min_speed']} m/s",
        f"- v_r from {_ground_truth_text(data)}",
        "",
        "| source | sha256 | bytes |",
        "|---|---|---:|",
        *(f"| {_cell(s['path'])} | `{s['sha256'][:16]}` | {s['size']} |" for s in data["sources"]),
        "",
        "Dropped samples, by the first rule each failed:",
        "",
        "| rule | dropped | meaning |",
        "|---|---:|---|",
        *(f"| {k} | {n} | {_cell(data['rules'][k])} |" for k, n in data["dropped"].items()),
        "",
        *_coverage_rows(data.get("coverage")),
        "## Training",
        "",
        f"- {training['epochs_run']} epochs ({stop}), best at epoch {training['best_epoch']}, "
        f"{training['seconds']:.1f} s",
        "- " + ", ".join(f"{k} {v}" for k, v in training["config"].items()),
        "",
        "## Validation",
        "",
        *_rmse_rows(card["metrics"]["validation_rmse"]),
        "",
        *_calibration_rows(card.get("calibration")),
        "## Export",
        "",
        f"- onnxruntime vs torch on {export['parity_samples']} validation samples: max abs "
        f"difference {export['parity_max_abs']:.3g} (batch-1 graph)"
        + (
            f", {export['parity_dynamic_max_abs']:.3g} (dynamic batch, `{export['dynamic_file']}`)"
            if export.get("dynamic_file")
            else ""
        )
        + f"; tolerance {export['parity_tolerance']}",
        "",
        "Metadata:",
        "",
        *(
            f"- `{k}`: {'(the coverage table above)' if k == META_COVERAGE else v}"
            for k, v in model["metadata"].items()
        ),
        "",
    ]
    return "\n".join(lines)


def build_card(
    *,
    model_path: Path,
    model_sha256: str,
    kind: str,
    metadata: dict[str, str],
    inputs: list[str],
    output: str,
    data: dict[str, Any],
    training: dict[str, Any],
    validation_rmse: dict[str, dict[str, float]],
    export: dict[str, Any],
) -> dict[str, Any]:
    """The card's dictionary (what ``write_card`` renders), from the pieces of a run."""
    return {
        "card_version": "1",
        "created": metadata.get("automata.created", ""),
        "package_version": metadata.get("automata.package_version", ""),
        "model": {
            "file": model_path.name,
            "sha256": model_sha256,
            "kind": kind,
            "inputs": inputs,
            "output": output,
            "metadata": metadata,
        },
        "data": data,
        "training": training,
        "metrics": {"validation_rmse": validation_rmse},
        "export": export,
    }
