"""Wall seconds per simulated hour of the puff plume sampled by 50 vehicles at 4 Hz (target: seconds).

    PYTHONPATH=. python benchmarks/puff_cost.py [--repeats 3] [--hours 1] [--points 50]

The field is missions/paper-4-sources-puff.toml's (4 sources, 50 m x 50 m, 2 puffs/s each). The
points walk at 1 m/s in random directions inside the area, as vehicles would, and the field is
asked every 0.25 simulated seconds in two patterns: "batched", one call with all points per tick
(what an in-process fleet can do), and "per vehicle", one call per point per tick (what sampling
vehicle by vehicle costs). Each pattern runs ``--repeats`` times with a new field seed; the
medians of wall and of this process's CPU seconds are printed, with the batched cost of the
steady GDM and of its intermittent hits (``kind = "intermittent"``, same mean) for comparison.
The machine is shared, so medians, not minima, and CPU beside wall.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from planner.mission import load_mission
from planner.mission.schema import Mission
from planner.world.build import gas_field, mean_plume
from planner.world.field import GasField
from planner.world.intermittent import IntermittentField, IntermittentModel

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4-sources-puff.toml"
RATE_HZ = 4.0


def walks(mission: Mission, points: int, ticks: int, rng: np.random.Generator) -> np.ndarray:
    """(ticks, points, 2) positions of points walking at 1 m/s, reflected at the area's edges."""
    a = mission.area
    heading = rng.uniform(0, 2 * np.pi, (ticks, points)).cumsum(axis=0) * 0.05
    step = np.stack([np.cos(heading), np.sin(heading)], axis=-1) / RATE_HZ
    start = rng.uniform([a.x_min, a.y_min], [a.x_max, a.y_max], (points, 2))
    free = start + step.cumsum(axis=0)
    low, span = np.array([a.x_min, a.y_min]), np.array([a.x_max - a.x_min, a.y_max - a.y_min])
    folded = np.mod(free - low, 2 * span)
    return low + np.where(folded > span, 2 * span - folded, folded)


def batched(field: GasField, path: np.ndarray) -> float:
    total = 0.0
    for k in range(len(path)):
        total += float(field.concentration(path[k], k / RATE_HZ).sum())
    return total


def per_vehicle(field: GasField, path: np.ndarray) -> float:
    total = 0.0
    for k in range(len(path)):
        t = k / RATE_HZ
        for point in path[k]:
            total += float(field.concentration(point, t))
    return total


def timed(
    run: Callable[[GasField, np.ndarray], float], field: GasField, path: np.ndarray
) -> tuple[float, float]:
    """(wall, this process's CPU) seconds of one run: on a shared machine the two differ."""
    wall, cpu = time.perf_counter(), time.process_time()
    run(field, path)
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--points", type=int, default=50)
    args = parser.parse_args()
    mission = load_mission(MISSION)
    sim = mission.simulation
    assert sim is not None
    ticks = int(args.hours * 3600 * RATE_HZ)
    path = walks(mission, args.points, ticks, np.random.default_rng(0))
    names = ("batched", "per vehicle", "GDM", "intermittent")
    walls: dict[str, list[float]] = {name: [] for name in names}
    cpus: dict[str, list[float]] = {name: [] for name in names}
    puffs: list[int] = []
    gdm = mean_plume(sim)
    hits = IntermittentModel(**{f: getattr(gdm.model, f) for f in ("wind_speed", "diffusion")})
    for r in range(args.repeats):
        runs = (
            ("batched", batched, gas_field(sim, np.random.default_rng(r), mission.area)),
            ("per vehicle", per_vehicle, gas_field(sim, np.random.default_rng(r), mission.area)),
            ("GDM", batched, gdm),
            ("intermittent", batched, IntermittentField(sim.sources, hits, np.random.default_rng(r))),
        )
        for name, run, field in runs:
            wall, cpu = timed(run, field, path)
            walls[name].append(wall / args.hours)
            cpus[name].append(cpu / args.hours)
            if name == "batched":
                puffs.append(len(field.ages))  # type: ignore[attr-defined]
    print(
        f"puff plume of {MISSION.name}: {args.points} points at {RATE_HZ:g} Hz, "
        f"{args.hours:g} simulated h, {args.repeats} repeats; {statistics.median(puffs):.0f} live puffs "
        "at the end (median)"
    )
    for name, values in walls.items():
        shown = ", ".join(f"{v:.2f}" for v in values)
        print(
            f"  {name:12s} median {statistics.median(values):6.2f} wall s per simulated hour ({shown}); "
            f"CPU {statistics.median(cpus[name]):6.2f} s"
        )
    ratio = statistics.median(walls["per vehicle"]) / statistics.median(walls["batched"])
    print(f"  per vehicle / batched: {ratio:.1f}x")


if __name__ == "__main__":
    main()
