"""Reading a flight log, complete or cut short.

A log whose process was killed has no summary, no indexes and perhaps half a chunk at its end, so
the log is read front to back with the ``mcap`` library's ``StreamReader`` (records in file order,
chunks decompressed as they come) and the first record that cannot be read marks the truncation:
everything before it is kept. A record cut off by the end of the file is a truncation (a killed
writer); one that fails its CRC or does not decode inside the file is damage (a bad disk, a bad
copy): both say where, and the commands report what was read before it and exit 3.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections import Counter
from collections.abc import Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
)
from mcap.stream_reader import CRCValidationError, StreamReader

from planner.log import records as r
from planner.log.generations import GenerationLog, loads, message_at
from planner.log.index import chunk_bytes, read_index
from planner.log.writer import LogError

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc


class LogIncomplete(LogError):
    """A command did what it could with a truncated or damaged log; the message says what was read."""


class LogStream:
    """The data records of one log in file order; after iterating, ``truncated`` and ``problem`` say
    whether (and where) it ended early, ``damaged`` whether that was corruption inside the file rather
    than its end, and ``indexed`` whether it has a usable summary section."""

    def __init__(self, path: str | Path, resync: bool = False) -> None:
        self.path = Path(path)
        self.resync = resync
        """After damage, go on at the next chunk that passes its CRC (``log recover``) instead of stopping."""
        self.skipped: list[tuple[int, int]] = []
        """Byte ranges passed over to resynchronise (only with ``resync``)."""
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
        self.damaged = False
        self.problem = ""
        self.indexed = False
        self.data_end = False
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}

    def __iter__(self) -> Iterator[McapRecord]:
        with self.path.open("rb") as f:
            start: int | None = 0
            while start is not None:
                start = yield from self._records(f, start)

    def _records(self, f: Any, start: int) -> Generator[McapRecord, None, int | None]:
        """Records from ``start`` (0: the file's magic) to the end, the footer or the first damage;
        returns where to go on after damage when ``resync`` is set and a good chunk follows."""
        f.seek(start)
        # no record is larger than the file: a damaged length field must not allocate gigabytes
        reader = StreamReader(f, skip_magic=start > 0, validate_crcs=True, record_size_limit=self.size)
        records = reader.records
        good = start or len(MAGIC)
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # EndOfFile, a bad chunk, a CRC mismatch, an unknown record ...
                cut = isinstance(exc, EndOfFile | RecordLengthLimitExceeded) or self._runs_past_end(f, good)
                reason = _ENDED if good == self.size else _CUT if cut else _damage(exc)
                self.fail(reason, damaged=not cut, at=good)
                after = _next_good_chunk(f, good + 1, self.size) if self.resync and not cut else None
                if after is not None:
                    self.skipped.append((good, after))
                return after
            at, good = good, f.tell()
            if isinstance(record, DataEnd):
                self.data_end = True
                f.seek(at)
                if struct.unpack("<BQ", f.read(9)) != (0x0F, 4):  # a length the library read past
                    self.damaged = True
                    self.problem = "the data section's end record is damaged (every record was read)"
                f.seek(good)
            elif isinstance(record, Footer):
                if not self.data_end:  # an unknown opcode is skipped: a damaged Data End looks like one
                    self.damaged = True
                    self.problem = "the data section has no end record (every record was read)"
                self.indexed = record.summary_start != 0 and not self.damaged
                if self.indexed and not _summary_crc_ok(f, record, good):
                    self.damaged, self.indexed = True, False
                    self.problem = (
                        "the summary section fails its CRC check (every record was read front to back)"
                    )
                f.seek(good)
                tail = f.read()
                if tail != MAGIC:
                    cut = len(tail) < len(MAGIC) and MAGIC.startswith(tail)
                    self.truncated, self.indexed = cut, False
                    self.damaged = self.damaged or not cut
                    what = "is cut short" if cut else "is damaged"
                    self.problem = f"the closing magic after the footer {what} (every record was read)"
                return None
            if self.data_end:
                continue  # the summary section repeats schemas and channels: not data
            if isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            yield record
        return None

    def _runs_past_end(self, f: Any, at: int) -> bool:
        f.seek(at)
        head = f.read(9)
        return len(head) < 9 or at + 9 + struct.unpack("<BQ", head)[1] > self.size

    def fail(self, reason: str, damaged: bool, at: int | None = None) -> None:
        """Stop here (at byte ``at`` when known): nothing after it is read."""
        self.truncated = True
        self.damaged = self.damaged or damaged
        where = "" if at is None else f"readable up to byte {at} of {self.size}: "
        self.problem = f"{where}{reason}"


def _next_good_chunk(f: Any, at: int, size: int) -> int | None:
    """The offset of the next chunk record after ``at`` whose length fits and whose CRC holds."""
    f.seek(at)
    rest = f.read()
    i = rest.find(b"\x06")
    while i >= 0:
        head = rest[i + 1 : i + 9]
        if len(head) == 8 and i + 9 + struct.unpack("<Q", head)[0] <= len(rest):
            try:
                length = struct.unpack("<Q", head)[0]
                chunk = Chunk.read(ReadDataStream(io.BytesIO(rest[i + 9 : i + 9 + length])))
                if chunk.uncompressed_crc:  # without a CRC a match could be chance
                    chunk_bytes(chunk)
                    return at + i
            except Exception:  # not a chunk after all: keep looking
                pass
        i = rest.find(b"\x06", i + 1)
    return None


_ENDED = "the file ends there, before its summary section (the writer never finished)"
_CUT = "the record there runs past the end of the file (cut short, or its length field is damaged)"


def _damage(exc: Exception) -> str:
    """What a read error means, in words (the mcap library's exceptions name the record type)."""
    if isinstance(exc, CRCValidationError):
        record = exc.record
        what = "the data section" if isinstance(record, DataEnd) else f"a {type(record).__name__.lower()}"
        return f"{what} fails its CRC check"
    if isinstance(exc, zstandard.ZstdError) or (isinstance(exc, RuntimeError) and "LZ4" in str(exc)):
        return "a chunk does not decompress"
    detail = f": {exc}" if str(exc) else ""
    return f"a record does not parse ({type(exc).__name__}{detail})"


def _summary_crc_ok(f: Any, footer: Footer, footer_end: int) -> bool:
    """The footer's CRC of the summary section (the indexes the fast path trusts), when it has one."""
    end = footer_end - 4
    if footer.summary_crc == 0:
        return True
    if not len(MAGIC) <= footer.summary_start <= end:
        return False
    here = f.tell()
    f.seek(footer.summary_start)
    crc = zlib.crc32(f.read(end - footer.summary_start))
    f.seek(here)
    return crc == footer.summary_crc


def _data_crc_ok(f: Any, summary_start: int) -> bool | None:
    """The Data End record's CRC of every byte before it (what the linear reader checks too); None
    when the writer wrote none (then every chunk's own CRC is checked instead)."""
    end = summary_start - (1 + 8 + 4)
    if end < len(MAGIC):
        return False
    f.seek(end)
    opcode, length, expected = struct.unpack("<BQI", f.read(13))
    if opcode != 0x0F or length != 4:
        return False
    if expected == 0:
        return None
    f.seek(0)
    crc, left = 0, end
    while left > 0:
        block = f.read(min(left, 1 << 20))
        if not block:
            return False
        crc, left = zlib.crc32(block, crc), left - len(block)
    return crc == expected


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
    """What replay needs from a log: its records, and where its generation records are."""

    path: Path
    library: str
    mission_text: str | None
    run: r.RunInfo | None
    parameters: dict[str, str]
    channels: tuple[ChannelCount, ...]
    generations: Sequence[r.GenerationRecord]
    """A ``GenerationLog`` (decoded from the file when used) from the indexes, a tuple otherwise."""
    events: tuple[str, ...]
    result: dict[str, Any] | None
    start_ns: int | None
    end_ns: int | None
    truncated: bool
    problem: str
    indexed: bool
    message_count: int
    frames: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict, repr=False)
    damaged: bool = False
    """``truncated`` by corruption inside the file (a CRC mismatch, a record that does not decode)."""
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
            try:
                if topic == r.GENERATION_TOPIC:
                    generations.append(r.GenerationRecord.from_json(loads(record.data)))
                elif topic == r.EVENT_TOPIC:
                    events.append(json.loads(record.data)["text"])
                elif topic == r.RESULT_TOPIC:
                    result = json.loads(record.data)
            except (ValueError, KeyError, TypeError, IndexError) as exc:  # a CRC-less chunk's bad bytes
                stream.fail(f"a {topic} record does not decode ({type(exc).__name__})", True)
                break
            if keep_frames and channel.message_encoding == r.FRAME_ENCODING:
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
        damaged=stream.damaged,
        problem=stream.problem
        or ("" if stream.indexed else "no summary section (the writer never finished)"),
        indexed=stream.indexed,
        message_count=total,
        frames=frames,
    )


