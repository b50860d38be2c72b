"""How much faster than the mission a flight log replays, and in how much memory (issue 18: `--verify`
at 1000x the vehicles' time, a two-hour 200-vehicle log within 500 MB).

    python benchmarks/log_replay.py [LOG.mcap ...] [--repeats 3] [--baseline REV] [--linear]

Without LOG, flies the closed-loop test site once (`planner run`, 16 mock vehicles at speed-up 100)
with a log into a temporary directory. For each log, what `planner replay LOG --verify` does (read the
log, its summary, re-run the engine) is timed in a fresh process each repeat, so each run's peak RSS is
its own; with ``--baseline REV`` the same is done with the planner of git revision REV (extracted with
``git archive``), interleaved run by run, so both sides see the same machine. Prints medians: wall and
CPU time (and the whole process's wall time, start-up and imports included), peak RSS (and the RSS
after imports alone), against the mission's wall-clock time and the vehicles' own time (what the
mission takes with real vehicles). ``--linear`` also times, in this process, the linear read a
truncated log needs and `log recover` (slow on big logs).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from planner.log.reader import read_log
from planner.log.recover import recover
from planner.log.replay import summary

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"

CHILD = """
import json, sys, time

def peak_mb():  # this process's own high-water mark (ru_maxrss would carry the parent's over exec)
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmHWM:")) / 1024

import planner
from planner.log.reader import read_log
from planner.log.replay import summary, verify
imported = peak_mb()
wall, cpu = time.perf_counter(), time.process_time()
log = read_log(sys.argv[1])
read_s = time.perf_counter() - wall
check = verify(log)
summary(log)
print(json.dumps({
    "wall_s": time.perf_counter() - wall,
    "cpu_s": time.process_time() - cpu,
    "read_s": read_s,
    "rss_mb": peak_mb(),
    "imported_mb": imported,
    "ok": check.ok,
    "generations": check.generations,
    "planner": planner.__file__,
}))
"""


def _child(root: Path, log: Path) -> dict:
    """One `replay --verify` in a fresh interpreter importing the planner under ``root``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    argv = [sys.executable, "-c", CHILD, str(log)]
    start = time.perf_counter()
    run = subprocess.run(argv, cwd=root, env=env, capture_output=True, text=True, check=False)
    process_s = time.perf_counter() - start
    if run.returncode != 0:
        raise SystemExit(f"replay --verify of {log} under {root} failed:\n{run.stderr}")
    data = json.loads(run.stdout)
    data["process_s"] = process_s  # the interpreter's start and the imports too, as the command has them
    if not data["planner"].startswith(str(root)):
        raise SystemExit(f"the child imported {data['planner']}, not the planner under {root}")
    return data


def _baseline(rev: str, into: Path) -> Path:
    """The planner of git revision ``rev``, extracted under ``into``."""
    archive = subprocess.run(
        ["git", "archive", "--format=tar", rev, "planner"], cwd=ROOT, capture_output=True, check=True
    ).stdout
    target = into / f"baseline-{rev}"
    target.mkdir()
    tar = target / "planner.tar"
    tar.write_bytes(archive)
    with tarfile.open(tar) as t:
        t.extractall(target, filter="data")
    return target


def _median(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _describe(path: Path) -> tuple[float, float]:
    """Print what the log holds; return (mission wall-clock s, vehicles' s)."""
    log = read_log(path)
    data = summary(log)
    first = log.generations[0] if log.generations else None
    last = log.generations[-1] if log.generations else None
    vehicle_s = 0.0 if last is None or first is None else last.search_time_s + first.elapsed_s
    frames = data["frames"]["in"] + data["frames"]["out"]
    print(
        f"{path.name}: {path.stat().st_size / 1e6:.1f} MB, {len(data['vehicles'])} vehicles, "
        f"{log.message_count} messages, {len(log.channels)} channels, {data['generations']} generations, "
        f"{frames} frames; mission {log.duration_s:.1f} s wall clock, {vehicle_s:.0f} s "
        f"({vehicle_s / 60:.1f} min) of the vehicles' time, stopped by {data['stopped_by']}"
    )
    return log.duration_s, vehicle_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="*", type=Path)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--baseline", help="git revision to compare with (e.g. the commit before a change)")
    parser.add_argument("--linear", action="store_true", help="also time the linear read and log recover")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        logs = list(args.logs)
        if not logs:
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
            logs = [path]
        sides = [("this checkout", ROOT)]
        if args.baseline:
            sides.insert(0, (f"baseline {args.baseline}", _baseline(args.baseline, Path(tmp))))
        for path in logs:
            wall_s, vehicle_s = _describe(path)
            runs: dict[str, list[dict]] = {name: [] for name, _ in sides}
            for _ in range(args.repeats):
                for name, root in sides:
                    runs[name].append(_child(root, path))
            for name, _ in sides:
                done = runs[name]
                t = statistics.median(d["wall_s"] for d in done)
                cpu = statistics.median(d["cpu_s"] for d in done)
                read = statistics.median(d["read_s"] for d in done)
                rss = statistics.median(d["rss_mb"] for d in done)
                base = statistics.median(d["imported_mb"] for d in done)
                ok = all(d["ok"] for d in done)
                whole = statistics.median(d["process_s"] for d in done)
                print(
                    f"  --verify, {name:<22} {t:7.2f} s wall ({read:5.2f} s reading), {cpu:6.2f} s CPU  "
                    f"{vehicle_s / t:7.0f}x vehicles' time ({vehicle_s / cpu:.0f}x per CPU s)   "
                    f"{wall_s / t:6.0f}x wall clock   peak RSS {rss:6.0f} MB ({base:.0f} MB after imports)   "
                    f"{'verified' if ok else 'DIVERGED'} {done[0]['generations']} generations; "
                    f"{whole:.2f} s with the interpreter's start and the imports"
                )
            if args.linear:
                rows = [
                    ("linear read (a truncated log)", lambda p=path: read_log(p, keep_frames=True)),
                    ("log recover", lambda p=path: recover(p, Path(tmp) / "recovered.mcap")),
                ]
                for name, fn in rows:
                    t = _median(fn, args.repeats)
                    print(
                        f"  {name:<34} {t * 1000:8.1f} ms   {wall_s / t:8.0f}x wall clock   "
                        f"{vehicle_s / t:8.0f}x vehicles' time"
                    )


if __name__ == "__main__":
    main()
