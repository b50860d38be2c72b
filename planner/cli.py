"""The ``planner`` command: run, simulate, sweep and check missions; experiments; flight logs."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from planner import __version__
from planner.engine import ENGINES, algorithm_label
from planner.mission import Mission, MissionError, load_mission

if TYPE_CHECKING:
    from planner.log.reader import LogContents
    from planner.mavlink.forward import Forwarder
    from planner.mavlink.signing import SigningKey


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


def _forward_spec(text: str):  # type: ignore[no-untyped-def]
    from planner.mavlink.forward import ForwardError, parse_forward

    try:
        return parse_forward(text)
    except ForwardError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _LiveAction(argparse.Action):
    """``--live [[HOST:]PORT]`` into a LiveAddress; planner.log is imported only when it is given."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # type: ignore[no-untyped-def]
        from planner.log.live import parse_address

        if values and (values.endswith((".toml", ".mcap")) or os.path.exists(values)):
            raise argparse.ArgumentError(
                self,
                f"takes an optional [HOST:]PORT, and {values!r} is a file: write the file before "
                f"--live (e.g. planner {parser.prog.split()[-1]} {values} --live)",
            )
        try:
            setattr(namespace, self.dest, parse_address(values or ""))
        except ValueError as exc:
            raise argparse.ArgumentError(self, str(exc)) from None


def _add_live_option(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--live",
        nargs="?",
        const="",
        action=_LiveAction,
        metavar="[HOST:]PORT",
        help=f"serve {what} to Foxglove over its WebSocket protocol (alone: 127.0.0.1:8765; "
        "needs the 'live' extra, foxglove-sdk)",
    )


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
        choices=list(ENGINES),
        help="override the mission's algorithm",
    )
    simulate.add_argument(
        "--jobs", type=_int_at_least(1), default=os.cpu_count() or 1, help="worker processes (all cores)"
    )
    _add_stop_option(simulate)
    _add_dispatch_option(simulate)
    simulate.add_argument(
        "--scheduler", metavar="ADDRESS", help="run the trials on this Dask cluster (tcp://host:8786)"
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
    run.add_argument(
        "--forward",
        action="append",
        type=_forward_spec,
        default=[],
        metavar="udpout:HOST:PORT",
        help="also send every vehicle's MAVLink to this ground station (QGroundControl, MAVProxy) and pass "
        "its commands to the vehicles; repeatable (docs/forwarding.md)",
    )
    _add_dispatch_option(run)
    _add_live_option(run, "the mission live, as its log is written,")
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
        help="draw the site map (.png, .svg or .pdf): plume field, the vehicles' recent tracks, and on top "
        "of them territories, declared and true sources",
    )
    replay.add_argument(
        "--animate",
        type=Path,
        metavar="OUT",
        help="the same map, one frame per generation (.gif; .mp4 needs ffmpeg), at most 200 frames "
        "(a longer flight is sampled evenly)",
    )
    replay.add_argument(
        "--at", type=_int_at_least(0), metavar="GEN", help="--plot/--animate up to generation GEN"
    )
    replay.add_argument(
        "--trail",
        type=_int_at_least(0),
        metavar="N",
        help="--plot/--animate: draw each vehicle's track over its last N generations, older legs fainter "
        "(5; 0: the whole flight)",
    )
    replay.add_argument(
        "--to",
        metavar="CONNECTION",
        help="re-send the vehicles' logged telemetry to this MAVLink endpoint (e.g. udpout:127.0.0.1:14550)",
    )
    _add_live_option(replay, "the log's channels again, paced at --rate, once a client subscribes,")
    replay.add_argument(
        "--rate",
        type=_float_above(0),
        default=1.0,
        metavar="X",
        help="--to or --live at X times the log's own time (1)",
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

    _add_experiment(commands)
    _add_sweep(commands)

    check = commands.add_parser(
        "check", help="validate a mission file without flying", description="Validate MISSION."
    )
    check.add_argument("mission", help="mission file (TOML)")
    check.set_defaults(handler=_check)
    return parser


def _signing_key(args: argparse.Namespace, mission: Mission) -> tuple[bool, SigningKey | None]:
    """The mission's MAVLink signing key, or (False, None) after printing why it cannot be read."""
    from planner.mavlink.signing import SigningKeyError, read_key  # pymavlink: only when needed

    gs = mission.ground_station
    try:
        return True, read_key(gs.signing_key_file, gs.signing_key_env)
    except SigningKeyError as exc:
        print(f"planner {args.command}: error: {args.mission}: ground_station: {exc}", file=sys.stderr)
        return False, None


def _add_stop_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--stop",
        choices=["requirement", "mission"],
        default="requirement",
        help="stop each trial when the requirement is met (the paper's rule, default) or only by the "
        "mission's own [stop] rule (evidence or stall, and the budget), scoring what it declared at the end",
    )


