"""tests/system: the real process on the mocked car (marked ``system``)."""

from __future__ import annotations

import sys
from pathlib import Path

# tests/control/onnx_models.py builds ONNX models of the real interface (a NaN model here).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "control"))
