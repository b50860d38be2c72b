"""Exact results of a fixed set of trials, to check that an engine change keeps every stream.

    python benchmarks/golden_trials.py OUT.txt       # before the change, then after, then: cmp
    python benchmarks/golden_trials.py OUT.txt --batch   # each case's trials as one batch (run_batch)

Runs 133 trials (about 30 s on one core): the requirement stop and the mission stop on six mission
files, the main job's asynchronous site both ways, and four random layouts (seed 4242)
synchronously and asynchronously; writes one line per trial, every field of its ``TrialResult``
as ``repr`` (floats to the last bit). A change meant to be a pure speed-up must leave the file
identical. ``--batch`` flies each case's trials through ``run_batch`` (one batch where the mission
allows, planner/experiments/batch.py): its file must be identical to the one-trial-at-a-time file.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from planner.experiments.batch import run_batch
from planner.experiments.layouts import random_layouts
from planner.experiments.montecarlo import StopMode, run_trial, with_dispatch
from planner.mission import Mission, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
FILES = (
    "paper-4-sources",
    "paper-7-sources",
    "small-swarm",
    "paper-4-sources-puff",
    "landfill-methane",
    "harbour-tank-farm",
)


def cases() -> list[tuple[str, Mission, int, StopMode]]:
    """(label, mission, trials, stop) in a fixed order."""
    out: list[tuple[str, Mission, int, StopMode]] = []
    for name in FILES:
        mission = load_mission(MISSIONS / f"{name}.toml")
        out += [(name, mission, 12, "requirement"), (f"{name}/mission", mission, 6, "mission")]
    survey = load_mission(MISSIONS / "survey-4-sources.toml")
    out += [("survey/mission", survey, 3, "mission"), ("survey/requirement", survey, 2, "requirement")]
    for k, layout in enumerate(random_layouts(4, 4242)):
        out += [
            (f"layout{k}/mission", layout, 4, "mission"),
            (f"layout{k}/async", with_dispatch(layout, "asynchronous"), 1, "mission"),
        ]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="file to write the trials' results to")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--batch", action="store_true", help="fly each case's trials as one batch")
    args = parser.parse_args()
    start, lines = time.perf_counter(), []
    for label, mission, trials, stop in cases():
        if args.batch:
            results = run_batch(mission, args.seed, list(range(trials)), stop)
        else:
            results = [run_trial(mission, args.seed, t, stop) for t in range(trials)]
        for t, result in enumerate(results):
            lines.append(f"{label} {t} {dataclasses.astuple(result)!r}\n")
    args.out.write_text("".join(lines))
    print(f"{len(lines)} trials in {time.perf_counter() - start:.1f} s -> {args.out}")


if __name__ == "__main__":
    main()
