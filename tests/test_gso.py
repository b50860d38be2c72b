"""Glowworm Swarm Optimization (the peer of issue 6): its equations, determinism, state, a search."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from planner.engine import GlowwormSwarm, GSOConfig, Rect, SearchConfig, engine_from_dict, make_engine
from planner.engine.gso import decision_range_update, gso_moves, luciferin_update
from planner.experiments.montecarlo import run_trial, summarise, with_algorithm
from planner.mission import load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"

AREA = Rect(0.0, 50.0, 0.0, 50.0)


def _engine(seed: int = 0, robots: int = 12) -> GlowwormSwarm:
    config = SearchConfig(name="gso", gas_threshold=0.3, n_hat=3)
    engine = make_engine(config, AREA, AREA, range(1, robots + 1), np.random.default_rng(seed))
    assert isinstance(engine, GlowwormSwarm)
    return engine


def _field(points: np.ndarray) -> np.ndarray:
    """A smooth two-peak field for the engine-level tests."""
    peaks = np.array([[10.0, 10.0], [40.0, 40.0]])
    d2 = ((points[:, None, :] - peaks[None, :, :]) ** 2).sum(axis=-1)
    return (10.0 * np.exp(-d2 / 200.0)).sum(axis=1)


def test_luciferin_update_by_hand():
    # (1 - 0.4) * 5 + 0.6 * 2 = 4.2;  0.6 * 0 + 0.6 * 10 = 6.0;  0.6 * 1 + 0 = 0.6
    got = luciferin_update(np.array([5.0, 0.0, 1.0]), np.array([2.0, 10.0, 0.0]), 0.4, 0.6)
    np.testing.assert_allclose(got, [4.2, 6.0, 0.6])


def test_luciferin_update_in_tell_from_l0():
    engine = _engine()
    targets = engine.ask()
    engine.tell(targets.robot_ids, targets.positions, np.full(len(targets.robot_ids), 2.0))
    np.testing.assert_allclose(engine.luciferin, 0.6 * 5.0 + 0.6 * 2.0)  # l0 = 5


def test_decision_range_update_by_hand():
    ranges = np.array([10.0, 10.0, 0.1, 9.9])
    counts = np.array([0, 5, 8, 2])
    got = decision_range_update(ranges, counts, beta=0.08, n_t=5, sensing_range=10.0)
    # 10 + 0.4 capped at r_s = 10; unchanged at n_t; 0.1 - 0.24 floored at 0; 9.9 + 0.24 capped
    np.testing.assert_allclose(got, [10.0, 10.0, 0.0, 10.0])
    np.testing.assert_allclose(decision_range_update(np.array([5.0]), np.array([3]), 0.08, 5, 10.0), [5.16])


def test_moves_a_step_toward_the_only_brighter_neighbour():
    positions = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 20.0]])  # the third is out of range
    luciferin = np.array([1.0, 2.0, 9.0])
    moved, counts = gso_moves(positions, luciferin, np.full(3, 6.0), 0.5, np.array([0.3, 0.3, 0.3]))
    np.testing.assert_allclose(moved[0], [0.3, 0.4])  # 0.5 m along (3, 4) / 5
    np.testing.assert_allclose(moved[1:], positions[1:])  # no brighter neighbour in range: stay
    assert counts.tolist() == [1, 0, 0]


def test_never_moves_toward_a_dimmer_or_equal_neighbour():
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    moved, counts = gso_moves(positions, np.array([5.0, 1.0, 5.0]), np.full(3, 10.0), 0.2, np.zeros(3))
    np.testing.assert_allclose(moved[0], [0.0, 0.0])  # glowworm 2 is only as bright: no neighbour
    np.testing.assert_allclose(moved[2], [0.0, 1.0])
    np.testing.assert_allclose(moved[1], [0.8, 0.0])  # u = 0: the first of its two neighbours, 0
    other, _ = gso_moves(positions, np.array([5.0, 1.0, 5.0]), np.full(3, 10.0), 0.2, np.full(3, 0.9))
    np.testing.assert_allclose(other[1], [1.0 - 0.2 / np.sqrt(2), 0.2 / np.sqrt(2)])  # u = 0.9: toward 2
    assert counts.tolist() == [0, 2, 0]


def test_neighbour_chosen_in_proportion_to_the_luciferin_difference():
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    luciferin = np.array([0.0, 1.0, 3.0])  # differences 1 and 3: P = 1/4 toward +x, 3/4 toward -x
    low, _ = gso_moves(positions, luciferin, np.full(3, 5.0), 0.1, np.array([0.2, 0.0, 0.0]))
    high, _ = gso_moves(positions, luciferin, np.full(3, 5.0), 0.1, np.array([0.3, 0.0, 0.0]))
    assert low[0, 0] == pytest.approx(0.1) and high[0, 0] == pytest.approx(-0.1)


def _run(engine: GlowwormSwarm, generations: int) -> None:
    for _ in range(generations):
        targets = engine.ask()
        engine.tell(targets.robot_ids, targets.positions, _field(targets.positions))


def test_deterministic_for_a_seed():
    a, b = _engine(7), _engine(7)
    _run(a, 30)
    _run(b, 30)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.luciferin, b.luciferin)
    c = _engine(8)
    _run(c, 30)
    assert not np.array_equal(a.positions, c.positions)


def test_state_round_trip_resumes_bit_for_bit():
    engine = _engine(3)
    _run(engine, 15)
    engine.drop([2])
    data = json.loads(json.dumps(engine.to_dict()))
    assert data["algorithm"] == "gso" and data["config"]["gso"]["rho"] == 0.4
    restored = engine_from_dict(data)
    assert isinstance(restored, GlowwormSwarm) and restored.config == engine.config
    _run(engine, 10)
    _run(restored, 10)
    np.testing.assert_array_equal(engine.positions, restored.positions)
    np.testing.assert_array_equal(engine.decision_range, restored.decision_range)
    np.testing.assert_array_equal(engine.declared_sources, restored.declared_sources)
    assert restored.active_ids == engine.active_ids and 2 not in restored.active_ids


def test_drop_and_readmit():
    engine = _engine()
    _run(engine, 2)
    engine.drop([1, 2])
    assert engine.ask().robot_ids == tuple(range(3, 13))
    engine.tell(engine._asked or (), engine.positions[2:], np.zeros(10))
    engine.readmit([1])
    assert 1 in engine.ask().robot_ids


def test_gso_config_from_a_mission_file_section():
    mission = load_mission(MISSIONS / "paper-2-sources.toml")
    assert mission.algorithm.gso == GSOConfig()
    with pytest.raises(ValueError, match="sensing_range"):
        GSOConfig(initial_range=12.0, sensing_range=10.0)


def test_converges_on_both_peaks_of_a_smooth_field():
    engine = _engine(1, robots=40)
    _run(engine, 80)
    declared = engine.declared_sources
    assert len(declared) == 2
    errors = np.sort(
        np.linalg.norm(declared[:, None] - np.array([[10.0, 10.0], [40.0, 40.0]]), axis=-1).min(0)
    )
    assert errors.max() < 3.0


def test_locates_two_well_separated_sources_on_the_paper_plume():
    mission = with_algorithm(load_mission(MISSIONS / "paper-2-sources.toml"), "gso")
    mission = dataclasses.replace(mission, stop=dataclasses.replace(mission.stop, max_generations=300))
    results = [run_trial(mission, 1, t) for t in range(10)]
    summary = summarise("gso", results)
    assert summary.successes >= 9
    assert summary.per_source_recall[0] >= 0.9 and summary.per_source_recall[1] >= 0.9
    assert summary.mean_false_declarations <= 0.1


def test_gso_section_of_a_mission_file_is_validated():
    import tomllib

    from planner.mission.load import MissionError, parse_mission

    data = tomllib.loads((MISSIONS / "paper-2-sources.toml").read_text())
    data["algorithm"] |= {"name": "gso", "gso": {"step": 0.5, "initial_range": 8.0, "sensing_range": 8.0}}
    assert parse_mission(data).algorithm.gso == GSOConfig(step=0.5, initial_range=8.0, sensing_range=8.0)
    data["algorithm"]["gso"] = {"stepp": 0.5}
    with pytest.raises(MissionError, match=r"algorithm\.gso\.stepp: unknown key"):
        parse_mission(data)
