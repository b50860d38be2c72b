"""Trials flown as one batch with a trial axis (planner/engine/batch.py, planner/experiments/batch.py)
are, number for number, the trials flown one at a time: both dispatches, every stop, any batch."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from planner.engine import make_engine
from planner.engine.batch import BatchedCSA, batchable
from planner.experiments.batch import batchable_mission, run_batch, sums_in_order
from planner.experiments.layouts import random_layouts
from planner.experiments.montecarlo import build_trial, run_trial, with_algorithm, with_dispatch
from planner.loop import StopReason
from planner.mission import load_mission
from planner.mission.schema import StopRules
from planner.world.sensor import SensorModel

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


@pytest.fixture(scope="module")
def paper4():
    return load_mission(MISSIONS / "paper-4-sources.toml")


@pytest.fixture(scope="module")
def small():
    return load_mission(MISSIONS / "small-swarm.toml")


def alone(mission, seed, trials, stop="requirement"):
    return [run_trial(mission, seed, t, stop) for t in trials]


@pytest.fixture(scope="module")
def survey():
    return load_mission(MISSIONS / "survey-4-sources.toml")  # the main job's site: asynchronous


@pytest.mark.parametrize("stop", ["requirement", "mission"])
def test_every_trial_of_a_batch_is_the_trial_flown_alone(paper4, small, survey, stop):
    for mission, count in ((paper4, 6), (small, 6), (survey, 3)):
        assert batchable_mission(mission)
        expected = alone(mission, 7, range(count), stop)
        assert run_batch(mission, 7, list(range(count)), stop) == expected
        # another batch, another order, another size: the same trials
        assert run_batch(mission, 7, [2, 0], stop) == [expected[2], expected[0]]


@pytest.mark.parametrize("dispatch", ["synchronous", "asynchronous"])
def test_a_batch_stops_each_trial_by_the_rule_that_stops_it_alone(paper4, dispatch):
    paper4 = with_dispatch(paper4, dispatch)
    stall = dataclasses.replace(
        paper4, stop=StopRules(rule="stall", stall_generations=4, flight_time_budget_h=5.0)
    )
    budget = dataclasses.replace(paper4, stop=StopRules(flight_time_budget_h=0.006))
    limit = dataclasses.replace(paper4, stop=StopRules(max_generations=6))
    for mission, stop, reason in (
        (stall, "mission", StopReason.STALL),
        (budget, "requirement", StopReason.BUDGET),
        (limit, "requirement", StopReason.MAX_GENERATIONS),
    ):
        batch = run_batch(mission, 2, list(range(5)), stop)
        assert batch == alone(mission, 2, range(5), stop)
        assert reason.value in {r.stop_reason for r in batch}, reason


@pytest.mark.parametrize("dispatch", ["synchronous", "asynchronous"])
def test_a_lane_whose_territories_cover_the_area_leaves_the_batch_as_it_stops_alone(paper4, dispatch):
    paper4 = with_dispatch(paper4, dispatch)
    # one source in a 10 m square and 12 m territories: the first declaration leaves nowhere to fly
    sim = dataclasses.replace(paper4.simulation, sources=paper4.simulation.sources[:1])
    sim = dataclasses.replace(sim, sources=(dataclasses.replace(sim.sources[0], x=5.0, y=5.0),))
    area = dataclasses.replace(paper4.area, x_max=10.0, y_max=10.0)
    algorithm = dataclasses.replace(paper4.algorithm, territory_side=12.0)
    mission = dataclasses.replace(
        paper4,
        area=area,
        swarm=dataclasses.replace(paper4.swarm, start=None),
        simulation=sim,
        algorithm=algorithm,
        stop=StopRules(rule="stall", max_generations=60),
    )
    batch = run_batch(mission, 1, list(range(4)), "mission")
    assert batch == alone(mission, 1, range(4), "mission")
    assert StopReason.AREA_EXHAUSTED.value in {r.stop_reason for r in batch}


def test_asynchronous_trials_of_random_layouts_fly_as_a_batch_as_they_fly_alone():
    layout = with_dispatch(random_layouts(1, 4242)[0], "asynchronous")
    layout = dataclasses.replace(layout, stop=dataclasses.replace(layout.stop, max_generations=25))
    assert batchable_mission(layout)
    assert run_batch(layout, 5, [0, 1, 2], "mission") == alone(layout, 5, range(3), "mission")


def test_sums_in_order_are_numpys_sums():
    rng = np.random.default_rng(3)
    values = rng.random((400, 20)) * 10.0 ** rng.uniform(-3, 3, (400, 20))
    mask = rng.random((400, 20)) < rng.random((400, 1))
    expected = [values[row][mask[row]].sum() for row in range(400)]
    assert sums_in_order(values, mask).tolist() == expected
    assert {int(k) for k in mask.sum(axis=1)} >= {0, 1, 2, 7, 8, 9}  # both of numpy's ways were met


def test_only_the_ideal_world_of_the_default_engine_flies_as_a_batch(paper4):
    noisy = dataclasses.replace(
        paper4,
        simulation=dataclasses.replace(
            paper4.simulation, sensor=SensorModel(kind="noisy", additive_noise=0.01)
        ),
    )
    gps = dataclasses.replace(paper4, flight=dataclasses.replace(paper4.flight, gps_error_m=0.5))
    assert batchable_mission(with_dispatch(paper4, "asynchronous"))
    for other in (
        with_algorithm(paper4, "improved-paper"),
        with_algorithm(paper4, "classical"),
        noisy,
        gps,
        load_mission(MISSIONS / "paper-4-sources-puff.toml"),
    ):
        assert not batchable_mission(other)
    # and what is not batchable is still flown, one trial at a time
    assert run_batch(noisy, 3, [0, 1], "requirement") == alone(noisy, 3, [0, 1])


def engines(mission, seed, count):
    return [build_trial(mission, seed, t)[0] for t in range(count)]


def test_lanes_are_views_of_the_batch_and_keep_their_state_when_retired(paper4):
    lanes = engines(paper4, 0, 3)
    batch = BatchedCSA(lanes)
    for lane in lanes:
        assert np.shares_memory(lane.nest_fitness, batch.nest_fitness)
        assert np.shares_memory(lane.visited, batch.visited)
    goal, exhausted = batch.ask()
    assert goal.shape == (3, paper4.swarm.robots, 2) and not exhausted.any()
    batch.tell(goal, np.zeros(goal.shape[:2]))
    retired = batch.retire(np.array([True, False, True]))
    assert retired == [lanes[1]] and batch.lanes == [lanes[0], lanes[2]]
    assert not np.shares_memory(lanes[1].positions, batch.positions)
    assert np.array_equal(lanes[1].positions, goal[1]) and lanes[1].generation == 0
    assert np.array_equal(batch.positions, goal[[0, 2]])
    assert np.shares_memory(lanes[2].positions, batch.positions)


def test_a_batch_asks_what_lone_engines_ask_generation_by_generation(paper4):
    lone, lanes = engines(paper4, 4, 3), engines(paper4, 4, 3)
    batch = BatchedCSA(lanes)
    plume = build_trial(paper4, 4, 0)[2]
    for _ in range(12):
        goal, _ = batch.ask()
        asked = [engine.ask() for engine in lone]
        assert all(np.array_equal(goal[t], a.positions) for t, a in enumerate(asked))
        readings = plume(goal.reshape(-1, 2)).reshape(goal.shape[:2])
        batch.tell(goal, readings)
        for t, engine in enumerate(lone):
            engine.tell(asked[t].robot_ids, asked[t].positions, readings[t])
            gate = engine.config.extensions.declare_gate * engine.config.gas_threshold
            gated = engine._eligible_fitness()[0] >= gate  # the nests whose sides can be read
            assert np.array_equal(engine.nest_sides[gated], lanes[t].nest_sides[gated])
            assert engine.declared_sources.tolist() == lanes[t].declared_sources.tolist()
    assert any(len(lane.territories) for lane in lanes)  # the declaration step was exercised


def test_a_batch_refuses_lanes_it_cannot_fly_together(paper4):
    a = build_trial(paper4, 0, 0)[0]
    other = make_engine(
        dataclasses.replace(paper4.search_config, n_hat=4), paper4.area, paper4.start, a.robot_ids, a.rng
    )
    with pytest.raises(ValueError, match="same search"):
        BatchedCSA([a, other])
    paper_engine = build_trial(with_algorithm(paper4, "improved-paper"), 0, 0)[0]
    assert not batchable(paper_engine)
    with pytest.raises(ValueError, match="fresh default engine"):
        BatchedCSA([paper_engine])
    batch = BatchedCSA([build_trial(paper4, 0, 1)[0]])
    goal, _ = batch.ask()
    readings = np.zeros(goal.shape[:2])
    readings[0, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        batch.tell(goal, readings)


@pytest.mark.parametrize(
    "change",
    [
        {"local_best": False},
        {"coverage": False},
        {"coverage_detour": False},
        {"peak_sides": 0},
        {"peak_declaration": False},
        {"bridge_reach": None, "flight_cap": None},
    ],
)
@pytest.mark.parametrize("dispatch", ["synchronous", "asynchronous"])
def test_each_extension_switched_off_flies_the_same_in_a_batch(small, change, dispatch):
    cfg = small.algorithm
    algorithm = dataclasses.replace(cfg, extensions=dataclasses.replace(cfg.extensions, **change))
    stop = dataclasses.replace(small.stop, max_generations=60)  # without coverage some never finish
    mission = with_dispatch(dataclasses.replace(small, algorithm=algorithm, stop=stop), dispatch)
    assert batchable_mission(mission)
    assert run_batch(mission, 11, [0, 1, 2], "mission") == alone(mission, 11, range(3), "mission")
