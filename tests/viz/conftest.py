"""tests/viz: the live view, watched by a Foxglove WebSocket client (``foxglove_client``)."""

from __future__ import annotations

import pytest

from automata.config import VizConfig
from automata.viz.live import LiveView


@pytest.fixture(scope="session", autouse=True)
def foxglove_runtime() -> None:
    """The SDK's runtime (its threads, an eventfd, a socket pair) lives as long as the process
    from the first server on: made before any test counts its file descriptors."""
    LiveView.start(VizConfig(enabled=True, port=0)).stop()
