"""Every engine on random layouts (issue 6): the "Random layouts" section of docs/results.md.

The layouts are ``random_layouts(count, seed)``; each is run like a paper scenario
(``run_reproduction``: same cells, trials, seeds, peer caps and oracle), for every engine
``planner.engine.ENGINES`` names, so an engine added there appears here without a change.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable

from planner.engine import ENGINES, algorithm_label
from planner.experiments.layouts import random_layouts
from planner.experiments.montecarlo import StopMode, Summary, wilson_interval
from planner.experiments.paper import PEER_MAX_GENERATIONS, Reproduction, Scenario, run_reproduction

SECTION = "random-layouts"


def layout_scenarios(count: int, seed: int) -> list[Scenario]:
    return [Scenario(f"layout-{i}", f"{i}", mission) for i, mission in enumerate(random_layouts(count, seed))]


def run_layouts(
    count: int,
    trials: int,
    seed: int,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int], None] | None = None,
    algorithms: tuple[str, ...] | None = None,
    stop_mode: StopMode = "requirement",
) -> Reproduction:
    """``trials`` trials of every engine on each of ``count`` layouts (trial and layout seed ``seed``)."""
    algorithms = tuple(ENGINES) if algorithms is None else algorithms
    return run_reproduction(
        layout_scenarios(count, seed),
        trials,
        seed,
        jobs,
        algorithms,
        progress,
        scheduler=scheduler,
        stop_mode=stop_mode,
    )


def algorithms_of(repro: Reproduction) -> list[str]:
    return list(dict.fromkeys(algorithm for _, algorithm in repro.cells))


def _bound(repro: Reproduction, key: str, algorithm: str) -> float:
    oracle = repro.oracle[key]
    return oracle.largest_h if algorithm == "classical" else oracle.all_h


def _cell(s: Summary, bound_h: float) -> str:
    low, high = s.success_rate_ci95
    rate = f"{s.success_rate:.0%} ({low:.0%}-{high:.0%})"
    if s.median_search_time_h is None:
        return f"{rate}, -"
    return f"{rate}, {s.median_search_time_h:.3f} h, {s.median_search_time_h / bound_h:.0f}x"


def layout_table(repro: Reproduction) -> list[str]:
    """What each layout is: the site, the swarm and what the rules set for it."""
    lines = [
        "| layout | area m (corner) | sources (rates) | robots, N-hat | b m | threshold "
        "| wind m/s, toward | start |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for scenario in repro.scenarios:
        m = scenario.mission
        assert m.simulation is not None
        a, sim, cfg = m.area, m.simulation, m.algorithm
        rates = ", ".join(f"{s.rate:g}" for s in sim.sources)
        start = "uniform" if m.swarm.start is None else "corner"
        lines.append(
            f"| {scenario.label} | {a.width:.0f} x {a.height:.0f} ({a.x_min:g}, {a.y_min:g}) "
            f"| {len(sim.sources)} ({rates}) | {m.swarm.robots}, {cfg.n_hat} | {cfg.territory_side:g} "
            f"| {cfg.gas_threshold:g} | {sim.plume.wind_speed:g}, {sim.plume.wind_direction_deg:g} deg "
            f"| {start} |"
        )
    return lines


def results_table(repro: Reproduction) -> list[str]:
    """Per layout and engine: success (95% Wilson), median search time, multiple of the oracle."""
    algorithms = algorithms_of(repro)
    lines = [
        "| layout | oracle h (all; largest) | " + " | ".join(algorithms) + " |",
        "|---|---|" + "---|" * len(algorithms),
    ]
    for scenario in repro.scenarios:
        o = repro.oracle[scenario.key]
        cells = [
            _cell(repro.cell(scenario.key, a).summary, _bound(repro, scenario.key, a)) for a in algorithms
        ]
        lines.append(f"| {scenario.label} | {o.all_h:.4f}; {o.largest_h:.4f} | " + " | ".join(cells) + " |")
    return lines


def engine_totals(repro: Reproduction, algorithm: str) -> dict[str, float]:
    """Over all layouts: pooled success and interval, layouts at >= 99%, worst layout, medians."""
    summaries = [(s.key, repro.cell(s.key, algorithm).summary) for s in repro.scenarios]
    k = sum(s.successes for _, s in summaries)
    n = sum(s.trials for _, s in summaries)
    low, high = wilson_interval(k, n)
    times = [s.median_search_time_h for _, s in summaries if s.median_search_time_h is not None]
    multiples = [
        s.median_search_time_h / _bound(repro, key, algorithm)
        for key, s in summaries
        if s.median_search_time_h is not None
    ]
    return {
        "pooled": k / n,
        "successes": k,
        "trials": n,
        "low": low,
        "high": high,
        "at_99": sum(s.success_rate >= 0.99 for _, s in summaries),
        "worst": min(s.success_rate for _, s in summaries),
        "median_time_h": statistics.median(times) if times else float("nan"),
        "median_multiple": statistics.median(multiples) if multiples else float("nan"),
        "false": statistics.fmean(s.mean_false_declarations for _, s in summaries),
        "missed": statistics.fmean(s.mean_missed_sources for _, s in summaries),
    }


def pooled_share(t: dict[str, float]) -> str:
    """The pooled share with its counts, never rounded up to 100% while a trial failed."""
    share = f"{t['pooled']:.1%}"
    if share == "100.0%" and t["successes"] < t["trials"]:
        share = f"{t['pooled']:.2%}"
    return f"{share} ({t['successes']:.0f} of {t['trials']:.0f})"


def totals_table(repro: Reproduction) -> list[str]:
    lines = [
        "| engine | all trials pooled (95% Wilson) | layouts with >= 99% | worst layout "
        "| median of the layouts' median times h | median oracle multiple | false decl. / trial "
        "| missed sources / trial |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for algorithm in algorithms_of(repro):
        t = engine_totals(repro, algorithm)
        timed = t["median_time_h"] == t["median_time_h"]  # nan: no layout had a success
        time, multiple = ("-", "-")
        if timed:
            time, multiple = f"{t['median_time_h']:.3f}", f"{t['median_multiple']:.0f}x"
        lines.append(
            f"| {algorithm} | {pooled_share(t)}; {t['low']:.1%}-{t['high']:.1%} "
            f"| {t['at_99']:.0f} of {len(repro.scenarios)} | {t['worst']:.0%} | {time} | {multiple} "
            f"| {t['false']:.2f} | {t['missed']:.2f} |"
        )
    return lines


def _worst(repro: Reproduction, algorithm: str) -> str:
    scenario = min(repro.scenarios, key=lambda sc: repro.cell(sc.key, algorithm).summary.success_rate)
    s, m = repro.cell(scenario.key, algorithm).summary, scenario.mission
    assert m.simulation is not None
    return (
        f"layout {scenario.label} ({m.area.width:.0f} x {m.area.height:.0f} m, "
        f"{len(m.simulation.sources)} sources, {m.swarm.robots} robots) at {s.success_rate:.0%}, with "
        f"{s.mean_missed_sources:.2f} missed sources and {s.mean_false_declarations:.2f} false "
        "declarations per trial"
    )


def reading(repro: Reproduction) -> list[str]:
    """What the tables say, in numbers computed from them, and what they do not."""
    lines = []
    for algorithm in algorithms_of(repro):
        t = engine_totals(repro, algorithm)
        rule = "its one-source requirement" if algorithm == "classical" else "the strict requirement"
        lines.append(
            f"- **{algorithm}** meets {rule} in {pooled_share(t)} of all trials "
            f"({t['low']:.1%}-{t['high']:.1%}), in at least 99% of trials on {t['at_99']:.0f} of "
            f"{len(repro.scenarios)} layouts; the worst is {_worst(repro, algorithm)}."
        )
    lines += [
        "- The site rules make b grow with the site (up to 12 m), so the accuracy asked (b/2) is",
        "  coarser on big sites than on the paper's; the budget grows with the area, and a CSA trial",
        "  that fails flies to it. The classical CSA's missed and false counts are against the",
        "  largest source only (its requirement).",
        f"- GSO's cap ({PEER_MAX_GENERATIONS['gso']} generations of 1 m steps) and its 10 m sensing range",
        "  were set on the paper's 50 m site and not re-tuned here: on most of these sites its swarm is",
        "  sparser than its sensing range and a glowworm can move at most 150 m, so its figures say",
        "  more about those settings than about GSO at its best.",
        f"- SPSO's cap ({PEER_MAX_GENERATIONS['spso']} generations) and its species radius (5 m) were also",
        "  set on the paper's site; its v_max (4 m) is a copter's flight of one generation anywhere.",
    ]
    return lines


def _caps() -> str:
    """ "GSO capped at 150 generations, SPSO at 300": the peers' generation caps."""
    caps = [f"{algorithm_label(p)} at {cap}" for p, cap in PEER_MAX_GENERATIONS.items()]
    return "the peers capped at " + ", ".join(caps) + " generations"


