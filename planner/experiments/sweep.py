"""Parameter sweeps of a mission (``planner sweep``): how to set N-hat, b, ... for a swarm and site.

A ``--param NAME=VALUES`` names a ``SearchConfig`` field (or an alias: b = territory_side,
K = declaration_period, pa = discovery_rate) and its values: ``3..8`` (whole numbers, step 1),
``2..6:0.5`` (any step), ``4,6,9`` (a list) or one value. Every cell of the grid runs the same
trials and seeds (``montecarlo.run_cells``, on local processes or a Dask cluster), is scored
like ``run_trials`` and set beside the oracle bound for its own N-hat.

The recommendation is the cell with the lowest median search time among those whose success
meets ``min_success`` (0.99) by the chosen criterion: the point estimate (default: with 100
trials the Wilson lower bound cannot reach 99% even at 100/100, it is 96.3%) or the Wilson 95%
lower bound (needs about 400 trials). Without such a cell it is the most reliable one (highest
Wilson lower bound, then shortest time), and says so. Sweeping b changes what success means:
the strict requirement asks each source be declared within b/2, so a larger b asks less (the
printed recommendation says so).
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from planner.engine.config import SearchConfig
from planner.experiments.montecarlo import StopMode, Summary, run_cells, summarise
from planner.experiments.paper import _oracle, cell_mission
from planner.mission.load import MissionError, parse_mission
from planner.mission.schema import Mission

ALIASES = {"b": "territory_side", "K": "declaration_period", "pa": "discovery_rate"}
MAX_VALUES = 100
"""Values one --param may expand to (a typo like 1..10000 should not start a week of trials)."""
Criterion = Literal["point", "wilson"]


class SweepError(ValueError):
    """A sweep that cannot run: the message names the --param, the value and what is allowed."""


def _kinds() -> dict[str, type]:
    """The sweepable SearchConfig fields and the type of their values (optional: float)."""
    hints = typing.get_type_hints(SearchConfig)
    kinds: dict[str, type] = {}
    for f in dataclasses.fields(SearchConfig):
        hint = hints[f.name]
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        base = hint if hint in (int, float, bool) else (args[0] if len(args) == 1 else None)
        if base in (int, float, bool):
            kinds[f.name] = base
    return kinds


KINDS = _kinds()


def allowed_names() -> str:
    aliases = ", ".join(f"{a} ({f})" for a, f in ALIASES.items())
    return f"{aliases}, or a field of [algorithm]: {', '.join(KINDS)}"


@dataclass(frozen=True)
class Param:
    field: str
    """The SearchConfig field."""
    label: str
    """What the user wrote (b, n_hat, ...), for axes and messages."""
    text: str
    values: tuple[Any, ...]


def _number(text: str, kind: type, where: str) -> Any:
    word = text.strip().lower()
    if kind is bool:
        if word in ("true", "false"):
            return word == "true"
        raise SweepError(f"{where}: {text!r} is not true or false")
    try:
        value = float(word)
    except ValueError:
        raise SweepError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SweepError(f"{where}: {text!r} is not a finite number")
    if kind is int:
        if value != int(value):
            raise SweepError(f"{where}: {text!r} is not a whole number (the field is an integer)")
        return int(value)
    return value


def _values(spec: str, kind: type, where: str) -> list[Any]:
    if ".." not in spec:
        return [_number(v, kind, where) for v in spec.split(",")]
    first, rest = spec.split("..", 1)
    last, has_step, step_text = rest.partition(":")
    if kind is bool:
        raise SweepError(f"{where}: a range makes no sense for a true/false field; write true,false")
    low, high = _number(first, float, where), _number(last, float, where)
    if not has_step:
        if low != int(low) or high != int(high):
            raise SweepError(f"{where}: a..b is a range of whole numbers; give a step for others: a..b:step")
        step = 1.0
    else:
        step = _number(step_text, float, where)
    if step <= 0 or high < low:
        raise SweepError(f"{where}: a range needs a <= b and a step above 0")
    count = math.floor((high - low) / step + 1e-9) + 1
    if count > MAX_VALUES:
        raise SweepError(f"{where}: {count} values; at most {MAX_VALUES} per --param")
    values = [round(low + i * step, 10) for i in range(count)]
    return [_number(repr(v), kind, where) for v in values]


def parse_param(text: str) -> Param:
    """``NAME=VALUES`` -> Param, or SweepError with one line saying what is wrong and allowed."""
    where = text
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not spec.strip():
        raise SweepError(f"{where}: expected NAME=VALUES, e.g. n_hat=3..8, b=4,6,8 or explore_step=1..5:0.5")
    field = ALIASES.get(name, name)
    if field not in KINDS:
        raise SweepError(f"{where}: unknown parameter {name!r}; allowed: {allowed_names()}")
    values = _values(spec, KINDS[field], where)
    if len(set(values)) != len(values):
        raise SweepError(f"{where}: a value is repeated")
    return Param(field, name, text, tuple(values))


def _with(mission: Mission, setting: dict[str, Any], algorithm: str | None) -> Mission:
    """The mission with ``setting`` in [algorithm], validated like a mission file."""
    config = dataclasses.replace(mission.algorithm, **setting)
    changed = dataclasses.replace(mission, algorithm=config)
    if algorithm is not None:
        changed = cell_mission(changed, algorithm)
    return parse_mission(dataclasses.asdict(changed), "the mission")


def sweep_missions(
    mission: Mission, params: list[Param], algorithm: str | None = None
) -> list[tuple[dict[str, Any], Mission]]:
    """Every cell (setting, mission) of the grid; SweepError for a value the mission refuses."""
    if not 1 <= len(params) <= 2:
        raise SweepError(f"a sweep takes one or two --param, got {len(params)}")
    if len({p.field for p in params}) != len(params):
        raise SweepError("the same parameter is given twice")
    if mission.simulation is None:
        raise SweepError("the mission has no [simulation] block to sweep over")
    for p in params:  # one value at a time first, so that the message names the culprit
        for value in p.values:
            try:
                _with(mission, {p.field: value}, algorithm)
            except (MissionError, ValueError) as exc:
                raise SweepError(
                    f"--param {p.text}: {p.label} = {value} is refused: {_reason(exc)}"
                ) from None
    cells = []
    for combo in itertools.product(*(p.values for p in params)):
        setting = {p.field: v for p, v in zip(params, combo, strict=True)}
        try:
            cells.append((setting, _with(mission, setting, algorithm)))
        except (MissionError, ValueError) as exc:
            shown = ", ".join(f"{p.label} = {v}" for p, v in zip(params, combo, strict=True))
            raise SweepError(f"{shown} is refused: {_reason(exc)}") from None
    return cells


def _reason(exc: Exception) -> str:
    return str(exc).removeprefix("the mission: ")


@dataclass(frozen=True)
class Cell:
    setting: dict[str, Any]
    summary: Summary
    oracle_h: float
    """The oracle's median time for this cell's N-hat (classical: the largest source only)."""

    @property
    def multiple(self) -> float | None:
        t = self.summary.median_search_time_h
        return None if t is None else t / self.oracle_h


@dataclass(frozen=True)
class Sweep:
    mission: str
    site: str
    robots: int
    algorithm: str
    trials: int
    seed: int
    params: tuple[Param, ...]
    cells: tuple[Cell, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "mission": self.mission,
            "site": self.site,
            "robots": self.robots,
            "algorithm": self.algorithm,
            "trials": self.trials,
            "seed": self.seed,
            "params": [{"name": p.label, "field": p.field, "values": list(p.values)} for p in self.params],
            "cells": [
                {
                    "setting": c.setting,
                    "oracle_h": c.oracle_h,
                    "oracle_multiple": c.multiple,
                    **c.summary.to_dict(),
                }
                for c in self.cells
            ],
        }


def run_sweep(
    mission_path: str,
    mission: Mission,
    params: list[Param],
    trials: int,
    seed: int,
    jobs: int = 1,
    scheduler: str | None = None,
    algorithm: str | None = None,
    progress: Callable[[int], None] | None = None,
    stop_mode: StopMode = "requirement",
) -> Sweep:
    """Every cell's trials on one executor; cell k's trial t is ``run_trial(cell_mission, seed, t)``."""
    cells = sweep_missions(mission, params, algorithm)
    results = run_cells(
        {k: m for k, (_, m) in enumerate(cells)},
        trials,
        seed,
        jobs,
        stop_mode,
        progress=progress,
        scheduler=scheduler,
    )
    name = cells[0][1].algorithm.name
    done = []
    for k, (setting, m) in enumerate(cells):
        oracle = _oracle(m, trials, seed)
        bound = oracle.largest_h if name == "classical" else oracle.all_h
        done.append(Cell(setting, summarise(name, results[k]), bound))
    return Sweep(
        mission_path, mission.site.name, mission.swarm.robots, name, trials, seed, tuple(params), tuple(done)
    )


@dataclass(frozen=True)
class Recommendation:
    cell: Cell
    met: bool
    """Whether the cell meets the success target (else it is only the most reliable one)."""
    criterion: Criterion
    min_success: float


def recommend(sweep: Sweep, min_success: float = 0.99, criterion: Criterion = "point") -> Recommendation:
    """Lowest median time among cells meeting ``min_success``; else the most reliable cell."""
    rate = (lambda s: s.success_rate) if criterion == "point" else (lambda s: s.success_rate_ci95[0])
    eligible = [c for c in sweep.cells if rate(c.summary) >= min_success and c.summary.median_search_time_h]
    if eligible:
        return Recommendation(
            min(eligible, key=lambda c: c.summary.median_search_time_h or math.inf),
            True,
            criterion,
            min_success,
        )
    best = max(
        sweep.cells,
        key=lambda c: (c.summary.success_rate_ci95[0], -(c.summary.median_search_time_h or math.inf)),
    )
    return Recommendation(best, False, criterion, min_success)


def recommendation_text(sweep: Sweep, rec: Recommendation) -> str:
    s = rec.cell.summary
    setting = ", ".join(f"{p.label} = {rec.cell.setting[p.field]}" for p in sweep.params)
    low, high = s.success_rate_ci95
    time = "-" if s.median_search_time_h is None else f"{s.median_search_time_h:.3f} h"
    multiple = "" if rec.cell.multiple is None else f", {rec.cell.multiple:.1f}x the oracle"
    measure = "point estimate" if rec.criterion == "point" else "Wilson 95% lower bound"
    head = (
        f"recommended for {sweep.robots} robots at {sweep.site!r} ({sweep.algorithm}): {setting}"
        if rec.met
        else f"no setting reached {rec.min_success:.0%} success ({measure}); the most reliable: {setting}"
    )
    caveat = ""
    if "territory_side" in rec.cell.setting:
        caveat = (
            "\n  note: b is also the accuracy asked (each source declared within b/2): a larger b asks less"
        )
    return (
        f"{head}\n  success {s.successes}/{s.trials} = {s.success_rate:.1%} "
        f"(95% Wilson {low:.1%}-{high:.1%}), "
        f"median search time {time}{multiple}\n  rule: lowest median search time among the settings with "
        f"success >= {rec.min_success:.0%} by the {measure}{caveat}"
    )


CSV_COLUMNS = (
    "trials",
    "successes",
    "success_rate",
    "success_ci95_low",
    "success_ci95_high",
    "median_search_time_h",
    "search_time_q1_h",
    "search_time_q3_h",
    "oracle_h",
    "oracle_multiple",
    "mean_localisation_error_m",
    "mean_false_declarations",
    "mean_distance_m",
    "mean_samples",
)


def write_tables(sweep: Sweep, rec: Recommendation, out: Path) -> list[Path]:
    """sweep.json (every cell's full summary and the recommendation) and sweep.csv."""
    out.mkdir(parents=True, exist_ok=True)
    data = sweep.to_dict() | {
        "recommendation": {
            "setting": rec.cell.setting,
            "meets_target": rec.met,
            "criterion": rec.criterion,
            "min_success": rec.min_success,
        }
    }
    (out / "sweep.json").write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    with (out / "sweep.csv").open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow([p.field for p in sweep.params] + list(CSV_COLUMNS))
        for c in sweep.cells:
            s = c.summary
            q1, q3 = s.search_time_quartiles_h or (None, None)
            row = [
                s.trials,
                s.successes,
                s.success_rate,
                *s.success_rate_ci95,
                s.median_search_time_h,
                q1,
                q3,
            ]
            row += [c.oracle_h, c.multiple, s.mean_localisation_error_m, s.mean_false_declarations]
            row += [s.mean_distance_m, s.mean_samples]
            writer.writerow(
                [c.setting[p.field] for p in sweep.params] + ["" if v is None else v for v in row]
            )
    return [out / "sweep.json", out / "sweep.csv"]


def _grid(sweep: Sweep, value: Callable[[Cell], float | None]) -> Any:
    import numpy as np

    first, second = sweep.params
    grid = np.full((len(first.values), len(second.values)), np.nan)
    for c in sweep.cells:
        v = value(c)
        grid[first.values.index(c.setting[first.field]), second.values.index(c.setting[second.field])] = (
            np.nan if v is None else v
        )
    return grid


def _heatmap(
    sweep: Sweep,
    grid: Any,
    title: str,
    fmt: str,
    cmap: str,
    path: Path,
    rec: Recommendation,
    limits: tuple[float, float] | None = None,
) -> None:
    from planner.experiments.paper import _pyplot

    plt = _pyplot()
    first, second = sweep.params
    fig, ax = plt.subplots(figsize=(max(5.0, 1.0 + 0.8 * len(second.values)), 1.6 + 0.5 * len(first.values)))
    vmin, vmax = limits or (None, None)
    image = ax.imshow(grid, origin="lower", cmap=cmap, aspect="auto", vmin=vmin, vmax=vmax)
    fig.colorbar(image, ax=ax)
    for i, j in itertools.product(range(grid.shape[0]), range(grid.shape[1])):
        value = grid[i, j]
        shown = "-" if value != value else format(value, fmt)
        dark = value == value and sum(image.cmap(image.norm(value))[:3]) < 1.5
        ax.text(j, i, shown, ha="center", va="center", fontsize=7, color="white" if dark else "black")
    r = rec.cell.setting
    ax.add_patch(
        plt.Rectangle(
            (second.values.index(r[second.field]) - 0.5, first.values.index(r[first.field]) - 0.5),
            1,
            1,
            fill=False,
            edgecolor="red",
            linewidth=2,
        )
    )
    ax.set_xticks(range(len(second.values)), [f"{v:g}" for v in second.values])
    ax.set_yticks(range(len(first.values)), [f"{v:g}" for v in first.values])
    ax.set_xlabel(second.label)
    ax.set_ylabel(first.label)
    ax.set_title(
        f"{title}\n{sweep.robots} robots, {sweep.algorithm}, {sweep.trials} trials (red: recommended)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _line(sweep: Sweep, path: Path, rec: Recommendation) -> None:
    from planner.experiments.paper import _pyplot

    plt = _pyplot()
    (p,) = sweep.params
    xs = list(p.values)
    s = [c.summary for c in sweep.cells]
    fig, left = plt.subplots(figsize=(6, 3.8))
    rate = [x.success_rate * 100 for x in s]
    low = [max(0.0, r - x.success_rate_ci95[0] * 100) for r, x in zip(rate, s, strict=True)]
    high = [max(0.0, x.success_rate_ci95[1] * 100 - r) for r, x in zip(rate, s, strict=True)]
    left.errorbar(xs, rate, yerr=[low, high], fmt="o-", color="tab:blue", capsize=3)
    left.set_ylabel("success % (95% Wilson)", color="tab:blue")
    left.set_xlabel(p.label)
    right = left.twinx()
    right.plot(xs, [x.median_search_time_h or float("nan") for x in s], "s--", color="tab:orange")
    right.set_ylabel("median search time h", color="tab:orange")
    left.axvline(rec.cell.setting[p.field], color="red", linewidth=1)
    left.set_title(
        f"{sweep.robots} robots, {sweep.algorithm}, {sweep.trials} trials (red: recommended)", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_plots(sweep: Sweep, rec: Recommendation, out: Path) -> list[Path]:
    """Two heatmaps (success, median time) for a 2-D sweep; one line plot for a 1-D sweep."""
    out.mkdir(parents=True, exist_ok=True)
    if len(sweep.params) == 1:
        _line(sweep, out / "sweep.png", rec)
        return [out / "sweep.png"]
    success = _grid(sweep, lambda c: 100 * c.summary.success_rate)
    times = _grid(sweep, lambda c: c.summary.median_search_time_h)
    _heatmap(
        sweep, success, "success % (strict requirement)", ".0f", "viridis", out / "success.png", rec, (0, 100)
    )
    _heatmap(
        sweep, times, "median search time h (successful trials)", ".3f", "magma_r", out / "time.png", rec
    )
    return [out / "success.png", out / "time.png"]
