"""One pymavlink connection per vehicle, and polling many of them at once."""

from __future__ import annotations

import contextlib
import select
import selectors
import socket
import time
from collections.abc import Callable, Iterable

from pymavlink import mavutil

from planner.mavlink import signing
from planner.mavlink.frames import split_datagram
from planner.mavlink.peer import pin_peer
from planner.mavlink.protocol import GCS_COMPONENT, Message
from planner.mavlink.signing import SigningKey

MAX_MESSAGES_PER_POLL = 500
"""Bound on what one poll reads from one link, so one flooded link cannot starve the others."""

RECEIVE_BUFFER_BYTES = 1 << 20
"""Asked of the kernel for each vehicle's UDP socket (it grants at most ``net.core.rmem_max``): the
default 208 KiB holds a few hundred datagrams, which a vehicle at a test speed-up fills while a busy
machine keeps the ground station off the core for a fraction of a second; the frames after that are
lost. Memory is used only while the ground station is behind."""


Tap = Callable[[str, int, bytes, float], None]
"""Sees every frame that crossed a link: direction ("in" or "out"), the vehicle's system id, the
frame's exact bytes and the wall time (``time.time()``); the flight log is one."""


class LinkError(RuntimeError):
    """A connection string that cannot be opened; the message says which and why."""


class Link:
    """A vehicle's link: send messages, drain what has arrived. Counts what crossed it.

    With a signing key every frame sent is signed (MAVLink 2 signing, ``link_id`` distinct per
    vehicle link, timestamps rising with the wall clock) and every frame received must be
    correctly signed and newer than the last from its stream; the rest are dropped and counted.
    """

    def __init__(
        self, connection: str, gcs_sysid: int, signing_key: SigningKey | None = None, link_id: int = 1
    ) -> None:
        self.connection = connection
        self.tap: Tap | None = None
        self.sysid = 0
        """The vehicle's system id, as the tap reports it (set with the tap)."""
        try:
            self.conn = mavutil.mavlink_connection(
                connection, source_system=gcs_sysid, source_component=GCS_COMPONENT, autoreconnect=True
            )
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {connection!r}: {exc}") from None
        self.sent = 0
        self.bad = 0
        self.received = 0
        """Frames delivered (after signing and peer checks)."""
        self.sequence_gaps = 0
        """Frames missing between consecutive sequence numbers of one sender: lost on the way. The
        sequence is 8 bits, so a run of lost frames counts modulo 256 (256 lost in a row count 0)."""
        self._last_seq: dict[tuple[int, int], int] = {}
        self.signed = signing_key is not None
        if signing_key is not None:
            signing.enable(self.conn.mav, signing_key, link_id)
        self.peer = pin_peer(self.conn)
        """Drops datagrams from any address but the vehicle's (planner/mavlink/peer.py)."""
        self.udp = isinstance(self.conn, mavutil.mavudp)
        if self.udp:
            with contextlib.suppress(OSError):
                self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)

    @property
    def rejected(self) -> int:
        """Incoming frames refused by signing: unsigned, wrongly signed or replayed (also in ``bad``)."""
        return signing.rejected(self.conn.mav)

    def send(self, msg: Message) -> None:
        try:
            if self.signed:
                signing.advance(self.conn.mav)
            self.conn.mav.send(msg)  # packs with the next sequence number, writes, advances it
            self.sent += 1
        except OSError:
            return  # a udpin link that has not heard its vehicle yet has nowhere to send
        if self.tap is not None:
            self.tap("out", self.sysid, bytes(msg.get_msgbuf()), time.time())

    def relay(self, msg: Message) -> None:
        """Send a message another ground station (an operator's, via ``forward.py``) addressed to
        this vehicle: under that station's system and component id, so the vehicle answers it, but
        with this link's sequence and signature, and logged ("out") like everything sent."""
        mav = self.conn.mav
        own = mav.srcSystem, mav.srcComponent
        mav.srcSystem, mav.srcComponent = msg.get_srcSystem(), msg.get_srcComponent()
        try:
            self.send(msg)
        finally:
            mav.srcSystem, mav.srcComponent = own

    def receive(self) -> list[Message]:
        out: list[Message] = []
        udp = self.udp
        peer, tap, last_seq = self.peer, self.tap, self._last_seq
        for _ in range(MAX_MESSAGES_PER_POLL):
            try:
                got = self._datagram() if udp else self.conn.recv_msg()
            except (OSError, ValueError):
                self.bad += 1
                continue
            if got is None:
                break
            for msg in got if isinstance(got, list) else [got]:
                if msg.get_type() == "BAD_DATA":
                    self.bad += 1
                    continue
                if peer is not None and peer.peer is None:  # pinned: nothing more to learn
                    peer.seen(msg)
                self.received += 1  # _count, inline: it runs for every frame
                header = msg.get_header()
                key = (header.srcSystem, header.srcComponent)
                last = last_seq.get(key)
                if last is not None:
                    self.sequence_gaps += (header.seq - last - 1) % 256
                last_seq[key] = header.seq
                if tap is not None:
                    tap("in", self.sysid, bytes(msg.get_msgbuf()), time.time())
                out.append(msg)
        return out

    def _datagram(self) -> list[Message] | None:
        """The frames of one UDP datagram. A frame never spans datagrams, so a cut-off tail is dropped:
        pymavlink's parser is a byte stream, and the tail would swallow the next datagram's frames
        (fuzzing found a garbage datagram could keep the ground station deaf to a vehicle).
        pymavlink's per-connection bookkeeping (``post_message``) is skipped: nothing here reads it,
        and it was a fifth of the cost of a frame."""
        data = self.conn.recv() if self.peer is None else self.peer.datagram()
        if not data:
            return None
        if self.conn.first_byte:
            self.conn.auto_mavlink_version(data)
        msgs, used = split_datagram(self.conn.mav, data)
        if used < len(data):
            self.bad += 1
        return msgs

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


class Poller:
    """The links of a fleet registered once with the operating system's readiness API (epoll on
    Linux), so that a poll costs in the links that have data rather than in all of them; with any
    link other than UDP, ``wait_readable`` itself."""

    def __init__(self, links: Iterable[Link]) -> None:
        self.links = list(links)
        self._selector: selectors.BaseSelector | None = None
        if all(link.udp and link.fileno() is not None for link in self.links):
            self._selector = selectors.DefaultSelector()
            for link in self.links:
                self._selector.register(link.fileno(), selectors.EVENT_READ, link)

    def readable(self, timeout: float) -> list[Link]:
        """What ``wait_readable(links, timeout)`` returns, in any order."""
        if self._selector is None:
            return wait_readable(self.links, timeout)
        if not self.links:
            return []
        return [key.data for key, _ in self._selector.select(timeout)]

    def close(self) -> None:
        if self._selector is not None:
            self._selector.close()


def wait_readable(links: Iterable[Link], timeout: float) -> list[Link]:
    """Block up to ``timeout`` wall seconds until some link has data; the links worth reading.

    A UDP link is worth reading only when its socket is readable; any other kind (TCP, serial)
    always, since pymavlink may hold frames of an earlier read in its own buffer."""
    links = list(links)
    by_fd = {fd: link for link in links if (fd := link.fileno()) is not None}
    ready = select.select(list(by_fd), [], [], timeout)[0] if by_fd else []
    readable = {by_fd[fd] for fd in ready}
    return [link for link in links if link in readable or not link.udp]
