import dataclasses

import numpy as np
import pytest

from planner.engine import Targets
from planner.experiments.montecarlo import build_trial, run_trial, run_trials, summarise, with_algorithm
from planner.fleets.sim import SimFleet
from planner.loop import StopReason, run_mission
from planner.mission import StopRules, load_mission
from planner.scoring import ClassicalRequirement, ImprovedRequirement, match_sources
from planner.world.plume import Plume, PlumeModel, Source
from planner.world.sensor import SensorModel


@pytest.fixture
def paper4(paper4_path):
    return load_mission(paper4_path)


def test_search_time_is_the_slowest_robot_per_generation():
    fleet = SimFleet(Plume((Source(0, 0, 1.0),)), SensorModel(), speed=2.0, rng=np.random.default_rng(0))
    first = fleet.fly_to(Targets(0, (1, 2), np.array([[0.0, 0.0], [10.0, 0.0]])))
    assert first.elapsed_s == 0.0 and (first.distances == 0).all()  # the initial distribution
    second = fleet.fly_to(Targets(1, (1, 2), np.array([[3.0, 4.0], [10.0, 1.0]])))
    np.testing.assert_allclose(second.distances, [5.0, 1.0])
    assert second.elapsed_s == pytest.approx(2.5)  # max D / speed


def test_launch_point_makes_the_deployment_a_real_flight():
    fleet = SimFleet(
        Plume((Source(0, 0, 1.0),)), SensorModel(), 1.0, np.random.default_rng(0), launch=[0.0, 0.0]
    )
    report = fleet.fly_to(Targets(0, (1,), np.array([[6.0, 8.0]])))
    assert report.elapsed_s == pytest.approx(10.0)


def test_matching_is_one_to_one_within_tolerance():
    truth = np.array([[10, 10], [40, 40]], dtype=float)
    m = match_sources(np.array([[11, 10], [12, 10]], dtype=float), truth, 3.0)
    assert m.errors_m == (1.0,) and m.false_declarations == 1 and m.missed_sources == 1


def test_improved_requirement_is_strict():
    truth = np.array([[10, 10], [20, 10]], dtype=float)
    req = ImprovedRequirement(truth, 6.0)

    class Declared:
        def __init__(self, points):
            self.declared_sources = np.array(points, dtype=float).reshape(-1, 2)

    assert req(Declared([[10.5, 10], [20, 11]]))
    assert not req(Declared([[15, 10]]))  # one merged territory swallowing both sources
    assert not req(Declared([[10, 10], [20, 10], [30, 30]]))  # a false declaration
    assert not req(Declared([[10, 13.5], [20, 10]]))  # more than b/2 off
    assert not req(Declared([[10, 10]]))


def test_classical_requirement_needs_n_hat_robots_and_the_best_on_the_largest_source(paper4):
    engine, _fleet, _plume = build_trial(with_algorithm(paper4, "classical"), 1, 0)
    req = ClassicalRequirement(np.array([10.0, 10.0]), 6.0, 5)
    t = engine.ask()
    positions = t.positions.copy()
    positions[:4] = [[10, 10], [11, 11], [9, 9], [12, 8]]
    readings = np.zeros(len(positions))
    readings[0] = 100.0
    engine.tell(t.robot_ids, positions, readings)
    assert not req(engine)  # four robots are not N-hat
    t = engine.ask()
    positions = t.positions.copy()
    positions[:5] = [[10, 10], [11, 11], [9, 9], [12, 8], [8, 12]]
    engine.tell(t.robot_ids, positions, np.zeros(len(positions)))
    assert req(engine)


def test_trials_do_not_depend_on_the_number_of_processes(paper4):
    serial = run_trials(paper4, 6, seed=3, jobs=1)
    parallel = run_trials(paper4, 6, seed=3, jobs=2)
    assert serial == parallel
    assert run_trials(paper4, 2, seed=4, jobs=1) != serial[:2]