def layouts_markdown(repro: Reproduction, command: str, wall_s: float, where: str, note: str = "") -> str:
    """The body of the "Random layouts" section."""
    count = len(repro.scenarios)
    out = [
        "## Random layouts",
        "",
        "Regenerated by one command (it rewrites only this section of the file):",
        "",
        "```",
        command,
        "```",
        "",
        f"{count} layouts drawn by `planner/experiments/layouts.py` (layout i from",
        f"`SeedSequence([{repro.seed}, i])`; its docstring gives the ranges and the rules that set b, the",
        "gas threshold, N-hat and the budget from the site), so that no setting is tuned to the paper's",
        f"seven scenarios alone. {repro.trials} trials per layout and engine, trial t from",
        f"`SeedSequence([{repro.seed}, t])`, every engine in `planner.engine.ENGINES`, the paper",
        "harness's rules: the strict one-to-one requirement (the classical CSA: its one-source",
        f"requirement, with the largest-source oracle), {_caps()},",
        f"success within the layout's budget. The whole run took {wall_s:.0f} s of wall time on",
        f"{where} of this machine (2 cores).{(' ' + note) if note else ''}",
        "",
        "### The layouts",
        "",
        *layout_table(repro),
        "",
        "### Success, median search time and oracle multiple",
        "",
        "Each cell: share of trials meeting the requirement (95% Wilson interval), median search time",
        "over the successful trials, and that median over the oracle's time for the same starts.",
        "",
        *results_table(repro),
        "",
        "### Over all layouts",
        "",
        *totals_table(repro),
        "",
        "### Reading",
        "",
        *reading(repro),
    ]
    return "\n".join(out) + "\n"
