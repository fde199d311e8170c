"""One run of the fault matrix end to end: the real `automata run` on the wire-mode mocked
car, an IMU stall on the straight. Figures and a stop, no speed goals (those are the bench's)."""

from __future__ import annotations

from pathlib import Path

import pytest

from automata.bench.faults.analysis import Verdict
from automata.bench.faults.matrix import TRACK_FILE, run_fault
from automata.bench.faults.operator import MatrixSetup
from automata.bench.faults.scenarios import FAULTS
from automata.bench.sim.track import load_track, positions
from automata.planning.route import load_route

pytestmark = pytest.mark.system

MODEL = Path(__file__).resolve().parents[2] / "models" / "backyard_learned.onnx"


def test_an_imu_stall_on_the_straight_stops_the_car_and_it_drives_again(tmp_path: Path) -> None:
    route = load_route(TRACK_FILE)
    straight, _ = positions(route)
    fault = next(f for f in FAULTS if f.name == "imu_stall")
    row = run_fault(
        MatrixSetup(model=MODEL, out=tmp_path), fault, straight, load_track(TRACK_FILE), route
    )
    assert row.has_data, row.note
    why = repr(row)
    assert row.speed_at_fault_mps is not None, why
    assert row.speed_at_fault_mps > 1.0, why  # it was cruising
    assert row.decel_ms is not None, why
    assert row.zero_ms is not None, why
    assert row.zero_ms >= row.decel_ms, why
    assert row.standstill_ms is not None, why  # the simulated car stood still
    assert not row.wall_hit, why
    assert "imu_stale" in row.status, why
    assert row.back_ms is not None, why
    assert row.resumed, why
    assert row.verdict("finite") is Verdict.PASS, why
    # Each run leaves its process's log behind, and nothing running.
    logs = list((tmp_path / "runs" / "imu_stall-straight").glob("automata-*.log"))
    assert logs
    assert "stopped (exit 0)" in logs[0].read_text()
