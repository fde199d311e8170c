"""`automata run` from start to exit: a NaN model, SIGTERM, and configs that cannot be used."""

from __future__ import annotations

import itertools
import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from onnx_models import constant_weights, write_model
from wire_scenarios import (
    BENCH,
    CRUISE_SPEED,
    REACTION_S,
    READY_TIMEOUT_S,
    car,
    finite,
    progress_along,
    states_since,
    stopped,
)

from automata.bench.wire.bench import READY_LINE
from automata.runtime import SHUTDOWN_RAMP_TIMEOUT_S

pytestmark = pytest.mark.system

# A bad config is refused before any device is opened: only the imports take time.
BAD_CONFIG_TIMEOUT_S = 60.0


def test_a_nan_model_never_reaches_the_wire_and_sigterm_brakes(tmp_path: Path) -> None:
    model = write_model(tmp_path / "nan.onnx", constant_weights("ablation", math.nan, math.nan))
    settings = {"controller.mode": "ablation", "controller.model": str(model)}
    with car(tmp_path / "bench", overrides=settings) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        t0, d0 = c.now_ns(), c.world.distance
        c.wait(lambda: c.world.distance >= d0 + 4.0, "4 m driven on the baseline")
        # Every step's model output was NaN: the baseline drove instead, counted.
        status = c.proc.wait_for_line(r"run armed .*ablation model (\d+) fallback (\d+)", 5.0)
        assert int(status[1]) == 0
        assert int(status[2]) > 0
        cmds = c.wire.commands_since(t0)
        assert finite(cmds)
        progress = progress_along(states_since(c, t0))
        assert progress[-1].distance - progress[0].distance >= 3.0

        c.wait_cruising(CRUISE_SPEED)
        t_term = c.now_ns()
        c.proc.send_signal(signal.SIGTERM)
        code = c.proc.wait()
        assert code == 0, c.proc.output
        assert "stopped (exit 0)" in c.proc.output
        after = c.wire.commands_since(t_term)
        brakes = [i for i, x in enumerate(after) if stopped(x)]
        assert brakes, "no brake on the wire after SIGTERM"
        first = after[brakes[0]]
        ramp = [x.speed for x in after[: brakes[0]]]
        peak = max(ramp, default=0.0)
        # SIGTERM ramps down at max decel through the supervisor, then brakes for good.
        took = (first.t_ns - t_term) / 1e9
        assert took <= REACTION_S + peak / BENCH.car.max_decel, took
        assert took <= SHUTDOWN_RAMP_TIMEOUT_S
        assert all(b <= a for a, b in itertools.pairwise(ramp))
        assert all(stopped(x) for x in after[brakes[0] :]), "it moved again after braking"


@pytest.mark.parametrize(
    ("setting", "key"),
    [
        ("controller.rate_hz=0", "controller.rate_hz"),
        ("controller.rate_hz=30", "imu.rate_hz 200"),  # not a whole number of IMU packets
        ("supervisor.imu_max_agee=0.1", "supervisor.imu_max_agee"),
        ("route.file=null", "route.file"),  # `run` has nothing to follow
    ],
)
def test_a_bad_config_exits_non_zero_naming_the_key(setting: str, key: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "automata.cli", "run", "--config", "bench", "--set", setting],
        capture_output=True,
        text=True,
        timeout=BAD_CONFIG_TIMEOUT_S,
        check=False,
    )
    assert done.returncode != 0
    assert re.search(rf"\b{re.escape(key)}\b", done.stderr), done.stderr


def test_a_bad_config_file_names_the_key_and_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "car.yaml"
    bad.write_text("vesc:\n  command_rate_hz: 5\n", encoding="utf-8")
    done = subprocess.run(
        [sys.executable, "-m", "automata.cli", "run", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=BAD_CONFIG_TIMEOUT_S,
        check=False,
    )
    assert done.returncode != 0
    assert "vesc.command_rate_hz" in done.stderr
    assert str(bad) in done.stderr
