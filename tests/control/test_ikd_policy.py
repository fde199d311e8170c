"""The IKD policy: model loading and refusal, fallback rules, clamping, counters."""

from __future__ import annotations

import dataclasses
import math
import tracemalloc
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx_models import build_model, constant_weights, metadata_for, write_model

from automata.config import CarConfig, ControllerConfig, ImuConfig
from automata.control.ikd import (
    IkdPolicy,
    ModelLoadError,
    ModelMismatch,
    OnnxIkdModel,
    PolicyCounters,
    session_options,
)
from automata.control.imu_window import ImuWindow
from automata.control.reference_net import IkdWeights, forward
from automata.messages import Command, ImuSample
from automata.model_contract import IMU_WINDOW

CAR = CarConfig()
# The default car's servo clamp steers 0.45 / 0.9015 rad each way: about 1.68 1/m.
SERVO_CURVATURE = math.tan(0.45 / 0.9015) / CAR.wheelbase
PERIOD_NS = 5_000_000
DESIRED = Command(2.0, 0.5)


def ready_window(n: int = IMU_WINDOW, seed: int = 0) -> tuple[ImuWindow, int]:
    rng = np.random.default_rng(seed)
    w = ImuWindow(max_age_s=0.020)
    t = 0
    for _ in range(n):
        t += PERIOD_NS
        a = rng.normal(0.0, 1.0, 6)
        w.push(ImuSample(t, t, (a[0], a[1], a[2] - 9.81), (a[3], a[4], a[5])))
    return w, t


def policy_for(tmp_path: Path, weights: IkdWeights, **kw: object) -> IkdPolicy:
    path = write_model(tmp_path / f"{weights.kind}.onnx", weights, **kw)
    return IkdPolicy(weights.kind, OnnxIkdModel(path, weights.kind), car=CAR)


@pytest.fixture(scope="module")
def learned_weights() -> IkdWeights:
    return IkdWeights.random("learned", np.random.default_rng(1))


def test_baseline_mode_passes_the_baseline_through() -> None:
    policy = IkdPolicy("baseline", None, car=CAR)
    out = policy.command(DESIRED, None, 0)
    assert out.command == DESIRED
    assert out.source == "baseline"
    assert out.fallback is None
    assert policy.counters() == PolicyCounters(0, 0, 0, 0, 0, 0)


def test_learned_uses_the_model_when_the_window_is_ready(
    tmp_path: Path, learned_weights: IkdWeights
) -> None:
    policy = policy_for(tmp_path, learned_weights)
    window, now = ready_window()
    out = policy.command(DESIRED, window, now)
    want = forward(learned_weights, [[DESIRED.speed, DESIRED.curvature]], window.window()[None])
    v = min(max(want[0, 0], 0.0), CAR.max_speed)
    c = min(max(want[0, 1], -SERVO_CURVATURE), SERVO_CURVATURE)
    assert out.source == "model"
    assert out.fallback is None
    assert out.command.speed == pytest.approx(v, abs=1e-5)
    assert out.command.curvature == pytest.approx(c, abs=1e-5)
    assert policy.counters().model == 1


def test_learned_falls_back_while_the_window_is_not_ready(
    tmp_path: Path, learned_weights: IkdWeights
) -> None:
    policy = policy_for(tmp_path, learned_weights)
    window, now = ready_window(IMU_WINDOW - 1)
    out = policy.command(DESIRED, window, now)
    assert (out.command, out.source) == (DESIRED, "baseline")
    assert out.fallback == f"IMU window not ready: filling: {IMU_WINDOW - 1}/{IMU_WINDOW} samples"
    window, now = ready_window()
    stale = policy.command(DESIRED, window, now + 50_000_000)
    assert stale.source == "baseline"
    assert stale.fallback is not None
    assert "stale" in stale.fallback
    none = policy.command(DESIRED, None, now)
    assert (none.source, none.fallback) == ("baseline", "no IMU window")
    assert policy.counters().not_ready == 3
    assert policy.counters().model == 0


def test_a_stopping_baseline_is_never_overridden(
    tmp_path: Path, learned_weights: IkdWeights
) -> None:
    policy = policy_for(tmp_path, learned_weights)
    window, now = ready_window()
    out = policy.command(Command(0.0, 0.3), window, now)
    assert out.command == Command(0.0, 0.3)
    assert out.source == "baseline"
    assert policy.counters().stop == 1


