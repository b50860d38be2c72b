"""Crash safety: `planner run --log` killed with SIGKILL mid-mission leaves a readable log, which
`planner replay` reports as truncated and `planner log recover` turns into an indexed file."""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from closed_loop_sites import QUICK_STALL, quick_site_text, write_quick_site
from mcap.reader import make_reader

from planner.log import LogError
from planner.log.reader import read_log

ROOT = Path(__file__).resolve().parent.parent


def _site(log_path: Path, stall_generations: int = QUICK_STALL) -> Path:
    """The closed-loop site at 3 m/s with a stall backstop of 15 (tests/closed_loop_sites.py),
    beside the log: the same vehicles, sources and engine as gs-two-sources.toml, a shorter mission.
    (A stall backstop of 15 cannot end a mission before generation 10.)"""
    return write_quick_site(log_path.parent, stall_generations=stall_generations)


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(p) for p in f.read().split()]


def _pidfds(pids: list[int]) -> dict[int, int]:
    """pidfd -> pid, opened while the processes are known to be the planner's children."""
    fds = {}
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            fds[os.pidfd_open(pid)] = pid
    return fds


def _still_alive(fds: dict[int, int], timeout_s: float) -> list[str]:
    """Wait (bounded, on the pidfds) until every process has ended; the command lines of the rest.
    Closes the pidfds."""
    waiting = dict(fds)
    deadline = time.monotonic() + timeout_s
    try:
        while waiting and time.monotonic() < deadline:
            ready, _, _ = select.select(list(waiting), [], [], max(0.0, deadline - time.monotonic()))
            for fd in ready:
                os.close(fd)
                del waiting[fd]
        return [_cmdline(pid) or str(pid) for pid in waiting.values()]
    finally:
        for fd in waiting:
            os.close(fd)


def _end(pid: int) -> None:
    """Cleanup guard: stop a process this test started, should it have outlived its planner (the
    tests assert that none does: the mock vehicles and the log writer end with the planner)."""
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
        try:
            if len(read_log(log_path).generations) >= count:
                return
        except LogError:  # not there yet, or the writer (a process still starting) has not begun it
            pass
        time.sleep(0.1)  # polling the file: the condition is read from the file itself
    pytest.fail(f"the log on disk did not reach {count} generations in {timeout_s:g} s")


def _killed_run(log_path: Path, kill_writer: bool) -> None:
    """`planner run --log` SIGKILLed once its log on disk holds 10 generations (with its log
    writer process, or without)."""
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "planner.cli",
            "run",
            str(_site(log_path)),
            "--seed",
            "2",
            "--log",
            str(log_path),
        ],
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
        assert any("sitl_mock" in _cmdline(p) for p in others), [_cmdline(p) for p in others]
        fds = _pidfds(others)
        if kill_writer:  # the whole ground station at once, as a power cut would
            os.kill(writers[0], signal.SIGKILL)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        # nothing outlives the planner: the writer sees its pipe close and finishes the file, the
        # mock vehicles see their stdin close and stop (bounded wait)
        assert _still_alive(fds, 30.0) == []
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
    assert log.run is not None and log.mission_text == quick_site_text()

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
    status, rest = signal_mid_run([_site(log_path), "--seed", "4", "--log", log_path], signal.SIGINT)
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


def _run_until(
    log_path: Path,
    seed: int,
    line_prefix: str,
    *options: str,
    retry: bool = False,
    stall_generations: int = QUICK_STALL,
) -> tuple[subprocess.Popen[str], list[int]] | None:
    """`planner run --log` started and read until it prints a line starting with ``line_prefix``;
    the process and its children (the mock vehicles, the log writer, multiprocessing's tracker).
    With ``retry``, None if the mission ended before that line instead of failing."""
    site = _site(log_path, stall_generations)
    run = ["run", str(site), "--seed", str(seed), "--log", str(log_path), *options]
    child = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", *run],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    assert child.stderr is not None
    for line in child.stderr:
        if line.startswith(line_prefix):
            return child, _children(child.pid)
    child.wait(timeout=30)
    if not retry:
        pytest.fail(f"planner run never printed {line_prefix!r} (exit status {child.returncode})")
    return None


