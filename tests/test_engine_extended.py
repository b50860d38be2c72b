"""The default ``improved`` engine (beyond the paper) and the paper-faithful ``improved-paper``."""

import dataclasses
import json
from pathlib import Path
from statistics import median

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.engine import (
    ExtendedCSA,
    ExtensionsConfig,
    ImprovedCSA,
    Rect,
    SearchConfig,
    engine_from_dict,
    make_engine,
)
from planner.engine.extended import cap_flights, neighbourhood_radius, sector_probes, sides_sampled
from planner.engine.territory import Territory
from planner.experiments.montecarlo import build_trial, run_trial, with_algorithm
from planner.experiments.paper import VARIANTS
from planner.fleets.path import straight_path_samples
from planner.loop import run_mission
from planner.mission import load_mission
from planner.mission.schema import StopRules
from planner.world.plume import Plume, PlumeModel, Source
from planner.world.sensor import SensorModel

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
AREA = Rect(0, 50, 0, 50)
PAPER = dict(gas_threshold=0.3, n_hat=5, territory_side=6.0)
OFF = dataclasses.replace(VARIANTS["paper + flight cap"][1], flight_cap=None)
"""Every extension off: the paper's search in the extended engine (the variant without its cap)."""
PLUME = Plume(
    (Source(10, 10, 12.0), Source(23, 45, 7.0), Source(45, 10, 6.0), Source(40, 45, 7.0)), PlumeModel()
)


def engine(name="improved", seed=0, robots=50, **overrides):
    config = SearchConfig(name=name, **{**PAPER, **overrides})
    return make_engine(config, AREA, AREA, list(range(1, robots + 1)), np.random.default_rng(seed))


# What ImprovedCSA gave at commit 3f53eda (before this engine existed), run_trial(mission, 1, t):
# (search time h, generations, samples, declared sources). improved-paper must give it bit for bit.
BEFORE = {
    ("paper-4-sources", 0): (0.12625697726909993, 13, 700, (45.151290530100496, 10.14107469236864)),
    ("paper-4-sources", 2): (0.22321180900798004, 20, 1050, (11.38904147994529, 10.03875334852677)),
    ("paper-far-start", 1): (0.3660666333373344, 39, 2000, (39.72165587130477, 45.366906021007125)),
}


@pytest.mark.parametrize(("mission", "trial"), list(BEFORE))
def test_improved_paper_is_bit_identical_to_the_paper_faithful_engine_before(mission, trial):
    m = with_algorithm(load_mission(MISSIONS / f"{mission}.toml"), "improved-paper")
    r = run_trial(m, 1, trial)
    time_h, generations, samples, first = BEFORE[(mission, trial)]
    assert (r.search_time_h, r.generations, r.samples, r.declared[0]) == (time_h, generations, samples, first)


def test_noisy_sensor_stream_is_unchanged_by_the_path_readings():
    """The fleet reads its path samples from a stream of their own (landfill-methane, noisy sensor)."""
    m = with_algorithm(load_mission(MISSIONS / "landfill-methane.toml"), "improved-paper")
    m = dataclasses.replace(m, stop=dataclasses.replace(m.stop, max_generations=40))
    r = run_trial(m, 1, 0, "mission")
    assert (r.search_time_h, r.samples) == (0.45285796595841715, 1640)
    assert r.declared[0] == (90.00528964252447, 94.9800281763859)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), robots=st.integers(5, 40))
def test_every_extension_off_is_the_paper_faithful_search(seed, robots):
    mission = load_mission(MISSIONS / "paper-4-sources.toml")
    mission = dataclasses.replace(mission, swarm=dataclasses.replace(mission.swarm, robots=robots))
    paper = with_algorithm(mission, "improved-paper")
    off = dataclasses.replace(mission, algorithm=dataclasses.replace(mission.algorithm, extensions=OFF))
    stop = StopRules(flight_time_budget_h=5.0, stall_generations=None, max_generations=25)
    states = []
    for m in (paper, off):
        e, fleet, _ = build_trial(m, seed, 0)
        run_mission(e, fleet, stop)
        data = e.to_dict()
        for key in ("config", "algorithm", "visited", "nest_generation", "nest_sides"):
            data.pop(key, None)
        states.append(json.dumps(data))
    assert type(build_trial(off, seed, 0)[0]) is ExtendedCSA
    assert states[0] == states[1]


