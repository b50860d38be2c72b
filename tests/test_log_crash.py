"""Crash safety: `planner run --log` killed with SIGKILL mid-mission leaves a readable log, which
`planner replay` reports as truncated and `planner log recover` turns into an indexed file."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from planner.log.reader import read_log

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(p) for p in f.read().split()]


def _end(pid: int) -> None:
    """Stop a process this test started (the mock vehicles its killed planner can no longer stop)."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    try:
        os.kill(pid, signal.SIGTERM)
        if not select.select([fd], [], [], 10.0)[0]:
            os.kill(pid, signal.SIGKILL)
            select.select([fd], [], [], 10.0)
    except ProcessLookupError:
        pass
    finally:
        os.close(fd)


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _wait_for_generations(log_path: Path, count: int, timeout_s: float = 60.0) -> None:
    """Until the file on disk holds ``count`` generations: the writer process may lag behind the
    planner on a loaded machine, and what a SIGKILL takes is what had not reached the file."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log_path.exists() and len(read_log(log_path).generations) >= count:
            return
        time.sleep(0.1)  # polling the file: the condition is read from the file itself
    pytest.fail(f"the log on disk did not reach {count} generations in {timeout_s:g} s")


def _killed_run(log_path: Path, kill_writer: bool) -> None:
    """`planner run --log` SIGKILLed once its log on disk holds 10 generations (with its log
    writer process, or without)."""
    child = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "run", str(SITE), "--seed", "2", "--log", str(log_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    others: list[int] = []
    try:
        assert child.stderr is not None
        for line in child.stderr:  # the live view prints every tenth generation when not on a terminal
            if line.startswith("generation 10,"):
                break
        else:
            pytest.fail("the mission never reached generation 10")
        _wait_for_generations(log_path, 10)
        others = _children(child.pid)  # the mock vehicles, the log writer, multiprocessing's tracker
        writers = [p for p in others if "spawn_main" in _cmdline(p)]
        assert len(writers) == 1, [_cmdline(p) for p in others]
        if kill_writer:  # the whole ground station at once, as a power cut would
            os.kill(writers[0], signal.SIGKILL)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        if not kill_writer:  # the writer sees the pipe close and finishes the file (bounded wait)
            fd = os.pidfd_open(writers[0])
            try:
                assert select.select([fd], [], [], 30.0)[0], "the log writer did not finish"
            finally:
                os.close(fd)
    finally:
        child.kill()
        child.wait(timeout=30)
        for pid in others:
            _end(pid)
    assert child.returncode == -signal.SIGKILL


def test_a_sigkilled_planner_and_log_writer_leave_a_log_that_replays_as_truncated_and_recovers(tmp_path):
    log_path = tmp_path / "killed.mcap"
    _killed_run(log_path, kill_writer=True)
    log = read_log(log_path)
    assert log.truncated and not log.indexed
    # the time-based flush: what was in the file before the kill is still there
    assert len(log.generations) >= 10, len(log.generations)
    assert log.run is not None and log.mission_text == SITE.read_text()

    replay = _planner("replay", str(log_path), "--json", "--verify")
    assert replay.returncode == 3, replay.stderr  # 3: an incomplete log, summarised as far as it goes
    data = json.loads(replay.stdout)
    assert data["truncated"] and not data["complete"] and data["problem"]
    assert data["verify"]["ok"] and data["verify"]["generations"] == len(log.generations)
    text = _planner("replay", str(log_path))
    assert "TRUNCATED" in text.stdout

    out = tmp_path / "recovered.mcap"
    rec = _planner("log", "recover", str(log_path), str(out))
    assert rec.returncode == 0, rec.stderr
    assert "it was truncated" in rec.stdout
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == log.message_count
    recovered = read_log(out)
    assert not recovered.truncated and recovered.generations == log.generations


def test_a_sigkilled_planner_leaves_a_complete_log_written_by_its_writer_process(tmp_path):
    log_path = tmp_path / "planner-killed.mcap"
    _killed_run(log_path, kill_writer=False)
    log = read_log(log_path)
    assert not log.truncated and log.indexed, log.problem
    assert log.result is None  # the planner never got to write one
    assert len(log.generations) >= 10
    replay = _planner("replay", str(log_path), "--json", "--verify")
    assert replay.returncode == 0, replay.stderr
    data = json.loads(replay.stdout)
    assert data["complete"] and data["stopped_by"] is None and data["verify"]["ok"]


def test_ctrl_c_finishes_the_log_with_its_summary(tmp_path, signal_mid_run):
    log_path = tmp_path / "interrupted.mcap"
    status, rest = signal_mid_run([SITE, "--seed", "4", "--log", log_path], signal.SIGINT)
    assert status == 130, rest
    log = read_log(log_path)
    assert not log.truncated and log.indexed, log.problem
    assert log.result is not None and log.result["stopped_by"] == "interrupted"
    assert any("interrupted: bringing the vehicles home" in e for e in log.events)
    # the vehicles were brought home after the interruption, and that traffic is in the log too
    assert any(e.startswith("returning 16 vehicle(s)") for e in log.events)
    replay = _planner("replay", str(log_path), "--json", "--verify")
    assert replay.returncode == 0, replay.stderr
    data = json.loads(replay.stdout)
    assert data["complete"] and data["stopped_by"] == "interrupted" and data["verify"]["ok"]
