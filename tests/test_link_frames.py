"""split_datagram (planner/mavlink/frames.py) against pymavlink's own robust byte-stream parser: the
same messages, BAD_DATA entries and signature verdicts, and the same cut-off tail, for valid frames,
flipped bytes, wrong lengths, garbage, MAVLink 1, bad CRCs, cut datagrams, unknown ids and signed
frames to receivers with and without the key. Seeded, so a failure repeats."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v10 import ardupilotmega as V1_DIALECT
from pymavlink.dialects.v20 import all as DIALECT

from planner.mavlink import signing
from planner.mavlink.clock import FleetClock
from planner.mavlink.frames import split_datagram
from planner.mavlink.signing import SigningKey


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
    """Everything a decoded message carries, every attribute included (the decoder builds messages
    without their constructors)."""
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
        sorted((k, repr(v)) for k, v in vars(m).items() if k != "_header"),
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


def mavlink1_frames(rng: np.random.Generator) -> list[bytes]:
    """MAVLink 1 frames (what an old radio or autopilot sends): no extensions, 8-bit message ids."""
    sender = parser()
    out = []
    for k in range(int(rng.integers(1, 6))):
        msgs = [
            DIALECT.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3),
            DIALECT.MAVLink_sys_status_message(1, 2, 3, 500, 12000, 150, 80, 0, 0, 0, 0, 0, 0),
            DIALECT.MAVLink_named_value_float_message(k, b"GAS", float(k) * 0.5),
            DIALECT.MAVLink_statustext_message(6, b"hello", 0, 0),
        ]
        out.append(bytes(msgs[int(rng.integers(len(msgs)))].pack(sender, force_mavlink1=True)))
        sender.seq = (sender.seq + 1) % 256
    return out


def same_as_pymavlink(data: bytes, make: Callable[[], DIALECT.MAVLink] = parser) -> list[tuple]:
    """Assert ``split_datagram`` gives what pymavlink's parser gives for ``data`` (and counts what it
    counts) on two parsers from ``make``; the messages."""
    ours, theirs = make(), make()
    msgs, used = split_datagram(ours, data)
    got = [summary(m) for m in msgs]
    assert (got, used) == reference(theirs, data), data.hex()
    for name in ("sig_count", "goodsig_count", "badsig_count", "unsigned_count", "reject_count"):
        assert getattr(ours.signing, name) == getattr(theirs.signing, name), name
    assert ours.total_receive_errors == theirs.total_receive_errors
    return got


def v1_parser() -> V1_DIALECT.MAVLink:
    """The parser a link has once pymavlink saw a MAVLink 1 vehicle (``auto_mavlink_version``)."""
    p = V1_DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    p.robust_parsing = True
    return p


def test_mavlink1_frames_match_pymavlinks_parser() -> None:
    """MAVLink 1 frames alone, mixed with MAVLink 2 frames in one datagram, and mutated; read by a
    MAVLink 2 parser and by the MAVLink 1 dialect's."""
    rng = np.random.default_rng(1)
    for trial in range(1000):
        parts = mavlink1_frames(rng)
        if trial % 3 == 1:
            parts += frames(rng)
            rng.shuffle(parts)
        data = b"".join(parts)
        if trial % 2:
            data = mutate(rng, data)
        same_as_pymavlink(data, parser if trial % 4 < 2 else v1_parser)
    got = same_as_pymavlink(b"".join(mavlink1_frames(np.random.default_rng(2))))
    assert got and all(m[0] is not DIALECT.MAVLink_bad_data and m[-1][1] == 0 for m in got)


def test_a_bad_crc_is_bad_data_and_the_next_frame_still_decodes() -> None:
    """Each frame of a datagram with its checksum wrong, in turn, MAVLink 1 and 2."""
    rng = np.random.default_rng(3)
    for parts in (frames(rng), mavlink1_frames(rng), frames(rng), mavlink1_frames(rng)):
        for k in range(len(parts)):
            broken = bytearray(parts[k])
            broken[-1] ^= 0x5A
            got = same_as_pymavlink(b"".join([*parts[:k], bytes(broken), *parts[k + 1 :]]))
            assert len(got) == len(parts)
            assert got[k][0] == "BAD_DATA" and "invalid MAVLink CRC" in got[k][2]
            assert all(m[0] != "BAD_DATA" for j, m in enumerate(got) if j != k)


