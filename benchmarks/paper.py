"""Issue 6: reproduce every result of the paper's Section 4, with the GSO peer and the oracle bound.

    python benchmarks/paper.py [--trials 100] [--seed 1] [--jobs 2] [--out docs/results.md]

Runs Figure 5 (uniform start), Figure 7 (far start), Tables 1-2 (sources 1-2 .. 1-7) and
Tables 3-4 (10-70 cuckoos, N-hat = ceil(12% N)) for the classical CSA, the improved CSA and GSO,
100 trials per cell with one fixed seed, and writes docs/results.md and docs/figures/*.png.
Figures need matplotlib (pip install '.[plots]'); without it the tables are still written.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from planner.experiments.paper import paper_scenarios, results_markdown, run_reproduction, write_figures
from planner.report import progress_bar

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    args = parser.parse_args()
    started = time.perf_counter()
    load_start = f"{os.getloadavg()[0]:.1f}"
    scenarios = paper_scenarios(ROOT / "missions")
    total = args.trials * len(scenarios) * 3
    with progress_bar(total, "paper Section 4") as advance:
        repro = run_reproduction(scenarios, args.trials, args.seed, args.jobs, progress=advance)
    facts: dict[str, object] = {}
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(
            "matplotlib is missing (pip install '.[plots]'): figures NOT written, tables only",
            file=sys.stderr,
        )
    else:
        facts = write_figures(repro, ROOT / "missions", args.out.parent / "figures")
    wall = time.perf_counter() - started
    facts |= {"load_start": load_start, "load_end": f"{os.getloadavg()[0]:.1f}"}
    command = f"python benchmarks/paper.py --trials {args.trials} --seed {args.seed} --jobs {args.jobs}"
    previous = args.out.read_text(encoding="utf-8") if args.out.exists() else ""  # keeps "Beyond the paper"
    args.out.write_text(results_markdown(repro, command, facts, wall, previous), encoding="utf-8")
    print(f"wrote {args.out}; total wall time {wall:.1f} s ({args.jobs} processes, {total} trials)")


if __name__ == "__main__":
    main()