def _add_dispatch_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--dispatch",
        choices=["synchronous", "asynchronous"],
        help="override the mission's [algorithm] dispatch: every robot waits for the slowest "
        "(synchronous) or each is re-tasked as soon as its own reading is in (asynchronous; the "
        "default improved engine only)",
    )


def with_dispatch(mission: Mission, dispatch: str | None) -> Mission:
    """The mission with ``--dispatch`` applied (one clear message when the engine has no such mode)."""
    if dispatch is None or dispatch == mission.algorithm.dispatch:
        return mission
    import dataclasses

    try:
        algorithm = dataclasses.replace(mission.algorithm, dispatch=dispatch)
    except ValueError as exc:
        raise MissionError(f"--dispatch {dispatch}: {exc}") from None
    return dataclasses.replace(mission, algorithm=algorithm)


def _add_executor_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=_int_at_least(1), default=100, help="trials per cell (100)")
    parser.add_argument("--seed", type=_int_at_least(0), default=1, help="seed of the trials' streams (1)")
    parser.add_argument(
        "--jobs",
        type=_int_at_least(1),
        default=os.cpu_count() or 1,
        help="local worker processes (all cores)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the trials on this Dask cluster (e.g. tcp://host:8786) instead of local processes; "
        "same seeds, same numbers",
    )


def _add_experiment(commands) -> None:  # type: ignore[no-untyped-def]
    experiment = commands.add_parser(
        "experiment",
        help="regenerate docs/results.md: the paper's Section 4, random layouts",
        description="Experiments of issue 6; each writes its part of docs/results.md.",
    )
    kinds = experiment.add_subparsers(dest="experiment", required=True, parser_class=_Parser)
    paper = kinds.add_parser(
        "paper",
        help="reproduce every figure and table of the paper's Section 4",
        description="Run Figures 5 and 7 and Tables 1-4 for the classical and improved CSA and the peers "
        "(GSO, SPSO), with "
        "the oracle bound, and write OUT and the PNGs in OUT's figures/ folder (sections written by "
        "other experiments are kept).",
    )
    _add_executor_options(paper)
    paper.add_argument("--out", type=Path, default=Path("docs/results.md"), help="docs/results.md")
    paper.add_argument(
        "--missions", type=Path, default=Path("missions"), help="folder of the paper-*.toml files (missions)"
    )
    paper.set_defaults(handler=_experiment_paper, needs_mission=False)
    layouts = kinds.add_parser(
        "layouts",
        help="every engine on random layouts: success, median time, oracle multiple",
        description="Draw LAYOUTS random sites (planner/experiments/layouts.py) and run every engine on "
        "each; rewrite the 'Random layouts' section of OUT.",
    )
    layouts.add_argument("--layouts", type=_int_at_least(1), default=20, help="number of layouts (20)")
    _add_executor_options(layouts)
    _add_stop_option(layouts)
    layouts.add_argument(
        "--algorithm",
        action="append",
        choices=list(ENGINES),
        help="run only this engine (repeatable; default: every engine)",
    )
    layouts.add_argument("--out", type=Path, default=Path("docs/results.md"), help="docs/results.md")
    layouts.add_argument("--note", default="", help="a sentence added to the section (e.g. why fewer trials)")
    layouts.set_defaults(handler=_experiment_layouts, needs_mission=False)


