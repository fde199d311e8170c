"""How two exported IKD models differ: their weights, graphs and training data, never their
dates (what `automata bench models --compare` reports when it rebuilds the shipped models)."""

from __future__ import annotations

from pathlib import Path

import onnx
from onnx import numpy_helper

from automata import model_contract as mi


def model_differences(a: Path, b: Path) -> list[str]:
    """How two exported models differ in weights, graph and data hash (not in their dates)."""
    if not b.is_file():
        return [f"{b}: no such model"]
    ma, mb = onnx.load(str(a)), onnx.load(str(b))
    out = []
    wa = {t.name: numpy_helper.to_array(t) for t in ma.graph.initializer}
    wb = {t.name: numpy_helper.to_array(t) for t in mb.graph.initializer}
    if wa.keys() != wb.keys():
        out.append(f"weights named differently: {sorted(wa.keys() ^ wb.keys())}")
    out += [
        f"weights {k} differ"
        for k in sorted(wa.keys() & wb.keys())
        if wa[k].tobytes() != wb[k].tobytes()
    ]
    if [n.op_type for n in ma.graph.node] != [n.op_type for n in mb.graph.node]:
        out.append("graphs differ")
    meta_a = {p.key: p.value for p in ma.metadata_props}
    meta_b = {p.key: p.value for p in mb.metadata_props}
    if meta_a.get(mi.META_DATA_HASH) != meta_b.get(mi.META_DATA_HASH):
        out.append(f"data hash {meta_a.get(mi.META_DATA_HASH)} != {meta_b.get(mi.META_DATA_HASH)}")
    return out