def test_names_pick_the_engines():
    assert type(engine("improved-paper")) is ImprovedCSA
    assert type(engine("improved")) is ExtendedCSA


def test_no_flight_is_longer_than_the_cap_before_any_territory():
    e = engine(seed=3, extensions=ExtensionsConfig(flight_cap=2.5))
    t = e.ask()
    e.tell(t.robot_ids, t.positions, PLUME(t.positions))
    checked = 0
    while not e.territories:
        before = e.positions[e.active].copy()
        t = e.ask()
        assert np.linalg.norm(t.positions - before, axis=1).max() <= 2.5 + 1e-9
        e.tell(t.robot_ids, t.positions, PLUME(t.positions))
        checked += 1
    assert checked >= 2


def test_cap_flights_shortens_along_the_line_only_what_is_too_far():
    origins = np.array([[0.0, 0.0], [10.0, 10.0]])
    targets = np.array([[6.0, 8.0], [10.5, 10.0]])
    out = cap_flights(origins, targets, 5.0)
    np.testing.assert_allclose(out, [[3.0, 4.0], [10.5, 10.0]])
    np.testing.assert_array_equal(cap_flights(origins, targets, None), targets)


def test_without_gas_robots_sweep_distinct_unsampled_cells():
    e = engine(seed=1, robots=20, extensions=ExtensionsConfig(flight_cap=None))
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(20))
    nxt = e.ask().positions
    assert len(np.unique(nxt, axis=0)) == 20  # one cell each
    cells = np.floor(nxt / 2.0).astype(int)  # cells of b/3 = 2 m
    assert not e.visited[cells[:, 1], cells[:, 0]].any()  # none of them sampled yet
    # nearest first: on average a robot's cell is closer than a random unsampled cell
    mean_random = np.linalg.norm(t.positions[:, None] - e._cell_centres[None], axis=-1).mean()
    assert np.linalg.norm(nxt - t.positions, axis=1).mean() < mean_random / 3


def test_each_robot_works_the_best_gas_nest_near_itself():
    e = engine(seed=2, robots=20, discovery_rate=0.0, extensions=ExtensionsConfig(flight_cap=None))
    assert e.radius == pytest.approx(neighbourhood_radius(5, 20, 2500.0))
    t = e.ask()
    left = t.positions[:, 0] < 25
    readings = np.zeros(20)
    a, b = np.flatnonzero(left)[0], np.flatnonzero(~left)[0]
    readings[a], readings[b] = 5.0, 1.0  # the weaker gas nest is the best on its side
    positions = t.positions.copy()
    positions[a], positions[b] = (5.0, 25.0), (45.0, 25.0)
    e.tell(t.robot_ids, positions, readings)
    e.radius = 15.0
    nxt = e.ask().positions
    near_a = np.linalg.norm(positions - positions[a], axis=1) <= 15
    near_b = np.linalg.norm(positions - positions[b], axis=1) <= 15
    np.testing.assert_array_equal(nxt[a], positions[a])
    np.testing.assert_array_equal(nxt[b], positions[b])
    assert (np.linalg.norm(nxt[near_b & ~near_a] - positions[b], axis=1) < 12).all()
    assert (np.linalg.norm(nxt[near_a] - positions[a], axis=1) < 12).all()


def test_global_best_variant_sends_everyone_around_one_best():
    e = engine(seed=2, robots=20, discovery_rate=0.0, extensions=ExtensionsConfig(local_best=False))
    assert e.config.extensions.coverage
    t = e.ask()
    readings = np.zeros(20)
    readings[4] = 2.0
    e.tell(t.robot_ids, t.positions, readings)
    nxt = e.ask()
    # capped at 4 m, every robot closes on the one best
    before = np.linalg.norm(t.positions - t.positions[4], axis=1)
    after = np.linalg.norm(nxt.positions - t.positions[4], axis=1)
    assert (after[before > 8] < before[before > 8]).all()


