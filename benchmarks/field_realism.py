"""Field realism: success and search time with a lagging MOX sensor and GPS error, and what dwell
and nest reading the planner needs to cope.

    python benchmarks/field_realism.py [--part PART ...] (table dwell tau navigation puff settled
        turbulence compare gps confirm failures, or all)
        [--trials 100] [--seed 1] [--jobs N] [--budget-h 1.0]
        [--figure docs/figures/degradation-sensor-tau.png]
        [--turbulence-figure docs/figures/degradation-turbulence.png]

Every row runs the experiment harness (planner/experiments/montecarlo.py run_trials, the strict
requirement, the same seeds) on a mission file changed only by the TOML tables of its condition and
its flight rule, validated as a mission file is, and with the search-time budget set to
``--budget-h`` (1 h: 4.5 times the paper-faithful ideal median, 100 times the default engine's;
failing trials run to the budget, and at the missions' own 5 h they would make the study too slow
to rerun). Prints Markdown tables; docs/results.md
("Field realism") quotes its output. A new condition is one line of CONDITIONS. Run it with
``PYTHONPATH=.`` when another checkout of ``planner`` is installed (the script's directory, not the
repository root, is on the path).
"""

from __future__ import annotations

import argparse
import copy
import os
import time
import tomllib
from pathlib import Path

import numpy as np

from planner.experiments.montecarlo import Summary, run_trials, summarise
from planner.mission import Mission, parse_mission

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = {name: ROOT / "missions" / f"{name}.toml" for name in ("paper-4-sources", "paper-7-sources")}

PUFF_MISSION = ROOT / "missions" / "paper-4-sources-puff.toml"


class Replace(dict):
    """An override table that replaces the mission's table instead of merging into it."""


PUFF = Replace(tomllib.loads(PUFF_MISSION.read_text(encoding="utf-8"))["simulation"]["plume"])
"""The puff plume of missions/paper-4-sources-puff.toml (same wind, mean field shaped like the GDM)."""

MOX = {"kind": "mox", "rise_s": 3.0, "decay_s": 16.0}
"""TGS2620-like: about 3 s rise and 16 s decay, power-law response (exponent 0.6), calibrated."""
DATASHEET = {"sensor_rise_s": 3.0, "sensor_decay_s": 16.0, "sensor_response_exponent": 0.6}
"""What the ground station knows of its sensor for ``nest_reading = "settled"`` (MOX's constants)."""
GPS = {"gps_error_m": 1.0, "gps_correlation_s": 60.0, "imperfect_arrival": True}
GPS_DATASHEET = {"gps_error_m": 1.0}
"""What the ground station knows of its GNSS receiver (``[flight] gps_error_m``): the engine then
declares from several readings (planner/engine/uncertain.py)."""

CONDITIONS: dict[str, dict] = {
    "ideal": {},
    "lag (MOX)": {"simulation": {"sensor": MOX}},
    "GPS error": {"simulation": {"navigation": GPS}},
    "lag + GPS": {"simulation": {"sensor": MOX, "navigation": GPS}},
    "puff": {"simulation": {"plume": PUFF}},
    "puff + lag + GPS": {"simulation": {"plume": PUFF, "sensor": MOX, "navigation": GPS}},
}
"""Overrides of the mission's TOML, per condition."""

FLIGHTS: dict[str, dict] = {
    "paper": {},
    "coping": {"flight": {"dwell_s": 20.0, "nest_reading": "max"}},
    "settled": {"flight": {"dwell_s": 5.0, "nest_reading": "settled", **DATASHEET}},
    "paper, GPS-aware": {"flight": GPS_DATASHEET},
    "settled, GPS-aware": {"flight": {"dwell_s": 5.0, "nest_reading": "settled"} | DATASHEET | GPS_DATASHEET},
}
"""The mission's own flight rule (dwell 1 s, mean of 3), the one chosen by the dwell sweep, and the
lag-compensating reading with its dwell chosen by the settled sweep (``--part settled``); the
"GPS-aware" ones add the receiver's error to ``[flight]`` (``--part gps``)."""


