"""What can go wrong on the training box, and whose fault it was."""

from __future__ import annotations

from pathlib import Path


class LearnError(Exception):
    """Base of every error the training box raises."""


class DataError(LearnError, ValueError):
    """Recordings that cannot make a dataset; names the file(s) and the rule that failed."""

    def __init__(self, where: Path | str, rule: str, detail: str) -> None:
        self.where = str(where)
        self.rule = rule
        super().__init__(f"{where}: {detail} (rule: {rule})")


class CheckpointError(LearnError):
    """A checkpoint file that is missing, unreadable or not from this package."""


class ExportError(LearnError):
    """The ONNX export failed or produced a file that does not honour the model contract."""


class ParityError(ExportError):
    """onnxruntime and torch disagree on the validation samples beyond the tolerance."""


class ModelError(LearnError):
    """An ONNX model whose metadata or tensors do not match the model contract."""
