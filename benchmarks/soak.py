"""Soak: many mock vehicles on lossy links for hours of simulated flight; memory, log and homecoming.

The ground station (this process, with its log writer in a child process as `planner run` has it)
flies the paper's four-source site with ``--vehicles`` sitl_mock vehicles (another child process),
every link losing ``--loss`` of its messages each way, until ``--hours`` of search time (the
mission's flight-time budget) or ``--wall`` seconds have passed, whichever comes first; then every
vehicle is brought home. Traffic is on 127.0.0.1 only.

It prints the resident memory of the three processes over time (flat = no leak), the frames the
ground station sent and received against the frames its log holds (equal = no lost log data),
and how many vehicles are landed and disarmed at the end; with each memory sample, the mock's own
clock and how far it has slipped behind its speed-up (the machine not keeping up).

    /tmp/venv/bin/python benchmarks/soak.py [--vehicles 200] [--loss 0.1] [--hours 2] [--speedup 10]
        [--wall 3000] [--max-rate 5] [--seed 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

from planner.field import fly
from planner.log import records as r
from planner.log.process import LogProcess
from planner.log.reader import read_log
from planner.mission import load_mission
from planner.mission.schema import Mission, VehicleLink

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4-sources.toml"


def soak_mission(vehicles: int, hours: float) -> Mission:
    """The paper's four-source site for ``vehicles`` robots, ending on the search-time budget only."""
    mission = load_mission(MISSION)
    stop = dataclasses.replace(
        mission.stop, flight_time_budget_h=hours, stall_generations=None, max_generations=1_000_000
    )
    return dataclasses.replace(mission, swarm=dataclasses.replace(mission.swarm, robots=vehicles), stop=stop)


def _mock(conn, vehicles: int, speedup: float, max_rate: float, loss: float, seed: int) -> None:  # type: ignore[no-untyped-def]
    """The vehicles, in a child process: ports out, then answer "state" until "stop"."""
    from sitl_mock.autopilot import AutopilotConfig
    from sitl_mock.endpoint import Faults
    from sitl_mock.fleet import FleetConfig, fleet_from_mission

    mission = load_mission(MISSION)
    config = FleetConfig(
        speedup=speedup,
        max_wall_rate_hz=max_rate,
        seed=seed,
        autopilot=AutopilotConfig(boot_s=1.0, position_estimate_s=3.0),
    )
    fleet = fleet_from_mission(mission, vehicles, config, connect="udpin:127.0.0.1:0")
    for sysid in fleet.vehicles:
        fleet.set_faults(sysid, Faults(drop_in=loss, drop_out=loss))
    fleet.start()
    conn.send({s: fleet.address(s)[1] for s in fleet.vehicles})
    while True:
        command = conn.recv()
        states = {s: fleet.state(s) for s in fleet.vehicles}
        conn.send(
            {
                "sim_s": fleet.sim_time,
                "slipped_s": fleet.clock.slipped_s,
                "home": sum(st.landed and not st.armed for st in states.values()),
                "armed": sum(st.armed for st in states.values()),
                "error": repr(fleet.error) if fleet.error else None,
            }
        )
        if command == "stop":
            fleet.stop()
            return


def rss_mb(pid: int | None) -> float:
    """Resident memory of a process (Linux /proc), MB; NaN when it cannot be read."""
    try:
        with open(f"/proc/{pid or os.getpid()}/status") as status:
            for line in status:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


