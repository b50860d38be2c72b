"""The reproduction of the paper's Section 4 (issue 6): every figure and table, the peers, the oracle.

``run_reproduction`` runs every cell (scenario x algorithm) with the same trials and seed,
``write_results`` turns the numbers into ``docs/results.md`` and ``write_figures`` draws the
PNGs. The scenarios are the shipped mission files; the cuckoo-count variants of Tables 3 and 4
are ``paper-4-sources`` with ``dataclasses.replace`` on the swarm size and N-hat, nothing else.
matplotlib (the ``plots`` extra) is imported only inside the plotting functions.
"""

from __future__ import annotations

import dataclasses
import statistics
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.engine import ExtensionsConfig, algorithm_label
from planner.experiments.montecarlo import (
    StopMode,
    Summary,
    build_trial,
    requirement_for,
    run_cells,
    summarise,
)
from planner.experiments.oracle import oracle_times_h
from planner.loop import Generation, run_mission
from planner.mission import load_mission
from planner.mission.schema import Mission
from planner.world.plume import Plume

PEERS = ("gso", "spso")
"""The established multi-source swarm algorithms run beside the CSAs (not in the paper)."""
ALGORITHMS = ("classical", "improved-paper", "improved", *PEERS)
"""``improved-paper`` is the paper-faithful improved CSA (the paper's column of every table);
``improved`` is the default engine, with the changes of "Beyond the paper" (docs/algorithm.md)."""
PAPER_IMPROVED = "improved-paper"
PEER_MAX_GENERATIONS = {"gso": 150, "spso": 300}
"""Each peer's trials end after this many generations; without a cap a settled swarm would run
to the 5 h budget (18000 generations). Measured with seed 1, 100 trials run to 3000 generations:
GSO (a glowworm moves at most s = 1 m a generation, so 150 s of flight) has settled on the peaks
it found by then (paper-4-sources: the latest of 49 successes at generation 73, paper-7-sources:
the only success at 44); SPSO's latest of 899 successes over the nine paper scenarios came at
generation 224 (10 cuckoos), all the others by 78."""
GSO_MAX_GENERATIONS = PEER_MAX_GENERATIONS["gso"]
"""GSO's cap under its earlier name (tests and scripts that predate the second peer)."""
PEER_COLOURS = {"improved": "tab:red", "gso": "tab:green", "spso": "tab:purple"}
"""Colours of the engines beyond the paper in the figures (the paper's two use blue and orange)."""
CUCKOOS = (10, 30, 50, 70)


