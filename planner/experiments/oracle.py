"""The physical limit beside every search time: an oracle that knows where the sources are.

It sends N-hat robots straight to each source from the trial's own start positions, choosing
which robot goes where so that the longest flight is as short as possible (a bottleneck
assignment), and needs ``longest flight / speed``. No search can declare every source (N-hat
robots at each) faster from the same start, up to the slack of the declaration rule itself
(a group may stand up to b/2 from its brightest member, which may stand b/2 from the source).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from planner.engine.geometry import FloatArray
from planner.experiments.montecarlo import trial_streams
from planner.mission.schema import Mission


def bottleneck_assignment(cost: FloatArray) -> tuple[float, np.ndarray, np.ndarray]:
    """Assign every column to a distinct row minimising the largest cost used.

    Binary search over the sorted distinct costs; a threshold is feasible when a matching that
    uses only entries at or below it covers every column (checked with linear_sum_assignment
    on the 0/1 matrix of entries above it). Returns (bottleneck, rows, cols).
    """
    cost = np.asarray(cost, dtype=float)
    rows_n, cols_n = cost.shape
    if cols_n == 0:
        return 0.0, np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    if cols_n > rows_n:
        raise ValueError(f"{cols_n} slots cannot be filled by {rows_n} robots")
    values = np.unique(cost)
    low, high = 0, len(values) - 1
    best: tuple[np.ndarray, np.ndarray] | None = None
    while low <= high:
        mid = (low + high) // 2
        over = (cost > values[mid]).astype(float)
        rows, cols = linear_sum_assignment(over)
        if over[rows, cols].sum() == 0:
            best, high = (rows, cols), mid - 1
        else:
            low = mid + 1
    assert best is not None  # the largest value is always feasible
    rows, cols = best
    return float(cost[rows, cols].max()), rows, cols


def oracle_time_s(start: FloatArray, sources: FloatArray, n_hat: int, speed: float) -> float:
    """Seconds for N-hat robots per source to fly straight there from ``start``, bottleneck-assigned."""
    start = np.asarray(start, dtype=float).reshape(-1, 2)
    slots = np.repeat(np.asarray(sources, dtype=float).reshape(-1, 2), n_hat, axis=0)
    cost = np.linalg.norm(start[:, None, :] - slots[None, :, :], axis=-1)
    longest, _, _ = bottleneck_assignment(cost)
    return longest / speed


def trial_start(mission: Mission, seed: int, trial: int) -> FloatArray:
    """The start positions trial ``trial`` of ``seed`` deploys to: the engine's first draws."""
    engine_rng, _ = trial_streams(seed, trial)
    return mission.start.uniform(engine_rng, mission.swarm.robots)


def oracle_times_h(mission: Mission, trials: int, seed: int) -> list[float]:
    """The oracle's time for each trial's start positions, hours."""
    if mission.simulation is None:
        raise ValueError("the oracle needs the mission's simulated sources")
    sources = np.array([[s.x, s.y] for s in mission.simulation.sources])
    return [
        oracle_time_s(trial_start(mission, seed, t), sources, mission.algorithm.n_hat, mission.swarm.speed)
        / 3600.0
        for t in range(trials)
    ]
