"""Truncated, corrupted and bogus flight logs through ``planner replay`` and ``planner log ...``.

The logs come from a real short simulated mission (tests/test_log_files.py's writer). Every damaged
log must give one line on stderr saying what is wrong and how much was still read, exit 3 (2 for a
file that is not a log at all), never a traceback; what was read must be a prefix of the real log.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_log_files import write_simulated_log

from planner.cli import main
from planner.log.reader import LogContents, read_log

ROOT = Path(__file__).resolve().parent.parent
FOOTER = 1 + 8 + 8 + 8 + 4 + 8
"""The footer record and the closing magic: the last bytes of every finished log."""


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bad-logs") / "full.mcap"
    write_simulated_log(path, seed=6, flush_s=0.0)  # small chunks: many records to cut and flip
    return path


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _assert_reported(log: Path, full_log, capsys, cli: bool = True) -> LogContents:
    """replay exits 3 with one line naming the problem and what was read; the reading is a prefix."""
    contents = read_log(log)
    assert contents.truncated and contents.problem
    assert contents.generations == full_log.generations[: len(contents.generations)]
    if not cli:
        return contents
    code, out, err = _cli(capsys, "replay", str(log))
    assert code == 3, (log.name, out, err)
    assert "DAMAGED" in out or "TRUNCATED" in out, out
    assert err.count("\n") == 1 and err.startswith(f"planner replay: error: {log}: "), err
    assert f"read {len(contents.generations)} generations" in err and contents.problem in err, err
    return contents


def test_a_log_cut_at_many_offsets_reports_what_it_still_holds(full, tmp_path, capsys):
    data = full.read_bytes()
    full_log = read_log(full)
    assert not full_log.truncated and full_log.generations
    rng = np.random.default_rng(11)
    offsets = sorted({8, 9, 17, 100, len(data) - FOOTER, len(data) - 1, *rng.integers(10, len(data), 30)})
    held = []
    for offset in offsets:
        cut = tmp_path / f"cut-{offset}.mcap"
        cut.write_bytes(data[:offset])
        contents = _assert_reported(cut, full_log, capsys)
        assert not contents.damaged, contents.problem  # the end of a file is a truncation, not damage
        held.append(len(contents.generations))
    assert held == sorted(held) and held[-1] == len(full_log.generations) and held[0] == 0

    code, _, err = _cli(capsys, "replay", str(tmp_path / "cut-8.mcap"), "--verify")
    assert code == 3 and "read 0 generations" in err and "cannot replay it" in err and err.count("\n") == 1, (
        err
    )
    middle = tmp_path / f"cut-{offsets[len(offsets) // 2]}.mcap"
    code, out, err = _cli(capsys, "replay", str(middle), "--verify", "--json")
    assert code == 3 and err.count("\n") == 1, err
    assert json.loads(out)["verify"]["ok"]  # the generations it holds still reproduce exactly


def test_every_flipped_byte_is_reported_never_read_as_complete(full, tmp_path, capsys):
    data = full.read_bytes()
    full_log = read_log(full)
    rng = np.random.default_rng(12)
    offsets = sorted({*rng.integers(8, len(data), 30), *range(len(data) - FOOTER, len(data), 3)})
    damaged = 0
    for k, offset in enumerate(offsets):
        flipped = bytearray(data)
        flipped[offset] ^= 1 << int(rng.integers(8))
        log = tmp_path / f"flip-{offset}.mcap"
        log.write_bytes(bytes(flipped))
        damaged += _assert_reported(log, full_log, capsys, cli=k % 3 == 0).damaged
        log.unlink()
    assert damaged >= len(offsets) // 2  # most flips are damage (CRC); some look like a cut (a length)


def test_a_damaged_data_end_record_is_reported(full, tmp_path, capsys):
    # an unknown opcode is skipped by MCAP readers and a shorter length read past: the data section's
    # CRC would then go unchecked, so the record itself must be as written (seen once in CI, where a
    # random flip of the test above landed on it)
    data = full.read_bytes()
    full_log = read_log(full)
    summary_start = struct.unpack_from("<Q", data, len(data) - FOOTER + 9)[0]
    data_end = summary_start - (1 + 8 + 4)
    assert data[data_end] == 0x0F
    for offset, bit in ((data_end, 4), (data_end, 7), (data_end + 1, 2)):
        flipped = bytearray(data)
        flipped[offset] ^= 1 << bit
        log = tmp_path / f"data-end-{offset}-{bit}.mcap"
        log.write_bytes(bytes(flipped))
        assert _assert_reported(log, full_log, capsys).damaged


def _middle_generation_chunk(path: Path) -> int:
    """The offset of the chunk (from the log's own chunk index) holding the middle generation record."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        times = [m.log_time for _, _, m in reader.iter_messages(topics=["/planner/generation"])]
        middle = times[len(times) // 2]
        summary = reader.get_summary()
        assert summary is not None
        chunk = next(c for c in summary.chunk_indexes if c.message_start_time <= middle <= c.message_end_time)
    return chunk.chunk_start_offset


def test_a_damaged_log_recovers_past_the_damage_and_exports_what_precedes_it(full, tmp_path, capsys):
    data = full.read_bytes()
    full_log = read_log(full)
    chunk = _middle_generation_chunk(full)  # a byte of the chunk that holds the middle generation
    flipped = bytearray(data)
    flipped[chunk + 40] ^= 0xFF
    log = tmp_path / "flipped.mcap"
    log.write_bytes(bytes(flipped))
    contents = read_log(log)
    assert contents.damaged and 0 < len(contents.generations) < len(full_log.generations)

    out = tmp_path / "recovered.mcap"
    code, text, err = _cli(capsys, "log", "recover", str(log), str(out))
    assert code == 0 and err == "" and "it was damaged" in text and "1 damaged stretch(es)" in text, text
    again = read_log(out)
    assert not again.truncated and f"({len(again.generations)} generations) recovered" in text, text
    # recover goes on past the damaged chunk: more than replay read, and all of it from the real log
    assert again.generations[: len(contents.generations)] == contents.generations
    assert len(contents.generations) < len(again.generations) <= len(full_log.generations)
    assert again.message_count < full_log.message_count  # the damaged chunk's records are gone
    assert all(g in full_log.generations for g in again.generations)
    assert _cli(capsys, "replay", str(out))[0] == 0

    tlog = tmp_path / "out.tlog"
    code, text, err = _cli(capsys, "log", "export", str(log), "--tlog", str(tlog))
    frames = sum(c.messages for c in contents.channels if c.topic.endswith("/mavlink/in"))
    assert code == 3 and f"wrote the {frames} frames read before it" in err and err.count("\n") == 1, err
    assert tlog.stat().st_size > 0


def test_a_zeroed_footer_still_gives_every_record(full, tmp_path, capsys):
    data = full.read_bytes()
    log = tmp_path / "zeroed.mcap"
    log.write_bytes(data[:-FOOTER] + bytes(FOOTER))
    contents = read_log(log)
    assert contents.generations == read_log(full).generations  # all data sits before the footer
    _assert_reported(log, read_log(full), capsys)
    out = tmp_path / "recovered.mcap"
    assert _cli(capsys, "log", "recover", str(log), str(out))[0] == 0
    assert not read_log(out).truncated


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "truncated within its first bytes"),
        (b"\x89MCA", "truncated within its first bytes"),
        (b"[site]\nname = 'a mission, not a log'\n", "not an MCAP file"),
        (bytes(np.random.default_rng(13).integers(0, 256, 4096, dtype=np.uint8)), "not an MCAP file"),
    ],
    ids=["empty", "cut-magic", "text", "garbage"],
)
def test_files_that_are_not_logs_exit_2_with_one_line(content, message, tmp_path, capsys):
    log = tmp_path / "bogus.mcap"
    log.write_bytes(content)
    for argv in (
        ["replay", str(log)],
        ["replay", str(log), "--verify", "--json"],
        ["log", "recover", str(log), str(tmp_path / "out.mcap")],
        ["log", "export", str(log), "--tlog", str(tmp_path / "out.tlog")],
    ):
        code, out, err = _cli(capsys, *argv)
        assert code == 2 and out == "" and err.count("\n") == 1, (argv, err)
        assert f"{log}: {message}" in err, err
    assert not (tmp_path / "out.mcap").exists() and not (tmp_path / "out.tlog").exists()