@pytest.mark.parametrize("kind", ["learned", "ablation"])
@pytest.mark.parametrize(
    ("speed", "curvature", "counter"),
    [
        (float("nan"), 0.0, "non_finite"),
        (1.0, float("inf"), "non_finite"),
        (10.0, 0.0, "out_of_range"),
        (1.0, -3.0, "out_of_range"),
    ],
)
def test_broken_outputs_fall_back_to_the_baseline_and_are_counted(
    tmp_path: Path, kind: str, speed: float, curvature: float, counter: str
) -> None:
    policy = policy_for(tmp_path, constant_weights(kind, speed, curvature))  # type: ignore[arg-type]
    window, now = ready_window()
    for _ in range(3):
        out = policy.command(DESIRED, window, now)
        assert out.command == DESIRED
        assert out.source == "baseline"
        assert out.fallback is not None
    assert getattr(policy.counters(), counter) == 3
    assert policy.counters().model == 0


@pytest.mark.parametrize(
    ("speed", "curvature", "want"),
    [
        (3.4, 0.2, Command(3.0, 0.2)),
        (-0.3, 0.2, Command(0.0, 0.2)),
        (1.0, 1.9, Command(1.0, SERVO_CURVATURE)),
        (1.0, -1.9, Command(1.0, -SERVO_CURVATURE)),
    ],
)
def test_plausible_outputs_beyond_the_limits_are_clamped(
    tmp_path: Path, speed: float, curvature: float, want: Command
) -> None:
    policy = policy_for(tmp_path, constant_weights("ablation", speed, curvature))
    out = policy.command(DESIRED, None, 0)
    assert out.source == "model"
    assert out.clamped
    assert out.command.speed == pytest.approx(want.speed, abs=1e-6)
    assert out.command.curvature == pytest.approx(want.curvature, abs=1e-6)
    assert policy.counters().clamped == 1


def test_the_model_steers_beyond_the_plans_arcs_up_to_the_command_limit(tmp_path: Path) -> None:
    """Past car.max_curvature (the plan's 1.35) the model's correction stands: turning the
    plan's curvature on ground that understeers takes more steering than the plan asks. Only
    the command limit (the servo's clamp, or car.max_command_curvature) holds it."""
    weights = constant_weights("ablation", 1.0, 1.6)
    free = policy_for(tmp_path, weights).command(DESIRED, None, 0)
    assert free.command.curvature == pytest.approx(1.6, abs=1e-6)
    assert not free.clamped
    car = dataclasses.replace(CAR, max_command_curvature=1.4)
    path = write_model(tmp_path / "held.onnx", weights)
    held = IkdPolicy("ablation", OnnxIkdModel(path, "ablation"), car=car).command(DESIRED, None, 0)
    assert held.command.curvature == pytest.approx(1.4, abs=1e-6)
    assert held.clamped


def test_the_ablation_needs_no_imu(tmp_path: Path) -> None:
    w = IkdWeights.random("ablation", np.random.default_rng(2))
    policy = policy_for(tmp_path, w)
    out = policy.command(DESIRED, None, 0)
    want = forward(w, [[DESIRED.speed, DESIRED.curvature]])
    assert out.source == "model"
    assert out.command.speed == pytest.approx(min(max(want[0, 0], 0.0), 3.0), abs=1e-5)


def test_a_learned_model_refused_as_an_ablation_names_each_difference(
    tmp_path: Path, learned_weights: IkdWeights
) -> None:
    path = write_model(tmp_path / "m.onnx", learned_weights)
    with pytest.raises(ModelMismatch) as err:
        OnnxIkdModel(path, "ablation")
    text = "; ".join(err.value.differences)
    assert "automata.kind: expected 'ablation', got 'learned'" in text
    assert "automata.inputs: expected 'desired', got 'imu,desired'" in text
    assert "input 'imu': not expected" in text
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"imu_rate_hz": "100"}, "automata.imu_rate_hz: expected '200', got '100'"),
        ({"schema": "2"}, "automata.schema: expected '1', got '2'"),
        ({"scaling": None}, "automata.scaling: missing"),
        (
            {"imu_channels": "gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z"},
            "automata.imu_channels",
        ),
        ({"imu_units": "g,g,g,deg/s,deg/s,deg/s"}, "automata.imu_units"),
        ({"command_units": "m/s,rad"}, "automata.command_units"),
    ],
)
def test_metadata_that_differs_is_refused(
    tmp_path: Path, learned_weights: IkdWeights, changes: dict[str, str | None], field: str
) -> None:
    path = write_model(
        tmp_path / "m.onnx", learned_weights, metadata=metadata_for("learned", **changes)
    )
    with pytest.raises(ModelMismatch) as err:
        OnnxIkdModel(path, "learned")
    assert len(err.value.differences) == 1
    assert err.value.differences[0].startswith(field)