def merged(base: dict, *overrides: dict) -> dict:
    """``base`` with every override's tables merged in, key by key (deep)."""
    out = copy.deepcopy(base)
    for override in overrides:
        for key, value in override.items():
            if isinstance(value, dict) and not isinstance(value, Replace) and isinstance(out.get(key), dict):
                out[key] = merged(out[key], value)
            else:
                out[key] = dict(value) if isinstance(value, Replace) else copy.deepcopy(value)
    return out


def mission(name: str, budget_h: float, *overrides: dict) -> Mission:
    data = tomllib.loads(MISSIONS[name].read_text(encoding="utf-8"))
    budget = {"stop": {"flight_time_budget_h": budget_h}}
    return parse_mission(merged(data, budget, *overrides), f"{name} {overrides}")


HEADER = (
    "| mission | condition | flight | success (95% Wilson) | median search time h | "
    "false / trial | missed / trial | wall s |\n|---|---|---|---|---|---|---|---|"
)


_RUNS: dict[Mission, tuple[Summary, float]] = {}
"""Each distinct mission's summary and wall time: a row that two parts share runs once."""


def row(args: argparse.Namespace, name: str, condition: str, flight: str, *overrides: dict) -> dict:
    m = mission(name, args.budget_h, *overrides)
    if m not in _RUNS:
        start = time.perf_counter()
        summary = summarise(m.algorithm.name, run_trials(m, args.trials, args.seed, args.jobs))
        _RUNS[m] = summary, time.perf_counter() - start
    s, wall = _RUNS[m]
    low, high = s.success_rate_ci95
    median = "-" if s.median_search_time_h is None else f"{s.median_search_time_h:.3f}"
    print(
        f"| {name} | {condition} | {flight} | {s.success_rate:.0%} ({low:.0%}-{high:.0%}) | {median} "
        f"| {s.mean_false_declarations:.2f} | {s.mean_missed_sources:.2f} | {wall:.0f} |",
        flush=True,
    )
    return {"success": s.success_rate, "low": low, "high": high, "median_h": s.median_search_time_h}


def table(args: argparse.Namespace) -> None:
    print(
        f"\nConditions x flight rules, {args.trials} trials each, seed {args.seed}, "
        f"budget {args.budget_h:g} h\n\n{HEADER}"
    )
    for name in MISSIONS:
        for condition, world in CONDITIONS.items():
            for flight, rule in FLIGHTS.items():
                row(args, name, condition, flight, world, rule)


def dwell(args: argparse.Namespace) -> None:
    print(f"\nDwell and nest reading, paper-4-sources, lag + GPS, {args.trials} trials each\n\n{HEADER}")
    world = CONDITIONS["lag + GPS"]
    for dwell_s, hows in ((1.0, MEAN_MAX), (8.0, MEAN_MAX), (16.0, MEAN_MAX), (20.0, ALL), (24.0, MEAN_MAX)):
        for how in hows:
            rule = {"flight": {"dwell_s": dwell_s, "nest_reading": how}}
            row(args, "paper-4-sources", "lag + GPS", f"dwell {dwell_s:g} s, {how}", world, rule)


def navigation(args: argparse.Namespace) -> None:
    print(f"\nNavigation one effect at a time, paper-4-sources, {args.trials} trials each\n\n{HEADER}")
    rows = (
        ("imperfect arrival only", {"imperfect_arrival": True}),
        ("GPS 1 m only", {"gps_error_m": 1.0}),
        ("GPS 0.5 m + arrival", {"gps_error_m": 0.5, "imperfect_arrival": True}),
    )
    for label, nav in rows:
        row(args, "paper-4-sources", label, "paper", {"simulation": {"navigation": nav}})
    nav = {"gps_error_m": 0.5, "gps_correlation_s": 60.0, "imperfect_arrival": True}
    for name in MISSIONS:
        world = {"simulation": {"sensor": MOX, "navigation": nav}}
        row(args, name, "lag + GPS 0.5 m", "coping", world, FLIGHTS["coping"])


