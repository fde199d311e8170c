"""The IKD policy: u = u_B (baseline), f_A(v_B, c_B) (ablation) or f_theta(v_B, c_B, y) (learned).

``OnnxIkdModel`` loads one exported model with onnxruntime set up for a tiny network on a small
CPU (one thread, sequential, no spinning, full graph optimisation), refuses it unless its
metadata and tensors match what the configuration expects (``model_contract``), warms it up,
and runs it through an I/O binding onto preallocated arrays, so a step allocates nothing.

``IkdPolicy`` decides per step whether the model's command is used: only when the mode asks
for a model, the IMU window is ready (learned), the baseline is not stopping, and the output
is finite and plausible; otherwise the baseline command, with the reason. Outputs are clamped
to the car's limits. Every fallback is counted for the status line.

An ensemble file (``automata train --ensemble K``) also returns its members' spread and the IMU
window's out-of-range score; the policy then blends the model's command towards the
baseline's as they rise (``uncertainty_blend``), and counts and reports the blend. A file
whose metadata holds its training coverage (``model_coverage``) is blended the same way while
the desired motion lies where the training data were thin (``controller.coverage_min_samples``):
such a step counts as uncertain and as outside the coverage. A plain file without the coverage
runs exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt
import onnxruntime as ort
from onnxruntime.capi import onnxruntime_pybind11_state as ort_errors

from automata import model_contract as mi
from automata.ackermann import Ackermann
from automata.config import CarConfig, ControllerConfig, ImuConfig
from automata.control.imu_window import ImuWindow
from automata.control.uncertainty_blend import BlendSettings, UncertaintyBlend, blend, uncertainty
from automata.messages import Command
from automata.model_coverage import CoverageFormatError, SampleCoverage

Mode = Literal["baseline", "ablation", "learned"]
Source = Literal["baseline", "model"]

WARMUP_RUNS = 5  # the first runs of a session pay for lazy allocation; not the first step
# An output beyond this multiple of the car's limits is a broken model, not a bold one: fall
# back instead of clamping it into a plausible-looking command.
OUT_OF_RANGE_FACTOR = 1.5

_ORT_ERRORS = (
    ort_errors.Fail,
    ort_errors.InvalidArgument,
    ort_errors.InvalidGraph,
    ort_errors.InvalidProtobuf,
    ort_errors.NoSuchFile,
    ort_errors.NotImplemented,
    ort_errors.RuntimeException,
)


class IkdError(Exception):
    """Something wrong with an IKD model."""


class ModelLoadError(IkdError):
    """The model file cannot be read or onnxruntime cannot load or run it."""


class ModelMismatch(IkdError, ValueError):
    """The model is not what the configuration expects; ``differences`` names each field."""

    def __init__(self, path: Path, differences: tuple[str, ...]) -> None:
        self.path = path
        self.differences = differences
        super().__init__(
            f"{path}: model does not match the configuration: {'; '.join(differences)}"
        )


def session_options() -> ort.SessionOptions:
    """onnxruntime options for a network of a few hundred thousand weights on a small CPU."""
    so = ort.SessionOptions()
    # Thread pools cost more than such a model's whole run: one thread, no spinning waiters.
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    so.log_severity_level = 3  # errors only: warnings about unused initialisers are noise
    return so


def model_kind(path: str | Path) -> mi.ModelKind:
    """The kind an exported model's metadata states (to load it as that kind).

    Raises ModelLoadError if onnxruntime cannot read it, ModelMismatch naming the key if the
    metadata states no kind this package runs.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ModelLoadError(f"{path}: cannot read: {e.strerror}") from e
    try:
        session = ort.InferenceSession(data, session_options(), providers=["CPUExecutionProvider"])
    except _ORT_ERRORS as e:
        raise ModelLoadError(f"{path}: onnxruntime cannot load it: {e}") from e
    kind = session.get_modelmeta().custom_metadata_map.get(mi.META_KIND)
    if kind == "learned":
        return "learned"
    if kind == "ablation":
        return "ablation"
    want = "'learned' or 'ablation'"
    got = "missing" if kind is None else f"got {kind!r}"
    raise ModelMismatch(path, (f"{mi.META_KIND}: {got} (expected {want})",))


