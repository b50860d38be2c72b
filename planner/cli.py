"""The ``planner`` command: run, simulate and check missions; replay and recover flight logs."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from planner import __version__
from planner.engine import algorithm_label
from planner.mission import Mission, MissionError, load_mission


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line and exits 2 (no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _int_at_least(minimum: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    return parse


def _float_above(minimum: float) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not value > minimum or value != value:
            raise argparse.ArgumentTypeError(f"must be above {minimum:g}, got {text}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="planner",
        description="Drone-swarm planner that locates gas sources with the improved cuckoo search.",
    )
    parser.add_argument("--version", action="version", version=f"planner {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    simulate = commands.add_parser(
        "simulate",
        help="run Monte-Carlo trials of a mission in the in-process simulation",
        description="Run trials of MISSION's [simulation] block with ideal straight-flying robots and "
        "score each against the true sources (strict requirement, see docs/algorithm.md).",
    )
    simulate.add_argument("mission", help="mission file (TOML)")
    simulate.add_argument("--trials", type=_int_at_least(1), default=100, help="number of trials (100)")
    simulate.add_argument("--seed", type=_int_at_least(0), default=1, help="seed of trial 0's streams (1)")
    simulate.add_argument(
        "--algorithm",
        choices=["classical", "improved", "improved-paper", "gso"],
        help="override the mission's algorithm",
    )
    simulate.add_argument(
        "--jobs", type=_int_at_least(1), default=os.cpu_count() or 1, help="worker processes (all cores)"
    )
    simulate.add_argument(
        "--stop",
        choices=["requirement", "mission"],
        default="requirement",
        help="stop each trial when the requirement is met (the paper's rule, default) or only by the "
        "mission's own stop rules (budget, stall), scoring what it declared at the end",
    )
    simulate.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    simulate.set_defaults(handler=_simulate)

    run = commands.add_parser(
        "run",
        help="fly the mission over MAVLink (mock vehicles when the mission lists none)",
        description="Connect to every vehicle of MISSION, run the search with the vehicles as the cuckoos "
        "until a stop rule ends it, then bring every vehicle home. Without a [vehicles] section, sitl_mock "
        "vehicles are started from the mission's [simulation] block.",
    )
    run.add_argument("mission", help="mission file (TOML)")
    run.add_argument("--seed", type=_int_at_least(0), default=1, help="seed of the engine's draws (1)")
    run.add_argument("--result", type=Path, help="write the mission's result as JSON here")
    run.add_argument(
        "--speedup", type=_float_above(0), help="mock vehicles' speed-up (mission's simulation.speedup)"
    )
    run.add_argument(
        "--log",
        type=Path,
        help="write the flight log (MCAP) here (default: logs/<UTC time>-<site>.mcap)",
    )
    run.set_defaults(handler=_run)

    replay = commands.add_parser(
        "replay",
        help="summarise a flight log, or re-run its engine to check it",
        description="Read LOG (an MCAP flight log of planner run, complete or cut short) and print the "
        "mission's summary. --verify re-runs the engine from the logged mission file and seed on the logged "
        "positions and readings and checks that every logged target is reproduced exactly (exit 1 at the "
        "first divergence).",
    )
    replay.add_argument("log", type=Path, help="flight log (MCAP)")
    replay.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    replay.add_argument("--verify", action="store_true", help="re-run the engine and compare every target")
    replay.add_argument(
        "--plot",
        type=Path,
        metavar="OUT",
        help="draw the site map (.png, .svg or .pdf): plume, tracks, territories, declared and true sources",
    )
    replay.add_argument("--at", type=_int_at_least(0), metavar="GEN", help="plot up to generation GEN")
    replay.add_argument(
        "--to",
        metavar="CONNECTION",
        help="re-send the vehicles' logged telemetry to this MAVLink endpoint (e.g. udpout:127.0.0.1:14550)",
    )
    replay.add_argument(
        "--rate", type=_float_above(0), default=1.0, metavar="X", help="--to at X times real time (1)"
    )
    replay.set_defaults(handler=_replay, needs_mission=False)

    log = commands.add_parser("log", help="flight log tools", description="Flight log tools.")
    log_commands = log.add_subparsers(dest="log_command", required=True, parser_class=_Parser)
    recover = log_commands.add_parser(
        "recover",
        help="write a complete, indexed copy of a truncated log",
        description="Copy every record LOG still holds (a log whose writer was killed has no summary and "
        "perhaps half a chunk at its end) into OUT, with chunk indexes and a summary.",
    )
    recover.add_argument("log", type=Path, help="flight log (MCAP), complete or truncated")
    recover.add_argument("out", type=Path, help="the recovered copy (MCAP)")
    recover.set_defaults(handler=_recover, needs_mission=False)
    export = log_commands.add_parser(
        "export",
        help="write the logged MAVLink stream as a tlog",
        description="Write every MAVLink frame of LOG (both directions, in time order) as a telemetry log "
        "(.tlog) that MAVProxy, Mission Planner and pymavlink's tools read.",
    )
    export.add_argument("log", type=Path, help="flight log (MCAP), complete or truncated")
    export.add_argument("--tlog", type=Path, required=True, metavar="OUT", help="the telemetry log to write")
    export.set_defaults(handler=_export, needs_mission=False)

    check = commands.add_parser(
        "check", help="validate a mission file without flying", description="Validate MISSION."
    )
    check.add_argument("mission", help="mission file (TOML)")
    check.set_defaults(handler=_check)
    return parser


def _check(args: argparse.Namespace, mission: Mission) -> int:
    sim = mission.simulation
    sources = f", {len(sim.sources)} simulated sources" if sim else ""
    print(
        f"{args.mission}: ok: {mission.site.name!r}, {mission.swarm.robots} robots, "
        f"{algorithm_label(mission.algorithm.name)}{sources}"
    )
    return 0


def _simulate(args: argparse.Namespace, mission: Mission) -> int:
    from planner.experiments.montecarlo import run_trials, summarise, with_algorithm
    from planner.report import print_summary, progress_bar

    if mission.simulation is None:
        print(f"{args.mission}: no [simulation] block: nothing to simulate", file=sys.stderr)
        return 2
    mission = with_algorithm(mission, args.algorithm)
    with progress_bar(args.trials, algorithm_label(mission.algorithm.name), enabled=not args.json) as advance:
        results = run_trials(mission, args.trials, args.seed, args.jobs, args.stop, advance)
    summary = summarise(mission.algorithm.name, results)
    if args.json:
        print(json.dumps({"mission": args.mission, "seed": args.seed, **summary.to_dict()}))
    else:
        print_summary(args.mission, args.seed, summary)
    return 0


def _default_log_path(mission: Mission) -> Path:
    import re
    import time

    slug = re.sub(r"[^a-z0-9]+", "-", mission.site.name.lower()).strip("-") or "mission"
    return Path("logs") / f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{slug}.mcap"


def _run(args: argparse.Namespace, mission: Mission) -> int:
    import time
    from contextlib import nullcontext

    from planner.field import engine_summary, fly, mock_vehicles, write_result
    from planner.fleets.mavlink import FleetError
    from planner.log import LogError
    from planner.log.process import LogProcess
    from planner.log.records import RunInfo
    from planner.report import LiveView, print_sources

    if mission.vehicles is None and mission.simulation is None:
        print(
            f"{args.mission}: neither [vehicles] to connect to nor [simulation] for mock vehicles",
            file=sys.stderr,
        )
        return 2
    speedup = args.speedup or (mission.simulation.speedup if mission.simulation else 1.0)
    view = LiveView(f"{mission.site.name}: {algorithm_label(mission.algorithm.name)}", mission.swarm.robots)
    engines = []

    def observe(g) -> None:  # type: ignore[no-untyped-def]
        engine = engines[0]
        fleet_lost = g.targets.robot_ids.__len__() - len(g.report.robot_ids)
        view.generation(
            g.targets.generation, g.search_time_s, len(g.report.robot_ids), fleet_lost, engine_summary(engine)
        )

    try:
        with view:
            if mission.vehicles is None:
                view.event(f"starting {mission.swarm.robots} mock vehicles at speed-up {speedup:g}")
                vehicles = mock_vehicles(args.mission, mission, args.seed, speedup)
            else:
                vehicles = nullcontext(list(mission.vehicle_links))
            log_path = args.log or _default_log_path(mission)
            with vehicles as links:
                info = RunInfo(
                    args.seed,
                    tuple(v.sysid for v in links),
                    __version__,
                    str(args.mission),
                    time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                )
                mission_text = Path(args.mission).read_text(encoding="utf-8")
                with LogProcess(log_path, mission, mission_text, info) as log:
                    view.event(f"flight log: {log_path}")
                    result = fly(mission, links, args.seed, view.event, observe, engines.append, log=log)
    except LogError as exc:
        print(f"planner run: error: {exc}", file=sys.stderr)
        return 2
    except FleetError as exc:
        print(f"planner run: error: {exc}", file=sys.stderr)
        return 1
    data = result.to_dict(mission)
    print_sources(data)
    if args.result is not None:
        write_result(args.result, data)
    if result.stopped_by == "interrupted":
        return 130
    return 1 if result.stopped_by.startswith("error") else 0


def _replay(args: argparse.Namespace) -> int:
    from planner.log import LogError
    from planner.log.reader import read_log
    from planner.log.replay import summary, verify
    from planner.log.show import print_log_summary

    log = read_log(args.log)
    data = summary(log)
    if args.verify:
        check = verify(log)
        data["verify"] = {
            "ok": check.ok,
            "generations": check.generations,
            "divergence": None if check.divergence is None else str(check.divergence),
            "note": check.note,
        }
    if args.at is not None and args.plot is None:
        raise LogError("--at needs --plot")
    if args.plot is not None:
        from planner.log.plot import plot_log

        data["plot"] = {"path": str(args.plot), "generation": plot_log(log, args.plot, args.at)}
    if args.json:
        print(json.dumps(data))
    else:
        print_log_summary(data)
        if args.plot is not None:
            print(f"  plot        {args.plot} (generation {data['plot']['generation']})")
    if args.to is not None:
        from planner.log.restream import restream

        if not args.json:
            print(f"  re-sending the vehicles' telemetry to {args.to} at {args.rate:g}x real time")
        sent = restream(args.log, args.to, args.rate)
        if not args.json:
            print(f"  sent {sent} frames")
    if args.verify and not data["verify"]["ok"]:
        if not args.json:
            print(f"planner replay: diverged at {data['verify']['divergence']}", file=sys.stderr)
        return 1
    return 0


def _recover(args: argparse.Namespace) -> int:
    from planner.log.recover import recover

    done = recover(args.log, args.out)
    state = f"it was truncated: {done.problem}" if done.truncated else "it was complete"
    print(f"{args.out}: {done.messages} messages recovered from {args.log} ({state})")
    return 0


def _export(args: argparse.Namespace) -> int:
    from planner.log.export import export_tlog

    count = export_tlog(args.log, args.tlog)
    print(f"{args.tlog}: {count} frames from {args.log}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not getattr(args, "needs_mission", True):
        from planner.log import LogError

        try:
            return args.handler(args)
        except LogError as exc:
            print(f"planner {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("planner: interrupted", file=sys.stderr)
            return 130
    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        print(f"planner {args.command}: error: {exc}", file=sys.stderr)
        return 2
    try:
        return args.handler(args, mission)
    except KeyboardInterrupt:
        print("planner: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
