"""The log writer's memory against the number of chunks it has written, with and without the spill.

``MissionLog`` is fed the frames of ``--vehicles`` vehicles (the mock's telemetry mix, one command
out for every eight frames in) and finishes a chunk every ``--frames-per-flush`` frames, the way
its 0.5 s flush does at the soak's frame rate (about 3,200 frames a second). Each variant runs in a
fresh process; the table gives the Python heap (tracemalloc, net of the start) and the resident
memory as the chunks accumulate, then the time ``close()`` takes to write the summary.

    /tmp/venv/bin/python benchmarks/log_memory.py [--vehicles 200] [--chunks 2000] [--frames-per-flush 1600]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

from planner.log import MissionLog
from planner.log import records as r
from planner.mission import load_mission

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4-sources.toml"

TELEMETRY: tuple[Callable[[int], mav.MAVLink_message], ...] = (
    lambda k: mav.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3),
    lambda k: mav.MAVLink_global_position_int_message(
        k, 514545000 + k, -25879000 - k, 20000, 8000, 0, 0, 0, 0
    ),
    lambda k: mav.MAVLink_attitude_message(k, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
    lambda k: mav.MAVLink_sys_status_message(1, 1, 1, 500, 12000, -1, 90, 0, 0, 0, 0, 0, 0),
    lambda k: mav.MAVLink_vfr_hud_message(1.0, 2.0, 90, 50, 20.0, 0.1),
    lambda k: mav.MAVLink_named_value_float_message(k, b"GAS", 1.5),
    lambda k: mav.MAVLink_gps_raw_int_message(k, 3, 514545000, -25879000, 20000, 100, 100, 0, 0, 10),
    lambda k: mav.MAVLink_battery_status_message(0, 0, 0, 20, [12000] + [65535] * 9, -1, -1, -1, 90),
)


def rss_mb() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def measure(spill: bool, vehicles: int, chunks: int, per_flush: int) -> list[str]:
    """One variant in this process: rows of (chunks, frames, heap MB, RSS MB), then the close time."""
    mission = load_mission(MISSION)
    info = r.RunInfo(1, tuple(range(1, vehicles + 1)), "benchmark", str(MISSION), "benchmark")
    encoders = {s: mav.MAVLink(None, srcSystem=s, srcComponent=1) for s in range(1, vehicles + 1)}
    ground = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    path = Path(tempfile.mkdtemp(prefix="log-memory-")) / "log.mcap"
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    log = MissionLog(path, mission, "", info, flush_s=float("inf"), spill_chunk_indexes=spill)
    rows, frames, k, wall_s, written = [], 0, 0, 1.7e9, 0
    report_every = max(chunks // 8, 1)
    while written < chunks:
        for sysid, encoder in encoders.items():
            log.tap("in", sysid, bytes(TELEMETRY[k % len(TELEMETRY)](k).pack(encoder)), wall_s)
            frames += 1
            if k % 8 == 0:
                command = mav.MAVLink_command_long_message(sysid, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)
                log.tap("out", sysid, bytes(command.pack(ground)), wall_s)
                frames += 1
            if frames % per_flush == 0:
                log.flush()
            wall_s += 3e-4
        k += 1
        chunks_now = log.chunk_count
        if chunks_now // report_every > written // report_every or chunks_now >= chunks:
            heap = (tracemalloc.get_traced_memory()[0] - base) / 2**20
            rows.append(f"  {chunks_now:6d}  {frames:9d}  {heap:7.1f}  {rss_mb():6.1f}")
        written = chunks_now
    tracemalloc.stop()
    start = time.perf_counter()
    log.close()
    rows.append(f"  close() {time.perf_counter() - start:.2f} s, file {path.stat().st_size / 2**20:.0f} MB")
    path.unlink()
    return rows


def _child(conn, *args) -> None:  # type: ignore[no-untyped-def]
    conn.send(measure(*args))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=200)
    p.add_argument("--chunks", type=int, default=2000)
    p.add_argument("--frames-per-flush", type=int, default=1600)
    args = p.parse_args(argv)
    ctx = multiprocessing.get_context("spawn")
    for spill, name in (
        (False, "library default (chunk indexes in memory)"),
        (True, "spilled chunk indexes"),
    ):
        ours, theirs = ctx.Pipe()
        child = ctx.Process(
            target=_child, args=(theirs, spill, args.vehicles, args.chunks, args.frames_per_flush)
        )
        child.start()
        rows = ours.recv()
        child.join()
        print(f"{name}, {args.vehicles} vehicles, a chunk every {args.frames_per_flush} frames at most:")
        print("  chunks     frames  heap_MB  rss_MB")
        print("\n".join(rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
