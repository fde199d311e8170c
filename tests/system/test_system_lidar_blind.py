"""`automata run` on the mocked car with its LiDAR window covered: fresh scans of error codes.

Only the wire shows the whole chain: the fake's error codes in SCIP, the driver's NaN, the
control step's blindness check, the supervisor's stop, the brake on the VESC wire and the
reason in the status line.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from wire_scenarios import CRUISE_SPEED, EVENT_TIMEOUT_S, READY_TIMEOUT_S, car, stop_deadline

from automata.bench.wire.bench import READY_LINE

pytestmark = pytest.mark.system

# A blind scan is seen by the first control step after it: at most one scan period late.
SCAN_PERIOD_S = 1 / 40


def test_a_blinded_lidar_stops_the_car_with_its_reason_and_it_drives_again(
    tmp_path: Path,
) -> None:
    with car(tmp_path) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        lidar = c.wire.lidar
        c.wait_cruising(CRUISE_SPEED)
        mark = c.proc.mark()
        t_fault = c.act(lidar.blind)
        first = c.wait_stopped_after(t_fault, "a brake after blinding", EVENT_TIMEOUT_S)
        peak = max(x.speed for x in c.wire.commands_since(t_fault) if x.t_ns <= first.t_ns)
        took = (first.t_ns - t_fault) / 1e9
        assert took <= stop_deadline(SCAN_PERIOD_S, peak), took
        line = c.proc.wait_for_line(
            r"run (disarmed|stopping) \(([^)]*)\)", EVENT_TIMEOUT_S, after=mark
        )
        reasons = line.group(2).split(",")
        # Fresh scans all along: blindness is its own reason, not staleness.
        assert "lidar_blind" in reasons, line.group(0)
        assert "lidar_stale" not in reasons, line.group(0)
        t_back = c.act(lidar.unblind)
        c.wait_moving_after(t_back, "driving again after the window was cleaned")
