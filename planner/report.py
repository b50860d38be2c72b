"""Terminal output for people: progress bars and result tables (rich), kept out of the numerics."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from planner.experiments.montecarlo import Summary


@contextmanager
def progress_bar(total: int, label: str, enabled: bool = True) -> Iterator[Callable[[int], None]]:
    """A progress bar on stderr (only on a terminal); yields ``advance(n)``."""
    console = Console(stderr=True)
    if not enabled or not console.is_terminal:
        yield lambda n: None
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task(label, total=total)
        yield lambda n: progress.advance(task, n)


def _hours(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f} h"


def print_summary(mission: str, seed: int, s: Summary) -> None:
    table = Table(title=f"{mission}: {s.algorithm} CSA, {s.trials} trials, seed {seed}", show_header=False)
    table.add_column(style="bold")
    table.add_column()
    low, high = s.success_rate_ci95
    table.add_row(
        "success", f"{s.successes}/{s.trials} = {s.success_rate:.1%} (95% Wilson {low:.1%}-{high:.1%})"
    )
    quartiles = s.search_time_quartiles_h
    spread = "" if quartiles is None else f" (quartiles {quartiles[0]:.3f}-{quartiles[1]:.3f} h)"
    table.add_row("median search time", _hours(s.median_search_time_h) + spread)
    error = s.mean_localisation_error_m
    table.add_row("mean localisation error", "-" if error is None else f"{error:.2f} m")
    table.add_row("mean distance flown", f"{s.mean_distance_m:.0f} m (all robots)")
    table.add_row("median generations", f"{s.median_generations:.0f}")
    table.add_row("mean samples", f"{s.mean_samples:.0f}")
    table.add_row("false declarations / trial", f"{s.mean_false_declarations:.2f}")
    table.add_row("missed sources / trial", f"{s.mean_missed_sources:.2f}")
    table.add_row("area under territories", f"{s.mean_territory_fraction:.1%}")
    Console(file=sys.stdout).print(table)
