"""``planner log recover``: a complete, indexed copy of a log whose writer never finished.

Every record the truncated file still holds is copied in order into a new file written by the
``mcap`` library's ``Writer`` (its chunk indexes spilled to a temporary file, as the log
writer's are), which adds the chunk and message indexes and the summary. Past a
damaged stretch (a chunk failing its CRC) the copy goes on at the next chunk that passes its CRC.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema

from planner.log import records as r
from planner.log.reader import LogStream
from planner.log.writer import CHUNK_BYTES, ChunkIndexSpill, LogError, mcap_writer


@dataclass(frozen=True)
class Recovered:
    messages: int
    truncated: bool
    problem: str
    generations: int = 0
    damaged: bool = False
    skipped: tuple[tuple[int, int], ...] = ()
    """Damaged byte ranges passed over, as (start, end) offsets in the source."""


def recover(source: str | Path, target: str | Path) -> Recovered:
    """Copy what ``source`` holds into ``target`` with a summary; the source is never changed."""
    source, target = Path(source), Path(target)
    stream = LogStream(source, resync=True)
    if target.resolve() == source.resolve():
        raise LogError(f"{target}: the recovered copy must not overwrite the log it is made from")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    planner_generations: set[int] = set()
    messages = generations = 0
    try:
        out = target.open("wb")
        spill = ChunkIndexSpill(target.parent)
    except OSError as exc:
        raise LogError(f"{target}: cannot write ({exc.strerror or exc})") from None
    with out, contextlib.closing(spill):
        writer = mcap_writer(out, CHUNK_BYTES * 16, spill)
        writer.start(profile=r.PROFILE, library="planner log recover")
        for record in stream:
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel) and record.id not in channel_ids:
                if record.topic == r.GENERATION_TOPIC:
                    planner_generations.add(record.id)
                channel_ids[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schema_ids.get(record.schema_id, 0),
                    record.metadata,
                )
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[record.channel_id],
                    record.log_time,
                    record.data,
                    record.publish_time,
                    record.sequence,
                )
                messages += 1
                generations += record.channel_id in planner_generations
            elif isinstance(record, Attachment):
                writer.add_attachment(
                    record.create_time, record.log_time, record.name, record.media_type, record.data
                )
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, record.metadata)
        writer.finish()
    problem = stream.problem or ("" if stream.indexed else "no summary section (the writer never finished)")
    return Recovered(
        messages,
        stream.truncated or not stream.indexed,
        problem,
        generations,
        stream.damaged,
        tuple(stream.skipped),
    )
