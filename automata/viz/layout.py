"""The Foxglove layout that opens ready: the same panels on a recording and on the live view.

Built with the SDK's typed layout module (``foxglove.layouts``), so a panel or a setting the
SDK does not know fails here rather than silently in the app. That module writes the SDK's
own format, which Foxglove's notebook and embedded viewer read but the app's "Import from
file..." does not: the app imports the layout it exports (panels by id in ``configById``, a
binary split tree in ``layout``). ``app_layout`` turns the one into the other, and
``layout_json()`` (what ``automata viz layout`` writes and docs/foxglove/automata_layout.json
holds; a test keeps the two equal) is the app's. Every topic and message path it names is a
channel of ``record.schema`` (a test checks each one against the channel's schema, or the
record the car writes).

What it shows:

- the map: a 3D panel in the ``map`` frame following ``base_link``, top down, with the route,
  the car's body, the scan (in ``laser``), the pose, and each step's plan (the carrot, u_B's
  arc and the commanded arc);
- the supervisor's state, why it stops, who commanded (baseline or model) over time;
- control: commanded (final, u_B) against measured speed; final against u_B curvature (the
  IKD's correction is the gap); the measured yaw rate; the ensemble's blend and uncertainty;
- collect: the collector's drive and events, what it wanted against what was sent;
- devices: every topic's message count and rate (the data source panel), the frame tree, the
  newest supervisor record.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, Final

from foxglove import layouts as fl

from automata.control.supervisor import State
from automata.record import schema
from automata.record.wellknown import FRAME_BASE, FRAME_LASER, FRAME_MAP

# The arcs' colours in the 3D panel (``record.wellknown``), so a plot's line and the arc it is
# the curvature of match: u_B green, the command sent red; what the car measured blue.
_FINAL: Final = "#ff4d33"
_BASELINE: Final = "#33e64d"
_MEASURED: Final = "#4d99ff"
_MODEL: Final = "#b266ff"
_SCAN: Final = "#ffd400"
_POSE: Final = "#ff4dcc"  # not the carrot's orange

# What the supervisor's states look like in its row: go green, stopping amber, e-stop red.
_STATE_COLORS: Final[dict[State, str]] = {
    State.DISARMED: "#808080",
    State.ARMED: "#33cc4d",
    State.STOPPING: "#ffaa00",
    State.ESTOP: "#ff3333",
}

_VIEW_M: Final = 12.0  # the top-down view's distance: the planner's 3-4 m and the walls around
_GRID_M: Final = 40.0  # the map grid's side: larger than the shipped tracks
_GRID_SQUARE_M: Final = 1.0


def _path(topic: str, field: str) -> str:
    """A Foxglove message path: the topic, then the field (``speed``, ``gyro[2]``)."""
    return f"{topic}.{field}"


def _map_panel() -> fl.ThreeDeePanel:
    scene = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    return fl.ThreeDeePanel(
        title="Map: route, car, scan, plan",
        config=fl.ThreeDeeConfig(
            fixed_frame=FRAME_MAP,
            follow_tf=FRAME_BASE,
            # The map stays north-up under the car: the arcs and the scan read against the
            # route without the view spinning at every turn.
            follow_mode="follow-position",
            camera_state=fl.ThreeDeeCameraState(perspective=False, distance=_VIEW_M),
            # The FrameTransform channels (/tf, /tf_static) need no entry: the panel reads
            # every transform itself. These are the frames they make.
            transforms={
                frame: fl.BaseRendererLayerSettingsTransform(visible=True)
                for frame in (FRAME_MAP, FRAME_BASE, FRAME_LASER)
            },
            scene=fl.BaseRendererSceneSettings(
                transforms=fl.BaseRendererTransforms(show_label=True, axis_size=0.3)
            ),
            layers={
                "grid": fl.BaseRendererGridLayerSettings(
                    instance_id="grid",
                    visible=True,
                    frame_id=FRAME_MAP,
                    size=_GRID_M,
                    divisions=_GRID_M / _GRID_SQUARE_M,
                )
            },
            topics={
                schema.TOPIC_SCENE_ROUTE: scene,
                schema.TOPIC_SCENE_CAR: scene,
                schema.TOPIC_SCENE_PLAN: scene,
                schema.TOPIC_SCAN: fl.BaseRendererLaserScanTopicSettings(
                    visible=True,
                    point_size=4.0,
                    color_mode="flat",
                    flat_color=_SCAN,
                    decay_time=0.0,  # the newest scan only: older ones smear as the car moves
                ),
                schema.TOPIC_POSE_MAP: fl.BaseRendererPoseTopicSettings(
                    visible=True, type="arrow", color=_POSE
                ),
            },
        ),
    )


def _supervisor_panel() -> fl.StateTransitionsPanel:
    sup = schema.TOPIC_SUPERVISOR
    states = fl.StateTransitionsDiscreteCustomStates(
        states=[
            fl.StateTransitionsDiscreteCustomState(value=s.value, label=s.value, color=c)
            for s, c in _STATE_COLORS.items()
        ]
    )
    return _state_rows(
        "Supervisor",
        [
            fl.StateTransitionsSeries(
                value=_path(sup, "state"), label="state", custom_states=states
            ),
            # The first reason names the stop; the Devices tab shows the whole record.
            fl.StateTransitionsSeries(value=_path(sup, "reasons[0]"), label="reason"),
            fl.StateTransitionsSeries(value=_path(sup, "limits[0]"), label="limit"),
            fl.StateTransitionsSeries(value=_path(sup, "source"), label="source"),
            fl.StateTransitionsSeries(value=_path(sup, "fallback"), label="fallback"),
            fl.StateTransitionsSeries(value=_path(sup, "autonomous"), label="autonomous"),
        ],
    )


def _state_rows(title: str, rows: list[fl.StateTransitionsSeries]) -> fl.StateTransitionsPanel:
    return fl.StateTransitionsPanel(
        title=title,
        config=fl.StateTransitionsConfig(
            is_synced=True,  # one time axis with the plots
            show_legend=True,
            x_axis_display_method="relative",
            paths=rows,
        ),
    )


def _plot(title: str, y_label: str | None, series: list[fl.PlotSeries]) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=series,
            is_synced=True,  # one time axis with the supervisor's row and the other plots
            x_axis_display_method="relative",  # seconds into the recording, not 1970 dates
            show_legend=True,
            legend_display="floating",
            y_axis_label=y_label,
        ),
    )


def _series(topic: str, field: str, label: str, color: str) -> fl.PlotSeries:
    return fl.PlotSeries(value=_path(topic, field), label=label, color=color, enabled=True)


def _control_tab() -> fl.TabItem:
    final, base = schema.TOPIC_COMMAND_FINAL, schema.TOPIC_COMMAND_BASELINE
    plots = [
        _plot(
            "Speed: commanded against measured",
            "m/s",
            [
                _series(final, "speed", "final (sent)", _FINAL),
                _series(base, "speed", "u_B (baseline)", _BASELINE),
                _series(schema.TOPIC_ODOM, "speed", "measured (odometry)", _MEASURED),
            ],
        ),
        _plot(
            "Curvature: the IKD's correction is the gap",
            "1/m",
            [
                _series(final, "curvature", "final (sent)", _FINAL),
                _series(base, "curvature", "u_B (baseline)", _BASELINE),
            ],
        ),
        _plot(
            "Yaw rate (IMU gyro z)",
            "rad/s",
            [_series(schema.TOPIC_IMU, "gyro[2]", "measured", _MEASURED)],
        ),
        _plot(
            "Ensemble: the baseline's weight and the uncertainty",
            None,  # w is a fraction, the uncertainty in calibration units
            [
                _series(schema.TOPIC_SUPERVISOR, "blend", "blend w", _BASELINE),
                _series(schema.TOPIC_SUPERVISOR, "uncertainty", "uncertainty", _MODEL),
            ],
        ),
    ]
    return fl.TabItem(title="Control", content=_column(plots))


def _collect_tab() -> fl.TabItem:
    col = schema.TOPIC_COLLECT
    events = _state_rows(
        "Collector",
        [
            fl.StateTransitionsSeries(value=_path(col, "drive"), label="drive"),
            fl.StateTransitionsSeries(value=_path(col, "events[0]"), label="event"),
        ],
    )
    final = schema.TOPIC_COMMAND_FINAL
    speed = _plot(
        "Collector: wanted against sent speed",
        "m/s",
        [
            _series(col, "wanted_speed", "wanted", _BASELINE),
            _series(final, "speed", "final (sent)", _FINAL),
            _series(schema.TOPIC_ODOM, "speed", "measured (odometry)", _MEASURED),
        ],
    )
    curvature = _plot(
        "Collector: wanted against sent curvature",
        "1/m",
        [
            _series(col, "wanted_curvature", "wanted", _BASELINE),
            _series(final, "curvature", "final (sent)", _FINAL),
        ],
    )
    raw = fl.RawMessagesPanel(title="Collector record", config=fl.RawMessagesConfig(topic_path=col))
    return fl.TabItem(title="Collect", content=_column([events, speed, curvature, raw]))


def _devices_tab() -> fl.TabItem:
    panels = [
        # Every channel with its schema, message count and rate: the devices' rates.
        fl.DataSourceInfoPanel(title="Topics and rates"),
        fl.TransformTreePanel(title="Frames"),
        fl.RawMessagesPanel(
            title="Supervisor record",
            config=fl.RawMessagesConfig(topic_path=schema.TOPIC_SUPERVISOR, expansion="all"),
        ),
    ]
    return fl.TabItem(title="Devices", content=_column(panels))


def _column(panels: Sequence[fl.BasePanel]) -> fl.SplitContainer:
    return fl.SplitContainer(
        direction="column", items=[fl.SplitItem(content=p, proportion=1) for p in panels]
    )


def layout() -> fl.Layout:
    """The layout: the map and the supervisor on the left, control, collect and devices tabs
    on the right."""
    left = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=_map_panel(), proportion=3),
            fl.SplitItem(content=_supervisor_panel(), proportion=1),
        ],
    )
    right = fl.TabContainer(tabs=[_control_tab(), _collect_tab(), _devices_tab()])
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(content=left, proportion=3),
                fl.SplitItem(content=right, proportion=2),
            ],
        )
    )


# The app's name of each SDK panel type, where they differ (the id's prefix names the panel).
_APP_PANEL: Final = {"ThreeDee": "3D", "DataSourceInfo": "SourceInfo"}


class _AppLayout:
    """The SDK's layout tree as the app's: ``configById`` and a split tree of panel ids."""

    def __init__(self) -> None:
        self.config_by_id: dict[str, dict[str, Any]] = {}

    def _id(self, kind: str) -> str:
        # Stable ids (the committed file is diffed): the kind and its rank among the panels.
        return f"{kind}!automata{len(self.config_by_id) + 1}"

    def node(self, node: dict[str, Any]) -> Any:
        kind = node["type"]
        if kind == "panel":
            return self._panel(node)
        if kind == "split":
            return self._split(node["direction"], node["items"])
        if kind == "tabs":
            tab_id = self._id("Tab")
            self.config_by_id[tab_id] = {}  # holds the place: ids count in document order
            tabs = [{"title": t["title"], "layout": self.node(t["content"])} for t in node["tabs"]]
            self.config_by_id[tab_id] = {
                "activeTabIdx": node.get("selectedTabIndex", 0),
                "tabs": tabs,
            }
            return tab_id
        raise ValueError(f"layout: no app form for a {kind!r} node")

    def _panel(self, node: dict[str, Any]) -> str:
        kind = _APP_PANEL.get(node["panelType"], node["panelType"])
        config = dict(node.get("config", {}))
        if kind == "3D":  # the app keys a frame's settings "frame:<name>"
            transforms = config.get("transforms", {})
            config["transforms"] = {f"frame:{k}": v for k, v in transforms.items()}
        if "title" in node:
            config["foxglovePanelTitle"] = node["title"]
        panel_id = self._id(kind)
        self.config_by_id[panel_id] = config
        return panel_id

    def _split(self, direction: str, items: list[dict[str, Any]]) -> Any:
        """n side-by-side items as the app's nested pairs, each share kept."""
        first = self.node(items[0]["content"])
        if len(items) == 1:
            return first
        share = items[0]["proportion"] / sum(i["proportion"] for i in items)
        return {
            "first": first,
            "second": self._split(direction, items[1:]),
            "direction": direction,
            "splitPercentage": round(100.0 * share, 3),
        }


def app_layout(sdk_layout: fl.Layout) -> dict[str, Any]:
    """``sdk_layout`` in the form Foxglove's app imports (Layouts, Import from file...)."""
    tree = json.loads(sdk_layout.to_json())
    app = _AppLayout()
    root = app.node(tree["content"])
    return {
        "configById": app.config_by_id,
        "globalVariables": tree.get("variables", {}),
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": root,
    }


def layout_json() -> str:
    """The layout as the committed file holds it: the app's form, indented (it is reviewed in
    diffs), one trailing newline."""
    return json.dumps(app_layout(layout()), indent=2) + "\n"
