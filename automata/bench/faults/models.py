"""The broken model files the fault bench drives with: one that outputs NaN, one of garbage.

``nan_model`` is a real model gone numerically bad: the given model's graph, inputs,
outputs and metadata unchanged, with its command multiplied by NaN at the end (one Mul), so
the IKD policy loads and runs it like the original and gets NaN every step. ``garbage_model``
is what a truncated copy or a disk error leaves at the model's path: random bytes of the
original's size, which onnxruntime cannot parse. Needs ``onnx`` (the training box's extra,
installed with the bench).
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np

from automata import model_contract as mi

__all__ = ["garbage_model", "nan_model"]

_BEFORE_NAN = f"{mi.OUTPUT_COMMAND}.before_nan"


def nan_model(source: Path, out: Path) -> Path:
    """``source``'s graph with its output times NaN, written to ``out``."""
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(source))
    graph = model.graph
    producers = [n for n in graph.node if mi.OUTPUT_COMMAND in n.output]
    if len(producers) != 1:
        raise ValueError(f"{source}: no single node writes {mi.OUTPUT_COMMAND!r}")
    outputs = producers[0].output
    outputs[list(outputs).index(mi.OUTPUT_COMMAND)] = _BEFORE_NAN
    nan = numpy_helper.from_array(np.full((1, 2), np.nan, np.float32), "nan_factor")
    graph.initializer.append(nan)
    graph.node.append(helper.make_node("Mul", [_BEFORE_NAN, "nan_factor"], [mi.OUTPUT_COMMAND]))
    onnx.checker.check_model(model)
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save_model(model, str(out))
    return out


def garbage_model(source: Path, out: Path, seed: int = 0) -> Path:
    """Random bytes of ``source``'s size at ``out`` (seeded: the same garbage every run)."""
    size = source.stat().st_size
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(random.Random(seed).randbytes(size))
    return out