def n_hat_for(robots: int) -> int:
    """The paper's rule for Tables 3 and 4: N-hat = 12% of N rounded up (10 robots: 2)."""
    return -(-12 * robots // 100)


@dataclass(frozen=True)
class Scenario:
    key: str
    label: str
    mission: Mission


def paper_scenarios(missions: Path) -> list[Scenario]:
    """Figure 5 and Tables 1-2 (sources 1-2 to 1-7), Figure 7 (far start), Tables 3-4 (cuckoos)."""
    load = lambda name: load_mission(missions / f"{name}.toml")  # noqa: E731
    scenarios = [
        Scenario(f"sources-1-{n}", f"sources 1-{n}", load(f"paper-{n}-sources")) for n in (2, 4, 6, 7)
    ]
    scenarios.append(Scenario("far-start", "sources 1-4, far start", load("paper-far-start")))
    base = load("paper-4-sources")
    for n in CUCKOOS:
        mission = dataclasses.replace(
            base,
            swarm=dataclasses.replace(base.swarm, robots=n),
            algorithm=dataclasses.replace(base.algorithm, n_hat=n_hat_for(n)),
        )
        scenarios.append(Scenario(f"cuckoos-{n}", f"{n} cuckoos, N-hat {n_hat_for(n)}", mission))
    return scenarios


def variant_extensions(changes: dict[str, object]) -> ExtensionsConfig:
    """The default ``improved`` engine's extensions with ``changes`` applied."""
    return dataclasses.replace(ExtensionsConfig(), **changes)  # type: ignore[arg-type]


VARIANTS: dict[str, tuple[str, ExtensionsConfig]] = {
    "paper + flight cap": (
        "improved",
        variant_extensions(
            dict(
                local_best=False,
                coverage=False,
                path_readings=False,
                min_group=1,
                peak_declaration=False,
                bridge_reach=None,
            )
        ),
    ),
    "improved, no flight cap": ("improved", variant_extensions(dict(flight_cap=None))),
    "improved, global best": ("improved", variant_extensions(dict(local_best=False))),
    "improved, no coverage": ("improved", variant_extensions(dict(coverage=False))),
    "improved + path readings": ("improved", variant_extensions(dict(path_readings=True))),
    "improved, groups of N-hat": ("improved", variant_extensions(dict(min_group=1))),
    "improved, declaring at once": ("improved", variant_extensions(dict(peak_declaration=False))),
    "improved, peak age 1": ("improved", variant_extensions(dict(peak_age=1))),
    "improved, no side test": ("improved", variant_extensions(dict(peak_sides=0))),
    "improved, paper merging": ("improved", variant_extensions(dict(bridge_reach=None))),
    "improved + gas gate 2x": ("improved", variant_extensions(dict(declare_gate=2.0))),
}
"""Ablations of the default engine for benchmarks/beyond_paper.py: each label is an engine name
and its extensions (the default with one change, or the paper with only the flight cap)."""


def cell_mission(mission: Mission, algorithm: str) -> Mission:
    """The scenario flown by one algorithm or variant; the peers' trials are capped (PEER_MAX_GENERATIONS)."""
    name, extensions = VARIANTS.get(algorithm, (algorithm, mission.algorithm.extensions))
    config = dataclasses.replace(mission.algorithm, name=name, extensions=extensions)  # type: ignore[arg-type]
    mission = dataclasses.replace(mission, algorithm=config)
    if algorithm in PEER_MAX_GENERATIONS:
        cap = PEER_MAX_GENERATIONS[algorithm]
        mission = dataclasses.replace(mission, stop=dataclasses.replace(mission.stop, max_generations=cap))
    return mission


@dataclass(frozen=True)
class Cell:
    scenario: str
    algorithm: str
    summary: Summary
    times_h: tuple[float, ...]
    """Search times of the successful trials (for the box plots)."""


@dataclass(frozen=True)
class Oracle:
    all_h: float
    """Median over trials of the oracle's time to put N-hat robots on every source."""
    largest_h: float
    """The same for the largest source only (the classical CSA's requirement)."""


@dataclass(frozen=True)
class Reproduction:
    trials: int
    seed: int
    jobs: int
    scenarios: tuple[Scenario, ...]
    cells: dict[tuple[str, str], Cell]
    oracle: dict[str, Oracle]
    wall_s: float = 0.0

    def cell(self, scenario: str, algorithm: str) -> Cell:
        return self.cells[(scenario, algorithm)]


def _oracle(mission: Mission, trials: int, seed: int) -> Oracle:
    assert mission.simulation is not None
    largest = max(mission.simulation.sources, key=lambda s: s.rate)
    only_largest = dataclasses.replace(
        mission, simulation=dataclasses.replace(mission.simulation, sources=(largest,))
    )
    return Oracle(
        statistics.median(oracle_times_h(mission, trials, seed)),
        statistics.median(oracle_times_h(only_largest, trials, seed)),
    )


def run_reproduction(
    scenarios: Iterable[Scenario],
    trials: int,
    seed: int,
    jobs: int,
    algorithms: tuple[str, ...] = ALGORITHMS,
    progress: Callable[[int], None] | None = None,
    chunk: int | None = None,
    scheduler: str | None = None,
    stop_mode: StopMode = "requirement",
) -> Reproduction:
    """Every cell, ``trials`` trials each with the same seed; ``progress(n)`` as n trials finish.

    The trials of all cells share one executor (so no core idles at the end of a cell; a Dask
    cluster at ``scheduler`` instead of ``jobs`` local processes); trial t of a cell is
    ``run_trial(mission, seed, t)`` exactly as ``run_trials`` runs it, so the numbers do not
    depend on ``jobs``, ``chunk`` or the cluster (tested).
    """
    scenarios = tuple(scenarios)
    missions = {(s.key, a): cell_mission(s.mission, a) for s in scenarios for a in algorithms}
    results = run_cells(
        missions, trials, seed, jobs, stop_mode, progress=progress, scheduler=scheduler, chunk=chunk
    )
    cells: dict[tuple[str, str], Cell] = {}
    for key, ordered in results.items():
        times = tuple(r.search_time_h for r in ordered if r.success)
        cells[key] = Cell(key[0], key[1], summarise(key[1], ordered), times)
    oracle = {s.key: _oracle(s.mission, trials, seed) for s in scenarios}
    return Reproduction(trials, seed, jobs, scenarios, cells, oracle)


# -- the paper's figures ------------------------------------------------------------------------

PAPER_FIGURE_ACCURACY = {
    "sources-1-4": {"classical": 0.98, PAPER_IMPROVED: 0.95},  # Figure 5
    "far-start": {"classical": 0.16, PAPER_IMPROVED: 0.85},  # Figure 7
}
PAPER_TABLE_1 = {"sources-1-2": (0.4508, 0.4467), "sources-1-4": (0.8376, 0.8294)}
PAPER_TABLE_1 |= {"sources-1-6": (0.9926, 1.3213), "sources-1-7": (1.1013, 2.6410)}
PAPER_TABLE_2 = {"sources-1-2": (1.00, 0.98), "sources-1-4": (1.00, 0.97)}
PAPER_TABLE_2 |= {"sources-1-6": (0.98, 0.98), "sources-1-7": (0.97, 0.96)}
PAPER_TABLE_3 = {"cuckoos-10": (1.9161, 1.7611), "cuckoos-30": (1.1818, 1.2394)}
PAPER_TABLE_3 |= {"cuckoos-50": (0.7873, 1.1571), "cuckoos-70": (0.3717, 1.0639)}
PAPER_TABLE_4 = {"cuckoos-10": (0.89, 0.72), "cuckoos-30": (0.99, 0.95)}
PAPER_TABLE_4 |= {"cuckoos-50": (1.00, 0.93), "cuckoos-70": (1.00, 0.93)}
SOURCE_ROWS = ("sources-1-2", "sources-1-4", "sources-1-6", "sources-1-7")
CUCKOO_ROWS = tuple(f"cuckoos-{n}" for n in CUCKOOS)


def _share(lowest: float) -> str:
    """ "all" or "at least 97%": the lowest success rate over the scenarios."""
    return "all" if lowest >= 1 else f"at least {lowest:.0%}"


def _cpu_sentence(facts: dict[str, object], jobs: int) -> str:
    """The CPU time of all processes, the figure a loaded machine does not inflate."""
    cpu = facts.get("cpu_s")
    if not isinstance(cpu, float):
        return ""
    return f" The processes used {cpu:.0f} CPU seconds in all ({cpu / jobs:.0f} s per process)."


def _rate(s: Summary) -> str:
    low, high = s.success_rate_ci95
    return f"{s.success_rate:.0%} ({low:.0%}-{high:.0%})"


def _time(s: Summary) -> str:
    if s.median_search_time_h is None:
        return "-"
    q1, q3 = s.search_time_quartiles_h or (0.0, 0.0)
    return f"{s.median_search_time_h:.3f} ({q1:.3f}-{q3:.3f})"


def _multiple(s: Summary, bound_h: float) -> str:
    return "-" if s.median_search_time_h is None else f"{s.median_search_time_h / bound_h:.1f}x"


def _recall(s: Summary) -> str:
    return " / ".join(f"{r:.0%}" for r in s.per_source_recall)


def _label(repro: Reproduction, key: str) -> str:
    return next(s.label for s in repro.scenarios if s.key == key)


def figure_table(repro: Reproduction, key: str, figure: str) -> list[str]:
    lines = [
        "| algorithm | accuracy, ours (95% Wilson) | accuracy, paper " + figure + " "
        "| median search time h, ours (quartiles) | median h, paper (Table 1) |",
        "|---|---|---|---|---|",
    ]
    for k, algorithm in enumerate(ALGORITHMS):
        s = repro.cell(key, algorithm).summary
        if algorithm in (*PEERS, "improved"):
            label = f"{algorithm} (not in the paper)" if algorithm in PEERS else "improved (beyond the paper)"
            lines.append(f"| {label} | {_rate(s)} | - | {_time(s)} | - |")
            continue
        paper_time = PAPER_TABLE_1.get(key, (None, None))[k]
        lines.append(
            f"| {algorithm} | {_rate(s)} | {PAPER_FIGURE_ACCURACY[key][algorithm]:.0%} | {_time(s)} "
            f"| {'not given' if paper_time is None else f'{paper_time:.4f}'} |"
        )
    return lines


def pair_table(repro: Reproduction, rows: tuple[str, ...], head: str, paper: dict, kind: str) -> list[str]:
    """Tables 1-4: ours beside the paper's, classical and paper-faithful improved, per row, and
    the default (beyond the paper) improved CSA in the last column."""
    what = "median search time h" if kind == "time" else "accuracy"
    lines = [
        f"| {head} | classical, ours | classical, paper | improved-paper, ours | improved, paper "
        "| improved (beyond the paper), ours |",
        "|---|---|---|---|---|---|",
    ]
    for key in rows:
        ours = [repro.cell(key, a).summary for a in ("classical", PAPER_IMPROVED, "improved")]
        theirs = paper[key]
        if kind == "time":
            cells = [_time(ours[0]), f"{theirs[0]:.4f}", _time(ours[1]), f"{theirs[1]:.4f}", _time(ours[2])]
        else:
            cells = [_rate(ours[0]), f"{theirs[0]:.0%}", _rate(ours[1]), f"{theirs[1]:.0%}", _rate(ours[2])]
        lines.append(f"| {_label(repro, key)} | " + " | ".join(cells) + " |")
    if kind == "time":
        return [f"{what}; ours: median (quartiles) over the successful trials", "", *lines]
    return lines


def peer_table(repro: Reproduction) -> list[str]:
    lines = [
        "| scenario | algorithm | requirement met (95% Wilson) | per-source recall | false decl. / trial "
        "| mean loc. error m | median search time h (quartiles) | x oracle | mean distance m "
        "| mean samples |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario in repro.scenarios:
        oracle = repro.oracle[scenario.key]
        for algorithm in ALGORITHMS:
            if (scenario.key, algorithm) not in repro.cells:
                continue
            s = repro.cell(scenario.key, algorithm).summary
            bound = oracle.largest_h if algorithm == "classical" else oracle.all_h
            rule = "largest source" if algorithm == "classical" else "all, one to one"
            error = "-" if s.mean_localisation_error_m is None else f"{s.mean_localisation_error_m:.2f}"
            lines.append(
                f"| {scenario.label} | {algorithm} | {_rate(s)} ({rule}) | {_recall(s)} "
                f"| {s.mean_false_declarations:.2f} | {error} | {_time(s)} | {_multiple(s, bound)} "
                f"| {s.mean_distance_m:.0f} | {s.mean_samples:.0f} |"
            )
    return lines


def oracle_table(repro: Reproduction) -> list[str]:
    lines = [
        "| scenario | oracle, all sources h | classical (largest-source oracle) | "
        + " | ".join(ALGORITHMS[1:])
        + " |",
        "|---|---|---|" + "---|" * len(ALGORITHMS[1:]),
    ]
    for scenario in repro.scenarios:
        o = repro.oracle[scenario.key]
        multiples = [
            _multiple(repro.cell(scenario.key, "classical").summary, o.largest_h),
            *(_multiple(repro.cell(scenario.key, a).summary, o.all_h) for a in ALGORITHMS[1:]),
        ]
        lines.append(
            f"| {scenario.label} | {o.all_h:.4f} (largest only {o.largest_h:.4f}) | "
            + " | ".join(multiples)
            + " |"
        )
    return lines


# -- figures (matplotlib, the optional ``plots`` extra) ------------------------------------------


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def accuracy_and_time_figure(repro: Reproduction, key: str, title: str, path: Path) -> None:
    """Figures 5 and 7: accuracy bars (ours with Wilson intervals, the paper's beside) and time boxes."""
    plt = _pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.8))
    algorithms = ALGORITHMS
    x = np.arange(len(algorithms))
    ours = [repro.cell(key, a).summary for a in algorithms]
    rates = np.array([s.success_rate for s in ours]) * 100
    low = np.array([s.success_rate_ci95[0] for s in ours]) * 100
    high = np.array([s.success_rate_ci95[1] for s in ours]) * 100
    errors = np.clip([rates - low, high - rates], 0, None)
    left.bar(x - 0.2, rates, 0.4, yerr=errors, capsize=4, label="ours (95% Wilson)")
    paper = [PAPER_FIGURE_ACCURACY[key].get(a, np.nan) * 100 for a in algorithms]
    left.bar(x + 0.2, paper, 0.4, color="lightgray", edgecolor="gray", hatch="//", label="paper")
    left.set_xticks(x, algorithms, fontsize=8)
    left.set_ylim(0, 105)
    left.set_ylabel("accuracy %")
    left.legend(loc="lower right", fontsize=8)
    left.set_title("accuracy")
    data = [repro.cell(key, a).times_h or (np.nan,) for a in algorithms]
    right.boxplot(data)
    right.set_xticks(range(1, len(algorithms) + 1), algorithms, fontsize=8)
    right.set_yscale("log")
    right.set_ylabel("search time h (successful trials, log)")
    right.set_title("search time")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tables_figure(repro: Reproduction, path: Path) -> None:
    """Tables 1-4 at a glance: median time and accuracy against sources and cuckoos, ours and paper's."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for column, (rows, xs, xlabel, t_paper, a_paper) in enumerate(
        (
            (SOURCE_ROWS, [2, 4, 6, 7], "sources in the area", PAPER_TABLE_1, PAPER_TABLE_2),
            (CUCKOO_ROWS, list(CUCKOOS), "cuckoos (N-hat = ceil(12% N))", PAPER_TABLE_3, PAPER_TABLE_4),
        )
    ):
        top, bottom = axes[0, column], axes[1, column]
        for k, (algorithm, colour) in enumerate((("classical", "tab:blue"), (PAPER_IMPROVED, "tab:orange"))):
            ours = [repro.cell(r, algorithm).summary for r in rows]
            top.plot(
                xs, [s.median_search_time_h or np.nan for s in ours], "o-", color=colour, label=f"{algorithm}"
            )
            top.plot(
                xs, [t_paper[r][k] for r in rows], "s--", color=colour, alpha=0.6, label=f"{algorithm}, paper"
            )
            bottom.plot(xs, [s.success_rate * 100 for s in ours], "o-", color=colour, label=algorithm)
            bottom.plot(xs, [a_paper[r][k] * 100 for r in rows], "s--", color=colour, alpha=0.6)
        for algorithm, colour in PEER_COLOURS.items():
            ours = [repro.cell(r, algorithm).summary for r in rows]
            times = [s.median_search_time_h or np.nan for s in ours]
            top.plot(xs, times, "^-", color=colour, label=algorithm)
            bottom.plot(xs, [s.success_rate * 100 for s in ours], "^-", color=colour, label=algorithm)
        top.set_yscale("log")
        top.set_ylabel("median search time h")
        bottom.set_ylabel("accuracy %")
        bottom.set_ylim(-3, 103)
        bottom.set_xlabel(xlabel)
        top.legend(fontsize=7)
    axes[0, 0].set_title("Tables 1 and 2 (dashed: paper)")
    axes[0, 1].set_title("Tables 3 and 4 (dashed: paper)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plume_figures(mission: Mission, surface_path: Path, contour_path: Path) -> None:
    """Figures 2 and 3: the field of all seven sources from ``Plume`` on a 0.25 m grid."""
    plt = _pyplot()
    assert mission.simulation is not None
    plume = Plume(mission.simulation.sources, mission.simulation.plume)
    area = mission.area
    xs = np.linspace(area.x_min, area.x_max, 201)
    ys = np.linspace(area.y_min, area.y_max, 201)
    gx, gy = np.meshgrid(xs, ys)
    c = plume(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    cap = 3.0
    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(gx, gy, np.minimum(c, cap), cmap="viridis", linewidth=0, rstride=2, cstride=2)
    ax.set_xlabel("x m")
    ax.set_ylabel("y m")
    ax.set_zlabel(f"concentration (capped at {cap:g})")
    ax.set_title("Odour sources 1-7, equation (3) (cf. paper Fig. 2)")
    fig.tight_layout()
    fig.savefig(surface_path, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 5.4))
    levels = np.geomspace(0.05, max(float(c.max()), 0.1), 14)
    from matplotlib.colors import LogNorm

    filled = ax.contourf(gx, gy, np.maximum(c, 0.05), levels=levels, norm=LogNorm(), cmap="viridis")
    ax.contour(gx, gy, c, levels=[mission.algorithm.gas_threshold], colors="white", linewidths=0.8)
    fig.colorbar(filled, ax=ax, label="concentration (log)", format="%.2g")
    for k, s in enumerate(mission.simulation.sources, start=1):
        ax.plot(s.x, s.y, "r+", ms=9)
        ax.annotate(f"{k}", (s.x, s.y), xytext=(3, 3), textcoords="offset points", color="white")
    ax.set_aspect("equal")
    ax.set_xlabel("x m")
    ax.set_ylabel("y m")
    ax.set_title("Contours; white: the gas threshold 0.3 (cf. Fig. 3)")
    fig.tight_layout()
    fig.savefig(contour_path, dpi=110)
    plt.close(fig)


@dataclass(frozen=True)
class Snapshot:
    generation: int
    positions: np.ndarray
    squares: tuple[tuple[float, float], ...]
    territories: int


def search_snapshots(mission: Mission, seed: int, trial: int, middle: int = 20) -> list[Snapshot]:
    """One seeded improved-CSA run driven by SimFleet: the swarm at deployment, ``middle``, the end."""
    mission = cell_mission(mission, PAPER_IMPROVED)
    engine, fleet, plume = build_trial(mission, seed, trial)
    snapshots: list[Snapshot] = []

    def snap(generation: int, positions: np.ndarray) -> Snapshot:
        territories = getattr(engine, "territories", [])
        squares = tuple(s for t in territories for s in t.squares)
        return Snapshot(generation, positions.copy(), squares, len(territories))

    def observe(g: Generation) -> None:
        if g.targets.generation in (0, middle):
            snapshots.append(snap(g.targets.generation, g.report.positions))

    stop = dataclasses.replace(mission.stop, rule="stall", stall_generations=None)
    run_mission(engine, fleet, stop, requirement_for(mission, plume), observe)
    if engine.generation != middle:
        snapshots.append(snap(engine.generation, engine.positions[engine.active]))
    return snapshots


def figure4_trial(mission: Mission, seed: int, at_least: int = 30, tries: int = 50) -> int:
    """The first trial whose improved-CSA run needs ``at_least`` generations (the paper's took 40),
    so the figure has a middle; trial 0 if none of the first ``tries`` does."""
    for trial in range(tries):
        if search_snapshots(mission, seed, trial, middle=-1)[-1].generation >= at_least:
            return trial
    return 0


def search_figure(mission: Mission, seed: int, path: Path, trial: int | None = None) -> tuple[int, int]:
    """Figure 4: initial swarm, after 20 generations, at the end, with territories.

    Returns (trial, last generation)."""
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    assert mission.simulation is not None
    trial = figure4_trial(mission, seed) if trial is None else trial
    shots = search_snapshots(mission, seed, trial)
    b = mission.algorithm.territory_side
    fig, axes = plt.subplots(1, len(shots), figsize=(4.2 * len(shots), 4.4))
    for ax, shot, tag in zip(axes, shots, "abc", strict=False):
        ax.plot(shot.positions[:, 0], shot.positions[:, 1], "k.", ms=4, label="cuckoos")
        for x, y in shot.squares:
            ax.add_patch(Rectangle((x - b / 2, y - b / 2), b, b, fill=False, color="tab:red"))
        for s in mission.simulation.sources:
            ax.plot(s.x, s.y, "b*", ms=9)
        ax.set_xlim(mission.area.x_min, mission.area.x_max)
        ax.set_ylim(mission.area.y_min, mission.area.y_max)
        ax.set_aspect("equal")
        ax.set_title(f"({tag}) generation {shot.generation}: {shot.territories} territories", fontsize=10)
    fig.suptitle(
        f"Improved CSA on sources 1-4, seed {seed} trial {trial} (blue: true sources; red: territories)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return trial, shots[-1].generation


def write_figures(repro: Reproduction, missions: Path, figures: Path) -> dict[str, object]:
    """Every PNG of docs/results.md; returns facts the text quotes (the Fig. 4 run's length)."""
    figures.mkdir(parents=True, exist_ok=True)
    accuracy_and_time_figure(
        repro, "sources-1-4", "Uniform start, sources 1-4 (cf. paper Fig. 5)", figures / "fig5-uniform.png"
    )
    accuracy_and_time_figure(
        repro, "far-start", "Far start, sources 1-4 (cf. paper Fig. 7)", figures / "fig7-far-start.png"
    )
    tables_figure(repro, figures / "tables-1-4.png")
    seven = load_mission(missions / "paper-7-sources.toml")
    plume_figures(seven, figures / "fig2-plume-surface.png", figures / "fig3-plume-contours.png")
    trial, end = search_figure(
        load_mission(missions / "paper-4-sources.toml"), repro.seed, figures / "fig4-search.png"
    )
    return {"fig4_trial": trial, "fig4_end_generation": end}


# -- docs/results.md ------------------------------------------------------------------------------


def _pct(s: Summary) -> str:
    return f"{s.success_rate:.0%}"


def _h(s: Summary) -> str:
    return "-" if s.median_search_time_h is None else f"{s.median_search_time_h:.3f} h"


def _multiples(repro: Reproduction, algorithm: str) -> tuple[float, float]:
    """Smallest and largest median search time over the all-sources oracle, over the scenarios."""
    values = [
        t / repro.oracle[s.key].all_h
        for s in repro.scenarios
        if (t := repro.cell(s.key, algorithm).summary.median_search_time_h) is not None
    ]
    return (min(values), max(values)) if values else (float("nan"), float("nan"))


BEYOND_START = "<!-- begin section: beyond-the-paper -->"
"""The block is a marked section (planner/experiments/sections.py) that ``planner experiment paper`` keeps."""
BEYOND_END = "<!-- end section: beyond-the-paper -->"


def beyond_block(text: str) -> str:
    """The marked "Beyond the paper" block of ``text`` (with its markers), or an empty string."""
    start, end = text.find(BEYOND_START), text.find(BEYOND_END)
    if start < 0 or end < start:
        return ""
    return "\n" + text[start : end + len(BEYOND_END)] + "\n"


def replace_beyond_block(text: str, block: str) -> str:
    """``text`` with its marked block replaced by ``block`` (appended if it has none)."""
    marked = f"{BEYOND_START}\n{block.rstrip()}\n{BEYOND_END}"
    start, end = text.find(BEYOND_START), text.find(BEYOND_END)
    if start < 0 or end < start:
        return text.rstrip("\n") + "\n\n" + marked + "\n"
    return text[:start] + marked + text[end + len(BEYOND_END) :]


PEER_NOTES = {
    "gso": (
        "Its steps are 1 m, so a generation costs at most 1 s of flight, where a CSA generation costs",
        "the longest Lévy flight of the swarm, and it stays on the peaks it found. It has no",
        "exploration: a glowworm only moves toward a brighter neighbour within 10 m, so the swarm",
        "splits over the peaks nearest and strongest at the start, and weaker sources that too few",
        "glowworms start near are missed (source 1 is almost always found, the others in 50-90% of",
        "trials); it never declares a false source on the paper scenarios with 30 or more robots.",
        "From the far start the swarm never leaves its corner and finds only source 4, which lies",
        "in it; with 10 robots (16 m apart, beyond the 10 m sensing range) almost nothing clusters.",
        "Its ranges were not tuned to win: `docs/algorithm.md` lists the few settings tried.",
    ),
    "spso": (
        "The species cap (p_max = N-hat) keeps exactly the particles a source needs on each peak and",
        "re-initialises every other member of a species at a random point of the area, so the swarm",
        "never runs out of searchers; particles of a species without gas fly straight on at v_max =",
        "4 m. Its time is what Parrott & Li's re-initialisation costs: a generation with a",
        "re-initialised particle costs that particle's flight across the area (up to the 71 m",
        "diagonal), against at most 4 m for the constriction steps (85% of the mean generation",
        "cost on paper-4-sources, `benchmarks/spso_settings.py`). `docs/algorithm.md` gives the",
        "p_max settings measured: a larger cap is faster where it succeeds, but a fixed 10 fails",
        "with 6-7 sources and N-hat + 1 with 10 robots, because every particle ends up held in a",
        "species and none is left to search.",
    ),
}
"""What each peer's figures in the comparison mean (docs/algorithm.md has the measurements)."""


def _peer_compared(peer: str) -> str:
    """The peer's line of "What is compared"."""
    cap = PEER_MAX_GENERATIONS[peer]
    return (
        f"- **{algorithm_label(peer)}** (`planner/engine/{peer}.py`, `docs/algorithm.md`) runs in the same\n"
        f"  loop with the same seeds; its trials end after {cap} generations\n"
        "  (`PEER_MAX_GENERATIONS` says why this changes nothing)."
    )


def _peer_bullet(repro: Reproduction, peer: str, multiples: tuple[float, float]) -> list[str]:
    """The peer's bullet of the comparison: its success per scenario, its time, what it means."""
    rates = ", ".join(f"{s.label} {_pct(repro.cell(s.key, peer).summary)}" for s in repro.scenarios)
    four = [repro.cell("sources-1-4", a).summary for a in (peer, "improved", PAPER_IMPROVED)]
    return [
        f"- **{algorithm_label(peer)} meets the strict requirement in** {rates} of the trials,",
        f"  at {multiples[0]:.1f}-{multiples[1]:.1f}x the oracle's time where it succeeds (sources 1-4:",
        f"  {_h(four[0])}, against {_h(four[1])} for `improved` and {_h(four[2])} for `improved-paper`).",
        *(f"  {line}" for line in PEER_NOTES[peer]),
    ]


def _beats_oracle(improved: tuple[float, float], peers: dict[str, tuple[float, float]]) -> str:
    """Whether any search's median time is below the oracle's somewhere."""
    under = [algorithm_label(p) for p, x in peers.items() if x[0] < 1]
    if improved[0] < 1:
        under.insert(0, "the improved CSA")
    return "none does here." if not under else f"{' and '.join(under)} does, in some scenario."


def results_markdown(
    repro: Reproduction, command: str, facts: dict[str, object], wall_s: float, previous: str = ""
) -> str:
    """The whole of docs/results.md: tables with the paper's figures beside ours, and what differs.

    ``previous`` is the file as it was: its "Beyond the paper" block (written by
    benchmarks/beyond_paper.py) is kept as it stands."""
    c = lambda key, algorithm: repro.cell(key, algorithm).summary  # noqa: E731
    classical = [c(k, "classical") for k in (*SOURCE_ROWS, *CUCKOO_ROWS)]
    improved = [c(k, PAPER_IMPROVED) for k in (*SOURCE_ROWS, *CUCKOO_ROWS, "far-start")]
    lo_c, hi_c = min(x.success_rate for x in classical), max(x.success_rate for x in classical)
    lo_i = min(x.success_rate for x in improved)
    ratio_t1 = [
        PAPER_TABLE_1[k][1] / (c(k, PAPER_IMPROVED).median_search_time_h or float("nan")) for k in SOURCE_ROWS
    ]
    i2, i7 = c("sources-1-2", PAPER_IMPROVED), c("sources-1-7", PAPER_IMPROVED)
    grow = (i7.median_search_time_h or 0) / (i2.median_search_time_h or 1)
    ten = c("cuckoos-10", PAPER_IMPROVED)
    end = facts.get("fig4_end_generation", "?")
    fig4_trial = facts.get("fig4_trial", "?")
    o4 = repro.oracle["sources-1-4"]
    peer_x = {peer: _multiples(repro, peer) for peer in PEERS}
    imp_x = _multiples(repro, PAPER_IMPROVED)
    new_x = _multiples(repro, "improved")
    new = [c(k, "improved") for k in (*SOURCE_ROWS, *CUCKOO_ROWS, "far-start")]
    lo_n = min(x.success_rate for x in new)
    n4, p4 = c("sources-1-4", "improved"), c("sources-1-4", PAPER_IMPROVED)
    paper_classical = {**PAPER_TABLE_1, **PAPER_TABLE_3}
    cl_ratios = [
        paper_classical[k][0] / t
        for k in (*SOURCE_ROWS, *CUCKOO_ROWS)
        if (t := c(k, "classical").median_search_time_h)
    ]
    cl_x = (min(cl_ratios), max(cl_ratios))
    out = f"""# Results: the paper's Section 4 reproduced, two peer algorithms, and the oracle bound

Regenerated by one command:

```
{command}
```

{repro.trials} trials per cell and one seed ({repro.seed}); trial t of every cell draws from
`SeedSequence([{repro.seed}, t])`, so the numbers do not depend on the number of processes (tested).
The whole run, {len(repro.cells)} cells of {repro.trials} trials and every figure, took
**{wall_s:.0f} s of wall time with {repro.jobs} processes** on this machine (2 cores); see
[Timing](#timing).

## What is compared, and how

- **Scenarios** are the shipped mission files: `paper-2-sources`, `paper-4-sources`,
  `paper-6-sources`, `paper-7-sources` (Tables 1-2; `paper-4-sources` is also Figure 5) and
  `paper-far-start` (Figure 7). Tables 3-4 are `paper-4-sources` with only `swarm.robots` and
  `algorithm.n_hat` replaced (`dataclasses.replace`): N-hat = 12% of N rounded up, so 2, 4, 6 and 9
  for 10, 30, 50 and 70 cuckoos, as the paper says (and so N-hat is 6, not 5, at 50 there).
- **Accuracy** is the share of trials that meet the requirement within the 5 h flight-time budget,
  with its 95% Wilson interval. The improved CSA and the peers are held to the strict requirement of
  `docs/algorithm.md`: every source declared once, within b/2 = 3 m, nothing else declared
  (one-to-one Hungarian matching). The classical CSA, which declares nothing, is held to the
  paper's: N-hat robots in the b x b square on the largest source and its best within b/2.
- **Search time** is the paper's `t_total = sum_g max_i D_i,g / speed` at 3600 m/h, in hours,
  median and quartiles over the successful trials.
{chr(10).join(_peer_compared(peer) for peer in PEERS)}

## Figure 5: uniform start, sources 1-4

""".splitlines()
    out += figure_table(repro, "sources-1-4", "(Fig. 5)")
    out += [
        "",
        "![Figure 5](figures/fig5-uniform.png)",
        "",
        "## Figure 7: far start (the quarter of the area farthest from source 1)",
        "",
        *figure_table(repro, "far-start", "(Fig. 7)"),
        "",
        "The paper gives no far-start search time. ![Figure 7](figures/fig7-far-start.png)",
        "",
        "## Table 1: search time with different numbers of sources",
        "",
        *pair_table(repro, SOURCE_ROWS, "sources", PAPER_TABLE_1, "time"),
        "",
        "## Table 2: accuracy with different numbers of sources",
        "",
        *pair_table(repro, SOURCE_ROWS, "sources", PAPER_TABLE_2, "accuracy"),
        "",
        "## Table 3: search time with different numbers of cuckoos (sources 1-4)",
        "",
        *pair_table(repro, CUCKOO_ROWS, "cuckoos", PAPER_TABLE_3, "time"),
        "",
        "## Table 4: accuracy with different numbers of cuckoos (sources 1-4)",
        "",
        *pair_table(repro, CUCKOO_ROWS, "cuckoos", PAPER_TABLE_4, "accuracy"),
        "",
        "![Tables 1-4 (solid: ours; dashed: the paper's; green: GSO; purple: SPSO)](figures/tables-1-4.png)",
        "",
        "## Figures 2 and 3: the plume of sources 1-7",
        "",
        "Equation (3) over (2) from `planner.world.plume.Plume` on a 0.25 m grid, with the rates, wind",
        "and diffusion of the mission files (the paper gives none of them: q = 12, 7, 6, 7, 6, 5, 6,",
        "u = 0.5 m/s toward +x, k = 1 m^2/s). The surface is capped at 3 so the streaks show (the",
        "peaks are capped by `min_range` at about 19 for source 1); the contours are logarithmic, with",
        "the gas threshold 0.3 in white: each plume is a streak downwind (+x) of its source.",
        "",
        "![Figure 2](figures/fig2-plume-surface.png)",
        "![Figure 3](figures/fig3-plume-contours.png)",
        "",
        "## Figure 4: the search procedure of the improved CSA",
        "",
        f"One seeded run (seed {repro.seed}, trial {fig4_trial} of `paper-4-sources`, the first that",
        "needs 30 or more generations, like the paper's 40; driven by `SimFleet` through",
        "`run_mission`): (a) the uniform initial swarm, (b) after 20 generations, (c) the generation",
        f"where the strict requirement is met ({end}); red squares are the territories' b x b squares",
        "(a merged territory is several). The paper's run found two sources in 20 generations and",
        "all four in 40; the median run here needs fewer (Table 1).",
        "",
        "![Figure 4](figures/fig4-search.png)",
        "",
        "## The peers: Glowworm Swarm Optimization and species-based PSO against the CSAs, every scenario",
        "",
        "Requirement as above; per-source recall is the share of trials in which each source (mission",
        "order, source 1 first) was matched by a declaration (the classical CSA: by its best) at the",
        "end of the trial; false declarations, localisation error (mean over matched declarations),",
        "total distance flown by all robots and samples taken are per trial (means over all trials,",
        "failures included); x oracle is the median search time over the oracle's. A failed CSA trial",
        "flies to the 5 h budget, a failed peer trial stops at its generation cap, so distance and",
        "samples of the peers' failures are not comparable with the CSAs' (they are truncated).",
        "",
        *peer_table(repro),
        "",
        *(line for peer in PEERS for line in _peer_bullet(repro, peer, peer_x[peer])),
        "- **The paper-faithful improved CSA (`improved-paper`) meets it in every scenario**",
        f"  (at least {lo_i:.0%} of trials) at"
        f"  {imp_x[0]:.0f}-{imp_x[1]:.0f}x the oracle's time: every generation costs the longest Lévy",
        "  flight of the whole swarm, and robots keep being sent to the current best from wherever",
        "  they are.",
        f"- **The default improved CSA (`improved`, beyond the paper) meets it in** {_share(lo_n)}",
        f"  of the trials of every scenario at {new_x[0]:.1f}-{new_x[1]:.1f}x the oracle's time",
        "  (sources 1-4:"
        f"  {_h(n4)} against {_h(p4)} for `improved-paper`); see [Beyond the paper](#beyond-the-paper).",
        f"- **The classical CSA** meets its easier, one-source requirement in {lo_c:.0%}-{hi_c:.0%}",
        "  of trials (see below); its per-source recall shows where its swarm settled instead.",
        "",
        "## The oracle bound",
        "",
        "`planner/experiments/oracle.py`: an oracle that knows the sources sends N-hat robots straight",
        "to each from the trial's own start positions (the engine's deployment draw), choosing who",
        "goes where to minimise the longest flight (a bottleneck assignment: binary search over the",
        "distance thresholds, each checked for a full matching with `linear_sum_assignment`); its time",
        "is the longest flight / speed, median over the same trials. The classical CSA is compared",
        "with the oracle for its own requirement (N-hat robots on the largest source only).",
        "",
        *oracle_table(repro),
        "",
        f"On `paper-4-sources` the bound is {o4.all_h:.4f} h (issue 6 expected about 0.0035 h). A search",
        "could in principle beat it slightly, because the declaration rule lets robots stand up to",
        "b/2 from the brightest member of their group; " + _beats_oracle(imp_x, peer_x),
        "",
        "## Where ours differ from the paper, and why",
        "",
        "The paper gives no source rates, wind, diffusion, gas threshold or declaration period K, and",
        "reports one figure per cell without an interval; our mission files fix them (their comments",
        "and `docs/algorithm.md` say why). So the comparison is of shapes and orders of magnitude,",
        "not of digits.",
        "",
        f"1. **The classical CSA is far less accurate than the paper says** ({lo_c:.0%}-{hi_c:.0%} with a",
        "   uniform start against the paper's 97-100%; "
        f"{_pct(c('far-start', 'classical'))} from the far start against 16%), and",
        "   we report it rather than tune it (README): under equation (7) the whole swarm collapses",
        "   within a generation or two onto the first plume it detects, and nothing ever moves it to a",
        "   stronger source, so its success is close to the chance that the first best reading lies on",
        "   source 1's plume. Its per-source recall above shows the rest settling on sources 2-7.",
        f"2. **Its search time is {cl_x[0]:.0f}-{cl_x[1]:.0f}x shorter than the paper's**"
        f" ({_h(c('sources-1-4', 'classical'))}",
        "   against 0.84 h on sources 1-4): when it succeeds it does so at once, as above. The paper's",
        "   classical times grow with the number of sources and fall with the number of cuckoos; ours",
        "   stay flat at about 0.014 h, because the trials that would have been slow fail instead.",
        f"3. **The improved CSA is more accurate** (at least {lo_i:.0%} against the paper's 72-98%) and",
        f"   **{min(ratio_t1):.1f}-{max(ratio_t1):.1f}x faster** (Table 1): we declare every generation",
        "   (K = 1) and gate declarations on a gas reading (`declare_requires_gas`), which the paper",
        "   does not describe; the gate is what keeps groups that bunch up in clean air from declaring",
        "   false sources.",
        f"4. **Its time grows more slowly with the number of sources**: {grow:.1f}x from 2 to 7 sources",
        "   (0.45 h to 2.64 h, 5.9x, in the paper).",
        f"5. **10 cuckoos with N-hat = 2 do not collapse** ({_pct(ten)} against the paper's 72%;",
        f"   {ten.mean_false_declarations:.2f} false declarations per trial): the paper's explanation, two",
        "   cuckoos meeting anywhere declare a false source, is exactly what the gas gate prevents.",
        "   The price is time: 10 cuckoos are the slowest row of Table 3, as in the paper.",
        "6. **Table 3's trend for the improved CSA matches the paper's in direction** (time falls as",
        "   the swarm grows) but not in size; the paper's classical CSA speeds up fivefold from 10 to 70",
        "   cuckoos, ours not at all (item 2).",
        "",
        "## Timing",
        "",
        f"The whole reproduction, {len(repro.cells) * repro.trials} trials and the figures, took",
        f"{wall_s:.0f} s of wall time with {repro.jobs} processes on 2 cores, every PNG included",
        "(interpreter start-up adds about a second); the machine's 1-minute load average was",
        f"{facts.get('load_start', '?')} at the start and {facts.get('load_end', '?')} at the end (other",
        f"jobs were sharing it when it is above {repro.jobs}).{_cpu_sentence(facts, repro.jobs)} Most of the",
        "time is the classical CSA's failed trials, which fly to the 5 h budget (several hundred",
        "generations each). All cells share one process pool.",
    ]
    return "\n".join(out) + "\n" + beyond_block(previous)
