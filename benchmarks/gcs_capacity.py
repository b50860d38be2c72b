"""How many vehicles one ground-station process drives with every generation's targets delivered.

    python benchmarks/gcs_capacity.py [--counts 50,100,150,200] [--generations 5] [--speedup 5]

For each count N: N sitl_mock vehicles in a child process (paper-4-sources' site), one ground
station in this process. It connects, arms and launches all N, then flies ``--generations``
generations of random targets over the whole area; a generation counts as delivered when every
vehicle confirmed its target, arrived and reported its gas. Prints, per N, the delivered
generations, the median wall time per generation, and this process's CPU time per generation
(the ground station's own cost, whatever the mock's).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from planner.engine import Targets
from planner.field import mock_vehicles
from planner.fleets.mavlink import FleetError, MavlinkFleet
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4-sources.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="50,100,150,200")
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--speedup", type=float, default=5.0)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    text = MISSION.read_text()
    for count in (int(c) for c in args.counts.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "site.toml"
            path.write_text(text.replace("robots = 50", f"robots = {count}"))
            mission = load_mission(path)
            flight = dataclasses.replace(mission.flight, dwell_s=1.0, samples_per_nest=2)
            walls, cpus, delivered = [], [], 0
            try:
                with mock_vehicles(str(path), mission, 1, args.speedup, timeout=120) as links:
                    fleet = MavlinkFleet(links, mission.site.origin, flight, mission.ground_station, 2.0)
                    try:
                        fleet.connect()
                        fleet.prepare()
                        ids = tuple(v.sysid for v in links)
                        for g in range(args.generations):
                            targets = Targets(g, ids, mission.area.uniform(rng, count) * 0.5 + 12.5)
                            wall, cpu = time.monotonic(), time.process_time()
                            report = fleet.fly_to(targets)
                            walls.append(time.monotonic() - wall)
                            cpus.append(time.process_time() - cpu)
                            delivered += len(report.robot_ids) == count
                    finally:
                        fleet.close()
            except FleetError as exc:
                print(f"{count} vehicles: could not fly ({exc})", flush=True)
                continue
            print(
                f"{count} vehicles: {delivered}/{args.generations} generations delivered to every vehicle; "
                f"median {statistics.median(walls):.2f} s wall and {statistics.median(cpus):.2f} s "
                f"ground-station CPU per generation (speed-up {args.speedup:g})",
                flush=True,
            )


if __name__ == "__main__":
    main()
