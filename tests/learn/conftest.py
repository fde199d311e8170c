"""Recordings for the training box's tests: hand-made ones with known answers
(``learn_scenarios``), and a synthetic drive with a known terrain effect. All are written by
the real recorder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from learn_scenarios import Scenario

from automata.learn import synthetic
from automata.learn.dataset import Dataset, build_dataset


@pytest.fixture
def write_scenario(tmp_path: Path) -> Callable[[Scenario], list[Path]]:
    counter = iter(range(1000))

    def write(s: Scenario) -> list[Path]:
        return s.write(tmp_path / f"rec{next(counter)}")

    return write


@pytest.fixture(scope="session")
def synthetic_drive() -> synthetic.Drive:
    return synthetic.drive(200.0, seed=3)


@pytest.fixture(scope="session")
def synthetic_files(
    tmp_path_factory: pytest.TempPathFactory, synthetic_drive: synthetic.Drive
) -> list[Path]:
    return synthetic.write_recording(tmp_path_factory.mktemp("synthetic"), synthetic_drive)


@pytest.fixture(scope="session")
def synthetic_dataset(synthetic_files: list[Path]) -> Dataset:
    return build_dataset(synthetic_files)


@pytest.fixture(scope="session", autouse=True)
def process_caches_opened(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Open, once, the files two libraries keep open for the life of the process: the fonts
    matplotlib caches (all of its bundled ones, whichever a plot's glyphs pick), and the
    device-id database onnxruntime opens with its first session.
    They are caches, not leaks; opening them here keeps the fd check about our code."""
    import matplotlib
    import numpy as np
    import onnxruntime as ort
    from matplotlib import font_manager
    from onnx import TensorProto, helper

    bundled = Path(matplotlib.get_data_path())
    for font in font_manager.fontManager.ttflist:
        if Path(font.fname).is_relative_to(bundled):
            font_manager.get_font(font.fname)
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "warm", [x], [y])
    proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    proto.ir_version = 8
    session = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    session.run(None, {"x": np.zeros(1, np.float32)})
