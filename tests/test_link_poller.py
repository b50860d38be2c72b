"""planner/mavlink/link.py's Poller over real sockets on 127.0.0.1: the links with a datagram waiting
and only those, with every selector the platform has (epoll here, kqueue on macOS, poll and
select everywhere), and a link that is not UDP answered as ``wait_readable`` answers it."""

from __future__ import annotations

import selectors
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import all as DIALECT

from planner.mavlink import link as link_module
from planner.mavlink.link import Link, Poller

SELECTORS = [
    getattr(selectors, name)
    for name in ("EpollSelector", "KqueueSelector", "PollSelector", "SelectSelector")
    if hasattr(selectors, name)
]


def heartbeat() -> bytes:
    return bytes(DIALECT.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3).pack(DIALECT.MAVLink(None, 1, 1)))


def readable_within(poller: Poller, want: set[int], links: list[Link]) -> set[int]:
    """The indices of the links the poller names, polled until it names ``want`` (datagrams on the
    loopback are not delivered at once) or a generous bound passes."""
    got: set[int] = set()
    deadline = time.monotonic() + 10.0
    while got != want and time.monotonic() < deadline:
        got = {links.index(x) for x in poller.readable(0.05)}
    return got


@pytest.fixture
def sender() -> Iterator[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield s
    s.close()


@pytest.mark.parametrize("kind", SELECTORS, ids=lambda k: k.__name__)
def test_the_poller_names_the_links_with_data(
    kind: type[selectors.BaseSelector], sender: socket.socket, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(link_module.selectors, "DefaultSelector", kind)
    links = [Link("udpin:127.0.0.1:0", 255) for _ in range(4)]
    poller = Poller(links)
    try:
        assert isinstance(poller._selector, kind)
        assert poller.readable(0.0) == []
        for k in (1, 3):
            sender.sendto(heartbeat(), links[k].conn.port.getsockname())
        assert readable_within(poller, {1, 3}, links) == {1, 3}
        assert [m.get_type() for m in links[1].receive()] == ["HEARTBEAT"]
        assert readable_within(poller, {3}, links) == {3}
        links[3].receive()
        assert poller.readable(0.0) == []
    finally:
        poller.close()
        for x in links:
            x.close()


def test_a_link_that_is_not_udp_is_always_worth_reading(sender: socket.socket) -> None:
    """pymavlink may hold frames of a TCP link in its own buffer, so the poller cannot judge it by
    its socket: it answers what ``wait_readable`` answers, the TCP link every time."""
    server = socket.create_server(("127.0.0.1", 0))
    udp = Link("udpin:127.0.0.1:0", 255)
    tcp = Link(f"tcp:127.0.0.1:{server.getsockname()[1]}", 255)
    poller = Poller([udp, tcp])
    try:
        assert poller._selector is None
        assert poller.readable(0.0) == [tcp]
        sender.sendto(heartbeat(), udp.conn.port.getsockname())
        assert readable_within(poller, {0, 1}, [udp, tcp]) == {0, 1}
    finally:
        poller.close()
        udp.close()
        tcp.close()
        server.close()


def test_a_burst_a_busy_ground_station_did_not_read_in_time_is_not_lost(sender: socket.socket) -> None:
    """600 frames arrive while nobody reads (a loaded machine keeps the ground station off the core):
    the default 208 KiB socket buffer holds fewer than 300 of them; the link's holds them all."""
    rmem_max = (
        int(Path("/proc/sys/net/core/rmem_max").read_text()) if Path("/proc/sys/net/core").exists() else 0
    )
    if rmem_max < link_module.RECEIVE_BUFFER_BYTES:
        pytest.skip(f"the kernel grants at most {rmem_max} bytes of receive buffer")
    link = Link("udpin:127.0.0.1:0", 255)
    try:
        address = link.conn.port.getsockname()
        mav = DIALECT.MAVLink(None, 1, 1)
        for seq in range(600):
            mav.seq = seq % 256  # pack() leaves the sequence to send(): set it as send() would
            sender.sendto(bytes(DIALECT.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3).pack(mav)), address)
        got: list[str] = []
        deadline = time.monotonic() + 10.0
        while len(got) < 600 and time.monotonic() < deadline:
            got += [m.get_type() for m in link.receive()]
        assert (len(got), set(got), link.sequence_gaps) == (600, {"HEARTBEAT"}, 0)
    finally:
        link.close()
