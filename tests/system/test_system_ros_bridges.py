"""The bridges as ROS 1 nodes: each runs as a user starts it (``python3 -m automata.bridges.X``
under Debian's python3 with rospy) in a real ROS graph (``ros_graph``), against stand-ins that
publish and subscribe as ENML and urg_node do, with the real `automata run` on the mocked car.

Under CI these must run: a machine without Debian's ROS 1 fails them there (``require_ros``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ros_graph import RosGraph, generate_messages, require_ros, ros_graph
from wire_scenarios import (
    BENCH,
    CRUISE_SPEED,
    EVENT_TIMEOUT_S,
    READY_TIMEOUT_S,
    start_pose,
    stop_deadline,
)

from automata import config
from automata.bench.wire.bench import READY_LINE, RuntimeProcess, Wire, WireThread, free_udp_port
from automata.bench.wire.car import Car
from automata.bench.wire.kinematic_world import MAX_RANGE_MM, KinematicWorld
from firmware_protocol import scip

pytestmark = pytest.mark.system

UST = scip.UST_10LX
STEPS = UST.amax - UST.amin + 1  # 1081


@pytest.fixture(scope="module")
def messages(tmp_path_factory: pytest.TempPathFactory) -> Path:
    require_ros()
    return generate_messages(tmp_path_factory.mktemp("amrl_msgs"))


@pytest.fixture
def graph(tmp_path: Path, messages: Path) -> Iterator[RosGraph]:
    with ros_graph(tmp_path, messages) as g:
        yield g


@contextlib.contextmanager
def _car(
    directory: Path, world: KinematicWorld, settings: dict[str, str], **wire: Any
) -> Iterator[Car[KinematicWorld]]:
    """The wire around ``world`` and `automata run` on it with the wire's overrides and
    ``settings`` (which win)."""
    with WireThread(lambda: Wire(world, directory, car=BENCH.car, **wire)) as bench:
        overrides = bench.wire.overrides() | settings
        with RuntimeProcess("run", overrides) as proc:
            yield Car(bench, world, proc)


def test_enml_poses_and_urg_scans_drive_the_car_and_a_stalled_enml_stops_it(
    tmp_path: Path, graph: RosGraph
) -> None:
    enml_in, loc_port, lidar_port = free_udp_port(), free_udp_port(), free_udp_port()
    enml = graph.script("enml", "--listen", str(enml_in))
    graph.node("-m", "automata.bridges.enml_loc2", "--port", str(loc_port))
    graph.script("urg_node", "--range", str(MAX_RANGE_MM / 1000))
    urg = graph.node("-m", "automata.bridges.urg_udp", "--port", str(lidar_port))
    world = KinematicWorld(BENCH.car, start_pose())
    settings = {
        "localization.port": str(loc_port),
        "lidar.transport": "udp",
        "lidar.port": str(lidar_port),
    }
    # The wire's poses go to ENML's stand-in, which publishes them; the runtime hears only
    # the bridges.
    with _car(tmp_path, world, settings, localization_port=enml_in) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        d0 = c.world.distance
        c.wait(lambda: c.world.distance >= d0 + 3.0, "3 m driven on ENML's poses")
        c.wait_cruising(CRUISE_SPEED)
        assert "not forwarded" not in urg.output  # urg_node's scans are the runtime's steps
        # ENML freezes (a stalled process: no more poses on the topic).
        mark = c.proc.mark()
        os.kill(enml.proc.pid, signal.SIGSTOP)
        t_stall = c.now_ns()
        try:
            first = c.wait_stopped_after(t_stall, "a brake after ENML stalled", EVENT_TIMEOUT_S)
            peak = max(x.speed for x in c.wire.commands_since(t_stall) if x.t_ns <= first.t_ns)
            took = (first.t_ns - t_stall) / 1e9
            assert took <= stop_deadline(BENCH.supervisor.localization_max_age, peak), took
            c.proc.wait_for_line(r"localization_stale", 5.0, after=mark)
        finally:
            os.kill(enml.proc.pid, signal.SIGCONT)
        t_back = c.now_ns()
        c.wait_moving_after(t_back, "driving again once ENML publishes again")


def _bridge_config(directory: Path, republish: str) -> Path:
    """The car's config as the installer leaves it, with the runtime sharing its scans."""
    data = yaml.safe_load(config.shipped("bench").read_text())
    data["lidar"]["republish"] = republish
    data["route"]["file"] = str((config.shipped("bench").parent / data["route"]["file"]).resolve())
    path = directory / "car.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _walls(x: float, y: float, half: float = 6.0) -> np.ndarray:
    """A square room around (x, y), shifted so no two beams see the same range."""
    x0, y0, x1, y1 = x - half, y - half * 0.7, x + half * 1.3, y + half
    return np.array(
        [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]], dtype=float
    )


