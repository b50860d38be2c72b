"""The live view: the flight log's JSON channels served over the Foxglove WebSocket protocol.

``FoxgloveSink`` hosts a server of the official ``foxglove-sdk`` (the optional ``live`` extra) and is
handed every message the log writes (``MissionLog``) or a replay reads, with its topic and schema, so
the live view has the log's channels by construction. Only JSON channels are served: the raw MAVLink
frames (encoding ``mavlink2``) are left out, Foxglove cannot decode them and their decoded copies are
served. ``foxglove`` is imported only when a sink is made: the log writer without ``--live`` never
loads it.

Foxglove's WebSocket protocol has no latched topics, so a client that connects mid-mission would wait
for the next generation to see the map: the last message of each ``LATCHED`` topic is sent again when
a client subscribes to it (stamped with the newest time published, so time never runs backwards).
"""

from __future__ import annotations

import importlib.util
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planner.log import records as r
from planner.log.writer import LogError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
"""Foxglove's default for a WebSocket connection."""
LATCHED = frozenset({r.MAP_TOPIC, r.GENERATION_TOPIC, r.RESULT_TOPIC})
LINGER_S = 1.0
"""After the last message, how long the server stays up so that clients' queues drain."""
SERVED_ENCODING = "json"
BACKLOG_MESSAGES = 32768
"""Messages buffered per client before the SDK drops the oldest (its default, 1024, is under a
second of a 10-vehicle mission at speed-up 50: a client held up that long lost generations)."""


class LiveError(LogError):
    """The live view cannot be served: a bad address, a port in use, or foxglove-sdk missing."""


@dataclass(frozen=True)
class LiveAddress:
    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    @property
    def hint(self) -> str:
        return f"live view: {self.url} (Foxglove: Open connection -> Foxglove WebSocket)"


def parse_address(text: str) -> LiveAddress:
    """``PORT``, ``HOST:PORT`` or ``[IPv6]:PORT`` (empty: the defaults); ValueError with what is allowed."""
    allowed = "expected PORT or HOST:PORT with PORT 1 to 65535 (e.g. 8765 or 127.0.0.1:8765)"
    if not text.strip():
        return LiveAddress(DEFAULT_HOST, DEFAULT_PORT)
    host, sep, port_text = text.strip().rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host or (":" in host and not sep) or any(c.isspace() for c in host):
        raise ValueError(f"{text!r}: {allowed}")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{text!r}: {allowed}") from None
    if not 1 <= port <= 65535:
        raise ValueError(f"{text!r}: port {port} out of range; {allowed}")
    return LiveAddress(host, port)


