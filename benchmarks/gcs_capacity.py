"""How many vehicles one ground-station process drives with every generation's targets delivered.

    python benchmarks/gcs_capacity.py [--counts 50,100,150,200,250] [--generations 5] [--speedup 5]
                                      [--profile FILE] [--log]

For each count N: N sitl_mock vehicles in a child process (paper-4-sources' site), one ground
station in this process. It connects, arms and launches all N, then flies ``--generations``
generations of random targets over the whole area; a generation counts as delivered when every
vehicle confirmed its target, arrived and reported its gas. Prints, per N, the delivered
generations and targets confirmed, the median wall time per generation, this process's CPU time
per generation (the ground station's own cost, whatever the mock's) and as a share of one core
(issue 18's goal: 250 vehicles at speed-up 5 within 0.6 of a core), and the ground station's
wall-clock latencies (planner/fleets/latency.py): from a generation's last nest reading to the
next targets all sent, and from a target sent to its confirmation, p50 and p99.

The share of a core is given twice: CPU seconds over wall seconds, and CPU seconds over the
vehicles' own elapsed seconds (the fleet clock, planner/mavlink/clock.py) divided by the speed-up.
The second is what the ground station costs per second of a fleet running at that speed-up, and
does not grow when a loaded machine slows the mock down (the wall-based one does).

``--log``: every frame also goes to a flight log, as in ``planner run`` (the ground station appends
each frame to a batch that a writer process turns into MCAP: ``planner/log/process.py``); the CPU
figures then include what logging costs the ground station (not the writer's own CPU).

``--profile FILE``: after the measured generations, one more flown under cProfile (this process
only: the ground station), its statistics written to FILE and the top functions printed.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import dataclasses
import pstats
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from planner.engine import Targets
from planner.field import mock_vehicles
from planner.fleets.mavlink import POLL_WALL_S, FleetError, MavlinkFleet
from planner.log.process import LogProcess
from planner.log.records import RunInfo
from planner.mission import load_mission
from planner.mission.schema import Mission, VehicleLink

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4-sources.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="50,100,150,200,250")
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--speedup", type=float, default=5.0)
    parser.add_argument("--profile", type=Path, default=None, help="cProfile one extra generation to FILE")
    parser.add_argument("--log", action="store_true", help="log every frame, as planner run does")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    text = MISSION.read_text()
    for count in (int(c) for c in args.counts.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "site.toml"
            path.write_text(text.replace("robots = 50", f"robots = {count}"))
            mission = load_mission(path)
            flight = dataclasses.replace(mission.flight, dwell_s=1.0, samples_per_nest=2)
            walls, cpus, fleet_walls, delivered = [], [], [], 0
            per_poll: list[tuple[int, int]] = []
            try:
                with (
                    mock_vehicles(str(path), mission, 1, args.speedup, timeout=120) as links,
                    flight_log(args.log, Path(tmp), path, mission, links) as log,
                ):
                    fleet = MavlinkFleet(links, mission.site.origin, flight, mission.ground_station, 2.0)
                    if log is not None:
                        for sysid, link in fleet.links.items():
                            link.sysid, link.tap = sysid, log.tap
                    try:
                        fleet.connect()
                        fleet.prepare()
                        ids = tuple(v.sysid for v in links)
                        polls = count_polls(fleet)
                        for g in range(args.generations):
                            targets = Targets(g, ids, mission.area.uniform(rng, count) * 0.5 + 12.5)
                            mark, frames = fleet.clock.mark(), fleet.counters()["frames_received"]
                            polls[0] = 0
                            wall, cpu = time.monotonic(), time.process_time()
                            report = fleet.fly_to(targets)
                            walls.append(time.monotonic() - wall)
                            cpus.append(time.process_time() - cpu)
                            fleet_walls.append(fleet.clock.since(mark, fleet.reachable) / args.speedup)
                            delivered += len(report.robot_ids) == count
                            per_poll.append((polls[0], fleet.counters()["frames_received"] - frames))
                        latency, counts = fleet.latency.summary(), dict(fleet.counts)
                        if args.profile is not None:
                            g = args.generations
                            targets = Targets(g, ids, mission.area.uniform(rng, count) * 0.5 + 12.5)
                            profiler = cProfile.Profile()
                            profiler.runcall(fleet.fly_to, targets)
                            profiler.dump_stats(str(args.profile))
                    finally:
                        fleet.close()
            except FleetError as exc:
                print(f"{count} vehicles: could not fly ({exc})", flush=True)
                continue
            think = percentiles(latency.get("report_to_targets", {}))
            confirm = percentiles(latency.get("target_to_confirmation", {}))
            wall, cpu = statistics.median(walls), statistics.median(cpus)
            vehicle_wall = statistics.median(fleet_walls)
            print(
                f"{count} vehicles: {delivered}/{args.generations} generations delivered to every vehicle, "
                f"{counts['targets_confirmed']}/{counts['targets_sent']} targets confirmed; "
                f"median {wall:.2f} s wall ({vehicle_wall:.2f} s fleet clock / speed-up) and {cpu:.2f} s "
                f"ground-station CPU per generation; share of a core {sum(cpus) / sum(fleet_walls):.2f} "
                f"on the fleet clock, {sum(cpus) / sum(walls):.2f} on the wall (speed-up {args.speedup:g}); "
                f"last reading to next targets p50/p99 {think} ms, target to confirmation p50/p99 "
                f"{confirm} ms; median {statistics.median(p for p, _ in per_poll):.0f} polls and "
                f"{statistics.median(f for _, f in per_poll):.0f} frames per generation"
                f"{'; every frame logged' if args.log else ''}",
                flush=True,
            )
            if args.profile is not None:
                pstats.Stats(str(args.profile)).sort_stats("tottime").print_stats(25)


@contextlib.contextmanager
def flight_log(
    wanted: bool, directory: Path, path: Path, mission: Mission, links: list[VehicleLink]
) -> Iterator[LogProcess | None]:
    """The flight log ``planner run`` writes (its writer process), or None without ``--log``."""
    if not wanted:
        yield None
        return
    info = RunInfo(0, tuple(v.sysid for v in links), "benchmark", str(path), "")
    with LogProcess(directory / "flight.mcap", mission, path.read_text(), info) as log:
        yield log


def count_polls(fleet: MavlinkFleet) -> list[int]:
    """A counter of the fleet's polls of its links (``pump``), reset by the caller per generation."""
    polls = [0]
    pump = fleet.pump

    def counted(timeout: float = POLL_WALL_S) -> None:
        polls[0] += 1
        pump(timeout)

    fleet.pump = counted  # type: ignore[method-assign]
    return polls


def percentiles(figures: dict) -> str:
    """``p50/p99`` of one latency's summary, in whole milliseconds ("-/-": none measured)."""
    return "/".join(f"{figures[k]:.0f}" if k in figures else "-" for k in ("p50_ms", "p99_ms"))


if __name__ == "__main__":
    main()
