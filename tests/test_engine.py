import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.engine import ClassicalCSA, ImprovedCSA, Rect, SearchConfig, engine_from_dict, make_engine
from planner.world.plume import Plume, PlumeModel, Source

AREA = Rect(0, 50, 0, 50)
PAPER = dict(gas_threshold=0.3, n_hat=5, territory_side=6.0)


def engine(name="improved-paper", seed=0, robots=50, **overrides):
    config = SearchConfig(name=name, **{**PAPER, **overrides})
    return make_engine(config, AREA, AREA, list(range(1, robots + 1)), np.random.default_rng(seed))


def fly(e, plume, generations):
    """Ideal robots: arrive at the target and read the plume there."""
    for _ in range(generations):
        t = e.ask()
        e.tell(t.robot_ids, t.positions, plume(t.positions))


PLUME = Plume(
    (Source(10, 10, 12.0), Source(23, 45, 7.0), Source(45, 10, 6.0), Source(40, 45, 7.0)), PlumeModel()
)


def test_first_ask_is_the_deployment_inside_the_start_area():
    start = Rect(30, 50, 30, 50)
    e = make_engine(SearchConfig(gas_threshold=0.3), AREA, start, [1, 2, 3, 4, 5], np.random.default_rng(1))
    t = e.ask()
    assert t.generation == 0 and t.robot_ids == (1, 2, 3, 4, 5)
    assert start.contains(t.positions).all()


def test_tell_needs_an_ask_and_known_robots():
    e = engine(robots=5)
    with pytest.raises(RuntimeError):
        e.tell([1], [[0, 0]], [0.0])
    t = e.ask()
    with pytest.raises(ValueError):
        e.tell([99], [[0, 0]], [0.0])
    with pytest.raises(ValueError):
        e.tell(t.robot_ids, t.positions[:2], [0.0] * 5)


def test_readings_at_actual_positions_are_what_the_nests_keep():
    e = engine(robots=5)
    t = e.ask()
    actual = t.positions + 0.5  # the robots stopped short of their targets
    e.tell(t.robot_ids, actual, np.arange(5.0))
    np.testing.assert_array_equal(e.nest_positions, actual)
    np.testing.assert_array_equal(e.best[0], actual[4])


@pytest.mark.parametrize("name", ["classical", "improved-paper", "improved"])
def test_same_seed_same_run(name):
    a, b = engine(name, seed=42), engine(name, seed=42)
    fly(a, PLUME, 30)
    fly(b, PLUME, 30)
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())
    c = engine(name, seed=43)
    fly(c, PLUME, 30)
    assert not np.array_equal(a.positions, c.positions)


@pytest.mark.parametrize("name", ["classical", "improved-paper", "improved"])
def test_state_round_trips_and_the_restored_engine_continues_identically(name):
    a = engine(name, seed=5)
    fly(a, PLUME, 15)
    restored = engine_from_dict(json.loads(json.dumps(a.to_dict())))
    assert type(restored) is type(a)
    fly(a, PLUME, 10)
    fly(restored, PLUME, 10)
    assert json.dumps(a.to_dict()) == json.dumps(restored.to_dict())


@pytest.mark.parametrize("name", ["improved-paper", "improved"])
def test_dropped_robots_are_no_longer_asked_and_the_search_goes_on(name):
    e = engine(name, seed=3)
    fly(e, PLUME, 5)
    e.drop([1, 2, 3])
    t = e.ask()
    assert set(t.robot_ids) == set(range(4, 51))
    # a robot lost between ask and tell is simply missing from the tell
    e.tell(t.robot_ids[1:], t.positions[1:], PLUME(t.positions[1:]))
    e.drop([t.robot_ids[0]])
    fly(e, PLUME, 60)
    assert len(e.ask().robot_ids) == 46
    assert len(e.territories) >= 1


def test_non_finite_readings_are_rejected_not_fed_to_the_search():
    e = engine(robots=5)
    t = e.ask()
    e.tell(t.robot_ids, t.positions, [np.nan, np.inf, 1.0, 2.0, 3.0])
    assert e.rejected_readings == 2
    assert np.isfinite(e.nest_fitness[2:]).all() and not np.isfinite(e.nest_fitness[:2]).any()