def _read_indexed(path: Path) -> LogContents | None:
    """The fast path for a complete log; None when it has no usable summary (read it linearly then).

    Every byte is still checked (the data section's CRC, the summary's CRC as it is streamed, each
    chunk's own CRC when it is decompressed), but only the chunks holding the planner's own topics are
    decompressed and only their messages decoded; the MAVLink frames are counted from the statistics.
    """
    try:
        with path.open("rb") as f:
            size = path.stat().st_size
            footer_start = size - len(MAGIC) - _FOOTER_BYTES
            if footer_start < len(MAGIC):
                return None
            f.seek(footer_start)
            tail = f.read(_FOOTER_BYTES + len(MAGIC))
            if tail[_FOOTER_BYTES:] != MAGIC:
                return None
            opcode, _, start, _, crc = struct.unpack("<BQQQI", tail[:_FOOTER_BYTES])
            if opcode != 0x02 or not len(MAGIC) <= start <= footer_start:
                return None
            whole = _data_crc_ok(f, start)
            if whole is False:
                return None
            index = read_index(f, start, footer_start, crc, PLANNER_TOPICS, all_chunks=whole is None)
            stats = index.statistics
            if stats is None or not index.chunk_count:
                return None
            f.seek(0)
            library = make_reader(f).get_header().library
            attachments = {a.name: a.data for a in _records_at(f, index.attachments, size)}
            metadata = {m.name: dict(m.metadata) for m in _records_at(f, index.metadata, size)}
            wanted = {cid: c.topic for cid, c in index.channels.items() if c.topic in PLANNER_TOPICS}
            # with every byte under the data CRC, a generation record is decoded when used (GenerationLog);
            # without it, here, so that a bad one sends the log to the linear reader, which says where
            lazy = whole is True
            places: list[tuple[int, int]] = []
            found: list[tuple[int, int, str, bytes]] = []
            for chunk in index.chunks:
                data = b""
                if not lazy or any(wanted[c] != r.GENERATION_TOPIC for c, _ in chunk.message_indexes):
                    f.seek(chunk.start + 1 + 8)
                    data = chunk_bytes(Chunk.read(ReadDataStream(f)))  # checks the chunk's CRC
                for cid, offset in chunk.message_indexes:
                    f.seek(offset)
                    head = ReadDataStream(f)
                    head.read1(), head.read8()
                    for _, at in MessageIndex.read(head).records:
                        if lazy and wanted[cid] == r.GENERATION_TOPIC:
                            places.append((chunk.start, at))
                        else:
                            found.append((chunk.start, at, wanted[cid], message_at(data, at).data))
        found.sort()
        places.sort()
        generations: list[r.GenerationRecord] = []
        events, result = [], None
        for _, _, topic, payload in found:
            if topic == r.GENERATION_TOPIC:
                generations.append(r.GenerationRecord.from_json(loads(payload)))
            elif topic == r.EVENT_TOPIC:
                events.append(json.loads(payload)["text"])
            else:
                result = json.loads(payload)
    except Exception:  # any damage the summary does not show: the linear reader says what it is
        return None
    channels = tuple(
        ChannelCount(
            c.topic,
            c.message_encoding,
            index.schemas[c.schema_id].name if c.schema_id in index.schemas else "",
            stats.channel_message_counts.get(cid, 0),
            -1,
        )
        for cid, c in sorted(index.channels.items())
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
        generations=GenerationLog(path, [c for c, _ in places], [at for _, at in places])
        if lazy
        else tuple(generations),
        events=tuple(events),
        result=result,
        start_ns=stats.message_start_time if stats.message_count else None,
        end_ns=stats.message_end_time if stats.message_count else None,
        truncated=False,
        problem="",
        indexed=True,
        message_count=stats.message_count,
    )


def _records_at(f: Any, indexes: list[AttachmentIndex] | list[MetadataIndex], size: int) -> Iterator[Any]:
    """The records an attachment or metadata index points at, CRCs checked by the library."""
    for index in indexes:
        f.seek(index.offset)
        yield next(StreamReader(f, skip_magic=True, validate_crcs=True, record_size_limit=size).records)


@dataclass(frozen=True)
class Frame:
    """One logged MAVLink frame: when the ground station sent or received it, on which link."""

    log_ns: int
    sysid: int
    direction: str
    sequence: int
    data: bytes


def iter_frames(path: str | Path | LogStream, directions: tuple[str, ...] = r.DIRECTIONS) -> Iterator[Frame]:
    """The raw frames in file order (the log's time order), from a complete or truncated log (pass a
    ``LogStream`` to see afterwards whether and where it ended early)."""
    stream = path if isinstance(path, LogStream) else LogStream(path)
    for record in stream:
        if isinstance(record, Message):
            channel = stream.channels.get(record.channel_id)
            link = None if channel is None else r.parse_frame_topic(channel.topic)
            if link is not None and link[1] in directions:
                yield Frame(record.log_time, link[0], link[1], record.sequence, bytes(record.data))
