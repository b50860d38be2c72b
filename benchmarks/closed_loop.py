"""Closed-loop missions over MAVLink against sitl_mock, quiet or beside CPU hogs: does the main job finish?

    python benchmarks/closed_loop.py [--mission missions/survey-4-sources.toml] [--missions 20]
                                     [--speedup X] [--hogs N] [--first-seed 1] [--dispatch D]
    python benchmarks/closed_loop.py --compare-speedups 10,50,100 [--hogs N] [--seed 1]

Each mission is the main job exactly as a user runs it (by default the README's,
``missions/survey-4-sources.toml``: the paper's four-source site, asynchronous dispatch; give
``--mission missions/paper-4-sources.toml`` for the paper's synchronous generation): ``planner run
MISSION --seed S --result R --log L`` in a child process (ground station, log writer and mock
vehicles: three processes), judged by ``success`` in its result JSON (the engine issue's strict
rule against the simulated sources).
``--hogs N`` runs N ``python3 -c 'while True: pass'`` beside every mission, started before it and
ended after it. Prints one line per mission and the totals: successes with a 95% Wilson interval,
median and largest wall time, median mission time (the vehicles' clock), the achieved speed-up,
the flight time (first takeoff to last landing) and the last declaration's mission time with their
quartiles, the share of the vehicles' search time spent hovering while waiting for the next target
(``hover_share``, to the target's confirmation on the vehicle's 2 Hz stream: an upper bound; and
``hover_share_until_sent``, to the vehicle's own time when the target went out: a lower bound; and
of that, ``hover_share_waiting_for_others``, the wait for other vehicles' readings alone), the
flight time outside the mission time (the takeoff, the return and the landing), the ground
station's own time from a report to the next targets sent (wall clock, p50 and p99: at speed-up S
each millisecond of it is S of the vehicles hovering), and the lowest battery any vehicle landed
with.

``--compare-speedups`` flies one seed at each speed-up and prints the mission time on the vehicles'
clock, the declarations and the achieved speed-up side by side, with the largest spread of the
mission times: a mission measured on the vehicles' clock should barely depend on the machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from planner.experiments.montecarlo import wilson_interval

ROOT = Path(__file__).resolve().parent.parent
WALL_LIMIT_S = 900.0
"""A mission still running after this is stopped (SIGTERM: it brings its vehicles home) and failed."""


@contextmanager
def hogs(count: int) -> Iterator[None]:
    """``count`` CPU-bound processes for the duration of the block."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def run_mission(
    mission: str, seed: int, speedup: float | None, hog_count: int, dispatch: str | None = None
) -> tuple[dict | None, float]:
    """One ``planner run``; its result JSON (None if it wrote none) and its wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        result = Path(tmp) / "result.json"
        args = [sys.executable, "-m", "planner.cli", "run", mission, "--seed", str(seed)]
        args += ["--result", str(result), "--log", str(Path(tmp) / "flight.mcap")]
        if speedup is not None:
            args += ["--speedup", f"{speedup:g}"]
        if dispatch is not None:
            args += ["--dispatch", dispatch]
        with hogs(hog_count):
            started = time.monotonic()
            child = subprocess.Popen(
                args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT
            )
            try:
                _, errors = child.communicate(timeout=WALL_LIMIT_S)
            except subprocess.TimeoutExpired:
                child.terminate()
                _, errors = child.communicate()
            wall = time.monotonic() - started
        if not result.exists():
            print(f"  seed {seed}: no result ({(errors or '').strip().splitlines()[-1:]})", flush=True)
            return None, wall
        return json.loads(result.read_text()), wall


def describe(seed: int, data: dict | None, wall: float) -> str:
    if data is None:
        return f"seed {seed}: FAILED (no result), wall {wall:.1f} s"
    minutes = (data["mission_time_s"] or 0.0) / 60
    pace = data.get("achieved_speedup") or 0.0
    left = sum((data.get("vehicles_left_out") or {}).values())
    landed = len(data.get("vehicles_landed", []))
    flight = (data.get("flight_time_s") or 0.0) / 60
    last = (data.get("last_declaration_s") or 0.0) / 60
    low = lowest_landing_battery(data)
    battery = "-" if low is None else f"{low:.0f}%"
    hover, sent = data.get("hover_share"), data.get("hover_share_until_sent")
    waiting = "-" if hover is None else f"{hover:.0%}"
    if hover is not None and sent is not None:
        waiting = f"{sent:.0%}-{hover:.0%}"
    others = data.get("hover_share_waiting_for_others")
    if others is not None:
        waiting += f" (for others {others:.1%})"
    think = (data.get("ground_station_latency") or {}).get("report_to_targets")
    thinking = "-" if think is None else f"{think['p50_ms']:.0f}/{think['p99_ms']:.0f} ms"
    return (
        f"seed {seed}: {'success' if data.get('success') else 'FAILED '} {len(data['sources'])} sources, "
        f"{data['generations']} generations, mission time {minutes:.1f} min, flight time {flight:.1f} min, "
        f"last declaration {last:.1f} min, hovering waiting {waiting}, lowest battery at landing {battery}, "
        f"achieved {pace:.1f}x, report to targets p50/p99 {thinking}, "
        f"lost {data['vehicles_lost']}, left out {left}, landed {landed}/{len(data['vehicles'])}, "
        f"wall {wall:.1f} s, {data['stopped_by']}"
    )


def lowest_landing_battery(data: dict) -> float | None:
    """The lowest battery_remaining any vehicle landed with (None: none reported)."""
    levels = [
        v["battery_at_landing_percent"]
        for v in (data.get("per_vehicle") or {}).values()
        if v.get("battery_at_landing_percent") is not None
    ]
    return min(levels) if levels else None


def quartiles(values: list[float]) -> str:
    q1, q2, q3 = statistics.quantiles(values, n=4) if len(values) > 1 else (values[0],) * 3
    return f"median {q2:.1f}, quartiles {q1:.1f}-{q3:.1f}"


def missions(args: argparse.Namespace) -> None:
    label = f"speed-up {args.speedup:g}" if args.speedup else "the mission's speed-up"
    dispatch = f", {args.dispatch} dispatch" if args.dispatch else ""
    print(
        f"{Path(args.mission).name}: {args.missions} missions, {label}{dispatch}, "
        f"{args.hogs} CPU hog(s) beside\n",
        flush=True,
    )
    walls, times, paces, successes = [], [], [], 0
    flights, lasts, batteries, hovers, sents, others, thinks, ends = [], [], [], [], [], [], [], []
    for seed in range(args.first_seed, args.first_seed + args.missions):
        data, wall = run_mission(args.mission, seed, args.speedup, args.hogs, args.dispatch)
        print(describe(seed, data, wall), flush=True)
        walls.append(wall)
        if data is None:
            continue
        successes += bool(data.get("success"))
        if data["mission_time_s"] is not None:
            times.append(data["mission_time_s"])
        if data.get("achieved_speedup"):
            paces.append(data["achieved_speedup"])
        if data.get("flight_time_s") is not None:
            flights.append(data["flight_time_s"] / 60)
            if data["mission_time_s"] is not None:
                ends.append(data["flight_time_s"] - data["mission_time_s"])
        if data.get("last_declaration_s") is not None:
            lasts.append(data["last_declaration_s"] / 60)
        if lowest_landing_battery(data) is not None:
            batteries.append(lowest_landing_battery(data))
        if data.get("hover_share") is not None:
            hovers.append(100 * data["hover_share"])
        if data.get("hover_share_until_sent") is not None:
            sents.append(100 * data["hover_share_until_sent"])
        if data.get("hover_share_waiting_for_others") is not None:
            others.append(100 * data["hover_share_waiting_for_others"])
        think = (data.get("ground_station_latency") or {}).get("report_to_targets")
        if think is not None:
            thinks.append((think["p50_ms"], think["p99_ms"]))
    low, high = wilson_interval(successes, args.missions)
    print(
        f"\nsuccess {successes}/{args.missions} = {successes / args.missions:.0%} "
        f"(95% Wilson {low:.0%}-{high:.0%})"
    )
    print(f"wall time per mission: median {statistics.median(walls):.1f} s, largest {max(walls):.1f} s")
    if times:
        print(f"median mission time {statistics.median(times) / 60:.1f} min (vehicles' clock)")
    if paces:
        print(
            f"achieved speed-up: median {statistics.median(paces):.1f}x "
            f"(min {min(paces):.1f}x, max {max(paces):.1f}x)"
        )
    if flights:
        print(f"flight time (first takeoff to last landing, vehicles' clock): {quartiles(flights)} min")
    if ends:
        print(
            f"of it before the first target and after the stop (takeoff to 10 m, return and landing): "
            f"{quartiles(ends)} s"
        )
    if lasts:
        print(f"last declaration (mission time): {quartiles(lasts)} min")
    if hovers:
        print(
            f"share of vehicle time hovering, waiting for the next target, to its confirmation (upper "
            f"bound): {quartiles(hovers)} %"
        )
    if sents:
        print(f"  to the target sent (lower bound): {quartiles(sents)} %")
    if others:
        print(f"  of which waiting for other vehicles' readings: {quartiles(others)} %")
    if thinks:
        p50 = statistics.median(t[0] for t in thinks)
        p99 = statistics.median(t[1] for t in thinks)
        print(
            f"ground station, from a report to the next targets sent (wall clock): median over missions "
            f"of p50 {p50:.1f} ms, of p99 {p99:.1f} ms"
        )
    if batteries:
        typical = statistics.median(batteries)
        print(f"lowest battery at landing: {min(batteries):.0f}% (median over missions {typical:.0f}%)")


def compare(args: argparse.Namespace) -> None:
    speedups = [float(x) for x in args.compare_speedups.split(",")]
    print(f"{Path(args.mission).name}, seed {args.seed}, {args.hogs} CPU hog(s) beside\n", flush=True)
    rows = []
    for speedup in speedups:
        data, wall = run_mission(args.mission, args.seed, speedup, args.hogs, args.dispatch)
        print(f"speed-up {speedup:g}: " + describe(args.seed, data, wall), flush=True)
        if data is not None and data["mission_time_s"] is not None:
            sources = sorted((round(s["x"], 1), round(s["y"], 1)) for s in data["sources"])
            rows.append((speedup, data["mission_time_s"], sources))
    if len(rows) >= 2:
        times = [t for _, t, _ in rows]
        spread = (max(times) - min(times)) / min(times)
        same = all(r[2] == rows[0][2] for r in rows)
        print(
            f"\nmission time (vehicles' clock): {', '.join(f'{s:g}x {t / 60:.2f} min' for s, t, _ in rows)}"
        )
        print(
            f"largest spread {spread:.1%} of the shortest; "
            f"same declarations (0.1 m): {'yes' if same else 'no'}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default=str(ROOT / "missions" / "survey-4-sources.toml"))
    parser.add_argument("--missions", type=int, default=20)
    parser.add_argument(
        "--speedup", type=float, default=None, help="default: the mission's simulation.speedup"
    )
    parser.add_argument("--hogs", type=int, default=0, help="CPU-bound processes beside every mission")
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument(
        "--dispatch", choices=["synchronous", "asynchronous"], default=None, help="default: the mission's"
    )
    parser.add_argument("--compare-speedups", default=None, metavar="X,Y,...")
    parser.add_argument("--seed", type=int, default=1, help="the seed of --compare-speedups")
    args = parser.parse_args()
    if args.compare_speedups:
        compare(args)
    else:
        missions(args)


if __name__ == "__main__":
    main()