class OnnxIkdModel:
    """One exported IKD model, checked against the expected interface and warmed up."""

    __slots__ = (
        "_binding",
        "_session",
        "command_std",
        "coverage",
        "desired_input",
        "ensemble",
        "imu_input",
        "imu_rate_hz",
        "imu_score",
        "imu_score_ref",
        "imu_window",
        "kind",
        "metadata",
        "output",
        "path",
        "std_ref",
    )

    def __init__(
        self,
        path: str | Path,
        kind: mi.ModelKind,
        *,
        imu_window: int = mi.IMU_WINDOW,
        imu_rate_hz: int = mi.IMU_WINDOW_RATE_HZ,
    ) -> None:
        """Load ``path``; raise ModelLoadError or ModelMismatch (naming every difference)."""
        self.path = Path(path)
        self.kind = kind
        self.imu_window = imu_window
        self.imu_rate_hz = imu_rate_hz
        try:
            data = self.path.read_bytes()
        except OSError as e:
            raise ModelLoadError(f"{self.path}: cannot read: {e.strerror}") from e
        try:
            self._session = ort.InferenceSession(
                data, session_options(), providers=["CPUExecutionProvider"]
            )
        except _ORT_ERRORS as e:
            raise ModelLoadError(f"{self.path}: onnxruntime cannot load it: {e}") from e
        self.metadata = dict(self._session.get_modelmeta().custom_metadata_map)
        # An ensemble file's member count and calibration (None, zeros: a plain file).
        self.ensemble: int | None = None
        self.std_ref = (0.0, 0.0)
        self.imu_score_ref = 0.0
        self.coverage: SampleCoverage | None = None
        differences = (
            *self._ensemble_differences(),
            *self._coverage_differences(),
            *self._differences(),
        )
        if differences:
            raise ModelMismatch(self.path, differences)
        self.imu_input = np.zeros((1, imu_window, len(mi.IMU_CHANNELS)), dtype=np.float32)
        self.desired_input = np.zeros((1, 2), dtype=np.float32)
        self.output = np.zeros((1, 2), dtype=np.float32)
        self.command_std = np.zeros((1, 2), dtype=np.float32)
        self.imu_score = np.zeros((1, 1), dtype=np.float32)
        # Bound once: onnxruntime reads the inputs and writes the output in place each run.
        self._binding = self._session.io_binding()
        if kind == "learned":
            self._binding.bind_cpu_input(mi.INPUT_IMU, self.imu_input)
        self._binding.bind_cpu_input(mi.INPUT_DESIRED, self.desired_input)
        self._binding.bind_output(
            mi.OUTPUT_COMMAND, "cpu", 0, np.float32, [1, 2], self.output.ctypes.data
        )
        if self.ensemble is not None:
            self._binding.bind_output(
                mi.OUTPUT_COMMAND_STD, "cpu", 0, np.float32, [1, 2], self.command_std.ctypes.data
            )
            self._binding.bind_output(
                mi.OUTPUT_IMU_SCORE, "cpu", 0, np.float32, [1, 1], self.imu_score.ctypes.data
            )
        self.imu_input[..., 2] = -9.81  # at rest, as the VN-100 reports gravity
        for _ in range(WARMUP_RUNS):
            self.run()

    def _ensemble_differences(self) -> list[str]:
        """Parse an ensemble file's count and calibration; what is wrong with them."""
        text = self.metadata.get(mi.META_ENSEMBLE)
        if text is None:
            return []
        out = []
        if self.kind != "learned":
            out.append(f"{mi.META_ENSEMBLE}: only a learned model can be an ensemble")
        try:
            self.ensemble = int(text)
        except ValueError:
            return [*out, f"{mi.META_ENSEMBLE}: expected a member count, got {text!r}"]
        if self.ensemble < 1:
            out.append(f"{mi.META_ENSEMBLE}: expected >= 1 member, got {self.ensemble}")
        try:
            refs = tuple(float(x) for x in self.metadata.get(mi.META_STD_REF, "").split(","))
        except ValueError:
            refs = ()
        if len(refs) != 2 or not all(math.isfinite(r) and r >= 0.0 for r in refs):
            got = self.metadata.get(mi.META_STD_REF)
            out.append(f"{mi.META_STD_REF}: expected two stds >= 0 (speed,curvature), got {got!r}")
        else:
            self.std_ref = (refs[0], refs[1])
        try:
            score_ref = float(self.metadata.get(mi.META_IMU_SCORE_REF, "nan"))
        except ValueError:
            score_ref = math.nan
        if not (math.isfinite(score_ref) and score_ref > 0.0):
            got = self.metadata.get(mi.META_IMU_SCORE_REF)
            out.append(f"{mi.META_IMU_SCORE_REF}: expected a score > 0, got {got!r}")
        else:
            self.imu_score_ref = score_ref
        return out

    def _coverage_differences(self) -> list[str]:
        """Parse the training coverage, if the file has one; what is wrong with it."""
        text = self.metadata.get(mi.META_COVERAGE)
        if text is None:
            return []
        try:
            self.coverage = SampleCoverage.from_metadata(text)
        except CoverageFormatError as e:
            return [f"{mi.META_COVERAGE}: {e}"]
        return []

    def _differences(self) -> tuple[str, ...]:
        out = []
        expected = mi.expected_metadata(
            self.kind, self.imu_window, self.imu_rate_hz, ensemble=self.ensemble
        )
        for key, want in expected.items():
            got = self.metadata.get(key)
            if got is None:
                out.append(f"{key}: missing (expected {want!r})")
            elif got != want:
                out.append(f"{key}: expected {want!r}, got {got!r}")
        want_inputs = {mi.INPUT_DESIRED: [2]}
        if self.kind == "learned":
            want_inputs[mi.INPUT_IMU] = [self.imu_window, len(mi.IMU_CHANNELS)]
        got_inputs = {i.name: i for i in self._session.get_inputs()}
        for name in sorted(set(got_inputs) - set(want_inputs)):
            out.append(f"input {name!r}: not expected for a {self.kind} model")
        for name, dims in want_inputs.items():
            if name not in got_inputs:
                out.append(f"input {name!r}: missing")
            else:
                out.extend(_tensor_differences(f"input {name!r}", got_inputs[name], dims))
        got_outputs = {o.name: o for o in self._session.get_outputs()}
        want_outputs = {mi.OUTPUT_COMMAND: [2]}
        if self.ensemble is not None:
            want_outputs |= {mi.OUTPUT_COMMAND_STD: [2], mi.OUTPUT_IMU_SCORE: [1]}
        for name, dims in want_outputs.items():
            if name not in got_outputs:
                out.append(f"output {name!r}: missing (got {sorted(got_outputs)})")
            else:
                out.extend(_tensor_differences(f"output {name!r}", got_outputs[name], dims))
        return tuple(out)

    def run(self) -> None:
        """Run the model on ``imu_input`` and ``desired_input``; the result is in ``output``."""
        try:
            self._session.run_with_iobinding(self._binding)
        except _ORT_ERRORS as e:
            raise ModelLoadError(f"{self.path}: onnxruntime failed to run it: {e}") from e

    def infer(
        self, speed: float, curvature: float, imu: npt.NDArray[np.float32] | None = None
    ) -> tuple[float, float]:
        """The model's raw command for desired (speed, curvature) and the (W, 6) IMU window."""
        if self.kind == "learned":
            if imu is None:
                raise ValueError("a learned model needs the IMU window")
            np.copyto(self.imu_input[0], imu)
        self.desired_input[0, 0] = speed
        self.desired_input[0, 1] = curvature
        self.run()
        return float(self.output[0, 0]), float(self.output[0, 1])


