"""Replay of what the real process recorded on the wire bench: the offline step is the real one.

`automata run` drives the mocked car with the shipped learned model until SIGTERM stops it;
replaying its recording with the same model must reproduce every final command it sent (the
ramp-down after SIGTERM included), and the process logs its latency beside the model's.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest
from wire_scenarios import READY_TIMEOUT_S, car

from automata.bench.wire.bench import READY_LINE
from automata.cli import main
from automata.record import schema
from automata.replay.replayer import replay
from automata.viz import layout
from tests import foxglove_reading

pytestmark = pytest.mark.system

MODELS = Path(__file__).resolve().parents[2] / "models"
LEARNED = MODELS / "backyard_learned.onnx"
ABLATION = MODELS / "backyard_ablation.onnx"
DRIVE_M = 6.0  # through T1-T3 of the backyard at the bench's 2 m/s


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], str]:
    directory = tmp_path_factory.mktemp("bench")
    settings = {"controller.mode": "learned", "controller.model": str(LEARNED)}
    with car(directory, "run", overrides=settings) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        d0 = c.world.distance
        c.wait(lambda: c.world.distance >= d0 + DRIVE_M, f"{DRIVE_M} m driven")
        c.proc.send_signal(signal.SIGTERM)
        assert c.proc.wait() == 0, c.proc.output
        files = sorted(c.wire.recordings.glob("*.mcap"))
        return files, c.proc.output


def test_replay_reproduces_what_the_process_sent(recorded_run: tuple[list[Path], str]) -> None:
    files, _ = recorded_run
    result = replay(files, model=LEARNED)
    assert len(result.steps) >= 100
    different = [
        (s.recorded.t_ns, s.recorded.final, s.result.final.command)
        for s in result.steps
        if s.result.final.command != s.recorded.final
    ]
    assert not different, different[:5]
    assert sum(s.recorded.source == "model" for s in result.steps) >= len(result.steps) // 2
    # The ramp after SIGTERM came from the recorded shutdown, not from a stale input.
    assert result.steps[-1].recorded.final.speed == 0.0
    assert "shutdown" in result.steps[-1].result.final.reasons[0].value


def test_the_cli_reports_another_model_on_the_same_recording(
    recorded_run: tuple[list[Path], str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files, _ = recorded_run
    out = tmp_path / "out"
    argv = ["replay", *map(str, files), "--model", str(ABLATION), "--out", str(out), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["controller_mode"] == "ablation"
    assert summary["overall"]["model_steps"] > 0
    assert summary["overall"]["same_as_sent"] < summary["overall"]["steps"]
    assert (out / "replay.png").stat().st_size > 0


def test_the_process_logs_its_latency_beside_the_models(
    recorded_run: tuple[list[Path], str],
) -> None:
    _, output = recorded_run
    assert "model latency 80.0 ms (fixed, from the metadata)" in output
    shutdown = [
        line for line in output.splitlines() if "latency at shutdown: car (closed loop) " in line
    ]
    assert shutdown, output[-2000:]
    assert shutdown[0].endswith("| model 80.0 ms (fixed, from the metadata)")


def test_the_recording_opens_in_foxglove_and_draws_what_the_layout_shows(
    recorded_run: tuple[list[Path], str],
) -> None:
    """What `make bench` records, read back as Foxglove reads it: every message decodes by the
    schema in the file, and every topic of the shipped layout's 3D panel has something to
    draw, in every file (the car, its laser and the route at the top of each)."""
    files, _ = recorded_run
    app = layout.app_layout(layout.layout())
    (map_panel,) = [c for k, c in app["configById"].items() if k.startswith("3D!")]
    shown = set(map_panel["topics"]) | {schema.TOPIC_TF, schema.TOPIC_TF_STATIC}
    assert files
    for path in files:
        names, counts, first = foxglove_reading.decoded(path)
        assert {t: names[t] for t in shown} == {t: schema.CHANNELS[t].schema_name for t in shown}
        missing = {t for t in shown if counts[t] == 0}
        assert not missing, f"{path.name}: nothing to draw on {sorted(missing)}"
        assert len(first[schema.TOPIC_SCAN].ranges) == 1081
        assert len(first[schema.TOPIC_SCENE_ROUTE].entities[0].lines[0].points) > 10
        assert first[schema.TOPIC_TF].child_frame_id == "base_link"