def test_path_readings_improve_nests_and_cover_cells():
    e = engine(seed=0, robots=3, extensions=ExtensionsConfig(path_readings=True, coverage_cell=3.0))
    t = e.ask()
    e.tell(t.robot_ids, [[1.0, 1.0], [25.0, 25.0], [49.0, 49.0]], [0.0, 0.5, 0.0])
    e.observe_path(
        [1, 1, 2, 3], [[10.0, 10.0], [11.0, 10.0], [20.0, 20.0], [40.0, 40.0]], [0.2, 0.9, 0.1, np.nan]
    )
    np.testing.assert_array_equal(e.nest_positions[0], [11.0, 10.0])  # its best sample on the way
    assert e.nest_fitness[0] == 0.9
    np.testing.assert_array_equal(e.nest_positions[1], [25.0, 25.0])  # a worse sample does not replace
    assert e.nest_fitness[2] == 0.0  # a NaN reading is not a sample
    assert e.visited[3, 3] and e.visited[6, 6] and not e.visited[13, 13]
    paper = engine("improved-paper", seed=0, robots=3)
    t = paper.ask()
    paper.tell(t.robot_ids, t.positions, [0.0, 0.0, 0.0])
    paper.observe_path([1], [[10.0, 10.0]], [5.0])
    assert paper.nest_fitness.max() == 0.0  # the paper's search ignores them


def territories_after(e, positions, readings):
    """Deploy with no gas, then tell one generation at ``positions``: the territories declared."""
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(len(t.robot_ids)))
    e.ask()
    e.tell(t.robot_ids, positions, readings)
    return e.territories


def test_a_pair_does_not_declare_three_do():
    pair = [[20.0, 20.0], [21.0, 20.0], [40.0, 40.0]]
    for min_group, declared in ((3, 0), (2, 1)):
        ext = ExtensionsConfig(min_group=min_group, peak_declaration=False)
        e = engine(seed=0, robots=3, n_hat=2, extensions=ext)
        assert len(territories_after(e, pair, [1.0, 0.8, 0.0])) == declared
    three = [[20.0, 20.0], [21.0, 20.0], [20.0, 21.0]]
    e = engine(seed=0, robots=3, n_hat=2, extensions=ExtensionsConfig(peak_declaration=False))
    assert len(territories_after(e, three, [1.0, 0.8, 0.5])) == 1


def test_peak_declaration_waits_a_generation_and_declares_at_the_best_nest():
    e = engine(
        seed=0,
        robots=5,
        n_hat=3,
        discovery_rate=0.0,
        extensions=ExtensionsConfig(peak_declaration=True, peak_age=1, peak_sides=0, path_readings=True),
    )
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(5))
    group = np.array([[20.0, 20.0], [21.0, 20.0], [20.0, 21.0], [45.0, 45.0], [5.0, 45.0]])
    e.ask()
    e.tell(t.robot_ids, group, [1.0, 0.8, 0.5, 0.0, 0.0])
    assert e.territories == []  # the best nest is new this generation
    e.observe_path([2], [[21.5, 20.5]], [2.0])  # a better reading on the way, inside the square
    e.ask()
    e.tell(t.robot_ids, group, [1.0, 0.8, 0.5, 0.0, 0.0])
    assert [t.source for t in e.territories] == [(21.5, 20.5)]


SURROUNDED = np.array([[20.0, 20.0], [21.0, 20.0], [20.0, 21.0], [19.0, 19.0], [21.0, 19.0]])
"""A best nest at (20, 20) with a lower reading in each quadrant around it (readings below)."""
AROUND = [1.0, 0.8, 0.5, 0.4, 0.3]


def declarations_per_generation(e, positions, readings, generations):
    t = e.ask()
    e.tell(t.robot_ids, t.positions, np.zeros(len(t.robot_ids)))
    return continue_declaring(e, positions, readings, generations)


def test_the_default_declares_once_the_best_nest_has_stood_for_peak_age_generations():
    e = engine(seed=0, robots=5, n_hat=3, discovery_rate=0.0)
    assert e.config.extensions.peak_declaration and e.config.extensions.peak_age == 3
    declared = declarations_per_generation(e, SURROUNDED, AROUND, 4)
    assert declared == [0, 0, 0, 1]  # the nest is set in the first of these, then stands 3 generations
    assert [t.source for t in e.territories] == [(20.0, 20.0)]


