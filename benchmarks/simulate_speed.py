"""Trials per second of the in-process simulation on paper-4-sources (issue 18: 100 in <= 0.2 s).

    python benchmarks/simulate_speed.py [--repeats 7] [--trials 100] [--async-trials 20] [--baseline REV]

Times ``run_trials`` (100 trials, improved CSA) in this process, with 1 process and with 2, several
times each, flown as batches (the default, planner/experiments/batch.py) and one trial at a time
(``batch=False``, the engine before batching), interleaved, and prints the medians and their
ratios; the machine is shared, so medians, not minima.
Also times the whole ``planner simulate`` command once per repeat (interpreter start-up included),
and ``--async-trials`` trials of survey-4-sources (the main job's site and asynchronous dispatch,
with its mission stop) in 2 processes, batched and one at a time, as seconds a trial.
``--baseline REV`` (default 4ecde45, the engine as issue 18 found it) also times the same 100 trials
with 2 processes under the planner and missions of git revision REV, in a fresh interpreter each
repeat (imports done before the clock starts), interleaved with the rest, and prints the ratio:
issue 18's "at least 4x faster than today in the same run". Pass ``--baseline ''`` to skip it.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from planner.experiments.montecarlo import run_trials
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4-sources.toml"
SURVEY = MISSION.with_name("survey-4-sources.toml")
BASELINE = "4ecde45"
"""The commit before issue 18's first engine change (e50b0f6): 'today' in the issue's goal."""

BASELINE_CHILD = """
import sys, time
import planner
from planner.experiments.montecarlo import run_trials
from planner.mission import load_mission
assert planner.__file__.startswith(sys.argv[1]), planner.__file__
mission = load_mission("missions/paper-4-sources.toml")
run_trials(mission, 4, seed=0, jobs=1)
start = time.perf_counter()
run_trials(mission, int(sys.argv[2]), seed=int(sys.argv[3]), jobs=2)
print(time.perf_counter() - start)
"""


def extract(rev: str, into: Path) -> Path:
    """The planner and missions of git revision ``rev``, extracted under ``into``."""
    command = ["git", "archive", "--format=tar", rev, "planner", "missions"]
    run = subprocess.run(command, cwd=ROOT, capture_output=True, check=False)
    if run.returncode != 0:
        why = run.stderr.decode().strip()
        raise SystemExit(f"--baseline {rev}: not in this git checkout ({why}); --baseline '' skips it")
    archive = run.stdout
    (into / "tree.tar").write_bytes(archive)
    with tarfile.open(into / "tree.tar") as tar:
        tar.extractall(into, filter="data")
    return into


def baseline_wall(root: Path, trials: int, seed: int) -> float:
    """Seconds ``run_trials`` of the planner under ``root`` takes for ``trials`` trials, 2 processes."""
    run = subprocess.run(
        [sys.executable, "-c", BASELINE_CHILD, str(root), str(trials), str(seed)],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        check=True,
    )
    return float(run.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--async-trials", type=int, default=20)
    parser.add_argument("--baseline", default=BASELINE, help="git revision to compare with ('' to skip)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run(args, extract(args.baseline, Path(tmp)) if args.baseline else None)


def run(args: argparse.Namespace, baseline: Path | None) -> None:
    mission, survey = load_mission(MISSION), load_mission(SURVEY)
    run_trials(mission, 4, seed=0, jobs=1)  # warm caches and imports
    walls: dict[tuple[int, bool], list[float]] = {(j, b): [] for j in (1, 2) for b in (True, False)}
    command: list[float] = []
    before: list[float] = []
    asynchronous: dict[bool, list[float]] = {True: [], False: []}
    for r in range(args.repeats):
        for jobs, batch in walls:
            t = time.perf_counter()
            run_trials(mission, args.trials, seed=r, jobs=jobs, batch=batch)
            walls[jobs, batch].append(time.perf_counter() - t)
        if baseline is not None:
            before.append(baseline_wall(baseline, args.trials, r))
        t = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "planner.cli",
                "simulate",
                str(MISSION),
                "--trials",
                str(args.trials),
                "--seed",
                str(r),
                "--json",
                "--jobs",
                "2",
            ],
            check=True,
            capture_output=True,
        )
        command.append(time.perf_counter() - t)
        for batch in asynchronous if args.async_trials else ():
            t = time.perf_counter()
            run_trials(survey, args.async_trials, seed=r, jobs=2, stop_mode="mission", batch=batch)
            asynchronous[batch].append(time.perf_counter() - t)
    for (jobs, batch), values in walls.items():
        m = statistics.median(values)
        how = "batched" if batch else "one trial at a time"
        print(
            f"{args.trials} trials, {jobs} process(es), {how}: median {m:.3f} s = "
            f"{args.trials / m:.0f} trials/s (min {min(values):.3f}, max {max(values):.3f}, "
            f"{args.repeats} repeats)"
        )
    median = {key: statistics.median(values) for key, values in walls.items()}
    for jobs in (1, 2):
        print(
            f"batched over one at a time, {jobs} process(es): {median[jobs, False] / median[jobs, True]:.2f}x"
        )
    print(f"speed-up of 2 processes over 1, batched: {median[1, True] / median[2, True]:.2f}x")
    if before:
        then = statistics.median(before)
        print(
            f"{args.trials} trials, 2 processes, the planner of {args.baseline} (before issue 18): median "
            f"{then:.3f} s (min {min(before):.3f}, max {max(before):.3f}); batched now "
            f"{then / median[2, True]:.2f}x faster, one at a time now {then / median[2, False]:.2f}x"
        )
    print(
        f"whole 'planner simulate --trials {args.trials} --jobs 2' command: "
        f"median {statistics.median(command):.3f} s"
    )
    if args.async_trials:
        sync_per_trial = median[2, True] / args.trials
        for batch, values in asynchronous.items():
            per_trial = statistics.median(values) / args.async_trials
            how = "batched" if batch else "one trial at a time"
            print(
                f"{args.async_trials} trials of survey-4-sources (asynchronous dispatch, mission stop), "
                f"2 processes, {how}: median {per_trial:.3f} s a trial, {per_trial / sync_per_trial:.1f}x a "
                f"batched synchronous paper-4-sources trial"
            )
        ratio = statistics.median(asynchronous[False]) / statistics.median(asynchronous[True])
        print(f"asynchronous, batched over one at a time, 2 processes: {ratio:.2f}x")


if __name__ == "__main__":
    main()
