"""Cutting a UDP datagram into MAVLink frames and decoding them: what pymavlink's robust parser
returns, for a ground station that reads tens of thousands of frames a second.

pymavlink parses a byte stream one frame per call, buffering and re-slicing as it goes, and its
``decode`` spends much of a frame's cost on generic work: a header ``struct`` call, a CRC object,
per-field Python loops to reorder the payload and trim strings. Its C parser (``mavnative``) was
removed in 2022 (pymavlink PR 728) and never read MAVLink 2. Here frames are cut by their header,
and an unsigned frame of a message without arrays is decoded from a table built once per message
type from pymavlink's own metadata (its ``unpacker``, ``orders``, ``crc_extra``, and its message
class to build the message); anything else (signed frames, arrays, unknown ids, a bad CRC) goes
to the parser's own ``decode``, so errors, signing and the result are pymavlink's.
"""

from __future__ import annotations

import operator
import struct
import sys
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from pymavlink.dialects.v20 import all as _default_dialect

from planner.mavlink.protocol import Message


@dataclass(frozen=True)
class _Layout:
    """How to decode one message type's payload (from pymavlink's class attributes)."""

    cls: type
    crc_extra: bytes
    crc: Callable[[bytes, int], int]
    unpack: Callable[[bytes | bytearray], tuple[Any, ...]]
    size: int
    order: Callable[[tuple[Any, ...]], tuple[Any, ...]] | None
    strings: tuple[int, ...]
    """Positions (after reordering) of the char[] fields: trimmed of trailing NULs, as pymavlink does."""


class _Dialect:
    """One pymavlink dialect module's constants and message tables, looked up once."""

    def __init__(self, module: ModuleType) -> None:
        self.module = module
        self.v1, self.v2 = module.PROTOCOL_MARKER_V1, module.PROTOCOL_MARKER_V2
        self.signed, self.signature_len = module.MAVLINK_IFLAG_SIGNED, module.MAVLINK_SIGNATURE_BLOCK_LEN
        self.v1_len, self.v2_len = module.HEADER_LEN_V1 + 2, module.HEADER_LEN_V2 + 2
        self.bad_data, self.error, self.header = (
            module.MAVLink_bad_data,
            module.MAVError,
            module.MAVLink_header,
        )
        self.crc = None if module.MAVLINK_IGNORE_CRC else getattr(module, "mcrf4xx", None)
        """pymavlink's own CRC-16/MCRF4XX (fastcrc's); None: its pure-Python one, or CRCs ignored,
        and its own decode does every frame."""
        self.layouts: dict[int, _Layout | None] = {}

    def layout(self, msg_id: int) -> _Layout | None:
        """The table for ``msg_id``, or None when pymavlink's own decode must do it."""
        if msg_id in self.layouts:
            return self.layouts[msg_id]
        cls = self.module.mavlink_map.get(msg_id)
        layout = None
        if cls is not None and self.crc is not None and sum(cls.lengths) == len(cls.lengths):
            count = len(cls.orders)
            order = None if list(cls.orders) == list(range(count)) else operator.itemgetter(*cls.orders)
            blank = cls.unpacker.unpack(bytes(cls.unpacker.size))
            if order is not None:
                blank = order(blank)
            strings = tuple(k for k, v in enumerate(blank) if isinstance(v, bytes))
            if count > 1 or order is None:
                unpacker = cls.unpacker
                layout = _Layout(
                    cls,
                    struct.pack("B", cls.crc_extra),
                    self.crc,
                    unpacker.unpack,
                    unpacker.size,
                    order,
                    strings,
                )
        self.layouts[msg_id] = layout
        return layout


_dialects: dict[type, _Dialect] = {}


def _dialect_of(parser: Any) -> _Dialect:
    kind = type(parser)
    d = _dialects.get(kind)
    if d is None:
        d = _dialects[kind] = _Dialect(sys.modules.get(kind.__module__, _default_dialect))
    return d


_UNSEEN = object()


def _decode(parser: Any, d: _Dialect, frame: bytearray, keyless: bool) -> Message:
    if not keyless or frame[0] != d.v2 or frame[2] != 0:
        return parser.decode(frame)
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    layout = d.layouts.get(msg_id, _UNSEEN)
    if layout is _UNSEEN:
        layout = d.layout(msg_id)
    if layout is None:
        return parser.decode(frame)
    crc = frame[-2] | frame[-1] << 8
    if crc != layout.crc(bytes(frame[1:-2]) + layout.crc_extra, 0xFFFF) or frame[1] != len(frame) - 12:
        return parser.decode(frame)  # raises pymavlink's own error
    payload = frame[10:-2]
    size = layout.size
    if len(payload) < size:
        payload.extend(bytes(size - len(payload)))  # MAVLink 2 trims trailing zeros
    elif len(payload) > size:
        payload = payload[:size]
    fields = layout.unpack(payload)
    if layout.order is not None:
        fields = layout.order(fields)
    if layout.strings:
        fields = list(fields)
        for k in layout.strings:
            fields[k] = fields[k].rstrip(b"\x00")
    try:
        m = layout.cls(*fields)
    except Exception:
        return parser.decode(frame)
    m._msgbuf = frame
    m._payload = frame[6:-2]
    m._crc = crc
    m._header = d.header(msg_id, 0, frame[3], frame[1], frame[4], frame[5], frame[6])
    return m


def split_datagram(parser: Any, data: bytes) -> tuple[list[Message], int]:
    """The frames of one datagram as pymavlink's robust parser returns them (a run of bytes that
    starts no frame as one BAD_DATA, a frame that fails to decode as BAD_DATA), and how many bytes
    they used: the rest is a cut-off frame."""
    d = _dialects.get(type(parser)) or _dialect_of(parser)
    v1, v2, signed = d.v1, d.v2, d.signed
    keyless = parser.signing.secret_key is None
    out: list[Message] = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic != v1 and magic != v2:
            j = i + 1
            while j < n and data[j] != v1 and data[j] != v2:
                j += 1
            out.append(d.bad_data(bytearray(data[i:j]), "Bad prefix"))
            parser.total_receive_errors += 1
            i = j
            continue
        if n - i < 3:
            break
        flags = data[i + 2]
        if magic == v2:
            end = i + data[i + 1] + d.v2_len + (d.signature_len if flags & signed else 0)
        else:
            end = i + data[i + 1] + d.v1_len
        if end > n:
            break
        frame = bytearray(data[i:end])
        i = end
        try:
            if magic == v2 and flags & ~signed:  # pymavlink's words, with the length it had reset to
                raise d.error(f"invalid incompat_flags 0x{flags:x} 0x{magic:x} {d.v2_len}")
            out.append(_decode(parser, d, frame, keyless))
        except d.error as reason:
            out.append(d.bad_data(frame, reason.message))
            parser.total_receive_errors += 1
    parser.total_bytes_received += n
    parser.total_packets_received += len(out)
    return out, i
