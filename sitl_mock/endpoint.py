"""The I/O side of one vehicle: its socket, MAVLink framing, fault injection, and the speed-up clock.

Everything protocol-related lives in ``autopilot.py``; this module only moves bytes. All fault
times are simulated seconds, like every other time a test or the planner sees from the mock.
"""

from __future__ import annotations

import heapq
import math
import selectors
import socket
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.mavlink import signing
from planner.mavlink.signing import SigningKey

LinkKind = Literal["udpout", "udpin", "tcpin"]


@dataclass(frozen=True)
class LinkSpec:
    """Where one vehicle's link goes: ``udpout:HOST:PORT``, ``udpin:HOST:PORT`` or ``tcpin:HOST:PORT``."""

    kind: LinkKind
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> LinkSpec:
        parts = text.strip().split(":")
        if len(parts) != 3 or parts[0] not in ("udpout", "udpin", "tcpin"):
            raise ValueError(f"link {text!r}: expected udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT")
        kind, host, port_text = parts
        try:
            port = int(port_text)
        except ValueError:
            raise ValueError(f"link {text!r}: port {port_text!r} is not a number") from None
        if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
            raise ValueError(f"link {text!r}: port {port} is out of range")
        return cls(kind, host or "127.0.0.1", port)  # type: ignore[arg-type]

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


class SimClock:
    """Simulated time: speed-up x wall time, but never ahead of what the simulation has computed.

    ``target()`` is the simulated time the wall clock allows now; the loop computes the world up
    to it in steps and records each with ``reach()``. When the loop cannot keep up (its work budget
    runs out before the target), it calls ``rebase()``: the owed simulated time is given up
    (``slipped_s`` adds it up), the clock restarts from what was computed, and the effective
    speed-up drops instead of the simulation jumping ahead of its physics and telemetry, as
    ArduPilot SITL slows down when the CPU cannot keep up. ``set_speedup()`` changes the rate from
    now on (the governor's decisions) without a jump either way.

    ``achieved_speedup`` is simulated seconds per wall second since the start, ``recent_speedup``
    the same over the last few wall seconds (``mark()`` samples it).
    """

    RECENT_WALL_S = 2.0

    def __init__(self, speedup: float, wall: Callable[[], float] = time.monotonic) -> None:
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError(f"speed-up must be a finite number above 0, got {speedup}")
        self.requested = speedup
        self.speedup = speedup
        """The speed-up the clock runs at now: the requested one, or less once governed."""
        self._wall = wall
        self.started_wall = wall()
        self._wall0 = self.started_wall
        self._sim0 = 0.0
        self.now_s = 0.0
        self.slipped_s = 0.0
        """Simulated time given up because the loop could not compute it in time."""
        self.rebases = 0
        self._marks: deque[tuple[float, float]] = deque([(self.started_wall, 0.0)], maxlen=16)

    def target(self) -> float:
        """The simulated time the wall clock allows now, at the current speed-up."""
        return self._sim0 + (self._wall() - self._wall0) * self.speedup

    def reach(self, sim_s: float) -> None:
        """The world has been computed up to ``sim_s``."""
        self.now_s = max(self.now_s, sim_s)

    def rebase(self) -> float:
        """Give up the simulated time owed beyond what was computed; returns how much."""
        owed = max(0.0, self.target() - self.now_s)
        self.slipped_s += owed
        self.rebases += 1
        self._sim0, self._wall0 = self.now_s, self._wall()
        return owed

    def set_speedup(self, speedup: float) -> None:
        """Run at ``speedup`` from now on; the simulated time owed so far is kept."""
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError(f"speed-up must be a finite number above 0, got {speedup}")
        self._sim0, self._wall0 = self.target(), self._wall()
        self.speedup = speedup

    def freeze(self) -> None:
        """The loop has stopped: wall time stops counting for ``achieved_speedup`` from here."""
        stopped = self._wall()
        self._wall = lambda: stopped

    def wall_delay(self, sim_s: float) -> float:
        return max(0.0, sim_s / self.speedup)

    def mark(self) -> None:
        """Sample (wall, simulated) for ``recent_speedup``, at most a few times a wall second."""
        wall = self._wall()
        if wall - self._marks[-1][0] >= self.RECENT_WALL_S / 8:
            self._marks.append((wall, self.now_s))
            while len(self._marks) > 2 and wall - self._marks[1][0] >= self.RECENT_WALL_S:
                self._marks.popleft()

    @property
    def achieved_speedup(self) -> float:
        """Simulated seconds per wall second since the start (0 before any wall time passed)."""
        wall = self._wall() - self.started_wall
        return self.now_s / wall if wall > 0 else 0.0

    @property
    def recent_speedup(self) -> float:
        """Simulated seconds per wall second over the last ``RECENT_WALL_S`` or so."""
        wall0, sim0 = self._marks[0]
        wall = self._wall() - wall0
        return (self.now_s - sim0) / wall if wall > 0 else 0.0

    @property
    def recent_wall_s(self) -> float:
        """How much wall time ``recent_speedup`` covers."""
        return self._wall() - self._marks[0][0]