MEAN_MAX = ("mean", "max")
ALL = ("mean", "max", "p90")

TAUS = (0.0, 2.0, 4.0, 8.0, 16.0, 32.0)
"""Decay time constants of the degradation curve; the rise is 3/16 of it, as for the TGS2620."""


def tau(args: argparse.Namespace) -> None:
    print(f"\nSensor time constant, paper-4-sources, lag + GPS, {args.trials} trials each\n\n{HEADER}")
    curves: dict[str, list[dict]] = {}
    for label, dwell_for in (
        ("paper flight (dwell 1 s, mean)", lambda t: {}),
        (
            "coping (dwell 1.25 tau_decay, max)",
            lambda t: {"dwell_s": max(1.0, 1.25 * t), "nest_reading": "max"},
        ),
        (
            "settled (dwell 5 s, the sensor's constants)",
            lambda t: {**FLIGHTS["settled"]["flight"], "sensor_rise_s": 3.0 * t / 16.0, "sensor_decay_s": t},
        ),
        (
            "settled, GPS-aware",
            lambda t: {
                **FLIGHTS["settled, GPS-aware"]["flight"],
                "sensor_rise_s": 3.0 * t / 16.0,
                "sensor_decay_s": t,
            },
        ),
    ):
        points = []
        for t in TAUS:
            sensor = {"kind": "mox", "rise_s": 3.0 * t / 16.0, "decay_s": t}
            world = {"simulation": {"sensor": sensor, "navigation": GPS}}
            rule = {"flight": dwell_for(t)} if dwell_for(t) else {}
            points.append(row(args, "paper-4-sources", f"decay tau {t:g} s", label, world, rule))
        curves[label] = points
    if args.figure:
        plot(
            curves,
            Path(args.figure),
            args.trials,
            TAUS,
            "sensor decay time constant tau_decay, s (rise = 3/16 of it)",
            "paper-4-sources, MOX sensor + 1 m GPS error",
        )


def plot(
    curves: dict[str, list[dict]], path: Path, trials: int, xs: tuple[float, ...], xlabel: str, title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for label, points in curves.items():
        y = [100 * p["success"] for p in points]
        err = [
            [max(0.0, 100 * (p["success"] - p["low"])) for p in points],
            [max(0.0, 100 * (p["high"] - p["success"])) for p in points],
        ]
        ax.errorbar(xs, y, yerr=err, marker="o", capsize=3, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"trials finding all 4 sources, % (n = {trials})")
    ax.set_title(title)
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"\nwrote {path}")


def puff(args: argparse.Namespace) -> None:
    """The puff rows of the table, paper-4-sources only (the issue's goal; puff rows cost minutes)."""
    print(f"\nPuff plume, paper-4-sources, {args.trials} trials each\n\n{HEADER}")
    for condition, flight in (
        ("puff + lag + GPS", "settled"),
        ("puff", "paper"),
        ("lag + GPS", "settled"),
        ("GPS error", "settled"),
        ("puff + lag + GPS", "coping"),
    ):
        row(args, "paper-4-sources", condition, flight, CONDITIONS[condition], FLIGHTS[flight])


def compare(args: argparse.Namespace) -> None:
    """The settled reading beside the lag-blind rules, and the same on paper-7-sources."""
    print(f"\nSettled against the other rules, {args.trials} trials each\n\n{HEADER}")
    long_settled = merged(FLIGHTS["settled"], {"flight": {"dwell_s": 20.0}})
    for name, condition, label, rule in (
        ("paper-4-sources", "ideal", "paper", FLIGHTS["paper"]),
        ("paper-4-sources", "GPS error", "paper", FLIGHTS["paper"]),
        ("paper-4-sources", "lag + GPS", "coping", FLIGHTS["coping"]),
        ("paper-4-sources", "puff + lag + GPS", "settled, dwell 20 s", long_settled),
        ("paper-7-sources", "lag + GPS", "coping", FLIGHTS["coping"]),
        ("paper-7-sources", "lag + GPS", "settled", FLIGHTS["settled"]),
        ("paper-7-sources", "puff + lag + GPS", "settled", FLIGHTS["settled"]),
        ("paper-7-sources", "puff", "paper", FLIGHTS["paper"]),
        ("paper-7-sources", "GPS error", "paper", FLIGHTS["paper"]),
    ):
        row(args, name, condition, label, CONDITIONS[condition], rule)


