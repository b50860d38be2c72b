"""How many mock vehicles one process flies at speed-up 100 while keeping up with simulated time.

Each vehicle is driven over real UDP the way a ground station would: REQUEST_DATA_STREAM(ALL, 4 Hz)
(MAVProxy's request), GUIDED, arm, takeoff, then position targets. Two workloads:

- ``search`` (the default and the honest figure): every 15 simulated seconds each vehicle gets a new
  target 3-12 m away, like a cuckoo-search generation: accelerate, brake, settle, hover. The targets
  are sent from this process, so the "ground station" costs are included.
- ``cruise``: one target 7 km away; straight-line cruise is integrated without the controller, so
  this is the cheap upper bound.

Telemetry runs at its default rates (no wall-clock cap unless --max-rate is given); the
ground-station socket is bound but never read, so the kernel drops what it cannot buffer and no
reader competes for the CPU.

A fleet keeps up when simulated time advances at >= 98% of speed-up x wall time over the window.

    /tmp/venv/bin/python benchmarks/sitl_capacity.py [--speedup 100] [--window 4] [--max 255]
        [--workload search|cruise] [--max-rate 50]
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.mission import load_mission
from sitl_mock.fleet import Fleet, FleetConfig, fleet_from_mission

MISSION = Path(__file__).resolve().parent.parent / "tests" / "data" / "mock-site.toml"


class Gcs:
    """Just enough ground station to send commands from the (never read) sink socket."""

    def __init__(self, fleet: Fleet, sink: socket.socket) -> None:
        self.fleet, self.sink = fleet, sink
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.ports = {s: fleet.address(s)[1] for s in fleet.vehicles}

    def send(self, sysid: int, msg: mavlink2.MAVLink_message) -> None:
        self.sink.sendto(msg.pack(self.mav), ("127.0.0.1", self.ports[sysid]))
        self.mav.seq = (self.mav.seq + 1) % 256

    def target(self, sysid: int, north: float, east: float) -> None:
        R = mavlink2
        self.send(
            sysid,
            R.MAVLink_set_position_target_local_ned_message(
                0, sysid, 1, R.MAV_FRAME_LOCAL_NED, 3576, north, east, -10, 0, 0, 0, 0, 0, 0, 0, 0
            ),
        )


def drive(fleet: Fleet, gcs: Gcs) -> None:
    """Ask every vehicle for streams, then make it take off."""
    R = mavlink2
    send = gcs.send

    def cmd(sysid: int, command: int, *p: float) -> None:
        params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
        send(sysid, R.MAVLink_command_long_message(sysid, 1, command, 0, *params))

    ready_at = fleet.config.autopilot.position_estimate_s + 0.5
    deadline = time.monotonic() + 30
    while fleet.sim_time < ready_at and time.monotonic() < deadline:
        time.sleep(0.01)  # waiting for the vehicles' position estimate (a bounded wait)
    for sysid in fleet.vehicles:
        send(sysid, R.MAVLink_request_data_stream_message(sysid, 1, R.MAV_DATA_STREAM_ALL, 4, 1))
        cmd(sysid, R.MAV_CMD_DO_SET_MODE, 1, 4)
        cmd(sysid, R.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        cmd(sysid, R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    takeoff_done = fleet.sim_time + 8.0
    while fleet.sim_time < takeoff_done and time.monotonic() < deadline:
        time.sleep(0.01)


def trial(
    count: int, speedup: float, window: float, workload: str, max_rate: float
) -> tuple[float, int, float]:
    """(achieved speed-up, vehicles flying, busy fraction of the loop) for ``count`` vehicles."""
    mission = load_mission(MISSION)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    port = sink.getsockname()[1]
    config = FleetConfig(speedup=speedup, max_wall_rate_hz=max_rate)
    fleet = fleet_from_mission(mission, count, config, connect=f"udpout:127.0.0.1:{port}")
    try:
        fleet.start()
        gcs = Gcs(fleet, sink)
        drive(fleet, gcs)
        flying = sum(not fleet.state(s).landed for s in fleet.vehicles)
        rng = np.random.default_rng(7)
        if workload == "cruise":
            for sysid in fleet.vehicles:
                gcs.target(sysid, 5000.0, 5000.0)
        sim0, wall0, busy0 = fleet.sim_time, time.monotonic(), fleet.stats.busy_s
        end = wall0 + window
        next_generation = sim0
        while time.monotonic() < end:
            if workload == "search" and fleet.sim_time >= next_generation:
                for sysid in fleet.vehicles:
                    r, a = rng.uniform(3.0, 12.0), rng.uniform(0.0, 2.0 * math.pi)
                    gcs.target(sysid, r * math.cos(a), r * math.sin(a))
                next_generation += 15.0
            time.sleep(0.005)  # pacing of this driver, not synchronisation
        wall = time.monotonic() - wall0
        achieved = (fleet.sim_time - sim0) / wall
        busy = (fleet.stats.busy_s - busy0) / wall
    finally:
        fleet.stop()
        sink.close()
    if fleet.error is not None:
        raise RuntimeError(f"the fleet loop failed: {fleet.error!r}")
    return achieved, flying, busy


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speedup", type=float, default=100.0)
    p.add_argument("--window", type=float, default=4.0, help="wall seconds measured per trial")
    p.add_argument("--workload", choices=("search", "cruise"), default="search")
    p.add_argument(
        "--max-rate",
        type=float,
        default=FleetConfig().max_wall_rate_hz,
        help="wall-clock cap per message, Hz",
    )
    p.add_argument("--max", type=int, default=255, help="largest fleet tried (MAVLink system ids end at 255)")
    args = p.parse_args()

    def keeps_up(n: int) -> bool:
        achieved, flying, busy = trial(n, args.speedup, args.window, args.workload, args.max_rate)
        ok = achieved >= 0.98 * args.speedup and flying == n
        print(
            f"  {n:5d} vehicles: speed-up {achieved:6.1f} of {args.speedup:g}, {flying} flying, "
            f"loop busy {busy:5.1%} -> {'keeps up' if ok else 'falls behind'}",
            flush=True,
        )
        return ok

    good, bad = 0, None
    n = 8
    while good < args.max:
        if keeps_up(n):
            good, n = n, min(n * 2, args.max)
        else:
            bad = n
            break
    if bad is not None:
        while bad - good > max(2, good // 16):
            mid = (good + bad) // 2
            if keeps_up(mid):
                good = mid
            else:
                bad = mid
    cap = args.max_rate
    print(
        f"one process keeps up with {good} vehicles at speed-up {args.speedup:g}, {args.workload} workload "
        f"(default telemetry: REQUEST_DATA_STREAM 4 Hz + GAS 4 Hz, wall cap {cap:g} Hz per message)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