def _tensor_differences(what: str, arg: ort.NodeArg, dims: list[int]) -> list[str]:
    out = []
    if arg.type != "tensor(float)":
        out.append(f"{what}: expected tensor(float), got {arg.type}")
    shape = list(arg.shape)
    # The batch dimension may be fixed at 1 or symbolic (a name or None); the rest must match.
    batch_ok = bool(shape) and (shape[0] == 1 or shape[0] is None or isinstance(shape[0], str))
    if not batch_ok or shape[1:] != dims:
        out.append(f"{what}: expected shape [batch, {', '.join(map(str, dims))}], got {shape}")
    return out


@dataclass(frozen=True, slots=True)
class PolicyOutput:
    """The command for this step, where it came from, and why not the model if it was not."""

    command: Command
    source: Source
    fallback: str | None  # None when the mode's own source was used
    clamped: bool = False
    # Ensemble models only: this step's uncertainty (calibration units) and the baseline's
    # weight w in the command, (1 - w) * model + w * baseline. None, 0.0 otherwise.
    uncertainty: float | None = None
    blend: float = 0.0


@dataclass(frozen=True, slots=True)
class PolicyCounters:
    """Steps per outcome since the policy was made (for the status line)."""

    model: int  # steps that used the model's command
    not_ready: int  # learned mode, IMU window missing, filling, stale or gappy
    stop: int  # the baseline wanted to stop: a stop is not for the model to change
    non_finite: int  # the model produced NaN or inf
    out_of_range: int  # the model's output was far outside the car's limits
    clamped: int  # the model's command was clamped to the car's limits (and used)
    # Ensemble models only, over the model steps: u above controller.uncertainty_low, the
    # command entirely the baseline's (w = 1), and the mean baseline weight w.
    uncertain: int = 0
    on_baseline: int = 0
    blend_mean: float = 0.0
    blending: bool = False  # an ensemble or a checked coverage: the ones above mean something
    # Model steps whose desired motion lay outside the model's training coverage (counted in
    # ``uncertain`` too); None: the model has no coverage, or the check is off.
    outside_coverage: int | None = None

    def blend_line(self) -> str:
        """The blend's part of the status line ("" for a plain model)."""
        if not self.blending:
            return ""
        outside = "" if self.outside_coverage is None else f" outside {self.outside_coverage}"
        return (
            f" uncertain {self.uncertain}{outside} on baseline {self.on_baseline} "
            f"mean w {self.blend_mean:.2f}"
        )