def gps(args: argparse.Namespace) -> None:
    """The engine told the GPS error ([flight] gps_error_m) against not told, condition by condition."""
    print(f"\nGPS-aware declaration, {args.trials} trials each\n\n{HEADER}")
    for name, condition, flight in (
        ("paper-4-sources", "puff + lag + GPS", "settled"),
        ("paper-4-sources", "lag + GPS", "settled"),
        ("paper-4-sources", "GPS error", "paper"),
        ("paper-4-sources", "GPS error", "settled"),
        ("paper-4-sources", "ideal", "paper"),
        ("paper-4-sources", "puff", "paper"),
        ("paper-7-sources", "puff + lag + GPS", "settled"),
        ("paper-7-sources", "lag + GPS", "settled"),
        ("paper-7-sources", "GPS error", "paper"),
    ):
        for rule in (flight, f"{flight}, GPS-aware"):
            row(args, name, condition, rule, CONDITIONS[condition], FLIGHTS[rule])


def confirm(args: argparse.Namespace) -> None:
    """GPS-aware declaration against its confirmation steps (1: the weighted estimate alone)."""
    print(f"\nConfirmation steps, paper-4-sources, {args.trials} trials each\n\n{HEADER}")
    for condition, flight in (("GPS error", "paper, GPS-aware"), ("puff + lag + GPS", "settled, GPS-aware")):
        for steps in (1, 2, 3, 4):
            rule = merged(FLIGHTS[flight], {"algorithm": {"extensions": {"confirm_generations": steps}}})
            label = f"{flight}, confirm_generations = {steps}"
            row(args, "paper-4-sources", condition, label, CONDITIONS[condition], rule)


def failure_modes(results: list, truth: np.ndarray) -> dict[str, int]:
    """Failing trials by what went wrong with their declarations (a source declared more than b/2
    off counts once as false and once as missed, with as many declarations as sources)."""
    modes = {"one or more declared off-source": 0, "duplicate": 0, "too few": 0, "too many": 0, "other": 0}
    for r in results:
        if r.success:
            continue
        declared = np.array(r.declared, dtype=float).reshape(-1, 2)
        nearest = np.linalg.norm(declared[:, None, :] - truth[None], axis=-1).argmin(axis=1)
        if len(declared) < len(truth):
            modes["too few"] += 1
        elif len(declared) > len(truth):
            modes["too many"] += 1
        elif len(set(nearest.tolist())) < len(truth):
            modes["duplicate"] += 1
        elif r.false_declarations:
            modes["one or more declared off-source"] += 1
        else:
            modes["other"] += 1
    return modes


def failures(args: argparse.Namespace) -> None:
    """Why GPS error fails trials: the failing trials' declarations, blind and GPS-aware."""
    print(f"\nFailure modes, paper-4-sources, {args.trials} trials each\n")
    print("| condition | flight | failed | failure modes | declarations' distance to nearest source m |")
    print("|---|---|---|---|---|")
    estimate_only = {"algorithm": {"extensions": {"confirm_generations": 1}}}
    for condition, flight, rule in (
        ("ideal", "paper", FLIGHTS["paper"]),
        ("GPS error", "paper", FLIGHTS["paper"]),
        ("GPS error", "paper, GPS-aware", FLIGHTS["paper, GPS-aware"]),
        (
            "GPS error",
            "paper, GPS-aware, confirm_generations = 1",
            merged(FLIGHTS["paper, GPS-aware"], estimate_only),
        ),
        ("puff + lag + GPS", "settled", FLIGHTS["settled"]),
        ("puff + lag + GPS", "settled, GPS-aware", FLIGHTS["settled, GPS-aware"]),
    ):
        m = mission("paper-4-sources", args.budget_h, CONDITIONS[condition], rule)
        truth = np.array([[s.x, s.y] for s in m.simulation.sources])
        results = run_trials(m, args.trials, args.seed, args.jobs)
        declared = np.array([p for r in results for p in r.declared], dtype=float).reshape(-1, 2)
        error = np.linalg.norm(declared[:, None, :] - truth[None], axis=-1).min(axis=1)
        modes = failure_modes(results, truth)
        text = ", ".join(f"{k}: {v}" for k, v in modes.items() if v) or "-"
        print(
            f"| {condition} | {flight} | {sum(not r.success for r in results)} | {text} | mean "
            f"{error.mean():.2f}, 95th percentile {np.quantile(error, 0.95):.2f}, max {error.max():.2f}, "
            f"beyond b/2: {int((error > m.algorithm.territory_side / 2).sum())} of {len(error)} |",
            flush=True,
        )


