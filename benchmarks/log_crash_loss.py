"""How many seconds of exchanges a SIGKILL of `planner run` takes from its flight log, on a starved machine.

    python benchmarks/log_crash_loss.py [--kills 5] [--hogs 2] [--at 30] [--seed 2] [--speedup X] [--tree DIR]

Starts HOGS busy loops (`python3 -c 'while True: pass'`), then, KILLS times: flies the closed-loop
test site (16 mock vehicles at speed-up 100) with `planner run --log`, SIGKILLs the planner when it
prints generation AT, waits (bounded) for its log writer to finish the file, and compares the last
record in the log (`message_end_time` of the summary; `planner log recover` first if the writer
never finished) with the wall time of the kill. Prints each kill and the median loss, how long the
writer took to finish after the kill, and whether any process the planner started outlived it.

``--tree DIR`` runs the planner of another checkout (its cwd and PYTHONPATH): how the "before"
figure of docs/logging.md was measured (`git archive` of the old commit into DIR).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from planner.log.reader import read_log
from planner.log.recover import recover

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(p) for p in f.read().split()]


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _wait_gone(pids: list[int], timeout_s: float) -> list[int]:
    """Wait (bounded) until every pid has ended; the ones still alive after timeout_s."""
    fds = {}
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            fds[os.pidfd_open(pid)] = pid
    deadline = time.monotonic() + timeout_s
    try:
        while fds and time.monotonic() < deadline:
            ready, _, _ = select.select(list(fds), [], [], max(0.0, deadline - time.monotonic()))
            for fd in ready:
                os.close(fd)
                del fds[fd]
        return list(fds.values())
    finally:
        for fd in fds:
            os.close(fd)


def _kill(pids: list[int]) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    _wait_gone(pids, 10.0)


def one_kill(
    tree: Path, at: int, seed: int, speedup: str | None, tmp: Path, k: int
) -> dict[str, float | int | bool] | None:
    log_path = tmp / f"killed-{k}.mcap"
    env = {**os.environ, "PYTHONPATH": str(tree)}
    child = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "run", str(SITE), "--seed", str(seed), "--log", str(log_path)]
        + (["--speedup", speedup] if speedup else []),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tree,
        env=env,
    )
    others: list[int] = []
    try:
        assert child.stderr is not None
        for line in child.stderr:
            if line.startswith(f"generation {at},"):
                break
        else:
            return None  # ended before generation AT (a starved mock can miss its gas readings)
        others = _children(child.pid)  # the mock vehicles, the log writer, multiprocessing's tracker
        writers = [p for p in others if "spawn_main" in _cmdline(p)]
        killed_at = time.time()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        _wait_gone(writers, 60.0)
        finished_s = time.time() - killed_at
        left = _wait_gone(others, 10.0)
    finally:
        child.kill()
        child.wait(timeout=30)
        _kill(others)
    path = log_path
    log = read_log(log_path)
    if log.truncated:
        path = tmp / f"recovered-{k}.mcap"
        recover(log_path, path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    last = summary.statistics.message_end_time / 1e9
    return {
        "lost_s": killed_at - last,
        "generations": len(read_log(path).generations),
        "children_end_s": finished_s,
        "outlived": len(left),
        "truncated": log.truncated,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=5)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--at", type=int, default=30, help="kill when the planner prints this generation")
    parser.add_argument("--seed", type=int, default=2, help="planner run --seed (2: a long mission)")
    parser.add_argument("--speedup", help="planner run --speedup (default: the site's 100)")
    parser.add_argument("--tree", type=Path, default=ROOT, help="the checkout whose planner flies")
    args = parser.parse_args()
    hogs = [subprocess.Popen(["python3", "-c", "while True: pass"]) for _ in range(args.hogs)]
    losses = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(2 * args.kills):
                if len(losses) == args.kills:
                    break
                r = one_kill(args.tree.resolve(), args.at, args.seed, args.speedup, Path(tmp), k)
                if r is None:
                    print(
                        f"run {k + 1}: the mission ended before generation {args.at}: not counted", flush=True
                    )
                    continue
                losses.append(r["lost_s"])
                print(
                    f"run {k + 1}: {r['lost_s']:.2f} s of exchanges lost, {r['generations']} generations "
                    f"in the log, {'truncated' if r['truncated'] else 'finished by the writer'}; the "
                    f"log writer ended {r['children_end_s']:.2f} s after the kill"
                    + (
                        f"; {r['outlived']} other child(ren) alive 10 s later (killed)"
                        if r["outlived"]
                        else ""
                    ),
                    flush=True,
                )
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait(timeout=10)
    print(
        f"median loss {statistics.median(losses):.2f} s over {len(losses)} kills beside {args.hogs} CPU hogs "
        f"({args.tree})"
    )


if __name__ == "__main__":
    main()
