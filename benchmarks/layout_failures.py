"""Why the default engine fails on random layouts: runs chosen layouts alone and classifies each failure.

    python benchmarks/layout_failures.py [--layouts 12 18] [--trials 30] [--seed 1] [--jobs 2]
        [--max-generations 3000] [--set coverage_sweep=true ...]

Each trial is ``run_trial``'s (same streams, strict one-to-one requirement, budget), except that
it also stops at ``--max-generations`` (a failing trial otherwise flies thousands of generations
to the budget). A failed trial is classed by what its final state shows, per true source:

- ``displaced``: a declaration is the nearest to the source but farther than b/2 (a plume's tail);
- ``covered``: no declaration near it, but it lies inside a territory (merged with another source's,
  or a square declared next to it);
- ``unvisited``: no declaration near it and its coverage cell was never sampled;
- ``visited``: sampled, not declared, not covered (the swarm passed it by);
and per false declaration: ``extra`` (the nearest source is matched by another declaration).
``--set name=value`` changes one field of the default's ``[algorithm.extensions]`` (compared
against the default in the same run when ``--compare`` is given).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from planner.experiments.layouts import random_layouts
from planner.experiments.montecarlo import build_trial, requirement_for
from planner.experiments.paper import paper_scenarios
from planner.loop import StopReason, run_mission
from planner.mission.schema import Mission
from planner.scoring import match_sources


def _value(text: str) -> object:
    return json.loads(text) if text not in ("None", "none") else None


def variant(mission: Mission, changes: dict[str, object]) -> Mission:
    ext = dataclasses.replace(mission.algorithm.extensions, **changes)  # type: ignore[arg-type]
    return dataclasses.replace(mission, algorithm=dataclasses.replace(mission.algorithm, extensions=ext))


def classify(mission: Mission, seed: int, trial: int, cap: int) -> dict[str, object]:
    """One trial, its outcome and (if it failed) what went wrong with each source."""
    engine, fleet, plume = build_trial(mission, seed, trial)
    stop = dataclasses.replace(mission.stop, stall_generations=None, max_generations=cap)
    outcome = run_mission(engine, fleet, stop, requirement_for(mission, plume))
    result: dict[str, object] = {
        "trial": trial,
        "success": outcome.stop_reason is StopReason.REQUIREMENT,
        "time_h": outcome.search_time_s / 3600,
        "generations": outcome.generations,
        "stop": outcome.stop_reason.value,
    }
    if result["success"]:
        return result
    side = mission.algorithm.territory_side
    declared, truth = engine.declared_sources, plume.sources_xy
    m = match_sources(declared, truth, side / 2)
    classes: list[str] = []
    unmatched = [i for i in range(len(truth)) if i not in m.matched_truth]
    for i in unmatched:
        d = np.linalg.norm(declared - truth[i], axis=1) if len(declared) else np.array([np.inf])
        if len(declared) and d.min() <= 2 * side:
            classes.append(f"displaced({d.min() / side:.1f}b)")
        elif bool(engine.in_territory(truth[i][None, :])[0]):
            classes.append("covered")
        else:
            visited = getattr(engine, "visited", None)
            seen = False
            if visited is not None:
                cell = np.floor((truth[i] - engine.area.lower) / engine._cell).astype(int)
                seen = bool(visited[min(cell[1], visited.shape[0] - 1), min(cell[0], visited.shape[1] - 1)])
            classes.append("visited" if seen else "unvisited")
    extra = m.false_declarations - len([c for c in classes if c.startswith("displaced")])
    classes += ["extra"] * max(0, extra)
    result |= {
        "classes": classes,
        "declared": len(declared),
        "sources": len(truth),
        "territory_fraction": engine.territory_fraction(),
    }
    return result


def _task(args: tuple[Mission, int, int, int]) -> dict[str, object]:
    return classify(*args)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=int, nargs="+", default=[12, 18])
    parser.add_argument("--count", type=int, default=20, help="layouts drawn (the indices pick from them)")
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--first-trial", type=int, default=0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--max-generations", type=int, default=3000)
    parser.add_argument("--set", action="append", default=[], help="extensions field=value (JSON value)")
    parser.add_argument("--compare", action="store_true", help="also run the unchanged default")
    parser.add_argument("--verbose", action="store_true")
    parser.add_argument("--paper", action="store_true", help="the indices pick the 9 paper scenarios instead")
    args = parser.parse_args()
    changes = {k: _value(v) for k, v in (s.split("=", 1) for s in args.set)}
    if args.paper:
        layouts = [s.mission for s in paper_scenarios(Path(__file__).resolve().parent.parent / "missions")]
    else:
        layouts = random_layouts(args.count, args.seed)
    variants = {"variant" if changes else "default": changes}
    if args.compare and changes:
        variants = {"default": {}, **variants}
    started = time.perf_counter()
    trials = range(args.first_trial, args.first_trial + args.trials)
    tasks = [
        (name, i, (variant(layouts[i], ch), args.seed, t, args.max_generations))
        for name, ch in variants.items()
        for i in args.layouts
        for t in trials
    ]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_task, [t[2] for t in tasks], chunksize=1))
    for name in variants:
        total_ok = total = 0
        print(f"== {name} {variants[name]}")
        for i in args.layouts:
            rows = [r for t, r in zip(tasks, results, strict=True) if t[0] == name and t[1] == i]
            ok = [r for r in rows if r["success"]]
            total_ok, total = total_ok + len(ok), total + len(rows)
            times = sorted(float(r["time_h"]) for r in ok)  # type: ignore[arg-type]
            med = f"{times[len(times) // 2]:.3f} h" if times else "-"
            kinds = Counter(c.split("(")[0] for r in rows if not r["success"] for c in r["classes"])  # type: ignore[union-attr]
            print(f"layout {i}: {len(ok)}/{len(rows)} median {med}; failures: {dict(kinds)}")
            if args.verbose:
                for r in rows:
                    if not r["success"]:
                        print("   ", r)
        print(f"pooled {total_ok}/{total}")
    print(f"wall {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
