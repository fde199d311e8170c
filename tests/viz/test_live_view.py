"""The live view, watched by a Foxglove WebSocket client: what is advertised, what arrives and
decodes, what the rate limits let through, the statics for a late viewer, a stuck viewer.

The samples are made by hand on a virtual clock and fed to an assembly, which feeds the view
(``Assembly.show``); ``flush`` is called where the runtime would schedule it. Only the socket
is real: every wait on it is for an event (a message, a subscription), with a generous bound.
"""

from __future__ import annotations

import asyncio
import base64
import math
from collections import Counter
from collections.abc import AsyncIterator, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from foxglove_client import FoxgloveClient, Received
from mcap.reader import make_reader

from automata.bench.sim.lidar_sim import BEAM_ANGLES
from automata.config import Config, VizConfig, load, shipped
from automata.control.step import StepInputs
from automata.messages import ImuSample, JoystickState, Odometry, Pose, Scan
from automata.planning.route import Route, load_route
from automata.record import schema
from automata.record.codec import encode
from automata.runtime.assembly import Assembly, RecorderSettings, assemble, drawn_statics
from automata.viz.live import (
    CHANNELS,
    SDK_POLLER_LOGGER,
    STATIC_TOPICS,
    LiveView,
    ViewStartError,
)

T0 = 1_000_000_000
PERIOD_NS = 25_000_000  # the bench's 40 Hz step
IMU_NS = 5_000_000  # 200 Hz
WAIT_S = 20.0  # a real socket between two threads: generous
SECONDS = 3.0  # of samples fed
DATA_TOPICS = set(CHANNELS) - STATIC_TOPICS


@pytest.fixture(scope="module")
def cfg() -> Config:
    """The bench car, collecting on the route: a step that puts every topic there is."""
    bench = load(shipped("bench"))
    return replace(bench, collect=replace(bench.collect, drive="route", seed=1))


@pytest.fixture(scope="module")
def route(cfg: Config) -> Route:
    assert cfg.route.file is not None
    return load_route(cfg.route.file)


def viz(**changes: object) -> VizConfig:
    """A view on any free port, holding all a test feeds for a viewer that reads late."""
    return replace(VizConfig(enabled=True, port=0, backlog=100_000), **changes)  # type: ignore[arg-type]


@pytest.fixture
def view(cfg: Config, route: Route) -> Iterator[LiveView]:
    v = LiveView.start(viz(), drawn_statics(cfg, route))
    yield v
    v.stop()


@pytest.fixture
async def client(view: LiveView) -> AsyncIterator[FoxgloveClient]:
    """A viewer subscribed to every channel, once the view has taken every subscription in."""
    c = await FoxgloveClient.connect(view.url)
    try:
        await c.wait_advertised(CHANNELS)
        await c.subscribe()
        assert await asyncio.to_thread(view.wait_subscribed, len(CHANNELS), WAIT_S)
        yield c
    finally:
        await c.close()


