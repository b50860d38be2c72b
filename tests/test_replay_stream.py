"""Getting the logged MAVLink stream out again: `planner log export --tlog` and `planner replay --to`."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from planner.log.reader import iter_frames
from planner.log.restream import restream

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def logged(tmp_path_factory) -> Path:
    from test_log_files import write_simulated_log

    path = tmp_path_factory.mktemp("stream") / "sim.mcap"
    write_simulated_log(path, seed=8)
    return path


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


def test_tlog_export_reads_back_with_pymavlink_with_the_same_messages(logged, tmp_path):
    tlog = tmp_path / "flight.tlog"
    run = _planner("log", "export", str(logged), "--tlog", str(tlog))
    assert run.returncode == 0, run.stderr
    frames = list(iter_frames(logged))
    assert f"{len(frames)} frames" in run.stdout and frames
    conn = mavutil.mavlink_connection(str(tlog))
    read = []
    for _ in range(len(frames) + 10):  # bounded: a few more reads than frames
        msg = conn.recv_match()
        if msg is None:
            break
        assert msg.get_type() != "BAD_DATA"
        read.append(msg)
    assert len(read) == len(frames)
    assert [bytes(m.get_msgbuf()) for m in read] == [f.data for f in frames]
    # pymavlink's own reading of the tlog timestamps: the log's times, to the microsecond
    assert abs(read[0]._timestamp - frames[0].log_ns / 1e9) < 1e-5


def test_replay_to_resends_the_received_frames_in_order(logged):
    frames = [f.data for f in iter_frames(logged, ("in",))]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    got: list[bytes] = []
    deadline = time.monotonic() + 30.0

    def drain() -> None:
        while len(got) < len(frames) and time.monotonic() < deadline:
            try:
                got.append(sock.recv(65536))
            except TimeoutError:
                continue

    reader = threading.Thread(target=drain)
    reader.start()
    try:
        sent = restream(logged, f"udpout:127.0.0.1:{sock.getsockname()[1]}", rate=50.0)
    finally:
        reader.join(timeout=35.0)
        sock.close()
    assert sent == len(frames) > 0
    assert got == frames


def test_replay_to_paces_at_the_requested_rate(logged):
    frames = list(iter_frames(logged, ("in",)))
    span_s = (frames[-1].log_ns - frames[0].log_ns) / 1e9
    now = [0.0]
    slept: list[float] = []

    def sleep(seconds: float) -> None:
        slept.append(seconds)
        now[0] += seconds

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    try:
        restream(logged, f"udpout:127.0.0.1:{sink.getsockname()[1]}", 4.0, clock=lambda: now[0], sleep=sleep)
    finally:
        sink.close()
    assert now[0] == pytest.approx(span_s / 4.0, rel=1e-6)


def test_replay_to_a_bad_connection_is_one_line(logged):
    run = _planner("replay", str(logged), "--to", "nonsense-device-that-is-not-there")
    assert run.returncode == 2 and "cannot open" in run.stderr and "Traceback" not in run.stderr, run.stderr
