"""Issue 16's simulation acceptance: synchronous against asynchronous dispatch of the default engine.

    python benchmarks/dispatch.py [--trials 100] [--seed 7] [--layouts 20] [--layout-seed 2718]

Every paper scenario and the small-swarm mission (missions/), then ``--layouts`` random layouts of a
seed never used before, each flown with ``dispatch = "synchronous"`` and ``"asynchronous"``, with the
requirement stop and with the mission's own stop rule, all on one process pool. Prints per
scenario: strict success of each (requirement stop / mission stop), the median vehicles' search time
at which the requirement was met (time on station included: for the synchronous search that is
t_total plus one dwell per generation), and the ratio synchronous / asynchronous (goal >= 2); then
the same at the mission's own stop.
"""

from __future__ import annotations

import argparse
import time
from statistics import median

from stop_rule import MISSIONS, SCENARIOS  # the same scenarios as issue 15's benchmark

from planner.experiments.layouts import random_layouts
from planner.experiments.montecarlo import run_cells, summarise, with_dispatch
from planner.mission import Mission, load_mission

MODES = ("synchronous", "asynchronous")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--layouts", type=int, default=20)
    parser.add_argument("--layout-seed", type=int, default=2718)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    scenarios: dict[str, Mission] = {name: load_mission(MISSIONS / f"{name}.toml") for name in SCENARIOS}
    for i, layout in enumerate(random_layouts(args.layouts, args.layout_seed)):
        scenarios[f"layout {i}: {layout.site.description}"] = layout
    cells = {(name, mode): with_dispatch(m, mode) for name, m in scenarios.items() for mode in MODES}
    start = time.perf_counter()
    found = run_cells(cells, args.trials, args.seed, args.jobs, stop_mode="requirement")
    stopped = run_cells(cells, args.trials, args.seed, args.jobs, stop_mode="mission")
    print(
        f"{args.trials} trials per scenario and mode, seed {args.seed}, layouts of seed {args.layout_seed}; "
        "times are the vehicles' median search times in hours (time on station included)"
    )
    print(
        f"{'scenario':44} {'sync ok':>8} {'async ok':>9} {'sync h':>7} {'async h':>7} {'ratio':>6}"
        f" | {'sync ok':>8} {'async ok':>9} {'sync h':>7} {'async h':>7} {'ratio':>6}"
    )
    print(f"{'':44} {'requirement stop':^42} | {'mission stop':^42}")
    worst, ratios, stop_ratios = 1.0, [], []
    for name in scenarios:
        row = []
        for results, key in ((found, "median_found_vehicle_time_h"), (stopped, "median_vehicle_time_h")):
            sync, asyn = (summarise("improved", results[(name, mode)]) for mode in MODES)
            worst = min(worst, sync.success_rate, asyn.success_rate)
            a, b = getattr(sync, key), getattr(asyn, key)
            ratio = None if a is None or not b else a / b
            (ratios if results is found else stop_ratios).append(ratio)
            row.append(
                f"{sync.success_rate:8.0%} {asyn.success_rate:9.0%} {_h(a)} {_h(b)} {'-':>6}"
                if ratio is None
                else f"{sync.success_rate:8.0%} {asyn.success_rate:9.0%} {_h(a)} {_h(b)} {ratio:6.2f}"
            )
        print(f"{name[:44]:44} {row[0]} | {row[1]}")
    known = [r for r in ratios if r is not None]
    known_stop = [r for r in stop_ratios if r is not None]
    print(
        f"worst strict success {worst:.0%}; median ratio {median(known):.2f} (requirement stop), "
        f"{median(known_stop):.2f} (mission stop); scenarios at >= 2x: {sum(r >= 2 for r in known)} of "
        f"{len(known)}; {time.perf_counter() - start:.0f} s wall"
    )


def _h(value: float | None) -> str:
    return f"{'-':>7}" if value is None else f"{value:7.4f}"


if __name__ == "__main__":
    main()
