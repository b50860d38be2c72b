"""Closed-loop missions over MAVLink against sitl_mock: success rate and wall time per mission.

    python benchmarks/closed_loop.py [--mission missions/paper-4-sources.toml] [--missions 20]
                                     [--speedup 100] [--first-seed 1]

Each mission starts the mission's mock vehicles in a child process (as ``planner run`` does),
flies the whole mission with the ground station over UDP on 127.0.0.1, brings the vehicles home,
and is judged against the simulated sources by the engine issue's strict rule. Prints one line
per mission and the totals (success with a 95% Wilson interval, median wall and mission time).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from planner.experiments.montecarlo import wilson_interval
from planner.field import fly, mock_vehicles
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default=str(ROOT / "missions" / "paper-4-sources.toml"))
    parser.add_argument("--missions", type=int, default=20)
    parser.add_argument("--speedup", type=float, default=100.0)
    parser.add_argument("--first-seed", type=int, default=1)
    args = parser.parse_args()
    mission = load_mission(args.mission)
    print(
        f"{Path(args.mission).name}: {mission.swarm.robots} mock vehicles, speed-up {args.speedup:g}, "
        f"{args.missions} missions\n",
        flush=True,
    )
    walls, times, successes = [], [], 0
    for seed in range(args.first_seed, args.first_seed + args.missions):
        started = time.monotonic()
        with mock_vehicles(args.mission, mission, seed, args.speedup) as links:
            result = fly(mission, links, seed, events=lambda text: None)
        wall = time.monotonic() - started
        data = result.to_dict(mission)
        successes += bool(data.get("success"))
        walls.append(wall)
        if data["mission_time_s"] is not None:
            times.append(data["mission_time_s"])
        print(
            f"seed {seed}: {'success' if data.get('success') else 'FAILED '} {len(data['sources'])} sources, "
            f"{data['generations']} generations, mission time {data['mission_time_s'] or 0:.0f} s, "
            f"lost {data['vehicles_lost']}, wall {wall:.1f} s, {data['stopped_by']}",
            flush=True,
        )
    low, high = wilson_interval(successes, args.missions)
    print(
        f"\nsuccess {successes}/{args.missions} = {successes / args.missions:.0%} "
        f"(95% Wilson {low:.0%}-{high:.0%})"
    )
    print(
        f"median wall time per mission {statistics.median(walls):.1f} s; "
        f"median mission time {statistics.median(times) / 60:.1f} min (simulated)"
    )


if __name__ == "__main__":
    main()
