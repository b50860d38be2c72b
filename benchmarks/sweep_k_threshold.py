"""How the declaration period K, the gas threshold and the settle rule move success and search time.

    python benchmarks/sweep_k_threshold.py [--mission missions/paper-4-sources.toml] [--trials 100]

Every cell runs the same trials (same seed) of the paper-faithful improved CSA (``improved-paper``,
``--algorithm improved`` for the default) with one parameter changed from the mission file;
prints a Markdown table. docs/algorithm.md quotes its output.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

from planner.experiments.montecarlo import run_trials, summarise, with_algorithm
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default=str(ROOT / "missions" / "paper-4-sources.toml"))
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--algorithm", default="improved-paper", choices=["improved-paper", "improved"])
    args = parser.parse_args()
    mission = with_algorithm(load_mission(args.mission), args.algorithm)
    cells = [("declaration_period", k) for k in (1, 3, 5, 10, 20)]
    cells += [("gas_threshold", g) for g in (0.05, 0.1, 0.2, 0.3, 0.5, 1.0)]
    cells += [("settle_generations", s) for s in (0, 3, 6)]
    print(f"{Path(args.mission).name}, {args.algorithm}, {args.trials} trials per cell, seed {args.seed}\n")
    print(
        "| parameter | value | success (95% Wilson) | median search time h "
        "| mean loc. error m | false / trial |"
    )
    print("|---|---|---|---|---|---|")
    for key, value in cells:
        variant = dataclasses.replace(
            mission, algorithm=dataclasses.replace(mission.algorithm, **{key: value})
        )
        s = summarise(args.algorithm, run_trials(variant, args.trials, args.seed, args.jobs))
        low, high = s.success_rate_ci95
        median = "-" if s.median_search_time_h is None else f"{s.median_search_time_h:.3f}"
        error = "-" if s.mean_localisation_error_m is None else f"{s.mean_localisation_error_m:.2f}"
        print(
            f"| {key} | {value} | {s.success_rate:.0%} ({low:.0%}-{high:.0%}) | {median} | {error} "
            f"| {s.mean_false_declarations:.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
