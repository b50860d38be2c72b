import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.engine.geometry import Rect, in_squares
from planner.engine.territory import (
    AreaExhausted,
    Territory,
    expel,
    find_groups,
    free_fallback_points,
    merge_near,
    merge_territory,
)

AREA = Rect(0, 50, 0, 50)


def test_group_needs_n_hat_robots_inside_the_b_square():
    cluster = np.array([[10, 10], [12.9, 12.9], [7.1, 7.1], [10, 12], [11, 8]], dtype=float)
    far = np.array([[40, 40], [30, 5]], dtype=float)
    positions = np.vstack([cluster, far])
    readings = np.array([5, 1, 1, 1, 1, 0, 0], dtype=float)
    groups = find_groups(positions, readings, n_hat=5, side=6.0)
    assert [sorted(g.tolist()) for g in groups] == [[0, 1, 2, 3, 4]]
    assert find_groups(positions[1:], readings[1:], n_hat=5, side=6.0) == []


def test_square_is_a_square_not_a_circle():
    # (2.9, 2.9) is 4.1 m away but inside the 6 x 6 square around the origin
    positions = np.array([[0, 0], [2.9, 2.9], [-2.9, 2.9], [2.9, -2.9], [-2.9, -2.9]], dtype=float)
    assert len(find_groups(positions, np.array([9.0, 1, 1, 1, 1]), 5, 6.0)) == 1
    positions[1] = [3.1, 0.0]
    assert find_groups(positions, np.array([9.0, 1, 1, 1, 1]), 5, 6.0) == []


def test_robot_joins_at_most_one_group():
    positions = np.array([[0, 0]] * 5 + [[2, 0]] * 5, dtype=float)
    readings = np.arange(10, dtype=float)
    groups = find_groups(positions, readings, 5, 6.0)
    members = np.concatenate(groups)
    assert len(members) == len(set(members.tolist()))


def test_overlapping_territories_merge_into_one_union_with_the_best_point():
    a = Territory(((10.0, 10.0),), (5.0,), 1)
    b = Territory(((30.0, 30.0),), (2.0,), 1)
    c = Territory(((14.0, 12.0),), (9.0,), 2)  # overlaps a (|dx| = 4 < 6)
    merged = merge_territory(merge_territory([a, b], c, 6.0), Territory(((45.0, 45.0),), (1.0,), 3), 6.0)
    assert len(merged) == 3
    union = next(t for t in merged if len(t.squares) == 2)
    assert union.source == (14.0, 12.0) and union.source_reading == 9.0 and union.generation == 1


def test_a_bridge_merges_two_territories_transitively():
    a = Territory(((10.0, 10.0),), (5.0,), 1)
    b = Territory(((20.0, 10.0),), (6.0,), 1)
    bridge = Territory(((15.0, 10.0),), (1.0,), 2)
    merged = merge_territory([a, b], bridge, 6.0)
    assert len(merged) == 1 and len(merged[0].squares) == 3 and merged[0].source == (20.0, 10.0)


def test_touching_squares_do_not_merge():
    a = Territory(((10.0, 10.0),), (5.0,), 1)
    assert len(merge_territory([a], Territory(((16.0, 10.0),), (1.0,), 1), 6.0)) == 2


def test_territory_round_trips_through_dict():
    t = Territory(((1.0, 2.0), (3.0, 4.0)), (0.5, 0.7), 4)
    assert Territory.from_dict(t.to_dict()) == t


def test_a_bridge_between_far_sources_joins_only_the_nearer_territory():
    a = Territory(((10.0, 10.0),), (5.0,), 1)
    b = Territory(((21.0, 10.0),), (6.0,), 1)  # sources 11 m apart: more than 1.5 b
    bridge = Territory(((15.6, 10.0),), (1.0,), 2)  # overlaps both, nearer to b
    merged = merge_near([a, b], bridge, 6.0, reach=9.0)
    assert sorted(t.source for t in merged) == [(10.0, 10.0), (21.0, 10.0)]
    assert next(t for t in merged if t.source == (21.0, 10.0)).squares == ((21.0, 10.0), (15.6, 10.0))
    assert len(merge_near([a, b], bridge, 6.0, reach=12.0)) == 1  # near enough: (10) as in the paper


centres_strategy = st.lists(st.tuples(st.floats(0, 50), st.floats(0, 50)), min_size=1, max_size=12).map(
    lambda c: np.array(c, dtype=float)
)


@settings(max_examples=150, deadline=None)
@given(
    centres=centres_strategy,
    targets=st.lists(st.tuples(st.floats(0, 50), st.floats(0, 50)), min_size=1, max_size=30),
    seed=st.integers(0, 2**32 - 1),
    retries=st.integers(1, 20),
    step=st.floats(0.01, 30.0),
)
def test_expulsion_terminates_inside_the_area_and_outside_every_territory(
    centres, targets, seed, retries, step
):
    targets = np.array(targets, dtype=float)
    moved, expelled = expel(targets, centres, 6.0, AREA, np.random.default_rng(seed), step, retries, 1.5)
    assert AREA.contains(moved).all()
    assert not in_squares(moved, centres, 3.0).any()
    np.testing.assert_array_equal(moved[~expelled], targets[~expelled])
    assert (expelled == in_squares(targets, centres, 3.0)).all()


def test_fallback_is_used_when_every_flight_lands_inside():
    centres = np.array([[25.0, 25.0]])
    targets = np.array([[25.0, 25.0]])
    moved, _ = expel(targets, centres, 6.0, AREA, np.random.default_rng(0), 1e-6, 1, 1.5)
    assert not in_squares(moved, centres, 3.0).any()
    assert np.abs(moved - 25.0).max() == pytest.approx(3.0, abs=1e-3)  # the nearest free point


def test_fully_covered_area_is_reported():
    small = Rect(0, 4, 0, 4)
    centres = np.array([[2.0, 2.0]])
    fallback = free_fallback_points(small, centres, 6.0)
    assert len(fallback) == 0
    with pytest.raises(AreaExhausted):
        expel(np.array([[2.0, 2.0]]), centres, 6.0, small, np.random.default_rng(0), 1e-6, 2, 1.5)


def test_union_area_is_exact():
    from planner.engine.geometry import union_area

    # two 6 x 6 squares overlapping in a 2 x 6 strip, one half outside the area
    centres = np.array([[10.0, 10.0], [14.0, 10.0], [0.0, 25.0]])
    assert union_area(centres, 3.0, AREA) == pytest.approx(36 + 36 - 12 + 18)
    assert union_area(np.empty((0, 2)), 3.0, AREA) == 0.0