def test_no_gas_means_random_walk_from_current_positions():
    e = engine(robots=20, seed=9)
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(20))
    assert not e.gas_found
    nxt = e.ask()
    # equation (5): steps around each robot's own position, not around one best
    assert np.median(np.linalg.norm(nxt.positions - t.positions, axis=1)) < 6.0


def test_gas_means_flights_around_the_best_which_stays_put():
    e = engine(robots=20, seed=9, discovery_rate=0.0)
    t = e.ask()
    readings = np.zeros(20)
    readings[7] = 1.0
    e.tell(t.robot_ids, t.positions, readings)
    assert e.gas_found
    nxt = e.ask()
    np.testing.assert_array_equal(nxt.positions[7], t.positions[7])  # equation (7), i = N_best
    assert np.median(np.linalg.norm(nxt.positions - t.positions[7], axis=1)) < 3.0


@settings(max_examples=40, deadline=None)
@given(
    name=st.sampled_from(["improved-paper", "improved"]),
    seed=st.integers(0, 2**32 - 1),
    generations=st.integers(1, 40),
    readings=st.lists(st.floats(0, 1e6, allow_nan=False), min_size=50, max_size=50),
    offset=st.floats(-3, 3),
)
def test_targets_stay_in_the_area_and_out_of_territories_whatever_the_readings(
    name, seed, generations, readings, offset
):
    e = engine(name, seed=seed, declaration_period=1)
    rng = np.random.default_rng(seed)
    base = np.array(readings)
    for _ in range(generations):
        t = e.ask()
        assert AREA.contains(t.positions).all()
        assert not e.in_territory(t.positions).any()
        actual = AREA.clip(t.positions + offset)
        e.tell(t.robot_ids, actual, rng.permutation(base)[: len(t.robot_ids)])
    assert AREA.contains(e.ask().positions).all()


@pytest.mark.parametrize("name", ["improved-paper", "improved"])
def test_improved_finds_every_source_of_the_four_source_scenario(name):
    e = engine(name, seed=11)
    for _ in range(300):
        fly(e, PLUME, 1)
        if len(e.territories) == 4:
            break
    declared = e.declared_sources
    truth = PLUME.sources_xy
    assert len(declared) == 4
    distance = np.linalg.norm(declared[:, None] - truth[None], axis=-1).min(axis=0)
    assert (distance < 3.0).all()


def test_classical_converges_on_a_single_source():
    plume = Plume((Source(35, 20, 10.0),), PlumeModel())
    e = engine("classical", seed=2)
    assert isinstance(e, ClassicalCSA) and not isinstance(e, ImprovedCSA)
    fly(e, plume, 40)
    best, _ = e.best
    assert np.linalg.norm(best - [35, 20]) < 1.0
    near = (np.abs(e.positions - [35, 20]) <= 3).all(axis=1).sum()
    assert near >= 5


@pytest.mark.parametrize("name", ["improved-paper", "improved"])
def test_declaration_requires_gas_by_default(name):
    quiet = Plume((Source(10, 10, 1e-9),), PlumeModel())
    e = engine(name, seed=4, robots=50, explore_step=0.2)
    fly(e, quiet, 20)  # robots bunch up in places, but nothing reads gas
    assert e.territories == []
    lax = engine(seed=4, robots=50, explore_step=0.2, declare_requires_gas=False)
    fly(lax, quiet, 20)
    assert len(lax.territories) > 0


@pytest.mark.parametrize("name", ["classical", "improved", "improved-paper", "gso", "spso"])
def test_a_robot_lost_before_its_first_report_and_heard_again_is_deployed_not_sent_to_nan(name):
    area = Rect(0.0, 50.0, 0.0, 50.0)
    e = make_engine(
        SearchConfig(name=name, gas_threshold=0.3, n_hat=2), area, area, range(1, 7), np.random.default_rng(0)
    )
    t = e.ask()
    e.drop([1])
    e.tell(t.robot_ids[1:], t.positions[1:], np.zeros(5))
    e.readmit([1])
    again = e.ask()
    assert again.robot_ids[0] == 1
    assert np.isfinite(again.positions).all() and area.contains(again.positions).all()
