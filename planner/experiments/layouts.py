"""Random site layouts, so that no setting is tuned to the paper's seven scenarios alone (issue 6).

``random_layout(rng)`` draws one mission from a seeded Generator; ``random_layouts(count, seed)``
draws layout i from ``SeedSequence([seed, i])`` (adding layouts never changes the first ones).
Every mission is validated exactly as a mission file is (``parse_mission``).

What is drawn (``LayoutRules``): 2-7 sources with rates 5-12 (the paper's range), an area whose
sides are 30-150 m and differ by at least 15% (never square) at a random offset, the wind
toward any direction at 0.2-1.5 m/s, 10-70 robots with N-hat = 12% of them rounded up (the
paper's Table 3 rule) and at least N-hat robots per source (so that the oracle, which occupies
every source at once, is defined), and a uniform start or a start in a random corner (40% of
each side, like the paper's far start).

What a user sets for the site follows from it (the paper's 50 x 50 m, b = 6, threshold 0.3
are the reference point):

- territory side b = 6 m x sqrt(area / 2500 m^2), clipped to 4-12 m and rounded to 0.5 m: a
  territory covers the same share of a bigger site;
- gas threshold = q_max / (2 pi k b): the strongest plume is above threshold for exactly one
  territory side downwind (equation (2) on the plume axis is q / (2 pi k r)); on the paper's
  site that is 12 / (2 pi 6) = 0.32 against its 0.3;
- sources at least 2.5 b apart (the paper's closest pair is 14.1 m = 2.35 b) and at least b
  from the boundary, so the above-threshold streak of one source (at most b long) never
  reaches another's territory;
- the flight-time budget grows with the area: 5 h (the paper's) x max(1, area / 2500 m^2).

Everything else is ``SearchConfig``'s default, so improvements to the defaults apply here too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from planner.engine.config import SearchConfig
from planner.engine.geometry import Rect
from planner.experiments.paper import n_hat_for
from planner.mission.load import parse_mission
from planner.mission.schema import Mission, Simulation, Site, StopRules, Swarm
from planner.world.plume import PlumeModel, Source

PAPER_AREA_M2 = 2500.0
PAPER_SIDE_B = 6.0
PAPER_BUDGET_H = 5.0


@dataclass(frozen=True)
class LayoutRules:
    """The ranges random layouts are drawn from (module docstring: why each)."""

    sources: tuple[int, int] = (2, 7)
    side_m: tuple[float, float] = (30.0, 150.0)
    min_aspect: float = 1.15
    """The longer side is at least this many times the shorter."""
    offset_m: float = 100.0
    """The area's lower-left corner lies within +-offset of the local origin."""
    wind_speed: tuple[float, float] = (0.2, 1.5)
    rates: tuple[float, float] = (5.0, 12.0)
    robots: tuple[int, int] = (10, 70)
    corner_start: float = 0.5
    """Probability of a corner start (else uniform over the whole area)."""
    corner_fraction: float = 0.4
    spacing_in_b: float = 2.5
    diffusion: float = 1.0
    attempts: int = 200
    """Layouts redrawn at most this often when the sources do not fit at the spacing."""


def territory_side_for(area_m2: float) -> float:
    """b = 6 m x sqrt(area / 2500 m^2), clipped to 4-12 m, rounded to 0.5 m."""
    return float(np.clip(round(2 * PAPER_SIDE_B * math.sqrt(area_m2 / PAPER_AREA_M2)) / 2, 4.0, 12.0))


def gas_threshold_for(max_rate: float, diffusion: float, side: float) -> float:
    """The strongest plume is above this for one territory side downwind: q_max / (2 pi k b)."""
    return round(max_rate / (2 * math.pi * diffusion * side), 3)


