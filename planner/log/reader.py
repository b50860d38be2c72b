"""Reading a flight log, complete or cut short.

A log whose process was killed has no summary, no indexes and perhaps half a chunk at its end, so
the log is read front to back with the ``mcap`` library's ``StreamReader`` (records in file order,
chunks decompressed as they come) and the first record that cannot be read marks the truncation:
everything before it is kept.
"""

from __future__ import annotations

import io
import json
import struct
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

from planner.log import records as r
from planner.log.writer import LogError

MAGIC = b"\x89MCAP0\r\n"


class LogStream:
    """The data records of one log in file order; after iterating, ``truncated`` and ``problem`` say
    whether (and where) it ended early, and ``indexed`` whether it has a summary section."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            with self.path.open("rb") as f:
                magic = f.read(len(MAGIC))
        except FileNotFoundError:
            raise LogError(f"{self.path}: no such log file") from None
        except IsADirectoryError:
            raise LogError(f"{self.path}: is a directory, not a log file") from None
        except OSError as exc:
            raise LogError(f"{self.path}: cannot read ({exc.strerror or exc})") from None
        if magic != MAGIC:
            cut = len(magic) < len(MAGIC) and MAGIC.startswith(magic)
            raise LogError(
                f"{self.path}: {'truncated within its first bytes' if cut else 'not an MCAP file'}"
            )
        self.size = self.path.stat().st_size
        self.truncated = False
        self.problem = ""
        self.indexed = False
        self.data_end = False
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}

    def __iter__(self) -> Iterator[McapRecord]:
        with self.path.open("rb") as f:
            reader = StreamReader(f, validate_crcs=True)
            records = reader.records
            good = len(MAGIC)
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception as exc:  # a cut-off record: EndOfFile, a bad chunk, a CRC mismatch ...
                    self.truncated = True
                    where = f"readable up to byte {good} of {self.size}"
                    self.problem = (
                        f"truncated {where} ({type(exc).__name__}{': ' + str(exc) if str(exc) else ''})"
                    )
                    return
                good = f.tell()
                if isinstance(record, DataEnd):
                    self.data_end = True
                elif isinstance(record, Footer):
                    self.indexed = record.summary_start != 0
                    return
                if self.data_end:
                    continue  # the summary section repeats schemas and channels: not data
                if isinstance(record, Schema):
                    self.schemas[record.id] = record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                yield record


@dataclass(frozen=True)
class ChannelCount:
    topic: str
    encoding: str
    schema: str
    messages: int
    bytes: int
    """Payload bytes (-1 when read through the summary, which does not count them)."""


@dataclass(frozen=True)
class LogContents:
    """What replay needs from a log, read in one pass."""

    path: Path
    library: str
    mission_text: str | None
    run: r.RunInfo | None
    parameters: dict[str, str]
    channels: tuple[ChannelCount, ...]
    generations: tuple[r.GenerationRecord, ...]
    events: tuple[str, ...]
    result: dict[str, Any] | None
    start_ns: int | None
    end_ns: int | None
    truncated: bool
    problem: str
    indexed: bool
    message_count: int
    frames: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict, repr=False)
    """Raw frames per topic as (MCAP sequence, bytes), only when asked for (``keep_frames``)."""

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


PLANNER_TOPICS = (r.GENERATION_TOPIC, r.EVENT_TOPIC, r.RESULT_TOPIC)


def read_log(path: str | Path, keep_frames: bool = False) -> LogContents:
    """Read everything replay uses; a truncated log gives what it holds, with ``truncated`` set.

    A complete log is read through its indexes: only the planner's own records are decoded, the
    MAVLink frames are counted from the summary's statistics (tens of times faster than reading every
    record). A truncated one, or one whose frames are wanted, is read front to back.
    """
    stream = LogStream(path)
    if not keep_frames:
        indexed = _read_indexed(stream.path)
        if indexed is not None:
            return indexed
    library = ""
    mission_text: str | None = None
    run: r.RunInfo | None = None
    parameters: dict[str, str] = {}
    counts: Counter[int] = Counter()
    sizes: Counter[int] = Counter()
    generations: list[r.GenerationRecord] = []
    events: list[str] = []
    result: dict[str, Any] | None = None
    frames: dict[str, list[tuple[int, bytes]]] = {}
    start = end = None
    total = 0
    for record in stream:
        if isinstance(record, Message):
            total += 1
            counts[record.channel_id] += 1
            sizes[record.channel_id] += len(record.data)
            start = record.log_time if start is None else min(start, record.log_time)
            end = record.log_time if end is None else max(end, record.log_time)
            channel = stream.channels.get(record.channel_id)
            if channel is None:
                continue
            topic = channel.topic
            if topic == r.GENERATION_TOPIC:
                generations.append(r.GenerationRecord.from_json(json.loads(record.data)))
            elif topic == r.EVENT_TOPIC:
                events.append(json.loads(record.data)["text"])
            elif topic == r.RESULT_TOPIC:
                result = json.loads(record.data)
            elif keep_frames and channel.message_encoding == r.FRAME_ENCODING:
                frames.setdefault(topic, []).append((record.sequence, bytes(record.data)))
        elif isinstance(record, Header):
            library = record.library
        elif isinstance(record, Attachment) and record.name == r.MISSION_ATTACHMENT:
            mission_text = record.data.decode("utf-8", errors="replace")
        elif isinstance(record, Metadata):
            if record.name == r.RUN_METADATA:
                try:
                    run = r.RunInfo.from_metadata(record.metadata)
                except (KeyError, ValueError):
                    run = None
            elif record.name == r.PARAMETERS_METADATA:
                parameters = dict(record.metadata)
    channels = []
    for cid, channel in sorted(stream.channels.items()):
        schema = stream.schemas.get(channel.schema_id)
        channels.append(
            ChannelCount(
                channel.topic,
                channel.message_encoding,
                schema.name if schema else "",
                counts[cid],
                sizes[cid],
            )
        )
    return LogContents(
        path=stream.path,
        library=library,
        mission_text=mission_text,
        run=run,
        parameters=parameters,
        channels=tuple(channels),
        generations=tuple(generations),
        events=tuple(events),
        result=result,
        start_ns=start,
        end_ns=end,
        truncated=stream.truncated or not stream.indexed,
        problem=stream.problem
        or ("" if stream.indexed else "no summary section (the writer never finished)"),
        indexed=stream.indexed,
        message_count=total,
        frames=frames,
    )


def _read_indexed(path: Path) -> LogContents | None:
    """The fast path for a complete log; None when it has no usable summary (read it linearly then)."""
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None or not summary.chunk_indexes:
                return None
            library = reader.get_header().library
            attachments = {a.name: a.data for a in reader.iter_attachments()}
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            wanted = {cid: c.topic for cid, c in summary.channels.items() if c.topic in PLANNER_TOPICS}
            found: list[tuple[int, int, str, bytes]] = []
            for chunk_index in summary.chunk_indexes:
                offsets = [
                    chunk_index.message_index_offsets[c]
                    for c in wanted
                    if c in chunk_index.message_index_offsets
                ]
                if not offsets:
                    continue
                f.seek(chunk_index.chunk_start_offset + 1 + 8)
                data = _chunk_bytes(Chunk.read(ReadDataStream(f)))
                for offset in offsets:
                    f.seek(offset)
                    head = ReadDataStream(f)
                    head.read1(), head.read8()
                    for _, at in MessageIndex.read(head).records:
                        length = struct.unpack_from("<Q", data, at + 1)[0]
                        message = Message.read(
                            ReadDataStream(io.BytesIO(data[at + 9 : at + 9 + length])), length
                        )
                        found.append(
                            (chunk_index.chunk_start_offset, at, wanted[message.channel_id], message.data)
                        )
    except Exception:  # any damage the summary does not show: the linear reader says what it is
        return None
    found.sort()
    generations, events, result = [], [], None
    for _, _, topic, payload in found:
        if topic == r.GENERATION_TOPIC:
            generations.append(r.GenerationRecord.from_json(json.loads(payload)))
        elif topic == r.EVENT_TOPIC:
            events.append(json.loads(payload)["text"])
        else:
            result = json.loads(payload)
    stats = summary.statistics
    channels = tuple(
        ChannelCount(
            c.topic,
            c.message_encoding,
            summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "",
            stats.channel_message_counts.get(cid, 0),
            -1,
        )
        for cid, c in sorted(summary.channels.items())
    )
    mission = attachments.get(r.MISSION_ATTACHMENT)
    run = None
    if r.RUN_METADATA in metadata:
        try:
            run = r.RunInfo.from_metadata(metadata[r.RUN_METADATA])
        except (KeyError, ValueError):
            run = None
    return LogContents(
        path=path,
        library=library,
        mission_text=None if mission is None else mission.decode("utf-8", errors="replace"),
        run=run,
        parameters=metadata.get(r.PARAMETERS_METADATA, {}),
        channels=channels,
        generations=tuple(generations),
        events=tuple(events),
        result=result,
        start_ns=stats.message_start_time if stats.message_count else None,
        end_ns=stats.message_end_time if stats.message_count else None,
        truncated=False,
        problem="",
        indexed=True,
        message_count=stats.message_count,
    )


def _chunk_bytes(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == "lz4":
        return lz4.frame.decompress(chunk.data)
    if chunk.compression:
        raise LogError(f"unsupported chunk compression {chunk.compression!r}")
    return chunk.data


@dataclass(frozen=True)
class Frame:
    """One logged MAVLink frame: when the ground station sent or received it, on which link."""

    log_ns: int
    sysid: int
    direction: str
    sequence: int
    data: bytes


def iter_frames(path: str | Path, directions: tuple[str, ...] = r.DIRECTIONS) -> Iterator[Frame]:
    """The raw frames in file order (the log's time order), from a complete or truncated log."""
    stream = LogStream(path)
    for record in stream:
        if isinstance(record, Message):
            channel = stream.channels.get(record.channel_id)
            link = None if channel is None else r.parse_frame_topic(channel.topic)
            if link is not None and link[1] in directions:
                yield Frame(record.log_time, link[0], link[1], record.sequence, bytes(record.data))