class IkdPolicy:
    """Turns the baseline's u_B into the command for the car, per the configured mode."""

    __slots__ = (
        "_blend",
        "_blend_sum",
        "_clamped",
        "_coverage_min",
        "_imu_ref",
        "_model_steps",
        "_non_finite",
        "_not_ready",
        "_on_baseline",
        "_out_of_range",
        "_out_of_range_curvature",
        "_outside",
        "_stop",
        "_uncertain",
        "curvature_range",
        "max_speed",
        "mode",
        "model",
    )

    def __init__(
        self,
        mode: Mode,
        model: OnnxIkdModel | None,
        *,
        car: CarConfig,
        blend: BlendSettings | None = None,
        coverage_min_samples: int = 0,
    ) -> None:
        """``coverage_min_samples``: the training samples a desired motion's cell needs for
        the model's command to be used as it is (``controller.coverage_min_samples``); 0, or
        a model without coverage metadata: no check."""
        if mode == "baseline":
            if model is not None:
                raise ValueError("baseline mode runs no model")
        elif model is None:
            raise ValueError(f"{mode} mode needs a model")
        elif model.kind != mode:
            raise ValueError(f"{mode} mode cannot run a {model.kind} model")
        self.mode = mode
        self.model = model
        self.max_speed = car.max_speed
        # The model may steer beyond the plan's arcs (car.max_curvature): making up for
        # understeer is what it is for. It is held to what the supervisor lets through.
        self.curvature_range = Ackermann(car).command_curvature_range()
        lo, hi = self.curvature_range
        self._out_of_range_curvature = OUT_OF_RANGE_FACTOR * max(-lo, hi)
        self._model_steps = self._not_ready = self._stop = 0
        self._non_finite = self._out_of_range = self._clamped = 0
        self._uncertain = self._on_baseline = self._outside = 0
        self._blend_sum = 0.0
        # Only an ensemble file says how sure it is, and a file with its coverage where it
        # knows the car; a plain one without runs as it always did.
        settings = blend or BlendSettings()
        plain = model is None or model.ensemble is None
        checked = model is not None and model.coverage is not None and coverage_min_samples > 0
        self._coverage_min = coverage_min_samples if checked else 0
        self._blend = None if plain and not checked else UncertaintyBlend(settings)
        self._imu_ref = (
            0.0
            if model is None
            else (settings.imu_z_max if settings.imu_z_max is not None else model.imu_score_ref)
        )

    @classmethod
    def from_config(cls, controller: ControllerConfig, car: CarConfig, imu: ImuConfig) -> IkdPolicy:
        """The policy of ``controller.mode``, loading ``controller.model`` if it needs one."""
        if controller.mode == "baseline":
            return cls("baseline", None, car=car)
        if controller.model is None:
            raise ModelLoadError(f"controller.model: required in {controller.mode} mode")
        model = OnnxIkdModel(controller.model, controller.mode, imu_rate_hz=imu.rate_hz)
        return cls(
            controller.mode,
            model,
            car=car,
            blend=blend_settings(controller),
            coverage_min_samples=controller.coverage_min_samples,
        )

    def command(self, desired: Command, imu: ImuWindow | None, now_ns: int) -> PolicyOutput:
        """u for this step from the baseline's ``desired`` u_B and the IMU window at ``now_ns``."""
        out = self._command(desired, imu, now_ns)
        if self._blend is not None and out.source == "baseline":
            # A fallback made the command the baseline's: the blend resumes from w = 1, so
            # the model's command glides back in instead of jumping.
            self._blend.on_baseline(now_ns)
        return out

    def _command(self, desired: Command, imu: ImuWindow | None, now_ns: int) -> PolicyOutput:
        model = self.model
        if model is None:
            return PolicyOutput(desired, "baseline", None)
        if desired.speed == 0.0:
            self._stop += 1
            return PolicyOutput(desired, "baseline", "the baseline is stopping")
        window = None
        if model.kind == "learned":
            if imu is None:
                self._not_ready += 1
                return PolicyOutput(desired, "baseline", "no IMU window")
            reason = imu.not_ready_reason(now_ns)
            if reason is not None:
                self._not_ready += 1
                return PolicyOutput(desired, "baseline", f"IMU window not ready: {reason}")
            window = imu.window()
        v, c = model.infer(desired.speed, desired.curvature, window)
        if not (math.isfinite(v) and math.isfinite(c)):
            self._non_finite += 1
            return PolicyOutput(desired, "baseline", "model output is not finite")
        if abs(v) > OUT_OF_RANGE_FACTOR * self.max_speed or abs(c) > self._out_of_range_curvature:
            self._out_of_range += 1
            return PolicyOutput(desired, "baseline", "model output is out of range")
        v_c = min(max(v, 0.0), self.max_speed)
        c_c = min(max(c, self.curvature_range[0]), self.curvature_range[1])
        clamped = v_c != v or c_c != c
        self._model_steps += 1
        if clamped:
            self._clamped += 1
        if self._blend is None:
            return PolicyOutput(Command(v_c, c_c), "model", None, clamped)
        return self._blended(model, desired, Command(v_c, c_c), clamped, now_ns)

    def _blended(
        self, model: OnnxIkdModel, desired: Command, command: Command, clamped: bool, now_ns: int
    ) -> PolicyOutput:
        assert self._blend is not None
        u = 0.0
        if model.ensemble is not None:
            std = (float(model.command_std[0, 0]), float(model.command_std[0, 1]))
            u = uncertainty(std, float(model.imu_score[0, 0]), model.std_ref, self._imu_ref)
        if self._coverage_min and self._outside_coverage(model, desired):
            # Where the model never saw the car drive: as unsure as the blend's top.
            self._outside += 1
            u = max(u, self._blend.high)
        w = self._blend.update(u, now_ns)
        if u > self._blend.low:
            self._uncertain += 1
        if w >= 1.0:
            self._on_baseline += 1
        self._blend_sum += w
        # Both ends already lie within the car's limits, so every blend of them does too.
        out = Command(
            blend(command.speed, desired.speed, w), blend(command.curvature, desired.curvature, w)
        )
        return PolicyOutput(out, "model", None, clamped, u, w)

    def _outside_coverage(self, model: OnnxIkdModel, desired: Command) -> bool:
        """Whether the desired motion's cell held fewer training samples than the minimum."""
        assert model.coverage is not None
        return model.coverage.count_at(desired.speed, desired.curvature) < self._coverage_min

    def counters(self) -> PolicyCounters:
        """A snapshot of the step counts."""
        return PolicyCounters(
            model=self._model_steps,
            not_ready=self._not_ready,
            stop=self._stop,
            non_finite=self._non_finite,
            out_of_range=self._out_of_range,
            clamped=self._clamped,
            uncertain=self._uncertain,
            on_baseline=self._on_baseline,
            blend_mean=self._blend_sum / self._model_steps if self._model_steps else 0.0,
            blending=self._blend is not None,
            outside_coverage=self._outside if self._coverage_min else None,
        )


def blend_settings(controller: ControllerConfig) -> BlendSettings:
    """The blend's settings from the ``controller`` config keys."""
    return BlendSettings(
        low=controller.uncertainty_low,
        high=controller.uncertainty_high,
        blend_time_s=controller.uncertainty_blend_time,
        imu_z_max=controller.imu_z_max,
    )
