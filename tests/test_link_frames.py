"""split_datagram (planner/mavlink/link.py) against pymavlink's own robust byte-stream parser: the
same messages, BAD_DATA entries and signature verdicts, and the same cut-off tail, for valid frames,
flipped bytes, wrong lengths, garbage and signed frames. Seeded, so a failure repeats."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import all as DIALECT

from planner.mavlink.clock import FleetClock
from planner.mavlink.frames import split_datagram


def parser(key: bytes | None = None) -> DIALECT.MAVLink:
    p = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    p.robust_parsing = True
    if key is not None:
        p.signing.secret_key = key
        p.signing.link_id = 3
    return p


def frames(rng: np.random.Generator, key: bytes | None = None) -> list[bytes]:
    sender = parser()
    if key is not None:
        sender.signing.secret_key, sender.signing.sign_outgoing = key, True
        sender.signing.timestamp = 10**9
    out = []
    for k in range(int(rng.integers(1, 6))):
        msgs = [
            DIALECT.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3),
            DIALECT.MAVLink_global_position_int_message(k * 100, 10, 20, 30, 40, 1, 2, 3, 65535),
            DIALECT.MAVLink_named_value_float_message(k, b"GAS", float(k) * 0.5),
            DIALECT.MAVLink_statustext_message(6, b"hello", 0, 0),
        ]
        out.append(bytes(msgs[int(rng.integers(len(msgs)))].pack(sender)))
        sender.seq = (sender.seq + 1) % 256
    return out


def mutate(rng: np.random.Generator, data: bytes) -> bytes:
    b = bytearray(data)
    what = int(rng.integers(5))
    if what == 0 and b:
        b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
    elif what == 1 and b:
        b = b[: int(rng.integers(len(b)))]
    elif what == 2:
        at = int(rng.integers(len(b) + 1))
        b[at:at] = rng.integers(0, 256, int(rng.integers(1, 20))).astype(np.uint8).tobytes()
    elif what == 3:
        b = bytearray(rng.integers(0, 256, int(rng.integers(1, 60))).astype(np.uint8).tobytes())
    return bytes(b)


def raw_frame(rng: np.random.Generator, msg_id: int) -> bytes:
    """An unsigned MAVLink 2 frame of ``msg_id`` with a random payload (random length: MAVLink 2
    trims trailing zeros, so a short payload is valid), its CRC right."""
    cls = DIALECT.mavlink_map[msg_id]
    payload = rng.integers(0, 256, int(rng.integers(1, cls.unpacker.size + 1))).astype(np.uint8).tobytes()
    header = bytes([len(payload), 0, 0, int(rng.integers(256)), 7, 1]) + msg_id.to_bytes(3, "little")
    crc = DIALECT.x25crc(header + payload + bytes([cls.crc_extra])).crc
    return b"\xfd" + header + payload + crc.to_bytes(2, "little")


def summary(m: DIALECT.MAVLink_message) -> tuple:
    """Everything a decoded message carries."""
    if m.get_type() == "BAD_DATA":
        return ("BAD_DATA", bytes(m.get_msgbuf()), m.reason)
    h = m.get_header()
    return (
        type(m),
        str(m.to_dict()),
        bytes(m.get_msgbuf()),
        None if m.get_payload() is None else bytes(m.get_payload()),
        m.get_crc(),
        m.get_signed(),
        m.get_link_id(),
        m.get_fieldnames(),
        (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem, h.srcComponent),
    )


def reference(p: DIALECT.MAVLink, data: bytes) -> tuple[list[tuple], int]:
    msgs = p.parse_buffer(data) or []
    left = p.buf_len()
    return [summary(m) for m in msgs], len(data) - left


def test_split_datagram_matches_pymavlinks_parser() -> None:
    rng = np.random.default_rng(18)
    key = bytes(range(32))
    for trial in range(3000):
        signed = trial % 3 == 0
        data = b"".join(frames(rng, key if signed else None))
        if trial % 2:
            data = mutate(rng, data)
        ours, theirs = parser(key if signed else None), parser(key if signed else None)
        msgs, used = split_datagram(ours, data)
        assert ([summary(m) for m in msgs], used) == reference(theirs, data), (trial, data.hex())
        assert ours.signing.goodsig_count == theirs.signing.goodsig_count
        assert ours.signing.reject_count == theirs.signing.reject_count


def test_a_mark_table_measures_each_vehicle_from_its_own_mark() -> None:
    """The marks shared by vehicles noted together are kept once; each vehicle still measures from
    the note that last included it, and a vehicle never noted is not reported."""
    clock = FleetClock([1, 2, 3, 4])
    table = clock.table()
    for s in (1, 2, 3, 4):
        clock.report(s, 0.0, 0.0)
    for t in (1.0, 2.0, 3.0):
        for s in (1, 2, 3, 4):
            clock.report(s, t, t)
        table.note([1, 2] if t < 3.0 else [1])
    for s in (1, 2, 3, 4):
        clock.report(s, 5.0, 5.0)
    assert table.moved([1, 2, 3, 4]) == {1: 2.0, 2: 3.0}
    table.note([3])
    assert table.moved([1, 2, 3, 4]) == {1: 2.0, 2: 3.0, 3: 0.0}


def test_every_message_type_decodes_as_pymavlink_decodes_it() -> None:
    """Random payloads of every message type the dialect knows (arrays, strings, extensions, short
    payloads), intact and with one bit flipped."""
    rng = np.random.default_rng(250)
    for msg_id in sorted(DIALECT.mavlink_map):
        for _ in range(4):
            data = raw_frame(rng, msg_id)
            for datagram in (data, mutate(rng, data)):
                msgs, used = split_datagram(parser(), datagram)
                assert ([summary(m) for m in msgs], used) == reference(parser(), datagram), msg_id
