"""Issue 15's acceptance for the evidence stop rule: strict success and overrun with ``--stop mission``.

    python benchmarks/stop_rule.py [--trials 100] [--seed 7] [--layouts 20] [--layout-seed 1515]
                                   [--dispatch asynchronous]

Runs every paper scenario and the small-swarm mission (missions/), then ``--layouts`` random layouts
of a seed never used before, all by the missions' own stop rules (no ground truth), on one process
pool. Prints per scenario: strict success with its 95% Wilson interval, the median search time at
which the requirement was first met (found), at which the mission stopped, their median ratio
(overrun; goal <= 1.3), and the median time the coverage took (covered). Where covered >= found,
the stop waited for the coverage, not for the sources. ``--dispatch`` flies every scenario with that
dispatch (default: each mission's own; the paper scenarios and the layouts are synchronous).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from planner.experiments.layouts import random_layouts
from planner.experiments.montecarlo import run_cells, summarise, with_dispatch
from planner.mission import Mission, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
SCENARIOS = (
    "paper-2-sources",
    "paper-4-sources",
    "paper-6-sources",
    "paper-7-sources",
    "paper-far-start",
    "small-swarm",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--layouts", type=int, default=20)
    parser.add_argument("--layout-seed", type=int, default=1515)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--dispatch", choices=("synchronous", "asynchronous"), default=None)
    args = parser.parse_args()
    cells: dict[str, Mission] = {name: load_mission(MISSIONS / f"{name}.toml") for name in SCENARIOS}
    for i, layout in enumerate(random_layouts(args.layouts, args.layout_seed)):
        cells[f"layout {i}: {layout.site.description}"] = layout
    if args.dispatch is not None:
        cells = {name: with_dispatch(m, args.dispatch) for name, m in cells.items()}
    start = time.perf_counter()
    how = "" if args.dispatch is None else f", {args.dispatch} dispatch"
    print(f"{args.trials} trials per scenario, seed {args.seed}, layouts of seed {args.layout_seed}{how}")
    columns = f"{'success':>8} {'95% CI':>13} {'found h':>8} {'stop h':>8} {'overrun':>8} {'covered h':>9}"
    print(f"{'scenario':58} {columns}", flush=True)
    worst_rate, overruns = 1.0, []
    for name, mission in cells.items():  # one at a time, each printed as it ends: a long run says what it has
        trials = run_cells({name: mission}, args.trials, args.seed, args.jobs, stop_mode="mission")[name]
        s = summarise("improved", trials)
        worst_rate = min(worst_rate, s.success_rate)
        overruns.append(s.median_overrun or float("nan"))
        low, high = s.success_rate_ci95
        print(
            f"{name[:58]:58} {s.success_rate:8.0%} {low:6.0%}-{high:<6.0%} {_h(s.median_found_time_h)} "
            f"{_h(s.median_search_time_h)} {_ratio(s.median_overrun)} {_h(s.median_covered_time_h, 9)}",
            flush=True,
        )
    print(
        f"worst strict success {worst_rate:.0%}; scenarios with overrun <= 1.3: "
        f"{sum(o <= 1.3 for o in overruns)} of {len(overruns)}; {time.perf_counter() - start:.0f} s wall"
    )


def _h(value: float | None, width: int = 8) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:{width}.4f}"


def _ratio(value: float | None) -> str:
    return f"{'-':>8}" if value is None else f"{value:8.2f}"


if __name__ == "__main__":
    main()
