"""A finished log's summary section, streamed: what the indexed read of a few channels needs.

The ``mcap`` library's ``get_summary()`` parses every chunk index into a dict of one message-index
offset per channel in the chunk, in pure Python: with 50 vehicles (some 180 channels a chunk) that was
most of a replay's time, and with 200 vehicles (hundreds of channels a chunk, tens of thousands of
chunks) hundreds of MB held at once. Here the summary is read one record at a time, its CRC checked
on the way; schemas, channels, statistics and the attachment and metadata indexes are parsed by the
library's record classes, and each chunk index keeps only the message-index offsets of the wanted
channels, picked out of its offset map with one numpy view (the map is an array of fixed-size
entries), then dropped.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from typing import IO

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import AttachmentIndex, Channel, Chunk, MetadataIndex, Schema, Statistics

from planner.log.writer import LogError

_HEAD = struct.Struct("<BQ")
_FOOTER_FIELDS = 1 + 8 + 8 + 8  # opcode, length, summary_start, summary_offset_start: under the CRC
_OFFSET_ENTRY = np.dtype([("channel", "<u2"), ("offset", "<u8")])
_CHUNK_INDEX_FIXED = 8 + 8 + 8 + 8 + 4  # start and end time, chunk offset and length, map length
_CHUNK_INDEX_TAIL = 8 + 4 + 8 + 8  # message index length, compression (empty), sizes


class SummaryUnusable(Exception):
    """The summary cannot be trusted or parsed: read the log front to back instead."""


@dataclass(frozen=True)
class IndexedChunk:
    """A chunk holding wanted messages: where it starts, and its message indexes for those channels."""

    start: int
    message_indexes: tuple[tuple[int, int], ...]
    """(channel id, file offset of the channel's message index record after the chunk)."""


@dataclass
class LogIndex:
    """What a finished log's summary section says, the chunk indexes cut down to the wanted channels."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    attachments: list[AttachmentIndex] = field(default_factory=list)
    metadata: list[MetadataIndex] = field(default_factory=list)
    chunks: list[IndexedChunk] = field(default_factory=list)
    """Every chunk holding a wanted channel, in file order (every chunk with ``all_chunks``)."""
    chunk_count: int = 0


def read_index(
    f: IO[bytes],
    summary_start: int,
    footer_start: int,
    summary_crc: int,
    topics: tuple[str, ...],
    all_chunks: bool = False,
) -> LogIndex:
    """Stream the summary from ``summary_start`` to the footer; raise ``SummaryUnusable`` if its CRC
    (when it has one) fails, a record does not parse, or a chunk index comes before the channels."""
    index = LogIndex()
    wanted: np.ndarray | None = None
    crc = 0
    f.seek(summary_start)
    at = summary_start
    while at < footer_start:
        head = f.read(_HEAD.size)
        if len(head) < _HEAD.size:
            raise SummaryUnusable("the summary section is cut short")
        opcode, length = _HEAD.unpack(head)
        if at + _HEAD.size + length > footer_start:
            raise SummaryUnusable("a summary record runs past the footer")
        body = f.read(length)
        crc = zlib.crc32(body, zlib.crc32(head, crc))
        at += _HEAD.size + length
        try:
            if opcode == Opcode.CHUNK_INDEX:
                if wanted is None:  # a lookup table: is channel id i wanted
                    wanted = np.zeros(1 << 16, dtype=bool)
                    wanted[[cid for cid, c in index.channels.items() if c.topic in topics]] = True
                index.chunk_count += 1
                chunk = _chunk_with(body, wanted, all_chunks)
                if chunk is not None:
                    index.chunks.append(chunk)
            elif opcode == Opcode.CHANNEL:
                if wanted is not None:
                    raise SummaryUnusable("a channel after the chunk indexes")
                channel = Channel.read(_stream(body))
                index.channels[channel.id] = channel
            elif opcode == Opcode.SCHEMA:
                schema = Schema.read(_stream(body))
                index.schemas[schema.id] = schema
            elif opcode == Opcode.STATISTICS:
                index.statistics = Statistics.read(_stream(body))
            elif opcode == Opcode.ATTACHMENT_INDEX:
                index.attachments.append(AttachmentIndex.read(_stream(body)))
            elif opcode == Opcode.METADATA_INDEX:
                index.metadata.append(MetadataIndex.read(_stream(body)))
        except (struct.error, ValueError, UnicodeDecodeError, IndexError) as exc:
            raise SummaryUnusable(f"a summary record does not parse ({type(exc).__name__})") from None
    if summary_crc:
        crc = zlib.crc32(f.read(_FOOTER_FIELDS), crc)
        if crc != summary_crc:
            raise SummaryUnusable("the summary section fails its CRC check")
    return index


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _chunk_with(body: bytes, wanted: np.ndarray, all_chunks: bool) -> IndexedChunk | None:
    """The chunk of one chunk-index record if it holds a wanted channel (or ``all_chunks``)."""
    start, _, map_length = struct.unpack_from("<QQI", body, 16)
    if not map_length:  # no message indexes: which channels it holds is unknown without reading it
        raise SummaryUnusable("a chunk index without message indexes")
    if map_length % _OFFSET_ENTRY.itemsize or _CHUNK_INDEX_FIXED + map_length + _CHUNK_INDEX_TAIL > len(body):
        raise ValueError("chunk index offset map")
    offsets = np.frombuffer(body, _OFFSET_ENTRY, map_length // _OFFSET_ENTRY.itemsize, _CHUNK_INDEX_FIXED)
    hits = offsets[wanted[offsets["channel"]]]
    if not len(hits) and not all_chunks:
        return None
    return IndexedChunk(int(start), tuple((int(c), int(o)) for c, o in hits.tolist()))


def chunk_bytes(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed, its CRC checked (when it has one)."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression:
        raise LogError(f"unsupported chunk compression {chunk.compression!r}")
    else:
        data = chunk.data
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogError("chunk CRC mismatch")
    return data
