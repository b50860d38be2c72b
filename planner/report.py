"""Terminal output for people: progress bars and result tables (rich), kept out of the numerics."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from planner.engine import algorithm_label
from planner.experiments.montecarlo import Summary
from planner.world.battery import BatteryModel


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


def battery_note(battery: BatteryModel, vehicle_time_h: float | None) -> str:
    """What the simulation leaves out: it drains no battery, where mock and real vehicles are sent
    home at their reserve (a site whose search is near the pack's endurance passes here and fails
    against vehicles)."""
    endurance_min = battery.capacity_mah / 1000.0 / battery.hover_current_a * 60.0
    share = ""
    if vehicle_time_h is not None:
        share = f"; the median vehicles' time at the stop is {vehicle_time_h * 60 / endurance_min:.0%} of it"
    return (
        f"not simulated: a {battery.capacity_mah:.0f} mAh pack lasts {endurance_min:.1f} min in hover at "
        f"{battery.hover_current_a:g} A{share}, before take-off, return and the reserve; "
        "fly the site against mock vehicles (planner run) to see its batteries"
    )


def print_summary(mission: str, seed: int, s: Summary, battery: BatteryModel | None = None) -> None:
    table = Table(
        title=f"{mission}: {algorithm_label(s.algorithm)}, {s.trials} trials, seed {seed}", show_header=False
    )
    table.add_column(style="bold")
    table.add_column()
    low, high = s.success_rate_ci95
    table.add_row(
        "success", f"{s.successes}/{s.trials} = {s.success_rate:.1%} (95% Wilson {low:.1%}-{high:.1%})"
    )
    quartiles = s.search_time_quartiles_h
    spread = "" if quartiles is None else f" (quartiles {quartiles[0]:.3f}-{quartiles[1]:.3f} h)"
    table.add_row("median search time", _hours(s.median_search_time_h) + spread)
    table.add_row("median found time", _hours(s.median_found_time_h) + " (the requirement first met)")
    overrun = "-" if s.median_overrun is None else f"{s.median_overrun:.2f}"
    table.add_row("median overrun", overrun + " (search time at the stop / found time)")
    table.add_row("median coverage time", _hours(s.median_covered_time_h) + " (every free cell sampled)")
    table.add_row(
        "median vehicles' time",
        _hours(s.median_vehicle_time_h)
        + f" at the stop, {_hours(s.median_found_vehicle_time_h)} when found (time on station included)",
    )
    error = s.mean_localisation_error_m
    table.add_row("mean localisation error", "-" if error is None else f"{error:.2f} m")
    table.add_row("mean distance flown", f"{s.mean_distance_m:.0f} m (all robots)")
    table.add_row("median generations", f"{s.median_generations:.0f}")
    table.add_row("mean samples", f"{s.mean_samples:.0f}")
    table.add_row("false declarations / trial", f"{s.mean_false_declarations:.2f}")
    table.add_row("missed sources / trial", f"{s.mean_missed_sources:.2f}")
    table.add_row("area under territories", f"{s.mean_territory_fraction:.1%}")
    if battery is not None:
        table.add_row("battery", battery_note(battery, s.median_vehicle_time_h))
    Console(file=sys.stdout).print(table)


class LiveView:
    """What a field team watches while the swarm flies: generation, time, vehicles, sources.

    On a terminal it is a rich Live panel; elsewhere (CI, a log file) events and every tenth
    generation are printed as plain lines on stderr.
    """

    def __init__(self, title: str, vehicles: int) -> None:
        self.console = Console(stderr=True)
        self.title = title
        self.vehicles = vehicles
        self.events: list[str] = []
        self.status = "connecting"
        self._live = None

    def __enter__(self) -> LiveView:
        if self.console.is_terminal:
            from rich.live import Live

            self._live = Live(self._render(), console=self.console, refresh_per_second=4, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.update(self._render())
            self._live.__exit__(None, None, None)

    def event(self, text: str) -> None:
        self.events = [*self.events[-5:], text]
        if self._live is None:
            self.console.print(text, highlight=False)
        else:
            self._live.update(self._render())

    def generation(
        self, generation: int, mission_time_s: float, active: int, lost: int, summary: str
    ) -> None:
        self.status = (
            f"generation {generation}, mission time {mission_time_s / 60:.1f} min, "
            f"vehicles {active} active / {lost} lost, {summary}"
        )
        if self._live is not None:
            self._live.update(self._render())
        elif generation % 10 == 0:
            self.console.print(self.status, highlight=False)

    def _render(self) -> Table:
        table = Table(title=self.title, show_header=False, expand=False)
        table.add_column()
        table.add_row(self.status)
        for line in self.events:
            table.add_row(f"[dim]{line}[/dim]")
        return table


def print_sources(data: dict) -> None:
    table = Table(title=f"{data['site']}: {len(data['sources'])} sources declared ({data['stopped_by']})")
    for column in ("#", "x (m E)", "y (m N)", "latitude", "longitude", "concentration"):
        table.add_column(column, justify="right")
    for k, s in enumerate(data["sources"]):
        table.add_row(
            str(k + 1),
            f"{s['x']:.2f}",
            f"{s['y']:.2f}",
            f"{s['lat']:.7f}",
            f"{s['lon']:.7f}",
            f"{s['concentration']:.4g}",
        )
    Console(file=sys.stdout).print(table)
    lost = ", ".join(map(str, data["vehicles_lost"])) or "none"
    home = data.get("vehicles_sent_home") or []
    left_out = data.get("vehicles_left_out") or {}
    extra = f", sent home: {', '.join(map(str, home))}" if home else ""
    if left_out:
        legs = sum(left_out.values())
        extra += f", left out of a generation {legs} time(s) (vehicles {', '.join(left_out)})"
    minutes = "-" if data["mission_time_s"] is None else f"{data['mission_time_s'] / 60:.1f} min"
    pace = data.get("achieved_speedup")
    pace_text = "" if pace is None else f" ({pace:.1f}x real time)"
    verdict = (
        ""
        if "success" not in data
        else f"; against the simulated sources: {'success' if data['success'] else 'FAILED'}"
    )
    Console(file=sys.stdout).print(
        f"{len(data['vehicles'])} vehicles, lost: {lost}{extra}; {data['generations']} generations, "
        f"mission time {minutes}{pace_text}{verdict}"
    )
    flight, last = data.get("flight_time_s"), data.get("last_declaration_s")
    coverage = data.get("coverage")
    parts = []
    if flight is not None:
        parts.append(f"flight time {flight / 60:.1f} min (first takeoff to last landing)")
    if last is not None:
        parts.append(f"last source declared at {last / 60:.1f} min of mission time")
    if coverage is not None:
        unexplained = coverage["unexplained_gas_cells"]
        parts.append(f"area covered {coverage['fraction']:.0%}, unexplained gas cells {unexplained}")
    if parts:
        Console(file=sys.stdout).print("; ".join(parts))
