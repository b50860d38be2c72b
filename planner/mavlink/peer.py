"""One vehicle, one address: datagrams from anywhere else on a vehicle's UDP link are dropped and
counted, and replies never go anywhere but the vehicle's address.

pymavlink's ``udpin`` link answers every address it has heard from, so a second sender (a rogue
vehicle claiming the same system id, or a flood of random bytes) would receive our commands.
Here the peer is fixed: for ``udpout`` it is the address we send to; for ``udpin`` it is the
address of the first valid MAVLink message from the expected system id (random bytes never
pass the CRC, so a flood cannot take the link over). MAVLink 2 signing is what stops a sender
that forges valid frames before the vehicle is heard.
"""

from __future__ import annotations

import socket

from pymavlink import mavutil

from planner.mavlink.protocol import Message

MAX_SKIPPED_PER_READ = 256
"""Bound on foreign datagrams skipped by one read, so a flood cannot hold the loop."""


class PeerPin:
    """Filters one pymavlink UDP connection's reads by source address (installed on its ``recv``)."""

    def __init__(self, conn: mavutil.mavudp) -> None:
        self.conn = conn
        self.sysid: int | None = None
        """The vehicle's system id; a udpin link is pinned on its first message from it."""
        self.peer: tuple[str, int] | None = None
        self.last_address: tuple[str, int] | None = None
        self.rejected = 0
        """Datagrams dropped because they came from another address than the vehicle's."""
        self.truncated = 0
        """Partial frames dropped at a datagram's end (a MAVLink frame never spans UDP datagrams)."""
        if not conn.udp_server:
            host, port = conn.destination_addr
            self.peer = (socket.gethostbyname(host), int(port))
        conn.recv = self.recv

    def recv(self, n: int | None = None) -> bytes | str:
        parser = self.conn.mav
        if parser.buf_len() >= parser.expected_length:
            return ""  # the last datagram still holds frames: let the parser take them first
        for _ in range(MAX_SKIPPED_PER_READ):
            try:
                data, address = self.conn.port.recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return ""
            address = address[:2]
            if self.peer is not None and address != self.peer:
                self.rejected += 1
                continue
            self.last_address = address  # not a reply address until pinned (see ``seen``)
            self._drop_partial()
            return data
        return ""

    def datagram(self) -> bytes:
        """The next datagram from the vehicle's address (b"" when none waits), for a reader that
        never leaves bytes in pymavlink's parser (``Link``: ``frames.split_datagram``)."""
        recvfrom, peer = self.conn.port.recvfrom, self.peer
        for _ in range(MAX_SKIPPED_PER_READ):
            try:
                data, address = recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return b""
            address = address[:2]
            if peer is not None and address != peer:
                self.rejected += 1
                continue
            self.last_address = address
            return data
        return b""

    def _drop_partial(self) -> None:
        """Forget the unfinished frame the previous datagram ended with, before parsing the next one.

        pymavlink parses a byte stream: a datagram of garbage that starts like a frame would
        otherwise swallow the start of the vehicle's next, valid datagram.
        """
        parser = self.conn.mav
        pending = parser.buf_len()
        if 0 < pending < parser.expected_length:
            self.truncated += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2

    def seen(self, msg: Message) -> None:
        """A valid message arrived: pin a udpin link to its sender if it is the vehicle."""
        if self.peer is None and self.last_address is not None and msg.get_srcSystem() == self.sysid:
            self.peer = self.last_address
            self.conn.clients = {self.peer}


def pin_peer(conn: object) -> PeerPin | None:
    """A PeerPin on a unicast UDP connection; None for serial, TCP and broadcast links."""
    if isinstance(conn, mavutil.mavudp) and not conn.broadcast:
        return PeerPin(conn)
    return None