SETTLED_DWELLS = (2.0, 5.0, 10.0)


def settled(args: argparse.Namespace) -> None:
    """Dwell of the lag-compensating reading, with and without the puff plume."""
    print(f"\nSettled reading against dwell, paper-4-sources, {args.trials} trials each\n\n{HEADER}")
    for condition in ("lag + GPS", "puff + lag + GPS"):
        for dwell_s in SETTLED_DWELLS:
            rule = merged(FLIGHTS["settled"], {"flight": {"dwell_s": dwell_s}})
            label = f"settled, dwell {dwell_s:g} s"
            row(args, "paper-4-sources", condition, label, CONDITIONS[condition], rule)


TURBULENCE = (0.0, 0.25, 0.5, 1.0)
"""Puff turbulence intensities sigma_v / u of the degradation curve (the puff mission's is 0.5)."""


def turbulence(args: argparse.Namespace) -> None:
    """Success against the puff plume's turbulence: the plume alone, and with lag + GPS (settled)."""
    print(f"\nTurbulence intensity, paper-4-sources, {args.trials} trials each\n\n{HEADER}")
    curves: dict[str, list[dict]] = {}
    for label, extra, flight in (
        ("puff + lag + GPS, settled (dwell 5 s)", {"sensor": MOX, "navigation": GPS}, "settled"),
        ("puff + lag + GPS, settled, GPS-aware", {"sensor": MOX, "navigation": GPS}, "settled, GPS-aware"),
        ("puff only, paper flight", {}, "paper"),
    ):
        points = []
        for intensity in TURBULENCE:
            plume = Replace(PUFF, turbulence_intensity=intensity)
            world = {"simulation": {"plume": plume, **extra}}
            condition = f"puff I = {intensity:g}" + (" + lag + GPS" if extra else "")
            points.append(row(args, "paper-4-sources", condition, flight, world, FLIGHTS[flight]))
        curves[label] = points
    if args.turbulence_figure:
        plot(
            curves,
            Path(args.turbulence_figure),
            args.trials,
            TURBULENCE,
            "puff turbulence intensity sigma_v / u (mission: 0.5)",
            "paper-4-sources, puff plume",
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parts = ("table", "dwell", "tau", "navigation", "puff", "settled", "turbulence", "compare")
    parts += ("gps", "confirm", "failures")
    parser.add_argument("--part", choices=(*parts, "all"), nargs="+", default=["all"])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--budget-h", type=float, default=1.0, help="search-time budget per trial (1 h)")
    parser.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "degradation-sensor-tau.png"))
    parser.add_argument(
        "--turbulence-figure", default=str(ROOT / "docs" / "figures" / "degradation-turbulence.png")
    )
    args = parser.parse_args()
    runs = {"table": table, "dwell": dwell, "tau": tau, "navigation": navigation}
    runs |= {"puff": puff, "settled": settled, "turbulence": turbulence, "compare": compare, "gps": gps}
    runs |= {"confirm": confirm, "failures": failures}
    for part in runs if "all" in args.part else args.part:
        runs[part](args)


if __name__ == "__main__":
    main()