def test_a_best_nest_sampled_on_three_sides_only_is_not_declared_however_long_it_stands():
    """peak_sides: the side with no lower reading may be where the gas rises (a plume's flank)."""
    e = engine(seed=0, robots=5, n_hat=3, discovery_rate=0.0)
    assert e.config.extensions.peak_sides == 4
    flank = SURROUNDED.copy()
    flank[4] = [19.0, 21.0]  # quadrant (+x, -y) is never sampled
    assert declarations_per_generation(e, flank, AROUND, 12) == [0] * 12
    assert continue_declaring(e, SURROUNDED, AROUND, 1) == [1]  # one lower reading there
    assert [t.source for t in e.territories] == [(20.0, 20.0)]


def test_a_higher_reading_elsewhere_starts_the_sides_of_the_new_best_afresh():
    e = engine(seed=0, robots=5, n_hat=3, discovery_rate=0.0)
    declarations_per_generation(e, SURROUNDED, AROUND, 2)
    moved = SURROUNDED.copy()
    moved[1] = [21.5, 20.0]
    higher = [1.0, 1.5, 0.5, 0.4, 0.3]  # robot 2's reading there beats the best
    e.ask()
    e.tell(e.active_ids, moved, higher)
    assert e.territories == [] and int(e.nest_sides[1]).bit_count() == 2  # nothing east of it yet
    east = moved.copy()
    east[2], east[4] = [22.5, 21.0], [22.5, 19.0]
    assert continue_declaring(e, east, higher, 3) == [0, 0, 1]
    assert [t.source for t in e.territories] == [(21.5, 20.0)]


def continue_declaring(e, positions, readings, generations):
    declared = []
    for _ in range(generations):
        e.ask()
        e.tell(e.active_ids, positions, readings)
        declared.append(len(e.territories))
    return declared


def test_sides_outside_the_area_count_as_sampled():
    """A peak at the area's edge has no side to sample beyond it; it declares with the others."""
    e = engine(seed=0, robots=5, n_hat=3, discovery_rate=0.0)
    edge = np.array([[0.0, 20.0], [1.0, 20.0], [0.5, 21.0], [0.5, 19.0], [1.0, 19.0]])
    assert declarations_per_generation(e, edge, AROUND, 4) == [0, 0, 0, 1]


def test_sides_sampled_marks_the_sector_of_each_lower_reading_within_the_square():
    nests = np.array([[0.0, 0.0], [10.0, 10.0]])
    fitness = np.array([1.0, 1.0])
    points = np.array([[1.0, 0.1], [-1.0, 0.1], [-1.0, -0.1], [1.0, -0.1], [2.0, 2.0], [0.0, 0.0]])
    values = np.array([0.5, 0.5, 0.5, 2.0, 0.1, 0.1])
    masks = sides_sampled(nests, fitness, points, values, half=1.5, sides=4)
    # (1, 0.1) -> sector 2, (-1, 0.1) -> 3, (-1, -0.1) -> 0; (1, -0.1) is higher; (2, 2) is
    # outside the square; (0, 0) is the nest itself
    assert masks.tolist() == [0b1101, 0]
    assert sides_sampled(nests, fitness, points, values, half=1.5, sides=0).tolist() == [0, 0]


def test_sector_probes_lie_in_their_own_sector_within_half():
    probes = sector_probes(np.array([5.0, 5.0]), 3.0, 6)
    assert probes.shape == (6, 6, 2)
    for sector in range(6):
        mask = sides_sampled(np.array([[5.0, 5.0]]), np.array([1.0]), probes[sector], np.zeros(6), 3.0, 6)
        assert mask.tolist() == [1 << sector]


