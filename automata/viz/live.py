"""The live view: a Foxglove WebSocket server fed like the recorder, never on the control path.

``LiveView`` is a ``Sink`` (``automata.record.steps``). ``put`` only keeps the newest message
of each topic a viewer watches, if the topic's rate limit (``viz.scan_hz``, ``imu_hz``,
``max_hz``, by the put's host time) lets it through: no encoding, no I/O, O(1). ``flush``
encodes what is pending in the recording's schemas and encodings (``automata.record.codec``)
and hands it to the SDK, which queues it per viewer and sends it from its own threads. The
runtime calls ``flush`` once the step's command has been written (``Runtime._control_loop``:
``call_soon`` after the step, and again half a period later, so the IMU's rate is not held to
the step's); the bench and the tests call it by hand.

What does not reach a viewer is counted: a message replaced before a flush sent it
(superseded), one that came sooner than its rate allows (rate-skipped). The SDK holds up to
``viz.backlog`` messages per viewer and drops that viewer's oldest when they do not fit; it
says so only in a log line (``foxglove.websocket.connected_client.send_lossy``, "outbox for
client ADDR full"), throttled to one a 30 s for the whole process and without a count, so
``outbox_full`` counts those lines: episodes, not messages.

The drawn statics (the laser's mount, the car, the route; ``drawn_statics``) are encoded once
and sent again whenever a viewer subscribes to one of them, so a viewer that connects late sees
them too. Read-only: the server offers no capability, so no viewer can publish, set
parameters or call services.
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Final

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener, WebSocketServer

from automata.config import VizConfig
from automata.record import schema
from automata.record.codec import Message, encode, encode_view
from automata.record.errors import MessageTypeError

log = logging.getLogger(__name__)

# What the live view shows: every recording channel but the scan's angle table, which only
# the reader needs (a LaserScan carries its first and last angle, as Foxglove draws it).
CHANNELS: Final = {t: c for t, c in schema.CHANNELS.items() if t != schema.TOPIC_SCAN_GEOMETRY}
STATIC_TOPICS: Final = frozenset(
    {schema.TOPIC_TF_STATIC, schema.TOPIC_SCENE_CAR, schema.TOPIC_SCENE_ROUTE}
)
SERVER_NAME: Final = "automata"
# Where the SDK says a viewer's outbox was full (its oldest messages dropped), and how.
SDK_LOGGER: Final = "foxglove"
OUTBOX_FULL: Final = "outbox for client"
# The SDK's own lines (viewers connecting, leaving, falling behind) reach our log at this level.
SDK_LOG_LEVEL: Final = logging.INFO
# Where the SDK logs a viewer's connection errors: one ERROR line for every message still in
# the outbox of a viewer whose connection broke (up to ``viz.backlog`` of them, each taking
# the GIL from the SDK's thread: ~30 ms of it for 600 lines, while the control loop runs).
# Off: "Registered client" and "Unregistered client" still say who came and went.
SDK_POLLER_LOGGER: Final = "foxglove.websocket.connected_client.poller"

_NEVER: Final = -(2**62)  # a topic's first message is always due
# The SDK's stop waits for every viewer's connection to end, and that of a viewer that does
# not read (its socket full) never does: past this the stop is left to finish in its thread.
STOP_TIMEOUT_S: Final = 1.0


class VizError(Exception):
    """Base of what the live view raises."""


class ViewStartError(VizError, OSError):
    """The server could not listen (the port in use, an address not on this computer)."""


@dataclass(frozen=True, slots=True)
class ViewStats:
    """The view's counters, safe to read from any thread at any time."""

    published: Mapping[str, int]  # per channel: messages handed to the SDK
    superseded: Mapping[str, int]  # per topic: replaced before a flush sent them
    rate_skipped: Mapping[str, int]  # per topic: sooner than the topic's rate allows
    viewers: int  # clients subscribed to at least one channel
    outbox_full: int  # the SDK's "outbox full" lines (episodes, at most one a 30 s)
    invalid: int  # messages whose type did not fit their topic: never sent

    def line(self) -> str:
        """The view's part of the status line."""
        full = f" outbox-full {self.outbox_full}" if self.outbox_full else ""
        bad = f" invalid {self.invalid}" if self.invalid else ""
        return (
            f"viz viewers {self.viewers} sent {sum(self.published.values())} "
            f"superseded {sum(self.superseded.values())} "
            f"rate-skipped {sum(self.rate_skipped.values())}{full}{bad}"
        )


class _Output:
    """One SDK channel a topic's message is drawn on, and how it is encoded there."""

    __slots__ = ("channel", "encode", "name", "published")

    def __init__(
        self, name: str, channel: foxglove.Channel, encoder: Callable[[Message, int], bytes | None]
    ) -> None:
        self.name = name
        self.channel = channel
        self.encode = encoder
        self.published = 0


