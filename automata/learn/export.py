"""ONNX export: one self-contained file per model, verified against torch before it is kept.

The graph takes raw SI inputs and returns raw SI commands (``model_contract``); its
``metadata_props`` hold ``expected_metadata(kind)`` plus provenance. A batch-1 graph is the
model the car loads; a dynamic-batch twin (``NAME.dynamic.onnx``) serves offline evaluation.
After writing, onnxruntime must reproduce torch on the given (validation) samples within
``PARITY_TOLERANCE`` or the export fails and leaves no model file behind.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt
import onnx
import onnxruntime as ort
import torch
from torch import nn

from automata import model_contract as mi
from automata.control.ikd import session_options
from automata.learn.errors import ExportError, ParityError
from automata.learn.nets import FoldedLearnedIKD, LearnedIKD
from automata.learn.train import predict
from automata.model_coverage import SampleCoverage

OPSET: Final = 18
PARITY_TOLERANCE: Final = 1e-5  # max abs difference, SI units (m/s and 1/m)


@dataclass(frozen=True, slots=True)
class ExportReport:
    path: Path
    dynamic_path: Path | None
    opset: int
    parity_samples: int
    parity_max_abs: float  # batch-1 graph, sample by sample
    parity_dynamic_max_abs: float | None  # dynamic graph, all samples in one batch
    metadata: dict[str, str]


def package_version() -> str:
    try:
        return importlib_metadata.version("automata-ikd")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def dynamic_path_for(path: Path) -> Path:
    return path.with_name(path.stem + ".dynamic.onnx")


def model_metadata(
    kind: mi.ModelKind,
    data_hash: str,
    created: str | None = None,
    imu_window: int = mi.IMU_WINDOW,
    latency: dict[str, Any] | None = None,
    coverage: dict[str, Any] | None = None,
) -> dict[str, str]:
    """The metadata_props of an exported model: the contract's keys plus provenance.

    ``latency`` is the dataset summary's record (value_s, method, spread_s): the runtime logs
    it beside the car's measured latency. ``coverage``: the summary's (v, |c|) histogram of
    the training inputs (``model_coverage``), which the policy checks the desired motion
    against; None (a checkpoint from before it existed): no check.
    """
    meta = mi.expected_metadata(kind, imu_window=imu_window)
    meta[mi.META_DATA_HASH] = data_hash
    if latency is not None:
        meta[mi.META_LATENCY_S] = repr(float(latency["value_s"]))
        meta[mi.META_LATENCY_METHOD] = str(latency.get("method", "fixed"))
        spread = latency.get("spread_s")
        if isinstance(spread, int | float):
            meta[mi.META_LATENCY_SPREAD_S] = repr(float(spread))
    if coverage is not None:
        meta[mi.META_COVERAGE] = SampleCoverage.from_json(coverage).to_metadata()
    meta[mi.META_CREATED] = created or dt.datetime.now(dt.timezone.utc).isoformat(
        timespec="seconds"
    )
    meta[mi.META_PACKAGE_VERSION] = package_version()
    return meta


@contextlib.contextmanager
def _quiet_exporter() -> Iterator[None]:
    # The exporter warns about its own internals (deprecations, optional torchvision ops):
    # nothing a user of this command can act on.
    names = ("torch.onnx", "torch.onnx._internal.exporter._registration", "onnxscript", "onnx_ir")
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _to_onnx(
    model: nn.Module,
    kind: mi.ModelKind,
    imu_window: int,
    dynamic: bool,
    output_names: tuple[str, ...] = (mi.OUTPUT_COMMAND,),
    example_batch: int = 1,
) -> Any:
    # ``example_batch``: the batch the exporter traces with. torch.export takes a traced size
    # of 1 for a constant wherever a [.., 1, ..] tensor broadcasts against it (the ensemble's
    # stacked biases), so a dynamic graph with such ops is traced at 2.
    desired = torch.zeros(example_batch, 2)
    if kind == "learned":
        args: tuple[torch.Tensor, ...] = (torch.zeros(example_batch, imu_window, 6), desired)
        names = [mi.INPUT_IMU, mi.INPUT_DESIRED]
    else:
        args = (desired,)
        names = [mi.INPUT_DESIRED]
    shapes = None
    if dynamic:
        batch = torch.export.Dim("batch", min=1)
        shapes = tuple({0: batch} for _ in args)
    with _quiet_exporter():
        try:
            program = torch.onnx.export(
                model,
                args,
                None,
                dynamo=True,
                input_names=names,
                output_names=list(output_names),
                opset_version=OPSET,
                dynamic_shapes=shapes,
                external_data=False,
                optimize=True,
                verbose=False,
            )
        except (RuntimeError, ValueError, TypeError) as e:
            raise ExportError(f"torch.onnx.export failed for the {kind} model: {e}") from e
    if program is None:
        raise ExportError("torch.onnx.export returned no program")
    return program.model_proto


def _finish(proto: Any, meta: dict[str, str], path: Path) -> bytes:
    del proto.metadata_props[:]
    for key, value in sorted(meta.items()):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    proto.producer_name = "automata.learn"
    proto.producer_version = package_version()
    for init in proto.graph.initializer:
        if init.data_location == onnx.TensorProto.EXTERNAL:
            raise ExportError(f"{path}: initializer {init.name} would be stored outside the file")
    try:
        onnx.checker.check_model(proto, full_check=True)
    except onnx.checker.ValidationError as e:
        raise ExportError(f"{path}: exported graph does not validate: {e}") from e
    data: bytes = proto.SerializeToString()
    return data


def _run(session: ort.InferenceSession, kind: mi.ModelKind, imu: Any, desired: Any) -> Any:
    feeds = {mi.INPUT_DESIRED: desired}
    if kind == "learned":
        feeds[mi.INPUT_IMU] = imu
    return session.run([mi.OUTPUT_COMMAND], feeds)[0]


def _parity_batch1(
    data: bytes, kind: mi.ModelKind, imu: npt.NDArray[np.float32], desired: npt.NDArray[np.float32]
) -> npt.NDArray[np.float32]:
    s = ort.InferenceSession(data, session_options(), providers=["CPUExecutionProvider"])
    out = np.empty_like(desired)
    for i in range(desired.shape[0]):
        out[i] = _run(s, kind, imu[i : i + 1], desired[i : i + 1])[0]
    return out


def export(
    model: nn.Module,
    kind: mi.ModelKind,
    path: str | Path,
    *,
    data_hash: str,
    imu: npt.NDArray[np.float32],
    desired: npt.NDArray[np.float32],
    dynamic_batch: bool = True,
    created: str | None = None,
    latency: dict[str, Any] | None = None,
    coverage: dict[str, Any] | None = None,
) -> ExportReport:
    """Export, verify against torch on (imu, desired) and only then write the file(s)."""
    path = checked_target(path, desired)
    model.eval()
    imu_window = int(getattr(model, "imu_window", mi.IMU_WINDOW))
    meta = model_metadata(kind, data_hash, created, imu_window, latency, coverage)
    imu = np.ascontiguousarray(imu, dtype=np.float32)
    desired = np.ascontiguousarray(desired, dtype=np.float32)
    reference = predict(model, imu, desired)

    # The car runs the folded graph; parity is checked against the model as trained.
    graph = FoldedLearnedIKD(model).eval() if isinstance(model, LearnedIKD) else model
    data = _finish(_to_onnx(graph, kind, imu_window, dynamic=False), meta, path)
    got = _parity_batch1(data, kind, imu, desired)
    parity = float(np.max(np.abs(got - reference)))
    if not parity <= PARITY_TOLERANCE:
        raise ParityError(
            f"{path}: onnxruntime differs from torch by {parity:.3g} > {PARITY_TOLERANCE} "
            f"on {len(desired)} validation samples; no model written"
        )
    dyn_data = None
    dyn_parity = None
    if dynamic_batch:
        dyn_data = _finish(_to_onnx(graph, kind, imu_window, dynamic=True), meta, path)
        s = ort.InferenceSession(dyn_data, session_options(), providers=["CPUExecutionProvider"])
        dyn_parity = float(np.max(np.abs(_run(s, kind, imu, desired) - reference)))
        if not dyn_parity <= PARITY_TOLERANCE:
            raise ParityError(
                f"{dynamic_path_for(path)}: onnxruntime differs from torch by {dyn_parity:.3g} "
                f"> {PARITY_TOLERANCE}; no model written"
            )
    return write_verified(path, data, dyn_data, meta, len(desired), parity, dyn_parity)


def checked_target(path: str | Path, desired: npt.NDArray[np.float32]) -> Path:
    """The model file's path, once it is one and there are samples to check parity on."""
    path = Path(path)
    if path.suffix != ".onnx":
        raise ExportError(f"{path}: the model file must end in .onnx")
    if desired.shape[0] == 0:
        raise ExportError("parity needs at least one sample (the validation split is empty)")
    return path


def write_verified(
    path: Path,
    data: bytes,
    dyn_data: bytes | None,
    meta: dict[str, str],
    samples: int,
    parity: float,
    dyn_parity: float | None,
) -> ExportReport:
    """Write graphs whose parity was checked (the dynamic twin beside the file), and say so."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_atomically(path, data)
    dyn_path = None
    if dyn_data is not None:
        dyn_path = dynamic_path_for(path)
        _write_atomically(dyn_path, dyn_data)
    return ExportReport(
        path=path,
        dynamic_path=dyn_path,
        opset=OPSET,
        parity_samples=samples,
        parity_max_abs=parity,
        parity_dynamic_max_abs=dyn_parity,
        metadata=meta,
    )


def _write_atomically(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"{path}: cannot write: {e.strerror}") from e