def test_a_datagram_cut_anywhere_keeps_its_whole_frames() -> None:
    """Several frames in one datagram, cut at every byte: the frames before the cut, the cut-off
    frame left unused."""
    rng = np.random.default_rng(4)
    parts = frames(rng) + mavlink1_frames(rng) + frames(rng)
    data = b"".join(parts)
    ends = np.cumsum([len(p) for p in parts]).tolist()
    for cut in range(len(data) + 1):
        msgs, used = split_datagram(parser(), data[:cut])
        whole = sum(1 for e in ends if e <= cut)
        assert used == (ends[whole - 1] if whole else 0) and len(msgs) == whole, cut
        same_as_pymavlink(data[:cut])


def test_unknown_message_ids_come_back_as_pymavlinks_unknown() -> None:
    """A well-formed frame of an id the dialect does not know, between known ones: MAVLink_unknown,
    as pymavlink returns it, and the frames around it decoded."""
    unknown = next(i for i in range(60000, 1 << 24) if i not in DIALECT.mavlink_map)
    payload = bytes(range(1, 20))
    header = bytes([len(payload), 0, 0, 9, 7, 1]) + unknown.to_bytes(3, "little")
    crc = DIALECT.x25crc(header + payload).crc
    frame = b"\xfd" + header + payload + crc.to_bytes(2, "little")
    rng = np.random.default_rng(5)
    for datagram in (frame, frames(rng)[0] + frame + mavlink1_frames(rng)[0]):
        got = same_as_pymavlink(datagram)
        assert [m for m in got if isinstance(m[0], type) and m[0] is DIALECT.MAVLink_unknown]
    v1_unknown = next(i for i in range(256) if i not in DIALECT.mavlink_map)
    header = bytes([len(payload), 3, 7, 1, v1_unknown])
    crc = DIALECT.x25crc(header + payload).crc
    got = same_as_pymavlink(b"\xfe" + header + payload + crc.to_bytes(2, "little"))
    assert got[0][0] is DIALECT.MAVLink_unknown


def test_signed_frames_against_every_receiver() -> None:
    """Signed frames to a receiver without a key, with the wrong key, with the key (replayed, out
    of order); unsigned frames to a receiver with a key (planner.mavlink.signing's accept list):
    the verdicts and counts are pymavlink's."""
    key, other = SigningKey(bytes(range(32))), SigningKey(bytes(range(1, 33)))
    sender = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    signing.enable(sender, key, link_id=3, wall_s=1.8e9)
    signed = [
        bytes(m.pack(sender))
        for m in (
            DIALECT.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3),
            DIALECT.MAVLink_global_position_int_message(100, 10, 20, 30, 40, 1, 2, 3, 65535),
            DIALECT.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7),
        )
    ]
    plain = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    unsigned = [
        bytes(m.pack(plain))
        for m in (
            DIALECT.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3),
            DIALECT.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7),
        )
    ]

    def keyed(k: SigningKey) -> Callable[[], DIALECT.MAVLink]:
        def make() -> DIALECT.MAVLink:
            p = parser()
            signing.enable(p, k, link_id=0, wall_s=1.8e9)
            return p

        return make

    got = same_as_pymavlink(b"".join(signed))
    assert [m[5] for m in got] == [False] * 3 and all(m[0] != "BAD_DATA" for m in got)
    got = same_as_pymavlink(b"".join(signed), keyed(other))
    assert [m[0] for m in got] == ["BAD_DATA"] * 2 + [DIALECT.MAVLink_radio_status_message]
    got = same_as_pymavlink(b"".join([*signed, signed[0], *reversed(signed)]), keyed(key))
    # the replayed and reordered frames are refused, but RADIO_STATUS is let in unsigned
    assert [m[0] == "BAD_DATA" for m in got] == [False] * 3 + [True, False, True, True]
    assert [m[5] for m in got[:3]] == [True] * 3
    got = same_as_pymavlink(b"".join(unsigned), keyed(key))
    assert [m[0] for m in got] == ["BAD_DATA", DIALECT.MAVLink_radio_status_message]
