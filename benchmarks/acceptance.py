"""Issue 2's acceptance table: 100 trials of every paper mission, classical and improved CSAs, one seed.

The paper's improved-CSA figures stand beside ``improved-paper`` (the paper-faithful engine);
``improved``, the default, goes beyond the paper (docs/algorithm.md) and has no paper figure.

    python benchmarks/acceptance.py [--trials 100] [--seed 1] [--jobs 2]

Prints a Markdown table with the paper's figures beside ours (the same numbers the README quotes).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from planner.experiments.montecarlo import run_trials, summarise, with_algorithm
from planner.mission import load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"

# (mission, paper's classical accuracy, paper's improved accuracy, paper's classical / improved median time h)
PAPER = {
    "paper-2-sources": ("100%", "98%", 0.4508, 0.4467),
    "paper-4-sources": ("98% (Fig. 5; Table 2: 100%)", "95% (Fig. 5; Table 2: 97%)", 0.8376, 0.8294),
    "paper-far-start": ("16%", "85%", None, None),
    "paper-6-sources": ("98%", "98%", 0.9926, 1.3213),
    "paper-7-sources": ("97%", "96%", 1.1013, 2.6410),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    print(f"{args.trials} trials per cell, seed {args.seed}, {args.jobs} processes, strict requirement\n")
    print(
        "| mission | algorithm | success (95% Wilson) | paper | median search time h (quartiles) "
        "| paper h | mean loc. error m | false / missed per trial |"
    )
    print("|---|---|---|---|---|---|---|---|")
    started = time.perf_counter()
    for name, (paper_c, paper_i, time_c, time_i) in PAPER.items():
        mission = load_mission(MISSIONS / f"{name}.toml")
        for algorithm, paper_rate, paper_time in (
            ("classical", paper_c, time_c),
            ("improved-paper", paper_i, time_i),
            ("improved", "beyond the paper", None),
        ):
            s = summarise(
                algorithm, run_trials(with_algorithm(mission, algorithm), args.trials, args.seed, args.jobs)
            )
            low, high = s.success_rate_ci95
            if s.median_search_time_h is None:
                timing = "-"
            else:
                q1, q3 = s.search_time_quartiles_h
                timing = f"{s.median_search_time_h:.3f} ({q1:.3f}-{q3:.3f})"
            error = "-" if s.mean_localisation_error_m is None else f"{s.mean_localisation_error_m:.2f}"
            print(
                f"| {name} | {algorithm} | {s.success_rate:.0%} ({low:.0%}-{high:.0%}) "
                f"| {paper_rate} | {timing} "
                f"| {paper_time if paper_time is not None else 'n/a'} | {error} "
                f"| {s.mean_false_declarations:.2f} / {s.mean_missed_sources:.2f} |",
                flush=True,
            )
    print(f"\nwall time {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
