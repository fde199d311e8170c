"""Tracks are built once per session: cutting the corridor walls takes a noticeable fraction
of a second, and every test only reads them."""

from __future__ import annotations

import pytest

from automata.bench.sim.track import Track, load_track
from automata.planning.route import TRACKS_DIR


@pytest.fixture(scope="session")
def backyard_track() -> Track:
    return load_track(TRACKS_DIR / "backyard_8turn.yaml")


@pytest.fixture(scope="session")
def indoor_track() -> Track:
    return load_track(TRACKS_DIR / "indoor_4turn.yaml")


@pytest.fixture(scope="session")
def hall_track() -> Track:
    return load_track(TRACKS_DIR / "hall_5turn.yaml")
