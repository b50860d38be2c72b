"""Trials per second of the in-process simulation on paper-4-sources (issue 18: 100 in <= 0.2 s).

    python benchmarks/simulate_speed.py [--repeats 7] [--trials 100] [--async-trials 20]

Times ``run_trials`` (100 trials, improved CSA) in this process, with 1 process and with 2, several
times each, flown as batches (the default, planner/experiments/batch.py) and one trial at a time
(``batch=False``, the engine before batching), interleaved, and prints the medians and their
ratios; the machine is shared, so medians, not minima.
Also times the whole ``planner simulate`` command once per repeat (interpreter start-up included),
and ``--async-trials`` trials of survey-4-sources (the main job's site and asynchronous dispatch,
with its mission stop) in 2 processes, batched and one at a time, as seconds a trial.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

from planner.experiments.montecarlo import run_trials
from planner.mission import load_mission

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4-sources.toml"
SURVEY = MISSION.with_name("survey-4-sources.toml")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--async-trials", type=int, default=20)
    args = parser.parse_args()
    mission, survey = load_mission(MISSION), load_mission(SURVEY)
    run_trials(mission, 4, seed=0, jobs=1)  # warm caches and imports
    walls: dict[tuple[int, bool], list[float]] = {(j, b): [] for j in (1, 2) for b in (True, False)}
    command: list[float] = []
    asynchronous: dict[bool, list[float]] = {True: [], False: []}
    for r in range(args.repeats):
        for jobs, batch in walls:
            t = time.perf_counter()
            run_trials(mission, args.trials, seed=r, jobs=jobs, batch=batch)
            walls[jobs, batch].append(time.perf_counter() - t)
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