class WallLimit(KeyboardInterrupt):
    """The soak's wall-clock bound: the mission ends the way a Ctrl-C ends it (every vehicle home)."""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=200)
    p.add_argument("--loss", type=float, default=0.1, help="fraction of messages lost each way")
    p.add_argument("--hours", type=float, default=2.0, help="simulated search time to fly")
    p.add_argument(
        "--speedup", type=float, default=10.0, help="the mock's; it slips when the machine cannot keep up"
    )
    p.add_argument("--wall", type=float, default=3000.0, help="wall-clock bound on the search, seconds")
    p.add_argument("--max-rate", type=float, default=5.0, help="mock's wall-clock cap per stream, Hz")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)

    mission = soak_mission(args.vehicles, args.hours)
    ctx = multiprocessing.get_context("spawn")
    ours, theirs = ctx.Pipe()
    child = ctx.Process(
        target=_mock, args=(theirs, args.vehicles, args.speedup, args.max_rate, args.loss, args.seed)
    )
    child.start()
    ports = ours.recv()
    links = [VehicleLink(f"udpout:127.0.0.1:{port}", sysid) for sysid, port in sorted(ports.items())]
    path = Path(tempfile.mkdtemp(prefix="soak-")) / "soak.mcap"
    info = r.RunInfo(args.seed, tuple(v.sysid for v in links), "soak", str(MISSION), "soak")
    taps = {"in": 0, "out": 0}
    samples: list[tuple[float, float, float, float, float]] = []
    reached = {"search_s": 0.0, "generation": 0}
    start = time.monotonic()
    last_print = -1e9
    print(
        f"soak: {args.vehicles} vehicles, loss {args.loss:.0%} each way, {args.hours:g} h search time, "
        f"speed-up {args.speedup:g}, wall bound {args.wall:g} s; log {path}",
        flush=True,
    )
    print("  wall_s  search_h  generation  rss_gs_MB  rss_log_MB  rss_mock_MB  mock_h  slipped_s", flush=True)
    with LogProcess(path, mission, MISSION.read_text(), info) as log:
        tap = log.tap

        def counting_tap(direction: str, sysid: int, frame: bytes, wall_s: float) -> None:
            taps[direction] += 1
            tap(direction, sysid, frame, wall_s)

        log.tap = counting_tap  # type: ignore[method-assign]

        def observer(g) -> None:  # type: ignore[no-untyped-def]
            nonlocal last_print
            wall = time.monotonic() - start
            reached.update(search_s=g.search_time_s, generation=g.targets.generation)
            sample = (wall, g.search_time_s / 3600, rss_mb(None), rss_mb(log.pid), rss_mb(child.pid))
            if wall - last_print >= 30.0:
                last_print = wall
                samples.append(sample)
                ours.send("state")
                mock = ours.recv()
                print(
                    f"  {wall:6.0f}  {sample[1]:8.3f}  {g.targets.generation:10d}  {sample[2]:9.1f}  "
                    f"{sample[3]:10.1f}  {sample[4]:11.1f}  {mock['sim_s'] / 3600:6.3f}  "
                    f"{mock['slipped_s']:9.0f}",
                    flush=True,
                )
            if wall > args.wall:
                raise WallLimit

        result = fly(mission, links, args.seed, events=lambda text: None, observer=observer, log=log)
    flown_wall = time.monotonic() - start
    ours.send("state")
    state = ours.recv()
    ours.send("stop")
    ours.recv()
    child.join(timeout=30)

    data = result.to_dict(mission)
    contents = read_log(path)
    logged = {"in": 0, "out": 0}
    for channel in contents.channels:
        link = r.parse_frame_topic(channel.topic)
        if link is not None:
            logged[link[1]] += channel.messages
    counters = data["ground_station"]
    print(f"stopped by: {data['stopped_by']} after {flown_wall:.0f} s wall")
    print(
        f"search time {reached['search_s'] / 3600:.3f} h over {reached['generation']} generations; "
        f"vehicles' clock {state['sim_s'] / 3600:.3f} h (mock slipped {state['slipped_s']:.0f} s)"
    )
    print(
        f"frames: sent {taps['out']} (link count {counters['frames_sent']}), logged {logged['out']}; "
        f"received {taps['in']}, logged {logged['in']}; log complete: {not contents.truncated}, "
        f"{path.stat().st_size / 2**20:.0f} MB"
    )
    print(
        f"targets sent {counters['targets_sent']}, confirmed {counters['targets_confirmed']}, "
        f"resent {counters['targets_resent']}, unconfirmed {counters['targets_unconfirmed']}, "
        f"abandoned {counters['targets_abandoned']}; lost at the end {data['vehicles_lost']}"
    )
    print(f"home (landed, disarmed): {state['home']} of {args.vehicles}; armed: {state['armed']}")
    if len(samples) >= 2:
        first, last = samples[0], samples[-1]
        print(
            f"RSS first -> last sample: ground station {first[2]:.1f} -> {last[2]:.1f} MB, "
            f"log writer {first[3]:.1f} -> {last[3]:.1f} MB, mock {first[4]:.1f} -> {last[4]:.1f} MB"
        )
    flew = not data["stopped_by"].startswith("error")
    ok = flew and logged == taps and state["home"] == args.vehicles and not contents.truncated
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
