"""Trials run in batches (chunks of trials per process call) give the same per-trial results, and
the per-generation shortcuts (caches, cheaper numerics) leave every number as it was.

The pinned figures below are those of the engine before the shortcuts (main at 4ecde45): every
figure in docs/ is computed from such trials, so a change that moves one bit fails here.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planner.engine.extended import free_cell_graph
from planner.engine.geometry import distances, sqrt_bound
from planner.evidence import EIGHT_NEIGHBOURS, unexplained_cells
from planner.experiments.montecarlo import run_cells, run_trial, with_algorithm
from planner.mission import load_mission


@pytest.fixture
def paper4(paper4_path):
    return load_mission(paper4_path)


def test_a_trial_does_not_depend_on_its_batch_or_the_processes(paper4):
    alone = [run_trial(paper4, 3, t) for t in range(5)]
    for jobs, chunk in ((1, 1), (1, 2), (1, 5), (2, 2), (2, 3)):
        batched = run_cells({"p4": paper4}, 5, seed=3, jobs=jobs, chunk=chunk)["p4"]
        assert batched == alone, (jobs, chunk)


def test_trial_t_of_seed_s_is_the_same_trial_in_a_longer_run(paper4):
    short = run_cells({0: paper4}, 2, seed=1, chunk=2)[0]
    longer = run_cells({0: paper4}, 4, seed=1, chunk=3)[0]
    assert longer[:2] == short


PINNED = {
    # (engine, dispatch, stop mode): trial 0 of seed 1 on paper-4-sources, as main computed it
    ("improved", "synchronous", "requirement"): (0.04393407272476597, 38, 5690.5306245869, 1950),
    # (the coverage detour's fix of session 11, 5f7d9d3, changed this one: a cell it used to give up)
    ("improved", "asynchronous", "mission"): (0.04150766560188726, 39, 5376.569278646703, 2038),
    ("improved-paper", "synchronous", "requirement"): (0.12625697726909993, 13, 8247.7131553674, 700),
}


@pytest.mark.parametrize(("algorithm", "dispatch", "stop"), list(PINNED))
def test_trials_are_bit_identical_to_the_engine_before_the_shortcuts(paper4, algorithm, dispatch, stop):
    mission = with_algorithm(paper4, algorithm)
    mission = dataclasses.replace(
        mission, algorithm=dataclasses.replace(mission.algorithm, dispatch=dispatch)
    )
    r = run_trial(mission, 1, 0, stop)
    assert (r.search_time_h, r.generations, r.distance_m, r.samples) == PINNED[(algorithm, dispatch, stop)]


def test_the_default_engines_declarations_are_bit_identical_to_before(paper4):
    r = run_trial(paper4, 1, 1)
    assert r.declared == (
        (39.92985649529524, 44.867573352408435),
        (45.151557833613545, 10.10143894516148),
        (10.03097198080512, 9.959045784546333),
        (22.859811973065572, 44.891829807326594),
    )
    assert r.territory_fraction == 0.08280477698482613


def _undirected_graph(shape: tuple[int, int], free: np.ndarray, cell: float) -> csr_matrix:
    """The free cells' graph as it was built before: each edge once, walked both ways by dijkstra."""
    rows, cols = shape
    ok = free.reshape(shape)
    ys, xs = np.nonzero(ok)
    heads, tails, lengths = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y2, x2 = ys + dy, xs + dx
        valid = (y2 < rows) & (x2 >= 0) & (x2 < cols)
        valid[valid] = ok[y2[valid], x2[valid]]
        heads.append(ys[valid] * cols + xs[valid])
        tails.append(y2[valid] * cols + x2[valid])
        lengths.append(np.full(int(valid.sum()), cell * np.hypot(dx, dy)))
    n = rows * cols
    return csr_matrix((np.concatenate(lengths), (np.concatenate(heads), np.concatenate(tails))), shape=(n, n))


@pytest.mark.parametrize("shape", [(25, 25), (6, 11), (1, 5)])
def test_free_path_lengths_are_the_numbers_of_the_undirected_graph(shape):
    rng = np.random.default_rng(7)
    for share in (0.6, 0.9, 1.0):
        free = rng.random(shape[0] * shape[1]) < share
        cells = np.arange(shape[0] * shape[1])
        want = dijkstra(_undirected_graph(shape, free, 2.0), directed=False, indices=cells)
        got = dijkstra(free_cell_graph(shape, free, 2.0), directed=True, indices=cells)
        np.testing.assert_array_equal(got, want)


def test_unexplained_cells_count_as_the_ndimage_measurement_did():
    rng = np.random.default_rng(3)
    for _ in range(50):
        peak = np.where(rng.random((12, 9)) < 0.7, rng.random((12, 9)), -np.inf)
        owned = rng.random((12, 9)) < 0.15
        gas = ~owned & (peak >= 0.5)
        labels, count = ndimage.label(gas | owned, structure=EIGHT_NEIGHBOURS)
        index = np.arange(1, count + 1)
        inside = ndimage.maximum(np.where(owned, peak, -np.inf), labels, index)
        outside = ndimage.maximum(np.where(gas, peak, -np.inf), labels, index)
        explained = index[np.isfinite(inside) & (outside <= inside)]
        want = int((gas & ~np.isin(labels, explained)).sum())
        assert unexplained_cells(labels, count, owned, gas, peak) == want


def test_distances_are_numpys_norm_bit_for_bit():
    rng = np.random.default_rng(5)
    a, b = rng.normal(0, 30, (17, 2)), rng.normal(0, 30, (40, 2))
    want = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    np.testing.assert_array_equal(distances(a, b), want)


@pytest.mark.parametrize("radius", [-1.0, 0.0, 1e-300, 0.7, 2.0, 9.15931, 1e150, np.inf])
def test_a_squared_distance_under_sqrt_bound_is_a_distance_under_the_radius(radius):
    bound = sqrt_bound(radius)
    around = np.array([bound, np.nextafter(bound, np.inf), np.nextafter(bound, -np.inf)])
    rng = np.random.default_rng(11)
    values = np.abs(np.r_[0.0, around, radius * radius * rng.uniform(0.999, 1.001, 2000)])
    np.testing.assert_array_equal(values <= bound, np.sqrt(values) <= radius)
    if np.isfinite(radius) and radius >= 0:  # the largest such value
        assert np.sqrt(bound) <= radius < np.sqrt(np.nextafter(bound, np.inf))