@dataclass(frozen=True)
class Faults:
    """Link faults, all off by default; the draws come from the vehicle's own seeded generator."""

    drop_in: float = 0.0
    """Fraction of incoming messages lost."""
    drop_out: float = 0.0
    """Fraction of outgoing messages lost."""
    delay_s: float = 0.0
    """Extra latency each way, simulated seconds."""
    duplicate: float = 0.0
    """Fraction of outgoing messages sent twice."""
    reorder: float = 0.0
    """Fraction of messages, each way, held back ``reorder_s`` longer so later ones overtake them."""
    reorder_s: float = 0.5
    """How long a reordered message is held back, simulated seconds."""

    def __post_init__(self) -> None:
        if self.reorder_s < 0:
            raise ValueError(f"fault reorder_s must be at least 0, got {self.reorder_s}")
        for name in ("drop_in", "drop_out", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"fault {name} must be a fraction in [0, 1], got {getattr(self, name)}")
        if self.delay_s < 0:
            raise ValueError(f"fault delay_s must be at least 0, got {self.delay_s}")


@dataclass
class LinkStats:
    sent: int = 0
    received: int = 0
    dropped_out: int = 0
    dropped_in: int = 0
    duplicated: int = 0
    reordered: int = 0
    bad: int = 0
    """Frames that did not parse, including those refused by signing (also in ``rejected``)."""
    rejected: int = 0
    """Frames refused by signing: unsigned, wrongly signed, or replayed (stale timestamp)."""