def feed(assembly: Assembly, view: LiveView, route: Route, seconds: float) -> None:
    """``seconds`` of the car's samples at the car's rates, standing at the route's start;
    flushed after every sample (so only the rate limits decide what a viewer gets)."""
    start = route.point_at(0.0)
    ranges = np.full(BEAM_ANGLES.size, 25.0, dtype=np.float32)
    for k in range(round(seconds * 1e9 / PERIOD_NS)):
        now = T0 + k * PERIOD_NS
        for i in range(5):
            t = now - (4 - i) * IMU_NS
            imu = ImuSample(t, t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.01 * i))
            assembly.imu(imu)
            view.flush()
        odom = Odometry(now, 0.5, 2800.0, 16.0, 0)
        pose = Pose(now, now / 1e9, start.x, start.y, start.heading, "backyard", k)
        scan = Scan(now, now // 1_000_000, ranges, BEAM_ANGLES)
        joy = JoystickState(now, (0.0,) * 6, (False,) * 11)
        for topic, sample in (
            (schema.TOPIC_ODOM, odom),
            (schema.TOPIC_POSE, pose),
            (schema.TOPIC_SCAN, scan),
            (schema.TOPIC_JOYSTICK, joy),
        ):
            assembly.record(topic, sample)
        assembly.step(StepInputs(imu=imu, pose=pose, scan=scan, odometry=odom, joystick=joy), now)
        view.flush()


async def receive_all(client: FoxgloveClient, view: LiveView) -> list[Received]:
    """Every message the view has handed to the SDK so far, as the viewer reads them."""
    expected = sum(view.stats().published.values())
    out: list[Received] = []
    async with asyncio.timeout(WAIT_S):
        while len(out) < expected:
            out.append(await client.receive())
    return out


def shown(cfg: Config, view: LiveView) -> Assembly:
    assembly = assemble(cfg, "collect", seed=1)
    assembly.show(view)
    return assembly


async def test_every_channel_is_advertised_in_the_recordings_schema_and_nothing_else(
    view: LiveView,
) -> None:
    async with await FoxgloveClient.connect(view.url) as c:
        await c.wait_advertised(CHANNELS)
    assert set(c.channels) == set(schema.CHANNELS) - {schema.TOPIC_SCAN_GEOMETRY}
    for topic, spec in CHANNELS.items():
        adv = c.channels[topic]
        assert (adv.schema_name, adv.schema_encoding, adv.encoding) == (
            spec.schema_name,
            spec.schema_encoding,
            spec.message_encoding,
        ), topic
        advertised = (
            base64.b64decode(adv.schema) if adv.encoding == "protobuf" else adv.schema.encode()
        )
        assert advertised == spec.schema_data, topic
    assert c.channels[schema.TOPIC_SCAN].schema_name == "foxglove.LaserScan"
    assert c.channels[schema.TOPIC_TF].schema_name == "foxglove.FrameTransform"
    assert c.channels[schema.TOPIC_SCENE_PLAN].schema_name == "foxglove.SceneUpdate"
    # Read-only: no capability (client publish, parameters, services) is offered.
    assert c.server_info["capabilities"] == []


async def test_a_viewer_of_everything_receives_and_decodes_every_topic(
    cfg: Config, route: Route, view: LiveView, client: FoxgloveClient
) -> None:
    assembly = shown(cfg, view)
    feed(assembly, view, route, SECONDS)
    got = await receive_all(client, view)
    by_topic: dict[str, list[Received]] = {}
    for r in got:
        by_topic.setdefault(r.topic, []).append(r)
    assert set(by_topic) == set(CHANNELS)
    assert Counter(r.topic for r in got) == +Counter(view.stats().published)

    scan = by_topic[schema.TOPIC_SCAN][-1]
    assert scan.message.frame_id == "laser"
    assert len(scan.message.ranges) == BEAM_ANGLES.size
    assert scan.message.ranges[0] == pytest.approx(25.0)
    assert scan.message.start_angle == pytest.approx(float(BEAM_ANGLES[0]))
    # The log time is the put time, the message's stamp too: the recording's clocks.
    assert scan.log_time_ns == scan.message.timestamp.ToNanoseconds() >= T0
    tf = by_topic[schema.TOPIC_TF][-1].message
    start = route.point_at(0.0)
    assert (tf.parent_frame_id, tf.child_frame_id) == ("map", "base_link")
    assert (tf.translation.x, tf.translation.y) == pytest.approx((start.x, start.y))
    assert by_topic[schema.TOPIC_POSE_MAP][-1].message.frame_id == "map"
    assert by_topic[schema.TOPIC_TF_STATIC][0].message.child_frame_id == "laser"
    assert by_topic[schema.TOPIC_SCENE_CAR][0].message.entities[0].id == "car"
    assert by_topic[schema.TOPIC_SCENE_ROUTE][0].message.entities[0].frame_id == "map"
    plan = by_topic[schema.TOPIC_SCENE_PLAN][-1].message.entities[0]
    assert plan.frame_id == "base_link"
    assert len(plan.lines) == 2  # u_B's arc and the final command's
    imu = by_topic[schema.TOPIC_IMU][-1].message
    assert imu["accel"] == [0.0, 0.0, -9.81]
    assert by_topic[schema.TOPIC_ODOM][-1].message["erpm"] == 2800.0
    assert by_topic[schema.TOPIC_POSE][-1].message["map_name"] == "backyard"
    assert set(by_topic[schema.TOPIC_JOYSTICK][-1].message) >= {"axes", "buttons"}
    final = by_topic[schema.TOPIC_COMMAND_FINAL][-1].message
    assert math.isfinite(final["speed"])
    assert "curvature" in by_topic[schema.TOPIC_COMMAND_BASELINE][-1].message
    assert "state" in by_topic[schema.TOPIC_SUPERVISOR][-1].message
    assert isinstance(by_topic[schema.TOPIC_COLLECT][-1].message, dict)


async def test_each_topic_arrives_at_no_more_than_its_rate(
    cfg: Config, route: Route, client: FoxgloveClient, view: LiveView
) -> None:
    assembly = shown(cfg, view)
    feed(assembly, view, route, SECONDS)
    counts = Counter(r.topic for r in await receive_all(client, view))
    limits = {schema.TOPIC_SCAN: 10.0, schema.TOPIC_IMU: 50.0}  # the defaults, as configured
    assert view.cfg.scan_hz == limits[schema.TOPIC_SCAN]
    assert view.cfg.imu_hz == limits[schema.TOPIC_IMU]
    for topic in DATA_TOPICS:
        source = schema.TOPIC_POSE if topic in (schema.TOPIC_TF, schema.TOPIC_POSE_MAP) else topic
        hz = limits.get(source, view.cfg.max_hz)
        # Generous below (the first step may have no plan); the limit itself above.
        assert 0.8 * hz * SECONDS - 2 <= counts[topic] <= hz * SECONDS + 1, topic
    stats = view.stats()
    # 200 Hz IMU at 50 Hz: three in four skipped; 40 Hz scans at 10 Hz: three in four too.
    assert stats.rate_skipped[schema.TOPIC_IMU] >= 2.9 * counts[schema.TOPIC_IMU]
    assert stats.rate_skipped[schema.TOPIC_SCAN] >= 2.9 * counts[schema.TOPIC_SCAN]
    assert stats.superseded[schema.TOPIC_IMU] == 0  # flushed after every sample


async def test_a_message_replaced_before_a_flush_is_counted_as_superseded(
    cfg: Config, route: Route, client: FoxgloveClient, view: LiveView
) -> None:
    odom = [Odometry(T0 + k * PERIOD_NS, 0.1 * k, 0.0, 16.0, 0) for k in range(3)]
    for o in odom:  # one odometry per period: each due, none flushed until the last
        assert view.put(schema.TOPIC_ODOM, o.t_host_ns, o)
    view.flush()
    got = await receive_all(client, view)
    odoms = [r for r in got if r.topic == schema.TOPIC_ODOM]
    assert [r.message["speed"] for r in odoms] == [pytest.approx(0.2)]  # the newest only
    assert view.stats().superseded[schema.TOPIC_ODOM] == 2


async def test_nothing_is_kept_for_a_topic_no_one_watches(cfg: Config, route: Route) -> None:
    v = LiveView.start(viz(), drawn_statics(cfg, route))
    try:
        async with await FoxgloveClient.connect(v.url) as c:
            await c.wait_advertised(CHANNELS)
            await c.subscribe([schema.TOPIC_ODOM])
            assert await asyncio.to_thread(v.wait_subscribed, 1, WAIT_S)
            imu = ImuSample(T0, T0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
            assert not v.put(schema.TOPIC_IMU, T0, imu)  # not watched: not even kept
            assert v.put(schema.TOPIC_ODOM, T0, Odometry(T0, 1.0, 0.0, 16.0, 0))
            v.flush()
            r = await asyncio.wait_for(c.receive(), WAIT_S)
            assert r.topic == schema.TOPIC_ODOM
        assert v.stats().published[schema.TOPIC_IMU] == 0
    finally:
        v.stop()


async def test_a_viewer_that_connects_late_gets_the_statics(
    cfg: Config, route: Route, view: LiveView, client: FoxgloveClient
) -> None:
    assembly = shown(cfg, view)
    feed(assembly, view, route, 0.5)
    await receive_all(client, view)  # the first viewer's statics are long sent
    async with await FoxgloveClient.connect(view.url) as late:
        await late.wait_advertised(CHANNELS)
        await late.subscribe(STATIC_TOPICS)
        assert await asyncio.to_thread(view.wait_subscribed, len(CHANNELS) + 3, WAIT_S)
        feed(assembly, view, route, 0.1)  # the runtime flushes after every step
        statics: dict[str, Received] = {}
        async with asyncio.timeout(WAIT_S):
            while statics.keys() != STATIC_TOPICS:
                r = await late.receive()
                statics[r.topic] = r
        assert view.stats().viewers == 2
    assert statics[schema.TOPIC_TF_STATIC].message.parent_frame_id == "base_link"
    assert statics[schema.TOPIC_SCENE_CAR].message.entities[0].id == "car"
    route_line = statics[schema.TOPIC_SCENE_ROUTE].message.entities[0].lines[0]
    assert len(route_line.points) == len(route.points)


def stuck_volume() -> int:
    """Bytes that surely fill every buffer between the view and a viewer that never reads:
    the server's socket at its largest (Linux: tcp_wmem's maximum), then generously what the
    viewer's socket and its websockets reader take before they stop (a 4 kB socket, one read
    of at most 256 kB); twice that."""
    wmem_max = int(Path("/proc/sys/net/ipv4/tcp_wmem").read_text().split()[2])
    return 2 * (wmem_max + (1 << 20))


async def test_a_stuck_viewer_never_blocks_put_and_the_other_viewer_still_receives(
    cfg: Config, route: Route, caplog: pytest.LogCaptureFixture
) -> None:
    """A viewer that subscribes and never reads: its socket fills, then its outbox in the
    SDK (``viz.backlog``), which drops its oldest messages and says so in a log line.
    ``put`` and ``flush`` returned every time; the other viewer then gets every new message,
    one by one. When the stuck one's connection breaks, the SDK's line for each message
    left in its outbox is not logged (``SDK_POLLER_LOGGER``)."""
    v = LiveView.start(viz(backlog=32), drawn_statics(cfg, route))
    arrived = asyncio.Condition()
    good_times: list[int] = []

    async def read_good(c: FoxgloveClient) -> None:
        while True:
            r = await c.receive()
            async with arrived:
                good_times.append(r.log_time_ns)
                arrived.notify_all()

    stuck = await FoxgloveClient.connect(v.url, receive_buffer=4096, max_queue=1)
    good = await FoxgloveClient.connect(v.url)
    reader = None
    ranges = np.full(BEAM_ANGLES.size, 3.0, dtype=np.float32)

    def put_scan(k: int) -> int:
        t = T0 + k * 100_000_000  # each scan due at 10 Hz
        assert v.put(schema.TOPIC_SCAN, t, Scan(t, t // 10**6, ranges, BEAM_ANGLES))
        v.flush()
        return t

    try:
        for c in (stuck, good):
            await c.wait_advertised(CHANNELS)
            await c.subscribe([schema.TOPIC_SCAN])
        assert await asyncio.to_thread(v.wait_subscribed, 2, WAIT_S)
        reader = asyncio.create_task(read_good(good))
        scan_bytes = len(encode(schema.TOPIC_SCAN, Scan(T0, 0, ranges, BEAM_ANGLES)) or b"")
        n = stuck_volume() // scan_bytes + v.cfg.backlog
        async with asyncio.timeout(WAIT_S * 3):
            for k in range(1, n + 1):
                put_scan(k)
                await asyncio.sleep(0)  # let the good viewer read (a yield, not a wait)
            assert v.stats().outbox_full >= 1  # the SDK dropped some of stuck's messages
            for k in range(n + 1, n + 11):  # the good viewer gets each new one
                t = put_scan(k)
                async with arrived:
                    await arrived.wait_for(lambda t=t: bool(good_times) and good_times[-1] == t)
        assert v.stats().published[schema.TOPIC_SCAN] == n + 10
        assert v.stats().viewers == 2
        # The SDK's stop waits for the stuck viewer's connection: the view's does not.
        assert not v.stop(timeout_s=0.5)
        assert "did not stop within 0.5 s" in caplog.text
    finally:
        if reader is not None:
            reader.cancel()
            await asyncio.gather(reader, return_exceptions=True)
        await stuck.abort()  # a close handshake would wait for it to read
        await good.close()
        assert v.stop(timeout_s=WAIT_S)  # once every viewer's connection is done with
    assert "outbox for client" in caplog.text
    assert not [r for r in caplog.records if r.name == SDK_POLLER_LOGGER]


def test_a_port_in_use_is_an_error_naming_it() -> None:
    first = LiveView.start(viz())
    try:
        with pytest.raises(ViewStartError, match=rf"viz\.port {first.port} .*cannot listen"):
            LiveView.start(viz(port=first.port))
    finally:
        first.stop()


def test_unwatched_puts_keep_nothing_and_stop_is_idempotent(tmp_path: Path) -> None:
    v = LiveView.start(viz())
    imu = ImuSample(T0, T0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
    assert not v.put(schema.TOPIC_IMU, T0, imu)
    v.flush()
    assert sum(v.stats().published.values()) == 0
    assert v.stats().line().startswith("viz viewers 0 sent 0")
    v.stop()
    v.stop()
    v.flush()  # a flush scheduled before the stop: nothing happens


def mcap_records(files: list[Path]) -> list[tuple[str, int, int, bytes]]:
    out = []
    for f in files:
        with f.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                out.append((channel.topic, message.log_time, message.publish_time, message.data))
    return out


async def test_a_view_shown_beside_the_recorder_leaves_the_recording_as_it_was(
    cfg: Config, route: Route, tmp_path: Path, view: LiveView, client: FoxgloveClient
) -> None:
    recordings = []
    for name, show in (("alone", False), ("with_view", True)):
        here = replace(cfg, record=replace(cfg.record, directory=tmp_path / name))
        assembly = assemble(here, "collect", seed=1, recording=RecorderSettings())
        if show:
            assembly.show(view)
        feed(assembly, view, route, 1.0)
        assert assembly.recorder is not None
        assembly.recorder.close()
        recordings.append(mcap_records(assembly.recorder.files))
    assert len(recordings[0]) > 500
    assert recordings[0] == recordings[1]
    assert sum(view.stats().published.values()) > 100  # the view was fed meanwhile
