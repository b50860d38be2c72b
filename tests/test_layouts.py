"""Random layouts: valid missions within the documented ranges, deterministic per seed; their report."""

from __future__ import annotations

import dataclasses
import math
from itertools import combinations

import numpy as np
import pytest

from planner.experiments.generalisation import SECTION, layouts_markdown, run_layouts
from planner.experiments.layouts import (
    LayoutRules,
    gas_threshold_for,
    random_layout,
    random_layouts,
    territory_side_for,
)
from planner.experiments.montecarlo import run_trials, summarise
from planner.experiments.paper import cell_mission, n_hat_for
from planner.experiments.sections import replace_section, sections, write_keeping_sections, write_section
from planner.mission.load import parse_mission

RULES = LayoutRules()


@pytest.fixture(scope="module")
def many():
    return random_layouts(150, seed=7)


def test_same_seed_same_layouts_and_layout_i_does_not_depend_on_the_count():
    assert random_layouts(6, seed=3) == random_layouts(6, seed=3)
    assert random_layouts(3, seed=3) == random_layouts(6, seed=3)[:3]
    assert random_layouts(3, seed=4) != random_layouts(3, seed=3)
    assert random_layout(np.random.default_rng(11)) == random_layout(np.random.default_rng(11))


def test_every_layout_is_a_valid_mission(many):
    for m in many:
        assert parse_mission(dataclasses.asdict(m)) == m  # what a mission file would load to


def test_layouts_stay_within_the_documented_ranges(many):
    for m in many:
        sim, cfg, area = m.simulation, m.algorithm, m.area
        assert sim is not None
        xy = np.array([[s.x, s.y] for s in sim.sources])
        assert RULES.sources[0] <= len(xy) <= RULES.sources[1]
        sides = sorted((area.width, area.height))
        assert RULES.side_m[0] <= sides[0] and sides[1] <= RULES.side_m[1]
        assert sides[1] >= RULES.min_aspect * sides[0]  # never square
        b = cfg.territory_side
        assert b == territory_side_for(area.area) and 4 <= b <= 12
        assert min(math.dist(p, q) for p, q in combinations(xy, 2)) >= RULES.spacing_in_b * b
        assert (xy >= area.lower + b).all() and (xy <= area.upper - b).all()
        assert all(RULES.rates[0] <= s.rate <= RULES.rates[1] for s in sim.sources)
        assert cfg.gas_threshold == gas_threshold_for(max(s.rate for s in sim.sources), 1.0, b)
        assert RULES.robots[0] <= m.swarm.robots <= RULES.robots[1]
        assert cfg.n_hat == n_hat_for(m.swarm.robots) and cfg.n_hat * len(xy) <= m.swarm.robots
        assert RULES.wind_speed[0] <= sim.plume.wind_speed <= RULES.wind_speed[1]
        assert m.stop.flight_time_budget_h == pytest.approx(5.0 * max(1.0, area.area / 2500))
        if m.swarm.start is not None:  # a corner, 40% of each side
            start = m.swarm.start
            assert start.width == pytest.approx(0.4 * area.width, abs=0.05)
            assert start.x_min in (area.x_min, pytest.approx(area.x_max - start.width))
            assert start.y_min in (area.y_min, pytest.approx(area.y_max - start.height))


def test_layouts_cover_the_ranges(many):
    counts = {len(m.simulation.sources) for m in many}
    assert counts == set(range(2, 8))
    assert 0.3 < np.mean([m.swarm.start is not None for m in many]) < 0.7
    quadrants = {int(m.simulation.plume.wind_direction_deg // 90) for m in many}
    assert quadrants == {0, 1, 2, 3}
    robots = [m.swarm.robots for m in many]
    assert min(robots) < 20 and max(robots) > 60


def test_site_rules_give_the_papers_values_on_the_papers_site():
    assert territory_side_for(50 * 50) == 6.0
    assert gas_threshold_for(12.0, 1.0, 6.0) == pytest.approx(0.318)  # the paper's 0.3
    assert territory_side_for(30 * 35) == 4.0 and territory_side_for(150 * 140) == 12.0


def test_sections_are_replaced_in_place_and_kept_by_a_full_rewrite(tmp_path):
    text = replace_section("# Title\n\nbody\n", "a", "first")
    assert text.startswith("# Title\n\nbody\n") and "first" in sections(text)["a"]
    again = replace_section(text + "\ntail\n", "a", "second")
    assert "first" not in again and "second" in again and again.endswith("tail\n")
    path = tmp_path / "results.md"
    write_section(path, "a", "kept")
    write_keeping_sections(path, "# New paper part\n")
    written = path.read_text()
    assert written.startswith("# New paper part\n") and "kept" in sections(written)["a"]


def test_layouts_report_has_every_engine_asked_on_every_layout_with_run_trials_numbers():
    repro = run_layouts(2, trials=2, seed=5, algorithms=("improved", "gso"))
    assert set(repro.cells) == {(f"layout-{i}", a) for i in range(2) for a in ("improved", "gso")}
    alone = summarise("improved", run_trials(cell_mission(random_layouts(2, 5)[1], "improved"), 2, 5))
    assert repro.cell("layout-1", "improved").summary == alone
    text = layouts_markdown(repro, "planner experiment layouts --layouts 2", 1.0, "this process")
    assert text.startswith("## Random layouts") and SECTION == "random-layouts"
    assert "| 1 | " in text and "| improved | gso |" in text and "### Over all layouts" in text
