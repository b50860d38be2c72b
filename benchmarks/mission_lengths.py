"""How long the searches of a mission are, in the vehicles' time: does the tail fit one battery pack?

    python benchmarks/mission_lengths.py [MISSION ...] [--trials 200] [--seed 1] [--jobs 2]

For each mission (default: the paper's synchronous four-source site and the main job, the same
site flown asynchronously), ``--trials`` in-process simulations with the mission's own stop rule;
prints the strict successes and the percentiles (50, 90, 95, 99, largest) of the generations and
of the vehicles' search time in minutes (time on station included: what the copters' packs pay),
and the median time at which the requirement was first met. ArduCopter SITL's pack hovers about
5.2 minutes from full to the 20% floor; take-off, deployment and the way home come out of it too.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from planner.experiments.montecarlo import run_trials
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = [ROOT / "missions" / "paper-4-sources.toml", ROOT / "missions" / "survey-4-sources.toml"]
PERCENTILES = (50, 90, 95, 99, 100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("missions", nargs="*", type=Path, default=DEFAULT)
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    print(f"{args.trials} trials each, seed {args.seed}, the mission's own stop; percentiles {PERCENTILES}")
    for path in args.missions:
        mission = load_mission(path)
        results = run_trials(mission, args.trials, args.seed, jobs=args.jobs, stop_mode="mission")
        generations = np.percentile([r.generations for r in results], PERCENTILES)
        minutes = np.percentile([60 * (r.vehicle_time_h or 0.0) for r in results], PERCENTILES)
        found = [60 * r.found_vehicle_time_h for r in results if r.found_vehicle_time_h is not None]
        print(
            f"{path.name} ({mission.algorithm.dispatch}): {sum(r.success for r in results)}/{len(results)} "
            f"strict successes; generations {' / '.join(f'{g:.0f}' for g in generations)}; "
            f"vehicles' search time {' / '.join(f'{m:.2f}' for m in minutes)} min; "
            f"requirement first met at a median {np.median(found):.2f} min",
            flush=True,
        )


if __name__ == "__main__":
    main()
