"""The paper reproduction harness: scenarios built from the shipped missions, a tiny run, the report."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from planner.experiments.paper import (
    ALGORITHMS,
    CUCKOO_ROWS,
    GSO_MAX_GENERATIONS,
    SOURCE_ROWS,
    VARIANTS,
    cell_mission,
    n_hat_for,
    paper_scenarios,
    replace_beyond_block,
    results_markdown,
    run_reproduction,
    search_snapshots,
)
from planner.mission import load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def test_n_hat_is_twelve_percent_rounded_up():
    assert [n_hat_for(n) for n in (10, 30, 50, 70)] == [2, 4, 6, 9]


def test_scenarios_are_the_shipped_missions_and_their_swarm_size_variants():
    scenarios = {s.key: s.mission for s in paper_scenarios(MISSIONS)}
    assert set(SOURCE_ROWS) | set(CUCKOO_ROWS) | {"far-start"} == set(scenarios)
    assert scenarios["sources-1-7"] == load_mission(MISSIONS / "paper-7-sources.toml")
    base = load_mission(MISSIONS / "paper-4-sources.toml")
    ten = scenarios["cuckoos-10"]
    assert (ten.swarm.robots, ten.algorithm.n_hat) == (10, 2)
    assert dataclasses.replace(ten, swarm=base.swarm, algorithm=base.algorithm) == base  # nothing else


def test_cell_mission_caps_gso_only():
    base = load_mission(MISSIONS / "paper-4-sources.toml")
    assert cell_mission(base, "gso").stop.max_generations == GSO_MAX_GENERATIONS
    assert cell_mission(base, "classical").stop == base.stop
    assert cell_mission(base, "classical").algorithm.name == "classical"


@pytest.fixture(scope="module")
def tiny():
    return run_reproduction(paper_scenarios(MISSIONS), trials=2, seed=1, jobs=1)


def test_tiny_reproduction_fills_every_cell_and_the_report(tiny):
    assert len(tiny.cells) == 9 * len(ALGORITHMS) and len(tiny.oracle) == 9
    assert all(c.summary.trials == 2 for c in tiny.cells.values())
    assert all(len(c.summary.per_source_recall) == 4 for k, c in tiny.cells.items() if k[0] == "far-start")
    text = results_markdown(tiny, "python benchmarks/paper.py --trials 2", {"fig4_end_generation": 1}, 1.0)
    for heading in ("Figure 5", "Figure 7", "Table 1", "Table 2", "Table 3", "Table 4", "oracle", "GSO"):
        assert heading in text
    assert "0.8376" in text and "72%" in text  # the paper's figures beside ours
    assert "improved-paper" in text and "beyond the paper" in text
    kept = replace_beyond_block(text, "## Beyond the paper\n\nthe variants' table")
    again = results_markdown(tiny, "python benchmarks/paper.py --trials 2", {}, 1.0, previous=kept)
    assert again.count("the variants' table") == 1 and again.count("## Beyond the paper") == 1


def test_variants_are_the_default_engine_with_one_change():
    base = load_mission(MISSIONS / "paper-4-sources.toml")
    for label, (name, extensions) in VARIANTS.items():
        config = cell_mission(base, label).algorithm
        assert (config.name, config.extensions) == (name, extensions)
        assert dataclasses.replace(
            config, name=base.algorithm.name, extensions=base.algorithm.extensions
        ) == (base.algorithm)
    assert cell_mission(base, "improved-paper").algorithm.name == "improved-paper"


def test_same_seed_same_numbers(tiny):
    again = run_reproduction(paper_scenarios(MISSIONS)[:1], trials=2, seed=1, jobs=1)
    key = ("sources-1-2", "improved")
    assert again.cells[key] == tiny.cells[key]


def test_search_snapshots_start_middle_end():
    shots = search_snapshots(load_mission(MISSIONS / "paper-4-sources.toml"), 1, 0)
    assert shots[0].generation == 0 and len(shots[0].positions) == 50 and shots[0].squares == ()
    assert shots[-1].generation >= shots[-2].generation and len(shots[-1].squares) >= 4


def test_shared_pool_gives_run_trials_numbers():
    from planner.experiments.montecarlo import run_trials, summarise

    scenario = paper_scenarios(MISSIONS)[0]
    pooled = run_reproduction([scenario], trials=3, seed=4, jobs=2, algorithms=("improved",), chunk=2)
    alone = summarise("improved", run_trials(cell_mission(scenario.mission, "improved"), 3, 4, jobs=1))
    assert pooled.cell(scenario.key, "improved").summary == alone