class Link:
    """One vehicle's socket and MAVLink 2 framing, with the fault hooks between them and the wire."""

    def __init__(
        self,
        spec: LinkSpec,
        sysid: int,
        compid: int,
        rng: np.random.Generator,
        selector: selectors.BaseSelector | None = None,
    ) -> None:
        self.spec = spec
        self.sysid = sysid
        self.selector = selector
        self.rng = rng
        self.faults = Faults()
        self.cut_until = -1.0
        self.stats = LinkStats()
        self._encoder = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parser = self._new_parser()
        self._delayed: list[tuple[float, int, str, object]] = []
        self._seq = 0
        self.timesync_holds: dict[float, list[float]] = {}
        """Per TIMESYNC request (its ts1 in seconds): the reordering holds of its copies sent, and
        of the answers taken in (a reordered round trip is the link, not the ground station)."""
        self._peer: tuple[str, int] | None = None
        self._client: socket.socket | None = None
        self._listener: socket.socket | None = None
        self.sock: socket.socket
        if spec.kind == "tcpin":
            self._listener = socket.create_server((spec.host, spec.port), reuse_port=False)
            self._listener.setblocking(False)
            self.sock = self._listener
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if spec.kind == "udpin":
                self.sock.bind((spec.host, spec.port))
            else:
                # resolve once, here: a bad host is a start-up error, not a silent send failure later
                try:
                    info = socket.getaddrinfo(spec.host, spec.port, socket.AF_INET, socket.SOCK_DGRAM)
                except socket.gaierror as exc:
                    self.sock.close()
                    raise OSError(f"{spec}: cannot resolve {spec.host!r} ({exc.strerror})") from None
                self.sock.bind(("0.0.0.0", 0))
                self._peer = info[0][4][:2]
            self.sock.setblocking(False)
        if selector is not None:
            selector.register(self.sock, selectors.EVENT_READ, self)

    def _new_parser(self) -> mavlink2.MAVLink:
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        signing.share(parser, self._encoder)  # a new TCP client meets the same key and replay table
        return parser

    def enable_signing(self, key: SigningKey, link_id: int = 1) -> None:
        """ArduPilot with a signing key: sign every frame sent; accept only correctly signed frames
        newer than the last seen from their (link id, system, component) stream, a new stream at most
        a minute older than our own signing clock, and unsigned only RADIO_STATUS and RADIO.

        One signing state for both directions (a frame accepted moves our clock up, as in ArduPilot).
        The clock is the wall clock, not the sped-up simulated one: it stands for GPS time on a real
        vehicle, and a ground station signs with the wall clock.
        """
        signing.enable(self._encoder, key, link_id)
        signing.share(self._parser, self._encoder)

    def setup_signing(self, secret: bytes, initial_timestamp: int) -> None:
        """A SETUP_SIGNING the autopilot accepted, applied as ArduPilot's load_signing_key does: an
        all-zero key with timestamp 0 turns signing off (unsigned frames pass again, nothing sent is
        signed); any other key replaces the current one at once, with the clock set a minute past
        ``initial_timestamp`` (then raised to the wall clock before sending, as always here). The
        replay table is kept, as ArduPilot keeps its signing streams."""
        s = self._encoder.signing
        if initial_timestamp == 0 and not any(secret):
            s.secret_key, s.sign_outgoing, s.allow_unsigned_callback = None, False, None
            return
        s.timestamp = initial_timestamp + 60 * signing.TICKS_PER_S
        self.enable_signing(SigningKey(secret, f"SETUP_SIGNING to vehicle {self.sysid}"), s.link_id or 1)

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]

    def sockets(self) -> list[socket.socket]:
        return [s for s in (self.sock, self._client) if s is not None]

    def close(self) -> None:
        self._drop_client()
        if self.selector is not None:
            self.selector.unregister(self.sock)
        self.sock.close()

    # -------------------------------------------------------------------------------- outgoing
    def send(self, msgs: list[mavlink2.MAVLink_message], now_s: float) -> None:
        f = self.faults
        enc = self._encoder
        if msgs:
            signing.advance(enc)
        for msg in msgs:
            data = msg.pack(enc)
            enc.seq = (enc.seq + 1) % 256  # pack() alone never advances it; MAVLink.send() would
            if f.drop_out and self.rng.random() < f.drop_out:
                self.stats.dropped_out += 1
                continue
            copies = 2 if f.duplicate and self.rng.random() < f.duplicate else 1
            self.stats.duplicated += copies - 1
            holds = []
            for _ in range(copies):
                late = self._held(f)
                holds.append(late)
                if f.delay_s + late > 0:
                    self._queue(now_s + f.delay_s + late, "out", data)
                else:
                    self._write(data, now_s)
            if f.reorder and msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                self._note_hold(msg.ts1 * 1e-9, min(holds))  # the first copy to arrive is answered

    def _note_hold(self, key: float, hold: float) -> None:
        self.timesync_holds.setdefault(key, []).append(hold)
        if len(self.timesync_holds) > 32:
            del self.timesync_holds[next(iter(self.timesync_holds))]

    def reordered_s(self, key: float) -> float:
        """How long reordering held the round trip of the TIMESYNC request ``key`` (its ts1 in
        seconds): the request's least-held copy plus the least-held answer; forgotten once asked."""
        holds = self.timesync_holds.pop(key, [])
        return holds[0] + min(holds[1:], default=0.0) if holds else 0.0

    def _write(self, data: bytes, now_s: float) -> None:
        if now_s < self.cut_until:
            self.stats.dropped_out += 1
            return
        try:
            if self.spec.kind == "tcpin":
                if self._client is not None:
                    self._client.sendall(data)
            elif self._peer is not None:
                self.sock.sendto(data, self._peer)
            else:
                return
            self.stats.sent += 1
        except BlockingIOError:
            self.stats.dropped_out += 1  # the receiver is not keeping up: like a full radio buffer
        except OSError:
            if self._client is not None and self.spec.kind == "tcpin":
                self._drop_client()
            # udpout to a port nobody listens on yet: ICMP refused, like any UDP sender

    def _held(self, f: Faults) -> float:
        """Extra hold for a message picked for reordering (0 for the others)."""
        if f.reorder and self.rng.random() < f.reorder:
            self.stats.reordered += 1
            return f.reorder_s
        return 0.0

    def _queue(self, due: float, direction: str, item: object) -> None:
        self._seq += 1
        heapq.heappush(self._delayed, (due, self._seq, direction, item))

    def release(self, now_s: float) -> list[mavlink2.MAVLink_message]:
        """Send delayed outgoing bytes that are due; return delayed incoming messages that are due."""
        incoming: list[mavlink2.MAVLink_message] = []
        while self._delayed and self._delayed[0][0] <= now_s:
            _, _, direction, item = heapq.heappop(self._delayed)
            if direction == "out":
                self._write(item, now_s)  # type: ignore[arg-type]
            elif now_s >= self.cut_until:
                incoming.append(item)  # type: ignore[arg-type]
        return incoming

    # -------------------------------------------------------------------------------- incoming
    def receive(self, ready: socket.socket, now_s: float) -> Iterator[mavlink2.MAVLink_message]:
        """Read whatever ``ready`` has; yield the messages to hand to the autopilot now.

        Lazily, datagram by datagram: a SETUP_SIGNING handled between two datagrams changes how the
        next one's signature is checked, as in ArduPilot, which parses and handles frame by frame.
        The socket is read at once, so input nobody takes (a killed vehicle's) is still swallowed."""
        return self._parse(self._read(ready), now_s)

    def _parse(self, chunks: list[bytes], now_s: float) -> Iterator[mavlink2.MAVLink_message]:
        f = self.faults
        datagrams = self.spec.kind != "tcpin"
        for chunk in chunks:
            msgs = self._parser.parse_buffer(chunk) or []
            due: list[mavlink2.MAVLink_message] = []
            if datagrams and self._parser.buf_len() > 0:
                # a MAVLink frame never spans UDP datagrams: drop a truncated tail rather than let it
                # swallow the start of the next datagram (pymavlink's parser is a byte stream)
                self.stats.bad += 1
                self._parser.buf = bytearray()
                self._parser.buf_index = 0
                self._parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.stats.bad += 1
                    continue
                if now_s < self.cut_until or (f.drop_in and self.rng.random() < f.drop_in):
                    self.stats.dropped_in += 1
                    continue
                self.stats.received += 1
                late = self._held(f)
                if f.reorder and msg.get_type() == "TIMESYNC" and msg.tc1 != 0:
                    key = msg.ts1 * 1e-9
                    if key in self.timesync_holds:  # an answer to one of this link's requests
                        self._note_hold(key, late)
                if f.delay_s + late > 0:
                    self._queue(now_s + f.delay_s + late, "in", msg)
                else:
                    due.append(msg)
            self.stats.rejected = signing.rejected(self._parser)
            yield from due

    def _read(self, ready: socket.socket) -> list[bytes]:
        chunks: list[bytes] = []
        if ready is self._listener:
            try:
                client, _ = self._listener.accept()
            except BlockingIOError:
                return chunks
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._drop_client()  # one ground station at a time, the newest wins
            self._client = client
            if self.selector is not None:
                self.selector.register(client, selectors.EVENT_READ, self)
            self._parser = self._new_parser()
            return chunks
        while True:
            try:
                if ready is self._client:
                    data = ready.recv(65536)
                    if not data:
                        self._drop_client()
                        break
                else:
                    data, addr = ready.recvfrom(65536)
                    if self.spec.kind == "udpin":
                        self._peer = addr
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                if ready is self._client:
                    self._drop_client()
                break
            chunks.append(data)
        return chunks

    def _drop_client(self) -> None:
        if self._client is not None:
            if self.selector is not None:
                self.selector.unregister(self._client)
            self._client.close()
            self._client = None
