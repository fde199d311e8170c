"""A real ROS 1 graph for the bridges' system tests: Debian's master, message types as catkin
would generate them, and nodes run as a user runs them.

- ``require_ros()``: skips (or, under CI, fails) when Debian's ROS 1 is not installed; the
  reason is the command that installs it.
- ``RosGraph``: ``rosmaster --core`` (the master ``roscore`` runs) on a free loopback port,
  with its own ``ROS_HOME`` and log directory; ``node(...)`` starts ``/usr/bin/python3 ARGS``
  in that graph's environment with the worktree and the generated messages on
  ``PYTHONPATH``; ``stop_master`` / ``start_master`` take the master away and bring it back
  on the same port. Everything it started is stopped and reaped on ``close``.
- ``generate_messages``: amrl_msgs (``Localization2DMsg``, ``AckermannCurvatureDriveMsg``,
  ``Pose2Df``) from their .msg definitions by genpy's ``genmsg_py.py``, into a directory.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import pytest

from automata.bridges.ros_master import master_pid

ROS_PYTHON = Path("/usr/bin/python3")  # Debian's, where python3-rospy installs
GENMSG_PY = Path("/usr/lib/genpy/genmsg_py.py")
APT_PACKAGES = (
    "ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs python3-genpy "
    "python3-rosbag python3-numpy"
)
INSTALL = f"apt-get install -y {APT_PACKAGES}"
WORKTREE = Path(__file__).resolve().parents[2]
NODES = Path(__file__).resolve().parent / "ros_nodes"
LOCALHOST = "127.0.0.1"

# A master starts in under a second; this bounds one that cannot (a loaded 2-core box).
MASTER_START_TIMEOUT_S = 15.0
# rosmaster tells no one it is up: its XML-RPC port is asked this often until it answers.
MASTER_POLL_S = 0.05
# rospy's shutdown joins its threads; a node still there after this is hung, and killed.
NODE_STOP_TIMEOUT_S = 5.0
# A node's imports (rospy, numpy, automata) and registration, on a loaded box.
NODE_START_TIMEOUT_S = 20.0

# The message definitions of ut-amrl/amrl_msgs (and std_msgs/Header, which genpy needs to
# compute the MD5s; Debian ships std_msgs' Python but not its .msg files).
AMRL_MSGS: Mapping[str, str] = {
    "Pose2Df": "float32 x\nfloat32 y\nfloat32 theta\n",
    "Localization2DMsg": "std_msgs/Header header\nPose2Df pose\nstring map\n",
    "AckermannCurvatureDriveMsg": "std_msgs/Header header\nfloat32 velocity\nfloat32 curvature\n",
}
STD_HEADER = "uint32 seq\ntime stamp\nstring frame_id\n"


def ros_missing() -> str | None:
    """Why this machine cannot run a ROS 1 graph, or None."""
    if shutil.which("rosmaster") is None:
        return "no rosmaster on PATH"
    if not ROS_PYTHON.exists() or not GENMSG_PY.exists():
        return f"no {ROS_PYTHON} or {GENMSG_PY}"
    probe = "import rospy, rosgraph, genpy, sensor_msgs.msg, geometry_msgs.msg, numpy, yaml"
    done = subprocess.run(
        [str(ROS_PYTHON), "-c", probe], capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        return f"{ROS_PYTHON} cannot import ROS 1: {done.stderr.strip().splitlines()[-1:]}"
    return None


def require_ros() -> None:
    reason = ros_missing()
    if reason is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI must run the ROS bridge tests: {reason}; .ci/run installs: {INSTALL}")
    pytest.skip(f"ROS 1 is not installed ({reason}): {INSTALL}")


def generate_messages(
    out: Path, package: str = "amrl_msgs", definitions: Mapping[str, str] = AMRL_MSGS
) -> Path:
    """``package``'s Python message module under ``out`` (as catkin's genpy step makes it);
    ``out``, for ``PYTHONPATH``."""
    src = out / "msg_src"
    (src / package).mkdir(parents=True)
    (src / "std_msgs").mkdir()
    (src / "std_msgs" / "Header.msg").write_text(STD_HEADER)
    files = []
    for name, text in definitions.items():
        path = src / package / f"{name}.msg"
        path.write_text(text)
        files.append(str(path))
    target = out / package / "msg"
    common = [str(ROS_PYTHON), str(GENMSG_PY), "-p", package, "-o", str(target)]
    include = [f"-I{package}:{src / package}", f"-Istd_msgs:{src / 'std_msgs'}"]
    subprocess.run([*common, *include, *files], check=True, capture_output=True)
    subprocess.run([*common, "--initpy"], check=True, capture_output=True)
    (out / package / "__init__.py").write_text("")
    return out


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOCALHOST, 0))
        return int(s.getsockname()[1])


class Node:
    """One process of the graph, its output (stdout and stderr) kept line by line."""

    def __init__(self, argv: Sequence[str], env: Mapping[str, str]) -> None:
        self.argv = list(argv)
        self.lines: deque[str] = deque(maxlen=5000)
        self._seen = 0  # lines ever read (``lines`` forgets the oldest)
        self._changed = threading.Condition()
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=dict(env),
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._seen += 1
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def count(self, pattern: str) -> int:
        regex = re.compile(pattern)
        return sum(1 for line in list(self.lines) if regex.search(line))

    def wait_for_line(
        self, pattern: str, timeout: float = NODE_START_TIMEOUT_S, *, after: int = 0
    ) -> re.Match[str]:
        """The first line from ``after`` on that ``pattern`` searches; TimeoutError (with
        the output) after ``timeout`` or once the node has exited without one."""
        return self.wait_for_lines(pattern, 1, timeout, after=after)[0]

    def wait_for_lines(
        self, pattern: str, count: int, timeout: float = NODE_START_TIMEOUT_S, *, after: int = 0
    ) -> list[re.Match[str]]:
        """The first ``count`` lines from ``after`` on that ``pattern`` searches."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                first_kept = self._seen - len(self.lines)
                found = []
                for line in list(self.lines)[max(0, after - first_kept) :]:
                    match = regex.search(line)
                    if match is not None:
                        found.append(match)
                        if len(found) == count:
                            return found
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self._reader.is_alive():
                    why = "exited" if not self._reader.is_alive() else f"nothing in {timeout:g} s"
                    raise TimeoutError(
                        f"{self.argv[1:3]}: no line matching {pattern!r} ({why}):\n{self.output}"
                    )
                self._changed.wait(remaining)

    def mark(self) -> int:
        """A position in the output, for ``wait_for_line(after=...)``."""
        with self._changed:
            return self._seen

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # what Ctrl-C or roslaunch sends a node
            try:
                self.proc.wait(NODE_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(NODE_STOP_TIMEOUT_S)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        return self.proc.returncode


class RosGraph:
    """A master on a free loopback port and the nodes started in its environment."""

    def __init__(self, directory: Path, messages: Path) -> None:
        self.port = free_tcp_port()
        self.uri = f"http://{LOCALHOST}:{self.port}"
        home = directory / "ros_home"
        home.mkdir(parents=True, exist_ok=True)
        python_path = os.pathsep.join([str(WORKTREE), str(messages)])
        self.env = {
            "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
            "HOME": str(home),
            "ROS_MASTER_URI": self.uri,
            "ROS_HOME": str(home),
            "ROS_LOG_DIR": str(home / "log"),
            "ROS_IP": LOCALHOST,
            "PYTHONPATH": python_path,
            "PYTHONUNBUFFERED": "1",
        }
        self.master: Node | None = None
        self.nodes: list[Node] = []

    def start_master(self) -> None:
        self.master = Node(["rosmaster", "--core", "-p", str(self.port), "-w", "3"], self.env)
        deadline = time.monotonic() + MASTER_START_TIMEOUT_S
        while master_pid(self.uri) is None:
            if self.master.proc.poll() is not None or time.monotonic() > deadline:
                raise TimeoutError(f"rosmaster did not start:\n{self.master.output}")
            time.sleep(MASTER_POLL_S)

    def stop_master(self) -> None:
        if self.master is not None:
            self.master.stop()
            self.master = None

    def node(self, *args: str, env: Mapping[str, str] | None = None) -> Node:
        """``/usr/bin/python3 ARGS`` in this graph (``env`` added)."""
        node = Node([str(ROS_PYTHON), *args], self.env | dict(env or {}))
        self.nodes.append(node)
        return node

    def script(self, name: str, *args: str, env: Mapping[str, str] | None = None) -> Node:
        """One of the stand-in nodes of tests/system/ros_nodes."""
        return self.node(str(NODES / f"{name}.py"), *args, env=env)

    def close(self) -> None:
        # All at once: each rospy node takes a moment to shut down, and none needs another.
        for node in self.nodes:
            if node.proc.poll() is None:
                node.proc.send_signal(signal.SIGINT)
        for node in reversed(self.nodes):
            node.stop()
        self.stop_master()


@contextlib.contextmanager
def ros_graph(directory: Path, messages: Path, *, master: bool = True) -> Iterator[RosGraph]:
    graph = RosGraph(directory, messages)
    try:
        if master:
            graph.start_master()
        yield graph
    finally:
        graph.close()