def test_the_configured_imu_rate_is_what_the_model_must_match(
    tmp_path: Path, learned_weights: IkdWeights
) -> None:
    path = write_model(tmp_path / "m.onnx", learned_weights)
    controller = ControllerConfig(mode="learned", model=path)
    with pytest.raises(ModelMismatch, match=r"automata\.imu_rate_hz: expected '100', got '200'"):
        IkdPolicy.from_config(controller, CAR, ImuConfig(rate_hz=100))
    policy = IkdPolicy.from_config(controller, CAR, ImuConfig(rate_hz=200))
    assert policy.mode == "learned"


def test_wrong_tensors_are_refused_even_with_the_right_metadata(tmp_path: Path) -> None:
    small = IkdWeights.random("learned", np.random.default_rng(3), imu_window=50)
    path = write_model(tmp_path / "m.onnx", small, metadata=metadata_for("learned"))
    with pytest.raises(ModelMismatch) as err:
        OnnxIkdModel(path, "learned")
    assert err.value.differences == ("input 'imu': expected shape [batch, 100, 6], got [1, 50, 6]",)
    renamed = IkdWeights.random("ablation", np.random.default_rng(3))
    path = write_model(tmp_path / "r.onnx", renamed, desired_name="vc", output_name="u")
    with pytest.raises(ModelMismatch) as err:
        OnnxIkdModel(path, "ablation")
    assert set(err.value.differences) == {
        "input 'vc': not expected for a ablation model",
        "input 'desired': missing",
        "output 'command': missing (got ['u'])",
    }


def test_unreadable_models_raise_model_load_error(tmp_path: Path) -> None:
    with pytest.raises(ModelLoadError, match="cannot read"):
        OnnxIkdModel(tmp_path / "missing.onnx", "learned")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"\x00not a model")
    with pytest.raises(ModelLoadError, match="onnxruntime cannot load it"):
        OnnxIkdModel(garbage, "learned")


def test_from_config_in_baseline_mode_loads_nothing() -> None:
    policy = IkdPolicy.from_config(ControllerConfig(), CAR, ImuConfig())
    assert policy.model is None
    assert policy.mode == "baseline"


def test_mode_and_model_must_agree(tmp_path: Path, learned_weights: IkdWeights) -> None:
    model = OnnxIkdModel(write_model(tmp_path / "m.onnx", learned_weights), "learned")
    with pytest.raises(ValueError, match="baseline mode runs no model"):
        IkdPolicy("baseline", model, car=CAR)
    with pytest.raises(ValueError, match="needs a model"):
        IkdPolicy("learned", None, car=CAR)
    with pytest.raises(ValueError, match="cannot run a learned model"):
        IkdPolicy("ablation", model, car=CAR)


def test_session_is_tuned_for_a_tiny_model() -> None:
    so = session_options()
    assert so.intra_op_num_threads == 1
    assert so.inter_op_num_threads == 1
    assert so.get_session_config_entry("session.intra_op.allow_spinning") == "0"
    assert so.get_session_config_entry("session.inter_op.allow_spinning") == "0"


def test_a_step_allocates_no_arrays(tmp_path: Path, learned_weights: IkdWeights) -> None:
    policy = policy_for(tmp_path, learned_weights)
    window, now = ready_window()
    tracemalloc.start()
    try:
        # onnxruntime's Python binding keeps a bounded pool of small objects (about 120 B per
        # run, a few hundred runs deep): let it fill, then measure the steady state.
        for _ in range(1000):
            policy.command(DESIRED, window, now)
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for _ in range(1000):
            policy.command(DESIRED, window, now)
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # A copy of the window alone would be 2400 bytes; the outputs are a few small objects.
    assert peak - before < 1500
    assert after - before < 500


def test_model_file_is_self_contained_onnx(tmp_path: Path, learned_weights: IkdWeights) -> None:
    # The helper's graphs are valid ONNX with the interface's metadata (for other tests' use).
    model = build_model(learned_weights)
    onnx.checker.check_model(model)
    props = {p.key: p.value for p in model.metadata_props}
    assert props["automata.kind"] == "learned"
    assert dataclasses.is_dataclass(learned_weights)
