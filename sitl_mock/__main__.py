"""``sitl-mock --mission MISSION.toml --count N``: run N mock copters until interrupted."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from typing import NoReturn

from planner.mavlink.signing import SigningKey, read_key
from planner.mission import Mission, MissionError, load_mission
from sitl_mock.autopilot import AutopilotConfig
from sitl_mock.dynamics import CopterConfig
from sitl_mock.endpoint import Faults
from sitl_mock.fleet import DEFAULT_CONNECT, FleetConfig, fleet_from_mission
from sitl_mock.sensor import GasConfig


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        print(f"sitl-mock: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="sitl-mock", description="MAVLink 2 mock ArduCopter swarm with a plume-backed gas sensor."
    )
    p.add_argument("--mission", required=True, help="mission TOML (site origin, area, launch, simulation)")
    p.add_argument("--count", type=int, default=1, help="number of vehicles (default 1)")
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        help="simulated seconds per wall second (default: the mission's simulation.speedup, else 1)",
    )
    p.add_argument(
        "--connect",
        default=DEFAULT_CONNECT,
        help=f"link template per vehicle i=0..N-1, udpout/udpin/tcpin (default {DEFAULT_CONNECT!r})",
    )
    p.add_argument("--sysid-base", type=int, default=1, help="system id of the first vehicle (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    p.add_argument(
        "--max-rate",
        type=float,
        default=0.0,
        help="wall-clock cap per periodic message in Hz, for benchmarks (default 0 = none: with a cap the "
        "telemetry rates in simulated time would depend on the speed-up)",
    )
    p.add_argument(
        "--position-delay", type=float, default=3.0, help="simulated s until arming is possible (default 3)"
    )
    p.add_argument("--gas-name", default="GAS", help="NAMED_VALUE_FLOAT name (default GAS)")
    p.add_argument("--gas-rate", type=float, default=4.0, help="gas readings per simulated s (default 4)")
    p.add_argument("--gas-lag", type=float, default=0.0, help="sensor time constant, simulated s (default 0)")
    p.add_argument(
        "--gps-noise", type=float, default=None, help="GPS error, m (default: the mission's navigation)"
    )
    p.add_argument("--home-spacing", type=float, default=3.0, help="metres between homes (default 3)")
    p.add_argument("--drop-in", type=float, default=0.0, help="fraction of incoming messages lost (fault)")
    p.add_argument("--drop-out", type=float, default=0.0, help="fraction of outgoing messages lost (fault)")
    p.add_argument("--delay", type=float, default=0.0, help="extra latency each way, simulated s (fault)")
    p.add_argument("--duplicate", type=float, default=0.0, help="fraction of outgoing messages sent twice")
    p.add_argument(
        "--reorder",
        type=float,
        default=0.0,
        help="fraction of messages, each way, held back --reorder-delay so later ones overtake them (fault)",
    )
    p.add_argument(
        "--reorder-delay", type=float, default=0.5, help="how long a reordered message is held, simulated s"
    )
    p.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    p.add_argument(
        "--signing-key-file",
        help="MAVLink 2 signing: accept only frames signed with this key (a file of 64 hex characters)",
    )
    p.add_argument(
        "--signing-key-env",
        help="MAVLink 2 signing: the key from this environment variable (64 hex characters; wins when set). "
        "Without either flag, the mission's [ground_station] key, if it names one",
    )
    p.add_argument(
        "--exit-with-stdin",
        action="store_true",
        help="stop when stdin reaches end of file: given a pipe from the parent, the vehicles end with it "
        "however it ends (planner run starts them so)",
    )
    return p


EXIT_GRACE_S = 10.0
"""After the lifeline's end of file, how long the vehicles get to stop before the process just exits."""


def _lifeline(stop: threading.Event) -> None:
    """Read stdin to its end (the kernel closes the parent's end of the pipe however the parent
    dies), then stop the vehicles; exit outright if stopping them hangs."""
    try:
        while os.read(sys.stdin.fileno(), 4096):
            pass
    except (OSError, ValueError):
        pass
    stop.set()
    if not threading.Event().wait(EXIT_GRACE_S):
        os._exit(1)


def _signing_key(args: argparse.Namespace, mission: Mission) -> SigningKey | None:
    """The flags' key, else the mission's: the vehicles then act as ArduPilot set up with that key."""
    if args.signing_key_file is not None or args.signing_key_env is not None:
        return read_key(args.signing_key_file, args.signing_key_env)
    gs = mission.ground_station
    return read_key(gs.signing_key_file, gs.signing_key_env)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        mission = load_mission(args.mission)
        key = _signing_key(args, mission)
        speedup = args.speedup
        if speedup is None:
            speedup = float(getattr(mission.simulation, "speedup", 1.0) or 1.0)
        autopilot = AutopilotConfig(
            boot_s=min(0.1, args.position_delay),
            position_estimate_s=args.position_delay,
            copter=CopterConfig(gps_noise_m=args.gps_noise or 0.0),
        )
        config = FleetConfig(
            speedup=speedup, max_wall_rate_hz=args.max_rate, seed=args.seed, autopilot=autopilot
        )
        gas = GasConfig(name=args.gas_name, rate_hz=args.gas_rate, lag_s=args.gas_lag)
        faults = Faults(
            drop_in=args.drop_in,
            drop_out=args.drop_out,
            delay_s=args.delay,
            duplicate=args.duplicate,
            reorder=args.reorder,
            reorder_s=args.reorder_delay,
        )
        fleet = fleet_from_mission(
            mission,
            args.count,
            config,
            connect=args.connect,
            sysid_base=args.sysid_base,
            home_spacing=args.home_spacing,
            gas=gas,
            gps_noise_m=args.gps_noise,
        )
    except (MissionError, ValueError) as exc:
        print(f"sitl-mock: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sitl-mock: error: cannot open a vehicle link: {exc}", file=sys.stderr)
        return 2

    for sysid, vehicle in fleet.vehicles.items():
        fleet.set_faults(sysid, faults)
        if key is not None:
            vehicle.link.enable_signing(key)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if args.exit_with_stdin:
        threading.Thread(target=_lifeline, args=(stop,), name="sitl-mock-lifeline", daemon=True).start()
    fleet.start()
    for sysid, v in fleet.vehicles.items():
        h, (east, north) = v.spec.home, v.spec.home_enu
        host, port = v.link.local_address
        print(
            f"vehicle {sysid}: {v.spec.link} (local {host}:{port}) "
            f"home {h.latitude:.7f},{h.longitude:.7f} ({east:.1f} E, {north:.1f} N)",
            flush=True,
        )
    if key is not None:
        print(f"sitl-mock: MAVLink 2 signing on ({key})", flush=True)
    print(f"sitl-mock: {len(fleet.vehicles)} vehicle(s) at speed-up {speedup:g}; Ctrl-C stops", flush=True)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    while not stop.is_set() and fleet.running:
        remaining = None if deadline is None else deadline - time.monotonic()
        if remaining is not None and remaining <= 0:
            break
        stop.wait(0.2 if remaining is None else min(0.2, remaining))
    fleet.stop()
    print(
        f"sitl-mock: stopped at {fleet.sim_time:.1f} simulated s; achieved speed-up "
        f"{fleet.achieved_speedup:.1f} (requested {speedup:g})",
        flush=True,
    )
    if fleet.error is not None:
        print(f"sitl-mock: error: the simulation loop failed: {fleet.error!r}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