def _add_sweep(commands) -> None:  # type: ignore[no-untyped-def]
    from planner.engine import ENGINES

    sweep = commands.add_parser(
        "sweep",
        help="sweep one or two search parameters and recommend a setting",
        description="Run trials of MISSION for every value (pair) of the --param settings, write "
        "sweep.json, sweep.csv and heatmaps (one parameter: a line plot) to OUT, and recommend the "
        "setting with the lowest median search time among those that reach --min-success.",
    )
    sweep.add_argument("mission", help="mission file (TOML) with a [simulation] block")
    sweep.add_argument(
        "--param",
        action="append",
        required=True,
        type=_sweep_param,
        metavar="NAME=VALUES",
        help="a [algorithm] field (b = territory_side, K = declaration_period, pa = discovery_rate) and "
        "its values: 3..8, 2..6:0.5 or 4,6,9; once or twice",
    )
    _add_executor_options(sweep)
    _add_stop_option(sweep)
    sweep.add_argument("--algorithm", choices=list(ENGINES), help="override the mission's algorithm")
    sweep.add_argument("--out", type=Path, help="output folder (sweeps/<mission name>)")
    sweep.add_argument(
        "--min-success", type=_float_above(0), default=0.99, help="success the recommendation needs (0.99)"
    )
    sweep.add_argument(
        "--criterion",
        choices=["point", "wilson"],
        default="point",
        help="judge --min-success by the point estimate (default) or the Wilson 95%% lower bound",
    )
    sweep.set_defaults(handler=_sweep)


def _sweep_param(text: str):  # type: ignore[no-untyped-def]
    from planner.experiments.sweep import SweepError, parse_param

    try:
        return parse_param(text)
    except SweepError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _command(args: argparse.Namespace, *words: str) -> str:
    where = f" --scheduler {args.scheduler}" if args.scheduler else f" --jobs {args.jobs}"
    return " ".join(words) + f" --trials {args.trials} --seed {args.seed}{where}"


def _experiment_paper(args: argparse.Namespace) -> int:
    from planner.experiments.commands import experiment_paper
    from planner.experiments.executor import ExecutorError

    if not (args.missions / "paper-4-sources.toml").is_file():
        print(
            f"planner experiment paper: error: {args.missions}: no paper-*.toml mission files there "
            "(run from the repository root or give --missions)",
            file=sys.stderr,
        )
        return 2
    command = getattr(args, "command_line", None) or _command(args, "planner experiment paper")
    try:
        done = experiment_paper(
            args.missions, args.trials, args.seed, args.jobs, args.out, command, args.scheduler
        )
    except (ExecutorError, MissionError) as exc:
        print(f"planner experiment paper: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {done.out}; {done.trials} trials in {done.wall_s:.1f} s on {done.where}")
    return 0


def _experiment_layouts(args: argparse.Namespace) -> int:
    from planner.experiments.commands import experiment_layouts
    from planner.experiments.executor import ExecutorError

    words = f"planner experiment layouts --layouts {args.layouts}"
    words += "".join(f" --algorithm {a}" for a in args.algorithm or ())
    words += " --stop mission" if args.stop == "mission" else ""
    command = getattr(args, "command_line", None) or _command(args, words)
    try:
        done = experiment_layouts(
            args.layouts,
            args.trials,
            args.seed,
            args.jobs,
            args.out,
            command,
            args.scheduler,
            args.note,
            args.stop,
            tuple(args.algorithm) if args.algorithm else None,
        )
    except ExecutorError as exc:
        print(f"planner experiment layouts: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"wrote the Random layouts section of {done.out}; {done.trials} trials in {done.wall_s:.1f} s "
        f"on {done.where}"
    )
    return 0


