from __future__ import annotations

import math
import socket
from types import SimpleNamespace as NS

import pytest

from automata.bridges.enml_loc2 import Forwarder, to_loc2
from firmware_protocol import localization as loc2


def ros1_msg(x: float, y: float, theta: float, secs=1700000000, nsecs=500000000):
    return NS(
        header=NS(stamp=NS(secs=secs, nsecs=nsecs)), pose=NS(x=x, y=y, theta=theta), map="GDC1"
    )


def ros2_msg(x: float, y: float, theta: float):
    stamp = NS(sec=1700000001, nanosec=250000000)
    return NS(header=NS(stamp=stamp), pose=NS(x=x, y=y, theta=theta), map="GDC1")


@pytest.mark.parametrize("make", [ros1_msg, ros2_msg])
def test_message_becomes_loc2(make) -> None:
    p = loc2.decode(to_loc2(make(1.25, -3.5, 0.75), seq=42))
    assert p.seq == 42
    assert (p.x, p.y, p.theta) == (1.25, -3.5, 0.75)
    assert p.map_name == "GDC1"
    assert p.stamp in (1700000000.5, 1700000001.25)


def test_forwarder_sends_and_rejects_nan() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5)
    fwd = Forwarder(rx.getsockname())
    try:
        fwd.forward(ros1_msg(math.nan, 0.0, 0.0))
        fwd.forward(ros1_msg(1.0, 2.0, 0.5))
        p = loc2.decode(rx.recv(200))
        assert (p.seq, p.x, p.y) == (0, 1.0, 2.0)
        assert (fwd.sent, fwd.rejected) == (1, 1)
    finally:
        fwd.close()
        rx.close()