class _Slot:
    """A topic ``put`` takes: its rate limit, its newest message not yet sent, its outputs."""

    __slots__ = (
        "message",
        "next_due_ns",
        "outputs",
        "period_ns",
        "rate_skipped",
        "superseded",
        "t_ns",
        "topic",
    )

    def __init__(self, topic: str, period_ns: int, outputs: tuple[_Output, ...]) -> None:
        self.topic = topic
        self.period_ns = period_ns
        self.outputs = outputs
        self.next_due_ns = _NEVER
        self.message: Message | None = None
        self.t_ns = 0
        self.superseded = 0
        self.rate_skipped = 0

    def watched(self) -> bool:
        return any(out.channel.has_sinks() for out in self.outputs)


class _Listener(ServerListener):
    """The SDK's callbacks (on its own threads): who watches, and statics to send again."""

    def __init__(self, view: LiveView) -> None:
        self._view = view

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._view._subscribed(client.id, channel.topic, +1)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._view._subscribed(client.id, channel.topic, -1)


class _OutboxFullCounter(logging.Handler):
    """Counts the SDK's log lines that say a viewer's outbox was full."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self._lock_count = threading.Lock()
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().startswith(OUTBOX_FULL):
            with self._lock_count:
                self.count += 1


def rate_hz(cfg: VizConfig, topic: str) -> float:
    """The most messages a second a viewer gets of ``topic``."""
    if topic == schema.TOPIC_SCAN:
        return cfg.scan_hz
    if topic == schema.TOPIC_IMU:
        return cfg.imu_hz
    return cfg.max_hz


class LiveView:
    """The server and its channels; see the module docstring. ``start`` builds one."""

    def __init__(self, cfg: VizConfig, statics: Sequence[tuple[str, Message]] = ()) -> None:
        """Channels and statics only: ``start`` also listens (what a caller wants)."""
        self.cfg = cfg
        self._context = foxglove.Context()  # our own: nothing else in the process logs here
        self._channels = {
            topic: foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
                ),
                message_encoding=spec.message_encoding,
                context=self._context,
            )
            for topic, spec in CHANNELS.items()
        }
        self._slots: dict[str, _Slot] = {}
        for topic, spec in schema.TOPICS.items():
            if topic in STATIC_TOPICS:
                continue
            own = _Output(topic, self._channels[topic], functools.partial(encode, topic))
            views = tuple(
                _Output(v, self._channels[v], functools.partial(encode_view, v)) for v in spec.views
            )
            period = round(1e9 / rate_hz(cfg, topic))
            self._slots[topic] = _Slot(topic, period, (own, *views))
        self._slot_list = tuple(self._slots.values())
        # Statics: encoded once (unknown topics and bad types raise here, a caller's bug).
        self._statics: dict[str, bytes] = {}
        self._static_sent: dict[str, int] = {}
        for topic, message in statics:
            if topic not in STATIC_TOPICS:
                raise ValueError(f"{topic!r} is not a static topic ({', '.join(STATIC_TOPICS)})")
            data = encode(topic, message, 0)
            if data is not None:
                self._statics[topic] = data
        self._resend: queue.SimpleQueue[str] = queue.SimpleQueue()  # from the SDK's threads
        # The subscriptions, changed on the SDK's threads (waited on by ``wait_subscribed``).
        self._lock = threading.Condition()
        self._clients: dict[int, int] = {}  # client id -> channels it subscribes to
        self._subscriptions = 0  # read unlocked by put: one int, a stale value is harmless
        self._latest_ns = 0  # the newest put time: what a static is logged at
        self._invalid = 0
        self._outbox = _OutboxFullCounter()
        self._server: WebSocketServer | None = None
        self._stopped = False
        self._stopper: threading.Thread | None = None

    @classmethod
    def start(cls, cfg: VizConfig, statics: Sequence[tuple[str, Message]] = ()) -> LiveView:
        """A view listening on ``viz.host``:``viz.port`` (0: any free port; see ``port``).

        Raises ViewStartError when the server cannot listen."""
        view = cls(cfg, statics)
        view._listen()
        return view

    def _listen(self) -> None:
        # The SDK's log reaches Python's only once asked, before its first server: then the
        # outbox-full line can be counted (a second call anywhere in the process is a no-op).
        foxglove.set_log_level(SDK_LOG_LEVEL)
        sdk = logging.getLogger(SDK_LOGGER)
        if sdk.getEffectiveLevel() > SDK_LOG_LEVEL:  # a quieter root must not hide the line
            sdk.setLevel(SDK_LOG_LEVEL)
        sdk.addHandler(self._outbox)
        # Before its first line: the SDK remembers a logger's level and then skips it
        # without the GIL.
        logging.getLogger(SDK_POLLER_LOGGER).setLevel(logging.CRITICAL)
        try:
            self._server = foxglove.start_server(
                name=SERVER_NAME,
                host=self.cfg.host,
                port=self.cfg.port,
                capabilities=[],  # read-only: no publishing, parameters or services
                server_listener=_Listener(self),
                context=self._context,
                message_backlog_size=self.cfg.backlog,
            )
        except RuntimeError as e:  # what the SDK raises for its FoxgloveError
            logging.getLogger(SDK_LOGGER).removeHandler(self._outbox)
            raise ViewStartError(
                f"viz.port {self.cfg.port} on viz.host {self.cfg.host}: cannot listen: {e}"
            ) from e

    @property
    def port(self) -> int:
        """The port the server listens on (the one picked when ``viz.port`` is 0)."""
        if self._server is None:
            raise VizError("the live view is not listening")
        return self._server.port

    @property
    def url(self) -> str:
        """What Foxglove's "Open connection", "Foxglove WebSocket" takes."""
        host = self.cfg.host
        return f"ws://{f'[{host}]' if ':' in host else host}:{self.port}"

    # --- the control loop's side: put never blocks, flush runs after the step ---------------

    def put(self, topic: str, t_ns: int, message: Message) -> bool:
        """Keep ``message`` for the next flush; False if no one watches it, it came sooner
        than its topic's rate allows, or the topic is not one ``put`` takes (the statics are
        given at the start). Never blocks, never encodes."""
        if not self._subscriptions:
            return False
        slot = self._slots.get(topic)
        if slot is None or not slot.watched():
            return False
        due = slot.next_due_ns
        if t_ns < due:
            slot.rate_skipped += 1
            return False
        # An absolute schedule while the topic streams (a message a little late does not push
        # every later one back); after a pause the schedule starts again from this one.
        period = slot.period_ns
        slot.next_due_ns = due + period if t_ns - due < period else t_ns + period
        if slot.message is not None:
            slot.superseded += 1
        slot.message = message
        slot.t_ns = t_ns
        self._latest_ns = t_ns
        return True

    def flush(self) -> None:
        """Encode what is pending and hand it to the SDK: the statics a viewer has just
        subscribed to, then each topic's newest message on every channel someone watches."""
        if self._stopped:
            return
        self._send_statics()
        for slot in self._slot_list:
            message = slot.message
            if message is None:
                continue
            slot.message = None
            t_ns = slot.t_ns
            for out in slot.outputs:
                if not out.channel.has_sinks():
                    continue
                try:
                    data = out.encode(message, t_ns)
                except MessageTypeError as e:
                    self._invalid += 1
                    if self._invalid == 1:
                        log.error("viz: message not sent (further ones counted only): %s", e)
                    break
                if data is not None:  # None: nothing to draw (a pose that is not finite)
                    out.channel.log(data, log_time=t_ns)
                    out.published += 1

    def _send_statics(self) -> None:
        while True:
            try:
                topic = self._resend.get_nowait()
            except queue.Empty:
                return
            data = self._statics.get(topic)
            if data is not None:
                self._channels[topic].log(data, log_time=self._latest_ns)
                self._static_sent[topic] = self._static_sent.get(topic, 0) + 1

    # --- the SDK's side ---------------------------------------------------------------------

    def _subscribed(self, client_id: int, topic: str, change: int) -> None:
        with self._lock:
            n = self._clients.get(client_id, 0) + change
            if n > 0:
                self._clients[client_id] = n
            else:
                self._clients.pop(client_id, None)
            self._subscriptions = max(0, self._subscriptions + change)
            self._lock.notify_all()
        if change > 0 and topic in STATIC_TOPICS:
            self._resend.put(topic)

    def wait_subscribed(self, subscriptions: int, timeout: float) -> bool:
        """Block until viewers hold at least ``subscriptions`` subscriptions (a viewer's
        subscribe is taken in by the SDK's threads); False after ``timeout`` seconds."""
        with self._lock:
            return self._lock.wait_for(lambda: self._subscriptions >= subscriptions, timeout)

    # --- what the view says about itself ----------------------------------------------------

    def stats(self) -> ViewStats:
        with self._lock:
            viewers = len(self._clients)
        published = {out.name: out.published for s in self._slot_list for out in s.outputs}
        published |= dict(self._static_sent)
        return ViewStats(
            published=published,
            superseded={s.topic: s.superseded for s in self._slot_list},
            rate_skipped={s.topic: s.rate_skipped for s in self._slot_list},
            viewers=viewers,
            outbox_full=self._outbox.count,
            invalid=self._invalid,
        )

    def line(self) -> str:
        return self.stats().line()

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> bool:
        """Stop sending, then stop the server (viewers are disconnected) and close the
        channels in a thread of its own. True once that is done; False if it took longer
        than ``timeout_s`` (see ``STOP_TIMEOUT_S``; logged): it finishes alone, a daemon
        thread that does not keep the process from exiting. Calling again waits again."""
        if self._stopper is None:
            self._stopped = True
            logging.getLogger(SDK_LOGGER).removeHandler(self._outbox)
            self._stopper = threading.Thread(target=self._shut, name="viz-stop", daemon=True)
            self._stopper.start()
        self._stopper.join(timeout_s)
        if self._stopper.is_alive():
            log.warning(
                "viz: the server did not stop within %g s (a viewer that does not read holds "
                "it); left to finish in its thread",
                timeout_s,
            )
            return False
        return True

    def _shut(self) -> None:
        if self._server is not None:
            self._server.stop()
        for channel in self._channels.values():
            channel.close()
