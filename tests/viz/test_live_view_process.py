"""The live view of the real `automata run` on the mocked car: a viewer gets every channel,
and a port in use leaves the car driving without the view (marked ``system``)."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import socket
import sys
from pathlib import Path

import pytest
from foxglove_client import FoxgloveClient

from automata.bench.wire.bench import READY_LINE, RuntimeProcess
from automata.bench.wire.lap import VIZ_LINE
from automata.record import schema
from automata.viz.live import CHANNELS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "system"))
from wire_scenarios import READY_TIMEOUT_S, car

pytestmark = pytest.mark.system

WAIT_S = 20.0


# What `automata run` on the bench puts: no collector, and no gamepad is plugged in.
RUN_CHANNELS = CHANNELS.keys() - {schema.TOPIC_COLLECT, schema.TOPIC_JOYSTICK}
STATUS_ONE_VIEWER = r"\| viz viewers 1 sent \d+"


async def watch(url: str, proc: RuntimeProcess) -> set[str]:
    """The channels a viewer of everything gets, read until it has each of RUN_CHANNELS;
    connected until the process's status line counts it."""
    async with await FoxgloveClient.connect(url) as viewer:
        await viewer.wait_advertised(CHANNELS)
        await viewer.subscribe()
        seen: set[str] = set()
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(WAIT_S):
                while not seen >= RUN_CHANNELS:
                    seen.add((await viewer.receive()).topic)
        mark = proc.mark()
        await asyncio.to_thread(proc.wait_for_line, STATUS_ONE_VIEWER, WAIT_S, after=mark)
        return seen


def test_a_viewer_of_the_running_car_gets_every_channel(tmp_path: Path) -> None:
    with car(tmp_path / "bench") as c:  # bench.yaml: the view on, any free port
        url = c.proc.wait_for_line(VIZ_LINE, READY_TIMEOUT_S).group("url")
        assert url is not None, c.log_tail()
        c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
        seen = asyncio.run(watch(url, c.proc))
        assert seen >= RUN_CHANNELS, f"missing: {sorted(RUN_CHANNELS - seen)}"
        c.proc.send_signal(signal.SIGTERM)
        assert c.proc.wait() == 0, c.log_tail()


def test_a_port_in_use_leaves_the_car_driving_without_the_view(tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with car(tmp_path / "bench", overrides={"viz.port": str(port)}) as c:
            line = c.proc.wait_for_line(VIZ_LINE, READY_TIMEOUT_S)
            assert line.group("url") is None
            assert f"viz.port {port} " in line.string
            assert " ERROR " in line.string
            c.proc.wait_for_line(READY_LINE, READY_TIMEOUT_S)
            d0 = c.world.distance
            c.wait(lambda: c.world.distance >= d0 + 1.0, "1 m driven without the view")
            c.proc.send_signal(signal.SIGTERM)
            assert c.proc.wait() == 0, c.log_tail()
