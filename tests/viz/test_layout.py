"""The Foxglove layout: the committed file is what the generator writes, in the form the app
imports; it has the panels the README describes, and every topic and message path it names is
one the recordings have."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from automata import cli, exit_codes
from automata.control.collect_status import CollectResult, CollectStatus
from automata.control.supervisor import State, SupervisorOutput
from automata.messages import STOP, Command
from automata.record import schema, wellknown
from automata.record.codec import Message
from automata.record.steps import record_step
from automata.viz import layout

COMMITTED = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "automata_layout.json"

# A Foxglove message path as the layout writes them: a topic, then fields and array indices.
_PATH = re.compile(r"^(?P<topic>/[A-Za-z0-9_/]+)(?P<rest>(?:\.[A-Za-z_]\w*|\[\d+\])*)$")
_STEP = re.compile(r"\.([A-Za-z_]\w*)|\[(\d+)\]")


def _parsed() -> dict[str, Any]:
    value: dict[str, Any] = json.loads(layout.layout_json())
    return value


def _panels(parsed: dict[str, Any]) -> Iterator[dict[str, Any]]:
    """Each panel of the app's layout: its kind (the id's prefix), title and config."""
    for panel_id, config in parsed["configById"].items():
        kind = panel_id.split("!", 1)[0]
        if kind != "Tab":
            yield {"panelType": kind, "title": config.get("foxglovePanelTitle"), "config": config}


def _ids_in(tree: Any, config_by_id: dict[str, Any]) -> Iterator[str]:
    """The panel ids a split tree places, into the tabs' own trees."""
    if isinstance(tree, str):
        yield tree
        if tree.startswith("Tab!"):
            for tab in config_by_id[tree]["tabs"]:
                yield from _ids_in(tab["layout"], config_by_id)
    else:
        assert set(tree) == {"first", "second", "direction", "splitPercentage"}, tree
        assert tree["direction"] in ("row", "column")
        assert 0 < tree["splitPercentage"] < 100
        yield from _ids_in(tree["first"], config_by_id)
        yield from _ids_in(tree["second"], config_by_id)


