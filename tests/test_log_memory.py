"""The log writer's memory stays flat however many chunks it writes (the chunk indexes go to a
temporary file, not a list), and the file is byte for byte what the ``mcap`` library writes alone."""

from __future__ import annotations

import io
import tracemalloc
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from pymavlink.dialects.v20 import ardupilotmega as mav

from planner.log import MissionLog
from planner.log import records as r
from planner.log.writer import ChunkIndexSpill, mcap_writer
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"


def _write(writer: Writer) -> None:
    """Many channels, many small chunks, flushed as the log writer flushes."""
    writer.start(profile="test", library="test")
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channels = [writer.register_channel(f"/c/{k}", "json", schema) for k in range(60)]
    for n in range(6000):
        writer.add_message(channels[(n * 7) % 60], 1_000 + n, b'{"n": %d}' % n, 1_000 + n, n % 256)
        if n % 97 == 0:
            writer.flush()
    writer.finish()


def test_the_spilled_writer_writes_the_same_bytes_as_the_library_and_they_read_back(tmp_path):
    plain, spilled = io.BytesIO(), io.BytesIO()
    _write(Writer(plain, chunk_size=2048, compression=CompressionType.ZSTD, enable_data_crcs=True))
    spill = ChunkIndexSpill(tmp_path)
    _write(mcap_writer(spilled, 2048, spill))
    spill.close()
    assert spill.count > 100
    assert spilled.getvalue() == plain.getvalue()
    spilled.seek(0)
    reader = make_reader(spilled, validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and len(summary.chunk_indexes) == spill.count
    assert all(index.message_index_offsets for index in summary.chunk_indexes)
    assert sum(1 for _ in reader.iter_messages(topics=["/c/3"])) == 100


def _heap_growth(path: Path, spill: bool) -> tuple[float, int]:
    """Python heap growth (bytes) of a MissionLog between its 50th and its last chunk, and the chunks."""
    mission = load_mission(SITE)
    info = r.RunInfo(1, tuple(range(1, 21)), "test", str(SITE), "test")
    encoders = [mav.MAVLink(None, srcSystem=s, srcComponent=1) for s in range(1, 21)]
    tracemalloc.start()
    try:
        log = MissionLog(
            path, mission, "", info, chunk_bytes=2048, flush_s=float("inf"), spill_chunk_indexes=spill
        )
        before = None
        for k in range(80):
            for sysid, encoder in enumerate(encoders, 1):
                position = mav.MAVLink_global_position_int_message(
                    k, 5145 + k, -258 - k, 2000, 800, 0, 0, 0, 0
                )
                log.tap("in", sysid, bytes(position.pack(encoder)), 1.7e9 + k)
                log.tap(
                    "in", sysid, bytes(mav.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(encoder)), 1.7e9
                )
            if before is None and log.chunk_count >= 50:
                before = tracemalloc.get_traced_memory()[0]
        assert before is not None
        growth, chunks = tracemalloc.get_traced_memory()[0] - before, log.chunk_count
        log.close()
    finally:
        tracemalloc.stop()
    return growth, chunks


def test_the_writer_memory_does_not_grow_with_the_chunks_it_writes(tmp_path):
    kept, chunks = _heap_growth(tmp_path / "kept.mcap", spill=False)
    spilled, spilled_chunks = _heap_growth(tmp_path / "spilled.mcap", spill=True)
    assert chunks == spilled_chunks > 300
    assert kept > 250_000  # the library's own list: about a kB a chunk with 60 channels in play
    assert spilled < 20_000, spilled
    assert read_count(tmp_path / "spilled.mcap") == read_count(tmp_path / "kept.mcap") == 80 * 20 * 5 + 1


def read_count(path: Path) -> int:
    with path.open("rb") as f:
        return sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