def _sweep(args: argparse.Namespace, mission: Mission) -> int:
    from planner.experiments.executor import ExecutorError
    from planner.experiments.sweep import (
        SweepError,
        recommend,
        recommendation_text,
        run_sweep,
        sweep_missions,
        write_plots,
        write_tables,
    )
    from planner.report import progress_bar

    try:
        cells = len(sweep_missions(mission, args.param, args.algorithm))
        with progress_bar(cells * args.trials, f"sweep of {cells} settings") as advance:
            sweep = run_sweep(
                args.mission,
                mission,
                args.param,
                args.trials,
                args.seed,
                args.jobs,
                args.scheduler,
                args.algorithm,
                advance,
                args.stop,
            )
    except (SweepError, ExecutorError) as exc:
        print(f"planner sweep: error: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("sweeps") / Path(args.mission).stem
    rec = recommend(sweep, args.min_success, args.criterion)
    written = write_tables(sweep, rec, out)
    try:
        written += write_plots(sweep, rec, out)
    except ImportError:
        print("matplotlib is missing (pip install '.[plots]'): no plots written", file=sys.stderr)
    print(recommendation_text(sweep, rec))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _check(args: argparse.Namespace, mission: Mission) -> int:
    ok, key = _signing_key(args, mission)
    if not ok:
        return 2
    sim = mission.simulation
    sources = f", {len(sim.sources)} simulated sources" if sim else ""
    signed = f", MAVLink 2 signing ({key})" if key is not None else ""
    print(
        f"{args.mission}: ok: {mission.site.name!r}, {mission.swarm.robots} robots, "
        f"{algorithm_label(mission.algorithm.name)}{sources}{signed}"
    )
    return 0


def _simulate(args: argparse.Namespace, mission: Mission) -> int:
    from planner.experiments.montecarlo import run_trials, summarise, with_algorithm
    from planner.report import print_summary, progress_bar

    if mission.simulation is None:
        print(f"{args.mission}: no [simulation] block: nothing to simulate", file=sys.stderr)
        return 2
    try:
        mission = with_dispatch(with_algorithm(mission, args.algorithm), args.dispatch)
    except MissionError as exc:
        print(f"planner simulate: error: {exc}", file=sys.stderr)
        return 2
    from planner.experiments.executor import ExecutorError

    try:
        with progress_bar(
            args.trials, algorithm_label(mission.algorithm.name), enabled=not args.json
        ) as advance:
            results = run_trials(
                mission, args.trials, args.seed, args.jobs, args.stop, advance, args.scheduler
            )
    except ExecutorError as exc:
        print(f"planner simulate: error: {exc}", file=sys.stderr)
        return 2
    summary = summarise(mission.algorithm.name, results)
    if args.json:
        print(json.dumps({"mission": args.mission, "seed": args.seed, **summary.to_dict()}))
    else:
        print_summary(args.mission, args.seed, summary, mission.simulation.battery)
    return 0


def _default_log_path(mission: Mission) -> Path:
    import re
    import time

    slug = re.sub(r"[^a-z0-9]+", "-", mission.site.name.lower()).strip("-") or "mission"
    return Path("logs") / f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{slug}.mcap"


class _RunSigterm:
    """SIGTERM over the whole of ``planner run``, beside ``fly``'s own handler (which, while the
    mission flies, turns it into bringing the vehicles home). Before the flight it ends the command at
    once: the ``with`` blocks stop the mock vehicles and finish the log. After the flight starts
    (``fly`` has built its engine) it is only noted: when it lands while the vehicles are brought home
    or the log is finished, that work goes on, and the command ends with status 143 once its children
    have ended; one that lands just before ``fly`` takes over is raised at the first generation."""

    def __init__(self) -> None:
        self.seen = False
        self.deferred = False
        self._raised = False
        self._previous: object = None

    def __enter__(self) -> _RunSigterm:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGTERM, self._previous)  # type: ignore[arg-type]

    def _handler(self, signum: int, frame: object) -> None:
        from planner.field import Terminated

        self.seen = True
        if not self.deferred:
            raise Terminated

    def check(self) -> None:
        """Called at every generation: a SIGTERM noted before ``fly``'s handler took over."""
        from planner.field import Terminated

        if self.seen and not self._raised:
            self._raised = True
            raise Terminated


def _run(args: argparse.Namespace, mission: Mission) -> int:
    from planner.field import Terminated

    with _RunSigterm() as sigterm:
        try:
            code = _run_mission(args, mission, sigterm)
        except Terminated:
            print("planner run: terminated (SIGTERM) before the mission started", file=sys.stderr)
            return 143
    if sigterm.seen and code != 143:
        print(
            "planner run: terminated (SIGTERM) after the mission: the vehicles were brought home and "
            "the log finished first",
            file=sys.stderr,
        )
        return 143
    return code