def _place(
    rng: np.random.Generator, area: Rect, count: int, spacing: float, margin: float
) -> np.ndarray | None:
    """``count`` points (0.1 m grid) ``spacing`` apart and ``margin`` inside; None if they do not fit."""
    low = np.ceil(10 * (area.lower + margin)) / 10
    high = np.floor(10 * (area.upper - margin)) / 10
    points: list[np.ndarray] = []
    for candidate in np.round(rng.uniform(low, high, size=(64 * count, 2)), 1):
        if all(np.hypot(*(candidate - p)) >= spacing for p in points):
            points.append(np.clip(candidate, low, high))
            if len(points) == count:
                return np.array(points)
    return None


def _robots(rng: np.random.Generator, rules: LayoutRules, sources: int) -> int:
    feasible = [n for n in range(rules.robots[0], rules.robots[1] + 1) if n_hat_for(n) * sources <= n]
    return int(rng.choice(feasible))


def random_layout(
    rng: np.random.Generator, name: str = "random layout", rules: LayoutRules = LayoutRules()
) -> Mission:
    """One random site with its simulated sources, validated like a mission file."""
    for _ in range(rules.attempts):
        sides = rng.uniform(*rules.side_m, size=2).round()
        if max(sides) < rules.min_aspect * min(sides):
            continue
        corner = rng.uniform(-rules.offset_m, rules.offset_m, size=2).round()
        area = Rect(corner[0], corner[0] + sides[0], corner[1], corner[1] + sides[1])
        side = territory_side_for(area.area)
        count = int(rng.integers(rules.sources[0], rules.sources[1] + 1))
        xy = _place(rng, area, count, rules.spacing_in_b * side, side)
        if xy is not None:
            break
    else:
        raise ValueError(f"no layout fitted its sources in {rules.attempts} draws: widen LayoutRules")
    rates = rng.uniform(*rules.rates, size=count).round(1)
    robots = _robots(rng, rules, count)
    start = None
    if rng.random() < rules.corner_start:
        w, h = np.round(rules.corner_fraction * sides, 1)
        x = (area.x_min, area.x_min + w) if rng.random() < 0.5 else (area.x_max - w, area.x_max)
        y = (area.y_min, area.y_min + h) if rng.random() < 0.5 else (area.y_max - h, area.y_max)
        start = Rect(float(x[0]), float(x[1]), float(y[0]), float(y[1]))
    plume = PlumeModel(
        wind_speed=round(float(rng.uniform(*rules.wind_speed)), 2),
        wind_direction_deg=round(float(rng.uniform(0.0, 360.0)), 1),
        diffusion=rules.diffusion,
    )
    mission = Mission(
        site=Site(name=name, description=describe_layout_parts(area, count, robots, start is not None)),
        area=area,
        swarm=Swarm(robots=robots, start=start),
        algorithm=SearchConfig(
            gas_threshold=gas_threshold_for(float(rates.max()), rules.diffusion, side),
            n_hat=n_hat_for(robots),
            territory_side=side,
        ),
        stop=StopRules(
            flight_time_budget_h=PAPER_BUDGET_H * max(1.0, area.area / PAPER_AREA_M2),
            max_generations=20_000,
        ),
        simulation=Simulation(
            sources=tuple(Source(float(x), float(y), float(q)) for (x, y), q in zip(xy, rates, strict=True)),
            plume=plume,
        ),
    )
    return parse_mission(dataclasses.asdict(mission), name)


def describe_layout_parts(area: Rect, sources: int, robots: int, corner: bool) -> str:
    start = "corner start" if corner else "uniform start"
    return f"{area.width:.0f} x {area.height:.0f} m, {sources} sources, {robots} robots, {start}"


def random_layouts(count: int, seed: int, rules: LayoutRules = LayoutRules()) -> list[Mission]:
    """Layouts 0..count-1 of ``seed``: layout i from ``SeedSequence([seed, i])``."""
    return [
        random_layout(np.random.default_rng([seed, i]), f"random layout {i} (seed {seed})", rules)
        for i in range(count)
    ]