def _signalled_run(
    log_path: Path, seed: int, line_prefix: str, sig: int, stall_generations: int = QUICK_STALL
) -> tuple[int, str]:
    """`planner run` sent ``sig`` when it prints ``line_prefix``; its exit status and the rest of its
    stderr, once every process it started has ended by itself (asserted, bounded)."""
    started = _run_until(log_path, seed, line_prefix, stall_generations=stall_generations)
    assert started is not None
    child, others = started
    try:
        assert any("sitl_mock" in _cmdline(p) for p in others), [_cmdline(p) for p in others]
        fds = _pidfds(others)
        child.send_signal(sig)
        _, rest = child.communicate(timeout=120)
        assert _still_alive(fds, 30.0) == []
    finally:
        child.kill()
        child.wait(timeout=30)
        for pid in others:
            _end(pid)
    return child.returncode, rest


def test_sigterm_mid_mission_brings_the_mock_vehicles_home_and_ends_every_child(tmp_path):
    log_path = tmp_path / "terminated.mcap"
    status, rest = _signalled_run(log_path, 2, "generation 10,", signal.SIGTERM)
    assert status == 143, rest[-2000:]
    assert "returning 16 vehicle(s) to launch" in rest
    log = read_log(log_path)
    assert not log.truncated and log.indexed, log.problem
    assert log.result is not None and log.result["stopped_by"] == "terminated"


def test_sigterm_while_the_vehicles_are_brought_home_lets_them_land_then_ends_with_143(tmp_path):
    """Once the mission is over fly's SIGTERM handler is gone; planner run's own one notes the
    signal, so the homing goes on, the log is finished and every child ends."""
    log_path = tmp_path / "terminated-homing.mcap"
    # the search is not what this is about: a stall backstop of 5 ends it early, by itself
    status, rest = _signalled_run(
        log_path, 3, "returning 16 vehicle(s) to launch", signal.SIGTERM, stall_generations=5
    )
    assert status == 143, rest[-2000:]
    assert "terminated (SIGTERM) after the mission" in rest
    log = read_log(log_path)
    assert not log.truncated and log.indexed, log.problem
    assert log.result is not None and log.result["stopped_by"] != "terminated"
    assert log.result["vehicles_lost"] == [] and any("Disarming motors" in e for e in log.events)


def _hogs(count: int) -> list[subprocess.Popen[bytes]]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]


def test_beside_two_cpu_hogs_a_sigkilled_planner_loses_no_generation_it_had_completed(tmp_path):
    """What the planner hands to the log is in the kernel (the pipe to the writer) at once for a
    generation and within BATCH_S for frames, so a writer that lags on a starved machine still
    logs all of it after the planner's death. The planner prints generation 10 after handing its
    record to the log and is killed after that line: the log must hold generations 0 to 10 (stricter
    than "all but the last second"), and the frames up to the record's time. (Generation 10: the
    first the live view prints, and one a starved mission of this site always reaches.)"""
    log_path = tmp_path / "starved.mcap"
    hogs = _hogs(2)
    try:
        # speed-up 40, not the site's 100: beside the hogs (and whatever else shares the machine) the
        # mock vehicles at 100 can miss their gas readings and end the mission before generation 10
        # mock vehicles at 100 can miss their gas readings and end the mission before generation 10;
        # on a machine loaded beyond that even at 40, so up to three flights (bounded)
        for _ in range(3):
            started = _run_until(log_path, 2, "generation 10,", "--speedup", "40", retry=True)
            if started is not None:
                break
        else:
            pytest.fail("three starved missions ended before generation 10")
        child, others = started
        try:
            fds = _pidfds(others)
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=30)
            assert _still_alive(fds, 60.0) == []  # the writer too, backlog and all
        finally:
            child.kill()
            child.wait(timeout=30)
            for pid in others:
                _end(pid)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait(timeout=10)
    out = tmp_path / "recovered.mcap"
    rec = _planner("log", "recover", str(log_path), str(out))
    assert rec.returncode == 0, rec.stderr
    recovered = read_log(out)
    numbers = [g.generation for g in recovered.generations]
    assert numbers[:11] == list(range(11)), numbers
    with out.open("rb") as f:
        stamps = {topic: 0 for topic in ("frame", "generation 10")}
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith(("/mavlink/in", "/mavlink/out")):
                stamps["frame"] = max(stamps["frame"], message.log_time)
            elif channel.topic == "/planner/generation" and json.loads(message.data)["generation"] == 10:
                stamps["generation 10"] = message.log_time
    assert stamps["generation 10"] and stamps["frame"] >= stamps["generation 10"] - 1_000_000_000, stamps
    replay = _planner("replay", str(out), "--json", "--verify")
    assert replay.returncode == 0, replay.stderr
    assert json.loads(replay.stdout)["verify"]["ok"]
