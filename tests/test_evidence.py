"""The evidence stop rule: coverage cells, explained gas, and where it ends a mission."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from planner.engine import ExtensionsConfig, SearchConfig, make_engine
from planner.engine.geometry import Rect
from planner.engine.territory import Territory
from planner.evidence import SearchEvidence, territory_centres
from planner.fleets.base import FlightReport
from planner.log.replay import as_flown_before_evidence
from planner.loop import StopReason, run_mission
from planner.mission import StopRules, load_mission
from planner.mission.load import MissionError, parse_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
AREA = Rect(0.0, 12.0, 0.0, 6.0)  # 6 x 3 cells of 2 m
THRESHOLD = 0.3
CENTRES = np.array([[x, y] for y in (1.0, 3.0, 5.0) for x in (1.0, 3.0, 5.0, 7.0, 9.0, 11.0)])


def evidence() -> SearchEvidence:
    return SearchEvidence(AREA, 2.0, THRESHOLD)


def test_nothing_sampled_is_not_covered():
    c = evidence().assess(np.empty((0, 2)), 3.0)
    assert (c.unsampled_cells, c.free_cells, c.covered, c.done) == (18, 18, False, False)


def test_every_cell_sampled_without_gas_is_done():
    ev = evidence()
    ev.observe(CENTRES, np.zeros(len(CENTRES)))
    c = ev.assess(np.empty((0, 2)), 3.0)
    assert c.covered and c.unexplained_cells == 0 and c.done and c.coverage == 1.0


def test_one_cell_short_is_not_done():
    ev = evidence()
    ev.observe(CENTRES[:-1], np.zeros(len(CENTRES) - 1))
    c = ev.assess(np.empty((0, 2)), 3.0)
    assert c.unsampled_cells == 1 and not c.done


def test_gas_without_a_territory_is_unexplained():
    ev = evidence()
    readings = np.zeros(len(CENTRES))
    readings[3] = 1.0  # the cell at (7, 1)
    ev.observe(CENTRES, readings)
    c = ev.assess(np.empty((0, 2)), 3.0)
    assert c.covered and c.unexplained_cells == 1 and not c.done


def test_gas_joined_to_a_territory_through_gas_is_explained():
    ev = evidence()
    readings = np.zeros(len(CENTRES))
    readings[[1, 2, 3, 4]] = [3.0, 2.0, 1.0, 0.5]  # the source's cell (3, 1), then its streak
    ev.observe(CENTRES, readings)
    territory = np.array([[3.0, 1.0]])  # a 2 m square on the cell at (3, 1): the streak touches it
    c = ev.assess(territory, 1.0)
    assert c.unexplained_cells == 0 and c.free_cells == 17 and c.done


def test_a_territory_on_a_plumes_tail_does_not_explain_the_gas_upwind_of_it():
    ev = evidence()
    readings = np.zeros(len(CENTRES))
    readings[[1, 2, 3, 4]] = [3.0, 2.0, 1.0, 0.5]  # the source at (3, 1), its streak downwind
    ev.observe(CENTRES, readings)
    tail = np.array([[9.0, 1.0]])  # declared where the streak reads 0.5
    c = ev.assess(tail, 1.0)
    assert c.unexplained_cells == 3 and not c.done


def test_gas_cut_off_from_the_territory_by_clean_air_is_unexplained():
    ev = evidence()
    readings = np.zeros(len(CENTRES))
    readings[[4, 5]] = 1.0  # cells (9, 1) and (11, 1); (5, 1) and (7, 1) read nothing
    ev.observe(CENTRES, readings)
    c = ev.assess(np.array([[3.0, 1.0]]), 1.0)
    assert c.unexplained_cells == 2 and not c.done


def test_cells_under_a_territory_need_no_sample_and_an_engines_given_up_cells_count():
    ev = evidence()
    ev.observe(CENTRES[6:], np.zeros(12))  # the bottom row unsampled
    territory = np.array([[2.0, 1.0], [6.0, 1.0]])  # 4 m squares over cells (1..7, 1)
    c = ev.assess(territory, 2.0)
    assert c.unsampled_cells == 2  # (9, 1) and (11, 1)
    visited = np.zeros(ev.shape, dtype=bool)
    visited[0, 4:] = True
    assert ev.assess(territory, 2.0, visited).covered


def test_readings_off_the_area_count_for_the_edge_cell_and_nan_for_nothing():
    ev = evidence()
    ev.observe([[-50.0, -50.0], [5.0, 5.0], [np.nan, 1.0]], [0.0, np.nan, 0.0])
    assert ev.sampled.sum() == 1 and ev.sampled[0, 0]


def test_territory_centres_lists_every_square():
    ts = [Territory(((1.0, 2.0), (3.0, 4.0)), (1.0, 2.0), 1), Territory(((5.0, 6.0),), (1.0,), 2)]
    np.testing.assert_array_equal(territory_centres(ts), [[1, 2], [3, 4], [5, 6]])
    assert territory_centres([]).shape == (0, 2)


class ScriptedFleet:
    """Every robot reports the reading ``field(point)`` at the point it is sent to, in one second."""

    def __init__(self, field):
        self.field = field

    def fly_to(self, targets):
        pos = np.asarray(targets.positions, dtype=float)
        return FlightReport(targets.robot_ids, pos, self.field(pos), np.zeros(len(pos)), 1.0)

    def close(self):
        pass


def small_engine(seed=0, **extensions):
    ext = dataclasses.replace(ExtensionsConfig(), **extensions)
    config = SearchConfig(gas_threshold=THRESHOLD, n_hat=2, territory_side=6.0, extensions=ext)
    return make_engine(config, AREA, AREA, list(range(1, 9)), np.random.default_rng(seed))


def test_a_clean_site_ends_as_soon_as_it_is_covered():
    engine = small_engine()
    outcome = run_mission(engine, ScriptedFleet(lambda p: np.zeros(len(p))), StopRules(max_generations=500))
    assert outcome.stop_reason is StopReason.EVIDENCE
    assert outcome.completion is not None and outcome.completion.covered
    assert outcome.covered_time_s == outcome.search_time_s
    assert engine.visited.all()


def test_gas_nobody_declares_keeps_the_mission_flying():
    engine = small_engine(declare_gate=1e9)  # it reads the gas but can never declare it

    def gas_in_one_corner(p):
        return np.where((p[:, 0] > 10.0) & (p[:, 1] > 4.0), 1.0, 0.0)

    outcome = run_mission(engine, ScriptedFleet(gas_in_one_corner), StopRules(max_generations=60))
    assert outcome.stop_reason is StopReason.MAX_GENERATIONS
    assert outcome.completion is not None and outcome.completion.covered
    assert outcome.completion.unexplained_cells > 0


def test_the_stall_rule_is_still_there():
    engine = small_engine()
    stop = StopRules(rule="stall", stall_generations=5, max_generations=500)
    outcome = run_mission(engine, ScriptedFleet(lambda p: np.zeros(len(p))), stop)
    assert outcome.stop_reason is StopReason.STALL and outcome.generations == 5
    assert outcome.completion is not None and outcome.completion.done  # covered long before: not its rule


def test_every_mission_file_uses_the_evidence_rule():
    for path in sorted(MISSIONS.glob("*.toml")):
        assert load_mission(path).stop.rule == "evidence", path


def test_an_unknown_rule_is_one_clear_message():
    data = {
        "site": {"name": "x"},
        "area": {"x_min": 0, "x_max": 10, "y_min": 0, "y_max": 10},
        "swarm": {"robots": 5},
        "algorithm": {"gas_threshold": 0.3},
        "stop": {"rule": "hope"},
    }
    with pytest.raises(MissionError, match=r"stop\.rule"):
        parse_mission(data, "site.toml")


def test_logs_from_before_the_rule_replay_with_their_stall_rule_and_cells():
    mission = load_mission(MISSIONS / "paper-4-sources.toml")
    old = as_flown_before_evidence(mission, {"stall_generations": 60}, {"extensions": {}})
    assert old.stop.rule == "stall"
    assert old.algorithm.extensions.coverage_cell == 3.0 and not old.algorithm.extensions.coverage_detour
    new = as_flown_before_evidence(mission, {"rule": "evidence"}, {"extensions": {"coverage_cell": None}})
    assert new == mission