def test_the_runtimes_scans_reach_a_scan_subscriber_with_their_geometry(
    tmp_path: Path, graph: RosGraph
) -> None:
    x, y, theta = start_pose()
    world = KinematicWorld(BENCH.car, (x, y, theta), walls=_walls(x, y))
    republish = free_udp_port()
    cfg = _bridge_config(tmp_path, f"127.0.0.1:{republish}")
    listener = graph.script("scan_listener")
    bridge = graph.node("-m", "automata.bridges.lidar", "--config", str(cfg))
    # The car holds still (a deadman is needed and nobody presses it): one pose, one scan.
    settings = {"lidar.republish": f"127.0.0.1:{republish}", "supervisor.require_deadman": "true"}
    with _car(tmp_path, world, settings, joystick=True) as c:
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        bridge.wait_for_line(r"lidar topology .* running udp_scan")
        mark = listener.mark()
        found = listener.wait_for_lines(r"^scan (.*)", 3, EVENT_TIMEOUT_S, after=mark)
        scans = [json.loads(m[1]) for m in found]
        expected = np.rint(np.asarray(world.ranges_mm(), dtype=float)).astype(int)
    assert len(set(expected.tolist())) > 100  # the room's shape, not a constant
    step = 2 * math.pi / UST.ares
    for scan in scans:
        assert scan["frame_id"] == "laser"
        assert len(scan["ranges_mm"]) == STEPS
        assert scan["angle_min"] == pytest.approx((UST.amin - UST.afrt) * step, abs=1e-6)
        assert scan["angle_max"] == pytest.approx((UST.amax - UST.afrt) * step, abs=1e-6)
        assert scan["angle_increment"] == pytest.approx(step, rel=1e-6)
        assert scan["scan_time"] == pytest.approx(60.0 / UST.scan_rpm, rel=1e-6)
        assert scan["range_min"] == pytest.approx(UST.dmin_mm / 1000, rel=1e-6)
        assert scan["range_max"] == pytest.approx(UST.dmax_mm / 1000, rel=1e-6)
        got = np.array(scan["ranges_mm"])
        assert np.abs(got - expected).max() <= 1, "the ranges changed on the way"
    stamps = [s["stamp_ns"] for s in scans]
    assert stamps == sorted(stamps)
    assert len(set(stamps)) == 3


class DatagramSender:
    """Sends one scan datagram every 50 ms to ``port`` from a thread, as the runtime would."""

    def __init__(self, port: int) -> None:
        self.values = np.arange(STEPS, dtype=np.uint32) + 1000
        self.echo = scip.md(UST.amin, UST.amax).decode("ascii").rstrip("\n")
        self.port = port
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            t_ms = 0
            while not self._stop.wait(0.05):
                t_ms += 50  # the sensor's clock goes on, as each scan's stamp says
                s.sendto(scip.encode_scan(self.echo, t_ms, self.values), ("127.0.0.1", self.port))

    def __enter__(self) -> DatagramSender:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def test_a_bridge_started_before_its_master_waits_and_rejoins_a_restarted_one(
    tmp_path: Path, messages: Path
) -> None:
    with ros_graph(tmp_path, messages, master=False) as g:
        port = free_udp_port()
        bridge = g.node("-m", "automata.bridges.udp_scan", "--port", str(port))
        with DatagramSender(port):
            bridge.wait_for_line(r"no ROS master at http://127\.0\.0\.1:\d+ yet: waiting")
            g.start_master()
            bridge.wait_for_line(r"ROS master at .* starting the node")
            listener = g.script("scan_listener")
            first = json.loads(listener.wait_for_line(r"^scan (.*)")[1])
            assert first["ranges_mm"][:3] == [1000, 1001, 1002]
            # The master goes away, and a new one comes up on the same port.
            mark = bridge.mark()
            g.stop_master()
            listener.stop()
            bridge.wait_for_line(r"lost the ROS master at .*; waiting", after=mark)
            g.start_master()
            bridge.wait_for_line(r"a ROS master is back .* restarting the node", after=mark)
            bridge.wait_for_line(r"ROS master at .* starting the node", after=mark)
            listener = g.script("scan_listener")
            again = json.loads(listener.wait_for_line(r"^scan (.*)")[1])
            assert again["ranges_mm"][-1] == 1000 + STEPS - 1
        assert bridge.proc.poll() is None  # the same process throughout (it re-executed)


def test_a_publisher_of_another_type_or_layout_is_refused_once_and_clearly(
    tmp_path: Path, graph: RosGraph, messages: Path
) -> None:
    other = tmp_path / "other_layout"
    other.mkdir()
    # An amrl_msgs whose Pose2Df is float64: the same type name, another layout (md5).
    doubles = {
        "Pose2Df": "float64 x\nfloat64 y\nfloat64 theta\n",
        "Localization2DMsg": "std_msgs/Header header\nPose2Df pose\nstring map\n",
    }
    alt = generate_messages(other, definitions=doubles)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(0.1)
        bridge = graph.node("-m", "automata.bridges.enml_loc2", "--port", str(rx.getsockname()[1]))
        bridge.wait_for_line(r"starting the node")
        graph.script("publisher", "localization", "geometry_msgs.msg", "Pose2D")
        graph.script(
            "publisher",
            "localization",
            "amrl_msgs.msg",
            "Localization2DMsg",
            env={"PYTHONPATH": f"{graph.env['PYTHONPATH'].split(os.pathsep)[0]}:{alt}"},
        )
        wrong_type = (
            r"refusing /localization: its publisher sends geometry_msgs/Pose2D,.*another message"
        )
        bridge.wait_for_line(wrong_type)
        layout = r"refusing /localization: its publisher sends amrl_msgs/Localization2DMsg .*layout"
        bridge.wait_for_line(layout)
        # rospy retries each refused connection (0.5 s, 1 s, 2 s ...): still said once each.
        mark = bridge.mark()
        with pytest.raises(TimeoutError):
            bridge.wait_for_line(r"refusing", 2.5, after=mark)
        assert bridge.count(r"refusing") == 2
        assert bridge.proc.poll() is None
        with pytest.raises(TimeoutError):
            rx.recv(65535)  # nothing was forwarded
