"""The generation records of a finished log, decoded from the file when they are used.

A two-hour mission of 200 vehicles logs a thousand generations, each with the readings along every
flight: decoded all at once that is over a gigabyte of Python objects. The indexed read keeps only
where each record is (its chunk and its offset in the chunk, from the message indexes), and this
sequence decompresses a chunk and decodes a record when asked; read in order (the replay's way),
each chunk is decompressed once. The file's CRCs were checked when the log was read, and each
chunk's own CRC is checked again as it is decompressed.
"""

from __future__ import annotations

import io
import json
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, overload

import numpy as np
import orjson
from mcap.data_stream import ReadDataStream
from mcap.records import Chunk, Message

from planner.log.index import chunk_bytes
from planner.log.records import GenerationRecord
from planner.log.writer import LogError


def loads(data: bytes) -> Any:
    """JSON with orjson (the same doubles as ``json``, over twice as fast on the readings along the
    flights, the bulk of a replay's decoding); ``json`` for what orjson refuses (NaN literals)."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return json.loads(data)


def message_at(data: bytes, at: int) -> Message:
    """The message record at offset ``at`` of a decompressed chunk (a message index's offset)."""
    length = struct.unpack_from("<Q", data, at + 1)[0]
    if at + 9 + length > len(data):
        raise ValueError(f"a message at byte {at} runs past the end of its chunk")
    return Message.read(ReadDataStream(io.BytesIO(data[at + 9 : at + 9 + length])), length)


class GenerationLog(Sequence[GenerationRecord]):
    """Generation records at (chunk start, message offset in the chunk), in file order."""

    def __init__(self, path: Path, chunks: Sequence[int], offsets: Sequence[int]) -> None:
        self.path = path
        self._chunks = np.asarray(chunks, dtype=np.int64)
        self._offsets = np.asarray(offsets, dtype=np.int64)
        self._cached: tuple[int, bytes] | None = None
        self._distances = np.full(len(self._chunks), np.nan)
        """Each generation's distance flown, remembered as it is decoded (a float each)."""

    def __len__(self) -> int:
        return len(self._chunks)

    @overload
    def __getitem__(self, i: int) -> GenerationRecord: ...

    @overload
    def __getitem__(self, i: slice) -> tuple[GenerationRecord, ...]: ...

    def __getitem__(self, i: int | slice) -> GenerationRecord | tuple[GenerationRecord, ...]:
        if isinstance(i, slice):
            return tuple(self._decode(k) for k in range(*i.indices(len(self))))
        k = i + len(self) if i < 0 else i
        if not 0 <= k < len(self):
            raise IndexError("generation index out of range")
        return self._decode(k)

    def __iter__(self) -> Iterator[GenerationRecord]:
        for k in range(len(self)):
            yield self._decode(k)

    def distance_m(self) -> float:
        """The distance flown over every generation, the same sum ``replay``'s summary always made; what
        a replay decoded is remembered, so a summary after ``--verify`` makes no second pass."""
        for k in np.flatnonzero(np.isnan(self._distances)):
            self._decode(int(k))
        return sum(self._distances.tolist())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Sequence) or isinstance(other, str | bytes):
            return NotImplemented
        return len(self) == len(other) and all(a == b for a, b in zip(self, other, strict=True))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"GenerationLog({str(self.path)!r}, {len(self)} generations)"

    def _decode(self, k: int) -> GenerationRecord:
        start, at = int(self._chunks[k]), int(self._offsets[k])
        data = self._chunk(start)
        try:
            record = GenerationRecord.from_json(loads(message_at(data, at).data))
        except (ValueError, KeyError, TypeError, IndexError, struct.error) as exc:
            raise LogError(
                f"{self.path}: the generation record at byte {at} of the chunk at byte {start} does not "
                f"decode ({type(exc).__name__})"
            ) from None
        self._distances[k] = sum(record.distances)
        return record

    def _chunk(self, start: int) -> bytes:
        if self._cached is not None and self._cached[0] == start:
            return self._cached[1]
        try:
            with self.path.open("rb") as f:
                f.seek(start + 1 + 8)
                data = chunk_bytes(Chunk.read(ReadDataStream(f)))
        except OSError as exc:
            raise LogError(f"{self.path}: cannot read ({exc.strerror or exc})") from None
        except Exception as exc:  # the file changed since it was read: say so, in one line
            raise LogError(
                f"{self.path}: the chunk at byte {start} no longer reads ({type(exc).__name__}: {exc})"
            ) from None
        self._cached = (start, data)
        return data
