"""How much faster than the mission a flight log replays (issue 5's target: at least 100 times).

    python benchmarks/log_replay.py [LOG.mcap] [--repeats 5]

Without LOG, flies the closed-loop test site once (`planner run`, 16 mock vehicles at speed-up 100)
with a log into a temporary directory. Then times, several times each (medians: the machine is
shared): the summary and `--verify` (read through the indexes, re-run the engine), the linear read
a truncated log needs, and `log recover`. Prints each against the mission's wall-clock time and the
vehicles' own time (what the mission takes with real vehicles).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from planner.log.reader import read_log
from planner.log.recover import recover
from planner.log.replay import summary, verify

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"


def _median(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", nargs="?", type=Path)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.log
        if path is None:
            path = Path(tmp) / "mission.mcap"
            start = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "planner.cli", "run", str(SITE), "--log", str(path)],
                check=True,
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            print(f"mission flown in {time.perf_counter() - start:.1f} s (planner run, start-up included)")
        log = read_log(path)
        data = summary(log)
        last = log.generations[-1] if log.generations else None
        vehicle_s = 0.0 if last is None else last.search_time_s + log.generations[0].elapsed_s
        wall_s = log.duration_s
        size = path.stat().st_size / 1e6
        print(
            f"{path.name}: {size:.1f} MB, {log.message_count} messages, {data['generations']} generations, "
            f"{data['frames']['in'] + data['frames']['out']} frames; mission {wall_s:.1f} s wall clock, "
            f"{vehicle_s:.0f} s of the vehicles' time"
        )
        rows = [
            ("summary (indexed)", lambda: summary(read_log(path))),
            ("--verify (indexed read + re-run)", lambda: verify(read_log(path))),
            ("linear read (a truncated log)", lambda: read_log(path, keep_frames=True)),
            ("log recover", lambda: recover(path, Path(tmp) / "recovered.mcap")),
        ]
        for name, fn in rows:
            t = _median(fn, args.repeats)
            print(
                f"  {name:<34} {t * 1000:8.1f} ms   {wall_s / t:8.0f}x wall clock   "
                f"{vehicle_s / t:8.0f}x vehicles' time"
            )


if __name__ == "__main__":
    main()