def test_garbage_after_a_valid_start_is_reported_with_nothing_read(full, tmp_path, capsys):
    header = full.read_bytes()[:8]
    log = tmp_path / "magic-then-garbage.mcap"
    log.write_bytes(header + bytes(np.random.default_rng(14).integers(0, 256, 4096, dtype=np.uint8)))
    _assert_reported(log, read_log(full), capsys)
    assert read_log(log).generations == ()


def test_a_record_claiming_a_huge_length_is_not_allocated(full, tmp_path, capsys):
    data = bytearray(full.read_bytes())
    struct.pack_into("<Q", data, 8 + 1, 2**62)  # the header record's length field
    log = tmp_path / "huge-length.mcap"
    log.write_bytes(bytes(data))
    _assert_reported(log, read_log(full), capsys)
    assert "runs past the end of the file" in read_log(log).problem


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


def test_the_command_line_reports_damage_in_one_line(full, tmp_path):
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0x55
    flip = tmp_path / "flip.mcap"
    flip.write_bytes(bytes(flipped))
    for argv in (["replay", str(cut)], ["log", "export", str(flip), "--tlog", str(tmp_path / "x.tlog")]):
        run = _planner(*argv)
        assert run.returncode == 3, run.stderr
        assert "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1, run.stderr
        assert "frames" in run.stderr, run.stderr
