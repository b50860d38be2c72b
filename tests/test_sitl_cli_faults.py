"""The sitl-mock command line's reordering fault, over real UDP on 127.0.0.1: seeded, and it reorders."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MISSION = Path(__file__).parent / "data" / "mock-site.toml"


def _late_frames(seed: int, reorder: float) -> set[int]:
    """Sequence numbers (of the vehicle's first 60 frames) that arrived after a later frame."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(10.0)
    argv = [sys.executable, "-m", "sitl_mock", "--mission", str(MISSION), "--speedup", "10"]
    argv += ["--connect", f"udpout:127.0.0.1:{rx.getsockname()[1]}", "--seed", str(seed), "--max-rate", "0"]
    argv += ["--gas-rate", "20", "--reorder", str(reorder), "--reorder-delay", "1.0", "--duration", "20"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        parser = mavlink2.MAVLink(None)
        arrived: list[int] = []
        deadline = time.monotonic() + 15.0
        while max(arrived, default=-1) < 100 and time.monotonic() < deadline:
            for msg in parser.parse_buffer(rx.recv(4096)) or []:
                arrived.append(msg.get_seq())
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
        rx.close()
    assert proc.returncode == 0, err
    first = [s for s in arrived if s < 60]
    assert sorted(first) == list(range(60)), arrived  # nothing lost, nothing duplicated
    return {s for k, s in enumerate(arrived) if s < 60 and max(arrived[:k], default=-1) > s}


def test_reorder_flag_holds_back_a_seeded_fraction_of_the_frames():
    late = _late_frames(seed=5, reorder=0.3)
    assert 5 <= len(late) <= 35, late  # about 30% of 60 are held back and overtaken
    assert _late_frames(seed=5, reorder=0.3) == late  # the same seed: the same frames
    assert _late_frames(seed=5, reorder=0.0) == set()