def check_available(address: LiveAddress) -> None:
    """Fail early, before vehicles are started: foxglove-sdk installed, and the port free to listen on
    (the server binds it for real later; a port taken in between is reported then)."""
    try:
        spec = importlib.util.find_spec("foxglove")
    except (ImportError, ValueError):  # ValueError: blocked in sys.modules
        spec = None
    if spec is None:
        raise LiveError(
            "--live needs the Foxglove SDK, which is not installed: pip install 'foxglove-sdk>=0.30' "
            "(or the project's 'live' extra)"
        )
    try:
        infos = socket.getaddrinfo(address.host, address.port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise LiveError(f"--live {address.host}:{address.port}: unknown host ({exc.strerror})") from None
    family, kind, proto, _, where = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the SDK's listener does
        try:
            probe.bind(where)
        except OSError as exc:
            raise LiveError(_bind_message(address, exc.strerror or str(exc))) from None


def _bind_message(address: LiveAddress, reason: str) -> str:
    return (
        f"--live {address.host}:{address.port}: cannot listen there ({reason}); "
        "choose another port, e.g. --live 8766"
    )


class _Subscriptions:
    """The server's listener: which channels clients subscribed to since the sink last looked."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._new: set[int] = set()
        self.any = threading.Event()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._new.add(channel.id)
        self.any.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """Called on every unsubscribe and disconnect (the SDK reports a listener without it)."""

    def take(self) -> set[int]:
        with self._lock:
            new, self._new = self._new, set()
        return new


class FoxgloveSink:
    """One Foxglove WebSocket server and a channel per topic served.

    The server is started (``start``) once the first channels exist: with foxglove-sdk 0.30.3 a client
    that connected as the server's first channel was created was told "unknown channel" when it
    subscribed to it (seen twice with the map; not reproduced in a smaller script)."""

    def __init__(self, address: LiveAddress, name: str = "planner") -> None:
        try:
            import foxglove
        except ImportError:
            check_available(address)  # the one-line message
            raise
        self._foxglove = foxglove
        self.address = address
        self.name = name
        self._context = foxglove.Context()  # its own context: nothing else in the process reaches it
        self._subscriptions = _Subscriptions()
        self._server: Any = None
        self._channels: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._latched: dict[int, tuple[Any, bytes]] = {}
        self._newest_ns = 0
        self.published = 0
        self.closed = False

    def start(self) -> None:
        """Listen; a LiveError in one line when the address cannot be listened on."""
        try:
            self._server = self._foxglove.start_server(
                name=self.name,
                host=self.address.host,
                port=self.address.port,
                context=self._context,
                server_listener=self._subscriptions,
                message_backlog_size=BACKLOG_MESSAGES,
            )
        except RuntimeError as exc:
            reason = str(exc).removeprefix("FoxgloveError: ").removeprefix("Failed to bind port: ")
            raise LiveError(_bind_message(self.address, reason)) from None

    def declare(self, topic: str, schema_name: str, schema_data: bytes, encoding: str) -> Any | None:
        """The channel for ``topic`` (advertised to clients), None for a topic not served."""
        channel = self._channels.get(topic)
        if channel is not None or topic in self._skipped:
            return channel
        if encoding != SERVED_ENCODING:
            self._skipped.add(topic)
            return None
        schema = self._foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema_data)
        channel = self._foxglove.Channel(
            topic, schema=schema, message_encoding=encoding, context=self._context
        )
        self._channels[topic] = channel
        return channel

    def publish(
        self, topic: str, schema_name: str, schema_data: bytes, encoding: str, data: bytes, log_ns: int
    ) -> None:
        if self.closed:
            return
        channel = self._channels.get(topic) or self.declare(topic, schema_name, schema_data, encoding)
        if channel is None:
            return
        self._newest_ns = max(self._newest_ns, log_ns)
        try:
            self._resend_latched()
            channel.log(data, log_time=log_ns)
        except Exception as exc:  # the SDK's errors are its own; the log must go on without the view
            self.closed = True
            print(f"planner: warning: the live view stopped ({exc}); the log goes on", file=sys.stderr)
            return
        self.published += 1
        if topic in LATCHED:
            self._latched[channel.id()] = (channel, data)

    def _resend_latched(self) -> None:
        for channel_id in self._subscriptions.take():
            latched = self._latched.get(channel_id)
            if latched is not None:
                latched[0].log(latched[1], log_time=self._newest_ns)

    def wait_for_subscriber(self, timeout_s: float | None = None) -> bool:
        """Until a client has subscribed to any channel (replay: nothing is sent into the void)."""
        return self._subscriptions.any.wait(timeout_s)

    def close(self, linger_s: float = LINGER_S) -> None:
        """Stop the server, after ``linger_s`` for the clients' queues to drain when any subscribed."""
        if self.closed:
            return
        self.closed = True
        if self._server is None:
            return
        end = time.monotonic() + (linger_s if self._subscriptions.any.is_set() else 0.0)
        while True:
            self._resend_latched()  # e.g. the result, subscribed to after it was published
            if time.monotonic() >= end:
                break
            time.sleep(0.05)  # the SDK has no flush: its per-client queues go out on their own threads
        self._server.stop()


SETTLE_S = 1.0
"""Replay: after a client's first subscription, the time its other panels get to subscribe too (the
Foxglove app subscribes panel by panel) before the first message is sent."""


def publish_log(
    path: Path,
    sink: FoxgloveSink,
    rate: float = 1.0,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    print_hint: Callable[[], None] = lambda: None,
) -> int:
    """``planner replay --live``: every served channel of the log is advertised, and once a client has
    subscribed, the log's messages are published in log-time order at ``rate`` times the log's own
    time; returns how many were published. A truncated log is published up to where it is readable."""
    from mcap.records import Message

    from planner.log.pacing import paced
    from planner.log.reader import LogStream

    channels = _channels(path)
    for topic, encoding, schema_name, schema_data in channels.values():
        sink.declare(topic, schema_name, schema_data, encoding)
    sink.start()
    print_hint()
    while not sink.wait_for_subscriber(0.5):  # a bounded wait in a loop, so that Ctrl-C gets through
        pass
    sleep(SETTLE_S)

    def served(record: object) -> bool:
        if not isinstance(record, Message):
            return False
        channel = channels.get(record.channel_id)
        return channel is not None and channel[1] == SERVED_ENCODING

    count = 0
    messages = (r for r in LogStream(path) if served(r))
    for record in paced(messages, lambda r: r.log_time, rate, clock, sleep):
        channel = channels[record.channel_id]
        topic, encoding, schema_name, schema_data = channel
        sink.publish(topic, schema_name, schema_data, encoding, bytes(record.data), record.log_time)
        count += 1
    return count


def _channels(path: Path) -> dict[int, tuple[str, str, str, bytes]]:
    """channel id -> (topic, encoding, schema name, schema data): from the summary of a complete log,
    from a pass over the records of a truncated one."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from planner.log.reader import LogStream

    summary = None
    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, struct.error):
        summary = None
    if summary is not None:
        schemas, channels = summary.schemas, summary.channels
    else:
        stream = LogStream(path)
        for _ in stream:
            pass
        schemas, channels = stream.schemas, stream.channels
    out = {}
    for cid, c in channels.items():
        schema = schemas.get(c.schema_id)
        name, data = ("", b"") if schema is None else (schema.name, bytes(schema.data))
        out[cid] = (c.topic, c.message_encoding, name, data)
    return out
