"""The experiment commands' work: run with a progress bar over the whole run, time it, write the docs.

``planner experiment paper|layouts`` and ``benchmarks/paper.py``/``layouts.py`` call these; the
numbers come from ``paper.run_reproduction`` and ``generalisation.run_layouts``.
"""

from __future__ import annotations

import os
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from planner.experiments.generalisation import SECTION, layouts_markdown, run_layouts
from planner.experiments.montecarlo import StopMode
from planner.experiments.paper import ALGORITHMS, paper_scenarios, results_markdown, run_reproduction
from planner.experiments.sections import write_keeping_sections, write_section
from planner.report import progress_bar


@dataclass(frozen=True)
class Done:
    out: Path
    trials: int
    wall_s: float
    where: str


def _where(jobs: int, scheduler: str | None) -> str:
    return f"the Dask cluster at {scheduler}" if scheduler else f"{jobs} processes"


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the process pool's workers): the
    figure that does not depend on what else shares the machine."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def experiment_paper(
    missions: Path, trials: int, seed: int, jobs: int, out: Path, command: str, scheduler: str | None = None
) -> Done:
    """The paper's Section 4 (``paper.run_reproduction``) into ``out`` and ``out``/../figures.

    Marked sections of the old ``out`` (the random layouts) are kept. Without matplotlib the
    tables are still written and a warning says the figures were not.
    """
    started, cpu_start = time.perf_counter(), _cpu_s()
    load_start = f"{os.getloadavg()[0]:.1f}"
    scenarios = paper_scenarios(missions)
    total = trials * len(scenarios) * len(ALGORITHMS)
    with progress_bar(total, "paper Section 4") as advance:
        repro = run_reproduction(scenarios, trials, seed, jobs, progress=advance, scheduler=scheduler)
    facts: dict[str, object] = {}
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(
            "matplotlib is missing (pip install '.[plots]'): figures NOT written, tables only",
            file=sys.stderr,
        )
    else:
        from planner.experiments.paper import write_figures

        facts = write_figures(repro, missions, out.parent / "figures")
    wall = time.perf_counter() - started
    facts |= {"load_start": load_start, "load_end": f"{os.getloadavg()[0]:.1f}"}
    if scheduler is None:
        facts["cpu_s"] = _cpu_s() - cpu_start
    out.parent.mkdir(parents=True, exist_ok=True)
    write_keeping_sections(out, results_markdown(repro, command, facts, wall))
    return Done(out, total, wall, _where(jobs, scheduler))


def experiment_layouts(
    count: int,
    trials: int,
    seed: int,
    jobs: int,
    out: Path,
    command: str,
    scheduler: str | None = None,
    note: str = "",
    stop_mode: StopMode = "requirement",
    algorithms: tuple[str, ...] | None = None,
) -> Done:
    """Engines (all) on ``count`` random layouts; rewrites only the "Random layouts" section of ``out``."""
    from planner.engine import ENGINES

    algorithms = algorithms or tuple(ENGINES)
    started = time.perf_counter()
    load_start = os.getloadavg()[0]
    total = trials * count * len(algorithms)
    with progress_bar(total, f"{count} random layouts") as advance:
        repro = run_layouts(count, trials, seed, jobs, scheduler, advance, algorithms, stop_mode)
    if stop_mode == "mission":
        note = f"Stopped by each layout's own stop rule (--stop mission), not by the requirement. {note}"
    wall = time.perf_counter() - started
    load_end = os.getloadavg()[0]
    load = f"The 1-minute load average was {load_start:.1f} at the start and {load_end:.1f} at the end."
    note = f"{load} {note}".strip()
    where = _where(jobs, scheduler)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_section(out, SECTION, layouts_markdown(repro, command, wall, where, note))
    return Done(out, total, wall, where)