def _slashed(node: Any) -> Iterator[str]:
    """Every string and key that starts with "/": each names a topic (alone or as a path)."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k.startswith("/"):
                yield k
            yield from _slashed(v)
    elif isinstance(node, list):
        for v in node:
            yield from _slashed(v)
    elif isinstance(node, str) and node.startswith("/"):
        yield node


def _by_type(kind: str) -> list[dict[str, Any]]:
    return [p for p in _panels(_parsed()) if p["panelType"] == kind]


class _Capture:
    """A sink keeping the records it is given (what the car writes on each topic)."""

    def __init__(self) -> None:
        self.records: dict[str, Message] = {}

    def put(self, topic: str, t_ns: int, message: Message) -> bool:
        self.records[topic] = message
        return True


def _written_records() -> dict[str, Message]:
    """The /supervisor and /collect records of one collect step: their schemas declare no
    fields, so a path into them is checked against what record_step puts."""
    sink = _Capture()
    status = CollectStatus(drive="random", wanted=Command(1.0, 0.5))
    record_step(sink, CollectResult(SupervisorOutput(STOP, State.DISARMED), collect=status), 7)
    return sink.records


def _resolve_in_schema(node: dict[str, Any], steps: list[tuple[str, str]]) -> str | None:
    """Walk a JSON Schema along the path; the missing step, or None if every step exists."""
    for field, index in steps:
        if field:
            properties = node.get("properties", {})
            if field not in properties:
                return f".{field}"
            node = properties[field]
        else:
            if "array" not in node.get("type", ()) or "items" not in node:
                return f"[{index}]"
            max_items = node.get("maxItems")
            if max_items is not None and int(index) >= max_items:
                return f"[{index}] (at most {max_items} items)"
            node = node["items"]
    return None


def _resolve_in_record(value: object, steps: list[tuple[str, str]]) -> str | None:
    for field, index in steps:
        if field:
            if not isinstance(value, dict) or field not in value:
                return f".{field}"
            value = value[field]
        else:
            # The record's list may be empty this step: the path names its first item then.
            if not isinstance(value, list):
                return f"[{index}]"
            value = value[int(index)] if int(index) < len(value) else None
    return None


def test_the_committed_layout_is_what_the_generator_writes() -> None:
    assert COMMITTED.read_text(encoding="utf-8") == layout.layout_json(), (
        "docs/foxglove/automata_layout.json is stale: "
        "automata viz layout --out docs/foxglove/automata_layout.json"
    )


def test_it_is_the_app_import_form_and_places_every_panel_once() -> None:
    parsed = _parsed()
    assert set(parsed) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    placed = list(_ids_in(parsed["layout"], parsed["configById"]))
    assert sorted(placed) == sorted(parsed["configById"])  # each once, none left out


def test_the_layout_has_the_panels_the_readme_describes() -> None:
    parsed = _parsed()
    kinds = [p["panelType"] for p in _panels(parsed)]
    assert kinds.count("3D") == 1
    assert kinds.count("Plot") >= 3
    assert "StateTransitions" in kinds
    assert "SourceInfo" in kinds  # the topics' rates
    assert all(p["title"] for p in _panels(parsed))

    (map_panel,) = _by_type("3D")
    config = map_panel["config"]
    assert config["fixedFrame"] == wellknown.FRAME_MAP
    assert config["followTf"] == wellknown.FRAME_BASE
    assert set(config["topics"]) == {
        schema.TOPIC_SCAN,
        schema.TOPIC_SCENE_ROUTE,
        schema.TOPIC_SCENE_CAR,
        schema.TOPIC_SCENE_PLAN,
        schema.TOPIC_POSE_MAP,
    }
    assert all(t["visible"] for t in config["topics"].values())
    assert set(config["transforms"]) == {
        f"frame:{f}" for f in (wellknown.FRAME_MAP, wellknown.FRAME_BASE, wellknown.FRAME_LASER)
    }


def _plotted() -> set[str]:
    return {s["value"] for p in _by_type("Plot") for s in p["config"]["paths"]}


def test_the_plots_put_commanded_against_measured() -> None:
    plotted = _plotted()
    final, base = schema.TOPIC_COMMAND_FINAL, schema.TOPIC_COMMAND_BASELINE
    assert {f"{final}.speed", f"{base}.speed", f"{schema.TOPIC_ODOM}.speed"} <= plotted
    assert {f"{final}.curvature", f"{base}.curvature", f"{schema.TOPIC_IMU}.gyro[2]"} <= plotted
    # Speed and curvature are never on one plot: their units differ.
    for plot in _by_type("Plot"):
        fields = {s["value"].rsplit(".", 1)[-1] for s in plot["config"]["paths"]}
        speeds = {f for f in fields if f.endswith("speed")}
        curvatures = {f for f in fields if f.endswith("curvature")}
        assert not (speeds and curvatures), plot["title"]


def test_the_supervisor_row_colours_every_state() -> None:
    sup = [
        s
        for p in _by_type("StateTransitions")
        for s in p["config"]["paths"]
        if s["value"] == f"{schema.TOPIC_SUPERVISOR}.state"
    ]
    assert len(sup) == 1
    states = sup[0]["customStates"]["states"]
    assert {s["value"] for s in states} == {s.value for s in State}
    assert all(re.fullmatch(r"#[0-9a-f]{6}", s["color"]) for s in states)
    all_paths = {s["value"] for p in _by_type("StateTransitions") for s in p["config"]["paths"]}
    assert {f"{schema.TOPIC_SUPERVISOR}.{f}" for f in ("reasons[0]", "source")} <= all_paths


def test_every_topic_it_names_is_a_recorded_channel() -> None:
    named = list(_slashed(_parsed()))
    assert len(named) > 10  # the walk finds the layout's references
    for text in named:
        match = _PATH.match(text)
        assert match is not None, f"{text!r} is not a topic or a message path"
        assert match["topic"] in schema.CHANNELS, f"{text!r}: no channel {match['topic']}"


def test_every_message_path_names_a_field_of_its_channel() -> None:
    records = _written_records()
    paths = [t for t in _slashed(_parsed()) if (m := _PATH.match(t)) and m["rest"]]
    assert len(paths) > 10
    for text in paths:
        match = _PATH.match(text)
        assert match is not None
        channel = schema.CHANNELS[match["topic"]]
        # The 3D panel reads the protobuf channels whole; a path into one needs its descriptor.
        assert channel.message_encoding == "json", f"{text!r}: a path into {channel.schema_name}"
        steps = _STEP.findall(match["rest"])
        json_schema = channel.json_schema
        if "properties" in json_schema:
            missing = _resolve_in_schema(json_schema, steps)
        else:
            assert match["topic"] in records, f"{text!r}: schema without fields, no record"
            missing = _resolve_in_record(records[match["topic"]], steps)
        assert missing is None, f"{text!r}: {channel.schema_name} has no {missing}"


def test_the_path_check_catches_a_wrong_field() -> None:
    # The checks above must be able to fail: a misspelt field, an index past a vector's end.
    odom = schema.CHANNELS[schema.TOPIC_ODOM].json_schema
    imu = schema.CHANNELS[schema.TOPIC_IMU].json_schema
    assert _resolve_in_schema(odom, _STEP.findall(".sped")) == ".sped"
    assert _resolve_in_schema(imu, _STEP.findall(".gyro[3]")) is not None
    assert _resolve_in_schema(imu, _STEP.findall(".gyro[2]")) is None
    sup = _written_records()[schema.TOPIC_SUPERVISOR]
    assert _resolve_in_record(sup, _STEP.findall(".reason")) == ".reason"
    assert _resolve_in_record(sup, _STEP.findall(".state[0]")) == "[0]"


def test_the_cli_writes_the_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "layout.json"
    assert cli.main(["viz", "layout", "--out", str(out)]) == exit_codes.OK
    assert out.read_text(encoding="utf-8") == layout.layout_json()
    assert str(out) in capsys.readouterr().err


def test_the_cli_prints_the_layout_without_out(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["viz", "layout"]) == exit_codes.OK
    assert capsys.readouterr().out == layout.layout_json()


@pytest.mark.parametrize("where", ["missing_dir", "a_directory"])
def test_the_cli_refuses_an_out_it_cannot_write(
    where: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "nowhere" / "layout.json" if where == "missing_dir" else tmp_path
    assert cli.main(["viz", "layout", "--out", str(out)]) == exit_codes.USAGE
    err = capsys.readouterr().err
    assert f"--out {out}" in err
    assert "error" in err
    assert sorted(tmp_path.iterdir()) == []  # nothing written