def test_improved_meets_the_strict_requirement_on_the_paper_scenario(paper4):
    results = run_trials(paper4, 10, seed=1, jobs=1)
    s = summarise("improved", results)
    assert s.successes >= 9
    assert s.median_search_time_h is not None and 0 < s.median_search_time_h < 5
    for r in results:
        if r.success:
            assert r.false_declarations == 0 and r.missed_sources == 0 and len(r.declared) == 4
            assert max(r.localisation_errors_m) <= 3.0


def test_a_trial_that_never_meets_the_requirement_is_a_failure(paper4):
    tiny_budget = dataclasses.replace(paper4, stop=StopRules(flight_time_budget_h=0.001))
    r = run_trial(tiny_budget, 1, 0)
    assert not r.success and r.stop_reason == StopReason.BUDGET.value


def test_mission_stop_mode_uses_the_stall_rule_and_scores_the_end(paper4):
    stop = StopRules(rule="stall", flight_time_budget_h=5.0, stall_generations=30)
    r = run_trial(dataclasses.replace(paper4, stop=stop), 1, 0, stop_mode="mission")
    assert r.stop_reason == StopReason.STALL.value
    assert r.success == (len(r.declared) == 4 and r.false_declarations == 0 and r.missed_sources == 0)


def test_mission_stop_mode_with_the_evidence_rule_stops_after_the_requirement_and_the_coverage(paper4):
    r = run_trial(paper4, 1, 0, stop_mode="mission")
    assert r.stop_reason == StopReason.EVIDENCE.value
    assert r.success and r.found_time_h is not None and r.covered_time_h is not None
    assert r.found_time_h <= r.search_time_h and r.covered_time_h <= r.search_time_h
    same = run_trial(paper4, 1, 0)  # the requirement stop flies the same search up to the requirement
    assert same.search_time_h == pytest.approx(r.found_time_h)
    s = summarise("improved", [r])
    assert s.median_overrun == pytest.approx(r.search_time_h / r.found_time_h)
    assert s.median_overrun >= 1.0


def test_loop_drops_robots_the_fleet_lost(paper4):
    engine, fleet, _plume = build_trial(paper4, 1, 0)

    class LosingFleet:
        def fly_to(self, targets):
            report = fleet.fly_to(targets)
            if targets.generation == 3:
                keep = slice(1, None)
                return dataclasses.replace(
                    report,
                    robot_ids=report.robot_ids[keep],
                    positions=report.positions[keep],
                    readings=report.readings[keep],
                    distances=report.distances[keep],
                )
            return report

        def close(self):
            pass

    outcome = run_mission(engine, LosingFleet(), StopRules(max_generations=10))
    assert outcome.generations == 10 and len(engine.active_ids) == 49


def test_summary_wilson_interval():
    s = summarise("improved", [_result(True)] * 95 + [_result(False)] * 5)
    assert s.success_rate == 0.95
    low, high = s.success_rate_ci95
    assert low == pytest.approx(0.8883, abs=1e-3) and high == pytest.approx(0.9785, abs=1e-3)


@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (95, 100), (100, 100), (37, 41)])
def test_wilson_interval_matches_scipy(k, n):
    from scipy.stats import binomtest

    from planner.experiments.montecarlo import wilson_interval

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def _result(success):
    from planner.experiments.montecarlo import TrialResult

    return TrialResult(0, success, "x", 0.5, 10, 100.0, 500, (0.5,), 0, 0, 0.1, ((0.0, 0.0),))


def test_three_dimensional_plume_and_noisy_sensor_run_in_the_simulation(paper4):
    sim = paper4.simulation
    noisy = dataclasses.replace(
        paper4,
        simulation=dataclasses.replace(
            sim,
            plume=PlumeModel(wind_speed=1.0, diffusion=1.0, dimensions=3),
            sensor=SensorModel(kind="noisy", additive_noise=0.01, multiplicative_noise=0.05),
        ),
        stop=StopRules(max_generations=20),
    )
    r = run_trial(noisy, 2, 0)
    assert 1 <= r.generations <= 20
    assert r.stop_reason in (StopReason.REQUIREMENT.value, StopReason.MAX_GENERATIONS.value)