def _run_mission(args: argparse.Namespace, mission: Mission, sigterm: _RunSigterm) -> int:
    """Check what can be checked before any vehicle is flown (a bad --forward among it), then fly."""
    try:
        mission = with_dispatch(mission, args.dispatch)
    except MissionError as exc:
        print(f"planner run: error: {exc}", file=sys.stderr)
        return 2
    if mission.vehicles is None and mission.simulation is None:
        print(
            f"{args.mission}: neither [vehicles] to connect to nor [simulation] for mock vehicles",
            file=sys.stderr,
        )
        return 2
    if mission.vehicles is None and mission.swarm.robots >= mission.ground_station.sysid:
        print(
            f"planner run: error: {args.mission}: swarm.robots {mission.swarm.robots}: mock vehicles take "
            f"system ids 1 to {mission.swarm.robots}, which must stay below ground_station.sysid "
            f"{mission.ground_station.sysid} (MAVLink allows 1 to 255)",
            file=sys.stderr,
        )
        return 2
    ok, key = _signing_key(args, mission)
    if not ok:
        return 2
    if args.live is not None:
        from planner.log.live import LiveError, check_available

        try:
            check_available(args.live)  # before any vehicle is started
        except LiveError as exc:
            print(f"planner run: error: {exc}", file=sys.stderr)
            return 2
    from planner.mavlink.forward import Forwarder, ForwardError

    try:
        forwarder = Forwarder(args.forward, key) if args.forward else None
    except ForwardError as exc:
        print(f"planner run: error: {exc}", file=sys.stderr)
        return 2
    try:
        return _fly_mission(args, mission, sigterm, key, forwarder)
    finally:
        if forwarder is not None:
            forwarder.close()


def _fly_mission(
    args: argparse.Namespace,
    mission: Mission,
    sigterm: _RunSigterm,
    key: SigningKey | None,
    forwarder: Forwarder | None,
) -> int:
    import time
    from contextlib import nullcontext

    from planner.field import engine_summary, fly, mock_vehicles, write_result
    from planner.fleets.mavlink import FleetError
    from planner.log import LogError
    from planner.log.process import LogProcess
    from planner.log.records import RunInfo
    from planner.report import LiveView, print_sources

    speedup = args.speedup or (mission.simulation.speedup if mission.simulation else 1.0)
    view = LiveView(f"{mission.site.name}: {algorithm_label(mission.algorithm.name)}", mission.swarm.robots)
    engines = []

    def observe(g) -> None:  # type: ignore[no-untyped-def]
        sigterm.check()
        engine = engines[0]
        fleet_lost = g.targets.robot_ids.__len__() - len(g.report.robot_ids)
        view.generation(
            g.targets.generation, g.search_time_s, len(g.report.robot_ids), fleet_lost, engine_summary(engine)
        )

    def engine_hook(engine) -> None:  # type: ignore[no-untyped-def]
        engines.append(engine)
        sigterm.deferred = True  # fly's handler takes over; after it, a SIGTERM must not cut the homing

    try:
        with view:
            if mission.vehicles is None:
                view.event(f"starting {mission.swarm.robots} mock vehicles at speed-up {speedup:g}")
                vehicles = mock_vehicles(args.mission, mission, args.seed, speedup, signing_key=key)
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
                with LogProcess(log_path, mission, mission_text, info, live=args.live) as log:
                    view.event(f"flight log: {log_path}")
                    if args.live is not None:
                        view.console.print(args.live.hint, highlight=False)
                    result = fly(
                        mission,
                        links,
                        args.seed,
                        view.event,
                        observe,
                        engine_hook,
                        log=log,
                        signing_key=key,
                        forwarder=forwarder,
                    )
    except LogError as exc:
        print(f"planner run: error: {exc}", file=sys.stderr)
        return 2
    except FleetError as exc:
        print(f"planner run: error: {exc}", file=sys.stderr)
        return 1
    data = result.to_dict(mission)
    if args.result is not None:
        write_result(args.result, data)
    if not result.started:
        reason = result.stopped_by.removeprefix("error: ")
        print(
            f"planner run: error: {reason}; the mission never started (flight log: {log_path})",
            file=sys.stderr,
        )
        return {"interrupted": 130, "terminated": 143}.get(result.stopped_by, 1)
    print_sources(data)
    if data["vehicles_held_by_operator"]:
        print(
            f"vehicle(s) {data['vehicles_held_by_operator']} held by the operator at the end: not sent home "
            "by the planner (the operator brings them down)"
        )
    achieved = data.get("achieved_speedup")
    if mission.vehicles is None and achieved is not None and achieved < 0.8 * speedup:
        print(
            f"planner run: the mock vehicles ran at {achieved:.1f}x real time, not the {speedup:g}x asked "
            "(the machine could not keep up); every duration is on the vehicles' own clock, so the "
            "mission is the same, only longer in wall time",
            file=sys.stderr,
        )
    if result.stopped_by == "interrupted":
        return 130
    if result.stopped_by == "terminated":
        return 143
    return 1 if result.stopped_by.startswith("error") else 0


