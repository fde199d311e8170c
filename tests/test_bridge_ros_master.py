"""The bridges' hold on a ROS 1 master, on what each poll saw (no ROS, no clock)."""

from __future__ import annotations

import threading
import xmlrpc.server

from automata.bridges.ros_master import Change, MasterWatch, master_pid, wait


def test_waits_once_then_connects() -> None:
    m = MasterWatch()
    assert [m.observe(None), m.observe(None), m.observe(None)] == [Change.WAITING, None, None]
    assert m.observe(41) is Change.CONNECTED
    assert m.observe(41) is None
    assert m.pid == 41


def test_a_lost_master_is_said_once_and_its_return_rejoins() -> None:
    m = MasterWatch()
    assert m.observe(7) is Change.CONNECTED
    assert [m.observe(None), m.observe(None)] == [Change.LOST, None]
    # Back with the same pid (a master restarted inside a container) is still a new master.
    assert m.observe(7) is Change.REJOIN
    assert m.observe(7) is None


def test_a_master_replaced_between_two_polls_rejoins() -> None:
    m = MasterWatch()
    m.observe(7)
    assert m.observe(8) is Change.REJOIN
    assert m.pid == 8
    assert m.observe(8) is None


def test_wait_returns_the_watch_that_saw_the_master() -> None:
    answers = iter([None, None, 99])
    machine = wait("n", "http://127.0.0.1:1", poll=lambda uri: next(answers))
    assert machine is not None
    assert machine.pid == 99


def test_wait_gives_up_when_told() -> None:
    assert wait("n", "http://127.0.0.1:1", stopping=lambda: True, poll=lambda uri: None) is None


def test_master_pid_asks_the_xmlrpc_api_and_none_when_nothing_answers() -> None:
    server = xmlrpc.server.SimpleXMLRPCServer(
        ("127.0.0.1", 0), logRequests=False, requestHandler=xmlrpc.server.SimpleXMLRPCRequestHandler
    )
    server.register_function(lambda caller: [1, "", 4242], "getPid")
    port = server.server_address[1]
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        assert master_pid(f"http://127.0.0.1:{port}") == 4242
    finally:
        server.shutdown()
        server.server_close()
        thread.join()
    assert master_pid(f"http://127.0.0.1:{port}") is None
