"""The oracle bound: a bottleneck assignment checked by hand and against brute force."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from planner.experiments.montecarlo import build_trial
from planner.experiments.oracle import bottleneck_assignment, oracle_time_s, oracle_times_h, trial_start
from planner.mission import load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def test_hand_checkable_case():
    # Robots at x = 0, 1, 10 on a line, sources at x = 2 and x = 9, one robot each (N-hat = 1).
    # Sum-optimal and bottleneck agree here: 1 -> 2 (1 m), 10 -> 9 (1 m); the longest flight is 1 m.
    start = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    sources = np.array([[2.0, 0.0], [9.0, 0.0]])
    assert oracle_time_s(start, sources, n_hat=1, speed=1.0) == pytest.approx(1.0)
    # N-hat = 1 but speed 2: half the time; one source with N-hat = 2: robots 0 and 1 (2 m)
    assert oracle_time_s(start, sources, n_hat=1, speed=2.0) == pytest.approx(0.5)
    assert oracle_time_s(start, sources[:1], n_hat=2, speed=1.0) == pytest.approx(2.0)


def test_bottleneck_differs_from_the_sum_optimum():
    # The sum-optimal assignment (1 + 4 = 5 vs 3 + 3 = 6) has a longest leg of 4; the bottleneck's is 3.
    cost = np.array([[1.0, 3.0], [3.0, 4.0]])
    longest, rows, cols = bottleneck_assignment(cost)
    assert longest == 3.0 and sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 1), (1, 0)]


def test_matches_brute_force_on_random_cases():
    rng = np.random.default_rng(0)
    for _ in range(30):
        cost = rng.uniform(0, 10, size=(5, 3))
        brute = min(max(cost[r, c] for c, r in enumerate(p)) for p in itertools.permutations(range(5), 3))
        assert bottleneck_assignment(cost)[0] == pytest.approx(brute)


def test_too_few_robots():
    with pytest.raises(ValueError, match="cannot be filled"):
        oracle_time_s(np.zeros((3, 2)), np.array([[1.0, 1.0], [2.0, 2.0]]), n_hat=2, speed=1.0)


def test_trial_start_is_the_engines_deployment_and_the_bound_is_near_the_issues_figure():
    mission = load_mission(MISSIONS / "paper-4-sources.toml")
    engine, _, _ = build_trial(mission, 1, 3)
    np.testing.assert_array_equal(trial_start(mission, 1, 3), engine.ask().positions)
    times = oracle_times_h(mission, 20, 1)
    assert 0.002 < float(np.median(times)) < 0.005  # issue 6: about 0.0035 h