def test_a_group_between_two_far_territories_does_not_merge_them():
    """bridge_reach: a chain square on the low gas between two sources keeps them two declarations."""
    declared = {}
    for reach in (None, 1.5):
        ext = ExtensionsConfig(peak_declaration=False, bridge_reach=reach)
        e = engine(seed=0, robots=9, n_hat=3, discovery_rate=0.0, extensions=ext)
        t = e.ask()
        e.tell(t.robot_ids, t.positions, np.zeros(9))
        far = [[45.0, 45.0]] * 3
        sources = [[10.0, 10.0], [10.5, 10.0], [10.0, 10.5], [21.0, 10.0], [21.5, 10.0], [21.0, 10.5]]
        e.ask()
        e.tell(t.robot_ids, sources + far, [5.0, 4.0, 4.0, 6.0, 5.0, 5.0, 0.0, 0.0, 0.0])
        assert len(e.territories) == 2
        bridge = [[15.6, 10.0], [15.6, 10.5], [15.9, 10.0]]  # overlaps both squares, on low gas
        e.ask()
        e.tell(t.robot_ids, far + bridge + far, [0.0] * 3 + [0.4, 0.35, 0.35] + [0.0] * 3)
        declared[reach] = sorted(e.declared_sources.tolist())
    assert declared[None] == [[21.0, 10.0]]  # the paper's (10): one declaration for two sources
    assert declared[1.5] == [[10.0, 10.0], [21.0, 10.0]]


def test_state_with_coverage_and_nest_ages_round_trips():
    e = engine(seed=5)
    fleet_plume = PLUME
    for _ in range(6):
        t = e.ask()
        e.tell(t.robot_ids, t.positions, fleet_plume(t.positions))
    restored = engine_from_dict(json.loads(json.dumps(e.to_dict())))
    assert type(restored) is ExtendedCSA and restored.config == e.config
    np.testing.assert_array_equal(restored.visited, e.visited)
    np.testing.assert_array_equal(restored.nest_generation, e.nest_generation)


def test_straight_path_samples_every_spacing_metres_without_the_end_point():
    origins = np.array([[0.0, 0.0], [5.0, 5.0], [1.0, 1.0]])
    goals = np.array([[1.0, 0.0], [5.0, 5.0], [1.0, 1.6]])
    path = straight_path_samples(
        (7, 8, 9), origins, goals, PLUME, SensorModel(), np.random.default_rng(0), 0.25
    )
    assert path.robot_ids == (7, 7, 7, 9, 9)
    np.testing.assert_allclose(path.positions, [[0.25, 0], [0.5, 0], [0.75, 0], [1, 1.25], [1, 1.5]])
    np.testing.assert_array_equal(path.readings, PLUME(path.positions))


def test_the_loop_feeds_the_path_readings_to_the_engine():
    m = load_mission(MISSIONS / "paper-4-sources.toml")
    stop = StopRules(flight_time_budget_h=5.0, stall_generations=None, max_generations=3)
    counts = {}
    for path_readings in (True, False):
        ext = ExtensionsConfig(path_readings=path_readings)
        mm = dataclasses.replace(m, algorithm=dataclasses.replace(m.algorithm, extensions=ext))
        e, fleet, _ = build_trial(mm, 1, 0)
        run_mission(e, fleet, stop)
        counts[path_readings] = e.samples
    assert counts[False] == 4 * 50  # the deployment and three generations, one reading each
    assert counts[True] > counts[False]


def test_default_meets_the_target_on_paper_4_sources_in_a_few_trials():
    """Issue 6's target, on 20 trials (benchmarks/beyond_paper.py measures 100 per scenario)."""
    m = load_mission(MISSIONS / "paper-4-sources.toml")
    assert m.algorithm.name == "improved"
    results = [run_trial(m, 7, t) for t in range(20)]
    assert sum(r.success for r in results) >= 19
    assert median(r.search_time_h for r in results if r.success) <= 0.1


def test_a_mission_sets_the_extensions_and_rejects_unknown_ones(tmp_path):
    text = (MISSIONS / "paper-4-sources.toml").read_text()
    good = text.replace("[stop]", "[algorithm.extensions]\nflight_cap = 6.0\ncoverage = false\n\n[stop]")
    (tmp_path / "good.toml").write_text(good)
    ext = load_mission(tmp_path / "good.toml").algorithm.extensions
    assert (ext.flight_cap, ext.coverage, ext.local_best) == (6.0, False, True)
    (tmp_path / "bad.toml").write_text(good.replace("coverage = false", "covrage = false"))
    with pytest.raises(Exception, match="covrage"):
        load_mission(tmp_path / "bad.toml")


