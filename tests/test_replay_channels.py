"""Replay of a finished log reads only the planner's channels, and holds no decoded generation.

The log is a real simulated mission (tests/test_log_files.py's writer) copied by the ``mcap``
library's Writer with data CRCs and small chunks, as the planner writes its logs, plus one extra
channel of large camera-like frames in chunks of their own, several times the size of everything
else. Which chunks were decompressed is watched through the one function that decompresses them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from test_log_files import copy_all_but_messages, write_simulated_log

from planner.log import generations as lazy
from planner.log import reader
from planner.log import records as r
from planner.log.generations import GenerationLog
from planner.log.index import chunk_bytes
from planner.log.reader import read_log
from planner.log.replay import summary, verify

ROOT = Path(__file__).resolve().parent.parent
CAMERA = "/vehicle/1/camera"
FRAME_BYTES = 16 * 1024


def copy_with_camera(
    source: Path,
    target: Path,
    frames_per_message: int = 1,
    change: Callable[[dict[str, Any]], bytes | None] | None = None,
) -> int:
    """Copy ``source`` with a camera channel: ``frames_per_message`` incompressible frames after every
    logged message of vehicle 1; ``change`` may give a generation record (decoded) new bytes. Returns
    the camera bytes written."""
    rng = np.random.default_rng(3)
    written = 0
    with source.open("rb") as f, target.open("wb") as out:
        lib = make_reader(f)
        writer = Writer(out, chunk_size=4096, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start()
        channels = copy_all_but_messages(lib, writer)
        camera = writer.register_channel(CAMERA, "raw", 0)
        for _, channel, message in lib.iter_messages():
            data = message.data
            if change is not None and channel.topic == r.GENERATION_TOPIC:
                data = change(json.loads(data)) or data
            writer.add_message(
                channels[channel.id], message.log_time, data, message.publish_time, message.sequence
            )
            if channel.topic.startswith("/vehicle/1/"):
                for _ in range(frames_per_message):
                    frame = rng.integers(0, 256, FRAME_BYTES, dtype=np.uint8).tobytes()
                    writer.add_message(camera, message.log_time, frame, message.publish_time)
                    written += len(frame)
        writer.finish()
    return written


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> tuple[Path, Path, int]:
    """(the simulated mission, its copy with the camera channel, the camera bytes in the copy)."""
    directory = tmp_path_factory.mktemp("channels")
    plain = directory / "plain.mcap"
    write_simulated_log(plain)
    big = directory / "camera.mcap"
    return plain, big, copy_with_camera(plain, big)


def _chunks(path: Path) -> tuple[set[tuple[int, int, int]], set[tuple[int, int, int]]]:
    """Every chunk of the log and those holding a planner topic, from the library's own index, each
    as (first and last message time, uncompressed size)."""
    with path.open("rb") as f:
        s = make_reader(f).get_summary()
        assert s is not None
        planner = {cid for cid, c in s.channels.items() if c.topic in reader.PLANNER_TOPICS}
        every, holding = set(), set()
        for c in s.chunk_indexes:
            key = (c.message_start_time, c.message_end_time, c.uncompressed_size)
            every.add(key)
            if planner & set(c.message_index_offsets):
                holding.add(key)
        return every, holding


def test_replay_verify_decompresses_only_the_chunks_of_the_planners_channels(logs, monkeypatch):
    plain, big, camera_bytes = logs
    assert camera_bytes > 4 * plain.stat().st_size  # the camera is most of the file
    generations = len(read_log(plain).generations)
    seen: list[tuple[int, int, int]] = []

    def watched(chunk):  # type: ignore[no-untyped-def]
        seen.append((chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size))
        return chunk_bytes(chunk)

    monkeypatch.setattr(reader, "chunk_bytes", watched)
    monkeypatch.setattr(lazy, "chunk_bytes", watched)
    log = read_log(big)
    assert log.indexed and not log.truncated and isinstance(log.generations, GenerationLog)
    check = verify(log)  # first, as ``planner replay --verify`` does: its pass serves the summary too
    data = summary(log)
    assert check.ok and check.generations == len(log.generations) == generations
    every, holding = _chunks(big)
    assert len(every) > 10 * len(holding)  # most chunks hold only frames and camera images
    assert set(seen) <= holding  # never a chunk of the camera or the frames alone
    # at most once for the read (events, result) and once for the generations, verify's pass
    assert max(seen.count(k) for k in set(seen)) <= 2
    counts = {c.topic: c.messages for c in log.channels}
    assert counts[CAMERA] * FRAME_BYTES == camera_bytes  # counted from the statistics, not read
    assert data["generations"] == generations and data["frames"]["in"] > 0


def test_an_indexed_read_holds_no_decoded_generation(logs):
    _, big, _ = logs
    tracemalloc.start()
    try:
        log = read_log(big)
        held, _ = tracemalloc.get_traced_memory()
        decoded = tuple(log.generations)
        with_records, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(decoded) == len(log.generations) > 10
    assert decoded == log.generations and log.generations == decoded
    assert decoded[3:7] == log.generations[3:7] and log.generations[-1] == decoded[-1]
    # the read keeps where each record is (two integers), not the records: holding them is many times more
    assert 5 * held < with_records - held, (held, with_records)


def test_verify_still_finds_a_tampered_reading_in_a_log_read_only_in_part(logs, tmp_path):
    plain, _, _ = logs

    def raise_reading(record: dict[str, Any]) -> bytes | None:
        if record["generation"] != 6:
            return None
        record["readings"][3] += 5.0  # far above any real reading: the next generation's best
        return r.dumps(record)

    tampered = tmp_path / "tampered.mcap"
    copy_with_camera(plain, tampered, frames_per_message=1, change=raise_reading)
    log = read_log(tampered)
    assert log.indexed and isinstance(log.generations, GenerationLog)
    check = verify(log)
    assert not check.ok and check.divergence is not None
    assert check.divergence.generation == 7 and check.divergence.what == "target"
    run = _planner("replay", str(tampered), "--verify")
    assert run.returncode == 1 and "diverged at generation 7, vehicle " in run.stderr, run.stderr


def test_a_generation_record_that_does_not_decode_is_one_line_not_a_traceback(logs, tmp_path):
    """Every CRC holds (the record was cut before the file was written), yet it is not JSON: said when
    the record is read, in one line."""
    plain, _, _ = logs

    def cut(record: dict[str, Any]) -> bytes | None:
        data = r.dumps(record)
        return data[: len(data) // 2] if record["generation"] == 2 else None

    bad = tmp_path / "bad-json.mcap"
    copy_with_camera(plain, bad, frames_per_message=0, change=cut)
    log = read_log(bad)
    assert log.indexed and not log.truncated
    assert [g.generation for g in log.generations[:2]] == [0, 1]
    for argv in (["replay", str(bad)], ["replay", str(bad), "--verify"]):
        run = _planner(*argv)
        assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr
        assert f"{bad}: the generation record at byte " in run.stderr and "does not decode" in run.stderr


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