def _replay(args: argparse.Namespace) -> int:
    from planner.log import LogError
    from planner.log.reader import LogIncomplete, read_log
    from planner.log.replay import incomplete_message

    drawing = args.plot is not None or args.animate is not None
    if args.at is not None and not drawing:
        raise LogError("--at needs --plot or --animate")
    if args.trail is not None and not drawing:
        raise LogError("--trail needs --plot or --animate")
    if args.to is not None and args.live is not None:
        raise LogError("--to and --live cannot be used together (run one replay for each)")
    if args.live is not None:
        from planner.log.live import check_available

        check_available(args.live)
    log = read_log(args.log)
    try:
        code = _replay_contents(args, log)
    except LogError as exc:  # --verify or --plot needing what the damage took: say both in one line
        if not log.truncated or isinstance(exc, LogIncomplete):
            raise
        raise LogIncomplete(f"{incomplete_message(log)}; {str(exc).removeprefix(f'{log.path}: ')}") from None
    if code == 0 and log.truncated:
        raise LogIncomplete(incomplete_message(log))
    return code


def _replay_contents(args: argparse.Namespace, log: LogContents) -> int:
    from planner.log.replay import summary, verify
    from planner.log.show import print_log_summary

    check = verify(log) if args.verify else None  # first: its pass over the generations serves the summary
    data = summary(log)
    if check is not None:
        data["verify"] = {
            "ok": check.ok,
            "generations": check.generations,
            "divergence": None if check.divergence is None else str(check.divergence),
            "note": check.note,
        }
    if args.plot is not None or args.animate is not None:
        from planner.log.plot import DEFAULT_TRAIL

        trail = DEFAULT_TRAIL if args.trail is None else args.trail
    if args.plot is not None:
        from planner.log.plot import plot_log

        drawn = plot_log(log, args.plot, args.at, trail)
        data["plot"] = {"path": str(args.plot), "generation": drawn.generation}
    if args.animate is not None:
        from planner.log.animate import animate_log

        movie = animate_log(log, args.animate, args.at, trail)
        data["animate"] = {"path": str(args.animate), "generation": movie.generation, "frames": movie.frames}
    if args.json:
        print(json.dumps(data))
    else:
        print_log_summary(data)
        if args.plot is not None:
            print(f"  plot        {args.plot} (generation {data['plot']['generation']})")
        if args.animate is not None:
            a = data["animate"]
            print(f"  animation   {args.animate} ({a['frames']} frames, up to generation {a['generation']})")
    if args.to is not None:
        from planner.log.restream import restream

        if not args.json:
            print(f"  re-sending the vehicles' telemetry to {args.to} at {args.rate:g}x real time")
        sent = restream(args.log, args.to, args.rate)
        if not args.json:
            print(f"  sent {sent} frames")
    if args.live is not None:
        _replay_live(args)
    if args.verify and not data["verify"]["ok"]:
        if not args.json:
            print(f"planner replay: diverged at {data['verify']['divergence']}", file=sys.stderr)
        return 1
    return 0


def _replay_live(args: argparse.Namespace) -> None:
    from planner.log.live import FoxgloveSink, publish_log

    say = sys.stderr if args.json else sys.stdout
    sink = FoxgloveSink(args.live, name=f"planner replay: {args.log.name}")

    def hint() -> None:
        print(f"  {args.live.hint}", file=say, flush=True)
        print("  waiting for a Foxglove client to subscribe (Ctrl-C to stop)", file=say, flush=True)

    try:
        count = publish_log(args.log, sink, args.rate, print_hint=hint)
    finally:
        sink.close()
    print(f"  published {count} messages at {args.rate:g}x the log's time", file=say)


def _recover(args: argparse.Namespace) -> int:
    from planner.log.recover import recover

    done = recover(args.log, args.out)
    kind = "damaged" if done.damaged else "truncated"
    state = f"it was {kind}: {done.problem}" if done.truncated else "it was complete"
    if done.skipped:
        lost = sum(end - start for start, end in done.skipped)
        state += f"; {len(done.skipped)} damaged stretch(es), {lost} bytes, skipped"
    print(
        f"{args.out}: {done.messages} messages ({done.generations} generations) recovered from {args.log} "
        f"({state})"
    )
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
        from planner.log.reader import LogIncomplete

        try:
            return args.handler(args)
        except LogIncomplete as exc:  # the command did what it could: the output says what was read
            print(f"planner {args.command}: error: {exc}", file=sys.stderr)
            return 3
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