def test_the_declaration_gate_asks_for_a_multiple_of_the_threshold():
    group = [[20.0, 20.0], [21.0, 20.0], [20.0, 21.0]]
    for gate, declared in ((1.0, 1), (2.0, 0)):
        ext = ExtensionsConfig(declare_gate=gate, peak_declaration=False)
        e = engine(seed=0, robots=3, n_hat=3, extensions=ext)
        assert len(territories_after(e, group, [0.5, 0.4, 0.3])) == declared  # gas, below 2 x 0.3


def test_only_an_engine_that_reads_along_the_way_asks_for_path_readings() -> None:
    assert engine("improved", extensions=ExtensionsConfig(path_readings=True)).ask().wants_path_readings
    for name in ("classical", "improved-paper", "gso", "spso", "improved"):  # the default reads none
        assert not engine(name).ask().wants_path_readings


def test_a_position_far_outside_covers_the_nearest_edge_cell_and_one_not_finite_none() -> None:
    e = engine(robots=3)
    t = e.ask()
    e.tell(t.robot_ids, [[1e300, 1e300], [np.nan, np.nan], [-np.inf, 5.0]], [0.0, 0.0, 0.0])
    assert e.visited.sum() == 1 and e.visited[-1, -1]


def test_a_cell_behind_a_territory_is_reached_round_it_not_given_up():
    """The last unsampled cell lies east of a territory, the robot west of it, and no free point
    within one flight gets nearer along the free cells (b = 12 m, 3 m apart, 4 m flights): the
    robot goes round one cell at a time, never into the territory, and samples the cell itself.
    Before, the cell was given up unsampled, and the evidence rule took it as covered: on layout 7
    of seed 2718 that stopped missions with a source in such a cell never read."""
    e = engine(seed=0, robots=1, n_hat=1, discovery_rate=0.0, territory_side=12.0)
    t = e.ask()
    e.tell(t.robot_ids, [[16.0, 25.0]], [0.0])
    e.territories = [Territory(squares=((25.0, 25.0),), readings=(5.0,), generation=1)]
    e._rebuild_geometry()
    e.visited[:] = True
    behind = (np.array([38.0, 25.0]) - AREA.lower) // e._cell
    row, col = int(behind[1]), int(behind[0])
    e.visited[row, col] = False
    told = []
    for _ in range(20):
        t = e.ask()
        told.append(t.positions[0].copy())
        e.tell(t.robot_ids, t.positions, [0.0])
        if e.visited[row, col]:
            break
    told = np.array(told)
    assert e.visited[row, col]
    assert e._cell_index(told[-1:])[0] == row * e._shape[1] + col  # sampled there, not given up
    assert not e.in_territory(told).any()


def _walled_engine(height: float):
    """A 36 m wide area with one 12 m territory across its middle (x 12-24, y 0-12)."""
    area = Rect(0.0, 36.0, 0.0, height)
    config = SearchConfig(gas_threshold=0.3, n_hat=2, territory_side=12.0)
    e = make_engine(config, area, area, [1, 2], np.random.default_rng(0))
    e.territories = [Territory(((18.0, 6.0),), (1.0,), 1)]
    e._rebuild_geometry()
    return e


def test_a_coverage_flight_into_a_territory_goes_round_it():
    e = _walled_engine(height=30.0)
    origin, goal = np.array([[10.0, 6.0]]), np.array([[30.0, 6.0]])
    capped = cap_flights(origin, goal, e.config.extensions.flight_cap)  # ends at x = 14, inside
    out = e._detour(origin, goal, capped)
    assert not e.in_territory(out).any()
    assert np.linalg.norm(out - origin) <= e.config.extensions.flight_cap + 1e-9
    assert out[0, 1] > 6.0  # up, round the top of the territory: the bottom is the boundary
    row, col = divmod(int(e._cell_index(goal)[0]), e._shape[1])
    assert not e.visited[row, col]


def test_a_cell_no_free_path_leads_to_is_given_up():
    e = _walled_engine(height=12.0)  # the territory spans the whole height: the right side is cut off
    origin, goal = np.array([[10.0, 6.0]]), np.array([[30.0, 6.0]])
    capped = cap_flights(origin, goal, e.config.extensions.flight_cap)
    out = e._detour(origin, goal, capped)
    np.testing.assert_array_equal(out, capped)  # left to the expulsion
    row, col = divmod(int(e._cell_index(goal)[0]), e._shape[1])
    assert e.visited[row, col]
