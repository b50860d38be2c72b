"""GPS-aware declaration: the engine told the navigation error ([flight] gps_error_m) declares from
several readings, once a peak has been confirmed at one place (planner/engine/uncertain.py)."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from planner.engine import ExtensionsConfig, Rect, SearchConfig, engine_from_dict, make_engine
from planner.engine.uncertain import confirmations, weighted_peak
from planner.experiments.montecarlo import run_trial
from planner.mission import MissionError, parse_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
AREA = Rect(0, 50, 0, 50)
GROUP = np.array([[20.0, 20.0], [21.0, 20.0], [20.0, 21.0], [45.0, 45.0], [5.0, 45.0]])
READINGS = np.array([1.0, 0.8, 0.5, 0.0, 0.0])


def test_weighted_peak_averages_the_best_readings_near_the_centre_once_each():
    points = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [0.0, 2.0], [9.0, 9.0], [1.0, 1.0]])
    values = np.array([3.0, 1.0, 2.0, 2.0, 50.0, 0.1])
    est = weighted_peak(points, values, np.array([0.0, 0.0]), 3.0, 3)
    # (9, 9) is out of reach, (0, 2) counts once, (1, 1) is the fourth best
    np.testing.assert_allclose(est, [(2.0 * 1) / 6, (2.0 * 2) / 6])
    np.testing.assert_allclose(weighted_peak(points, values, np.array([30.0, 30.0]), 3.0, 3), [30, 30])
    nan = weighted_peak([[np.nan, 0.0], [1.0, 1.0]], [5.0, 1.0], np.array([0.0, 0.0]), 3.0, 2)
    np.testing.assert_allclose(nan, [1.0, 1.0])


def test_confirmations_extend_the_longest_run_nearby():
    previous = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 10.0]])
    runs = np.array([1, 2, 5])
    assert confirmations(previous, runs, np.array([0.2, 0.0]), 1.0) == 3
    assert confirmations(previous, runs, np.array([5.0, 5.0]), 1.0) == 1
    assert confirmations(np.empty((0, 2)), np.empty(0), np.array([0.0, 0.0]), 1.0) == 1


def engine(error_m, seed=0):
    """The default engine but declaring from the robots' current readings (no peak age), so the
    steps below are the GPS-aware declaration's alone."""
    ext = ExtensionsConfig(position_error_m=error_m, peak_declaration=False)
    config = SearchConfig(gas_threshold=0.3, n_hat=3, territory_side=6.0, discovery_rate=0.0, extensions=ext)
    return make_engine(config, AREA, AREA, list(range(1, 6)), np.random.default_rng(seed))


def step(e, positions, readings=READINGS):
    t = e.ask()
    e.tell(t.robot_ids, positions, readings)
    return [t.source for t in e.territories]


def test_a_group_declares_the_weighted_mean_once_confirmed_for_three_steps():
    e = engine(1.0)
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(5))
    assert step(e, GROUP) == [] and step(e, GROUP) == []
    (source,) = step(e, GROUP)
    w = READINGS[:3]
    np.testing.assert_allclose(source, (GROUP[:3] * w[:, None]).sum(axis=0) / w.sum())
    blind = engine(0.0)
    t = blind.ask()
    blind.tell(t.robot_ids, t.positions, np.zeros(5))
    assert step(blind, GROUP) == [(20.0, 20.0)]  # not told: the best reading, at once


def test_a_peak_that_keeps_moving_is_not_declared():
    e = engine(1.0)
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(5))
    for k in range(6):
        moved = GROUP.copy()
        moved[:3] += [1.5 * k, 0.0]  # climbing a plume 1.5 m a step: farther than the 1 m error
        assert step(e, moved, READINGS * (1 + k)) == []


def test_the_confirmation_memory_survives_a_round_trip():
    e = engine(1.0)
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(5))
    step(e, GROUP)
    step(e, GROUP)
    restored = engine_from_dict(json.loads(json.dumps(e.to_dict())))
    np.testing.assert_array_equal(restored.peak_runs, [2])
    assert step(restored, GROUP) == step(e, GROUP) != []


BASE = tomllib.loads((MISSIONS / "paper-4-sources.toml").read_text())


def mission(flight=None, extensions=None, navigation=None):
    data = {**BASE, "stop": {"flight_time_budget_h": 1.0}, "flight": flight or {}}
    data["algorithm"] = {**BASE["algorithm"], "extensions": extensions or {}}
    if navigation:
        data["simulation"] = {**BASE["simulation"], "navigation": navigation}
    return parse_mission(data, "m.toml")


def test_the_engine_is_told_the_gps_error_of_the_flight_block_only():
    m = mission({"gps_error_m": 1.5})
    assert m.search_config.extensions.position_error_m == 1.5
    assert m.algorithm.extensions.position_error_m == 0.0
    plain = mission()
    assert plain.search_config is plain.algorithm
    with pytest.raises(MissionError, match=r"position_error_m is set from flight\.gps_error_m"):
        mission(extensions={"position_error_m": 1.0})
    with pytest.raises(MissionError, match=r"flight\.gps_error_m"):
        mission({"gps_error_m": -1.0})


def test_told_the_gps_error_the_search_finds_the_source_it_declared_off_before():
    """Trial 50 of field_realism's GPS-error condition: the blind engine declares a source off
    (with the coverage of that run: b/2 cells, no detours, as before the evidence stop rule)."""
    nav = {"gps_error_m": 1.0, "gps_correlation_s": 60.0, "imperfect_arrival": True}
    then = {"coverage_cell": 3.0, "coverage_detour": False}
    blind = run_trial(mission(extensions=then, navigation=nav), 1, 50)
    assert not blind.success and blind.false_declarations == 1
    told = run_trial(mission({"gps_error_m": 1.0}, extensions=then, navigation=nav), 1, 50)
    assert told.success and max(told.localisation_errors_m) < 2.0
