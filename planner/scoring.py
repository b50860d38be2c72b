"""Scoring a search against ground truth: the paper's requirements, strict, for benchmarks only.

Missions in the field have no ground truth; nothing in the engines or the loop imports this.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from planner.engine import ClassicalCSA
from planner.engine.geometry import FloatArray


@dataclass(frozen=True)
class Matching:
    """A one-to-one matching of declared to true sources within a tolerance."""

    errors_m: tuple[float, ...]
    """Distance of each matched declaration to its true source."""
    matched_truth: tuple[int, ...]
    false_declarations: int
    missed_sources: int


def match_sources(declared: FloatArray, truth: FloatArray, tolerance: float) -> Matching:
    """Hungarian matching on distance; pairs farther apart than ``tolerance`` do not count."""
    declared = np.asarray(declared, dtype=float).reshape(-1, 2)
    truth = np.asarray(truth, dtype=float).reshape(-1, 2)
    if len(declared) == 0 or len(truth) == 0:
        return Matching((), (), len(declared), len(truth))
    cost = np.linalg.norm(declared[:, None, :] - truth[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    good = cost[rows, cols] <= tolerance
    errors = tuple(float(e) for e in cost[rows, cols][good])
    matched = tuple(int(c) for c in cols[good])
    return Matching(errors, matched, len(declared) - len(errors), len(truth) - len(errors))


class ImprovedRequirement:
    """Every true source declared once, each within b/2, and nothing else declared."""

    def __init__(self, truth: FloatArray, side: float) -> None:
        self.truth = np.asarray(truth, dtype=float).reshape(-1, 2)
        self.tolerance = side / 2
        self._last: tuple | None = None
        self._met = False

    def __call__(self, engine: ClassicalCSA) -> bool:
        declared = engine.declared_sources
        key = tuple(map(tuple, declared))
        if key != self._last:
            self._last = key
            m = match_sources(declared, self.truth, self.tolerance)
            self._met = (
                len(declared) == len(self.truth) and m.false_declarations == 0 and m.missed_sources == 0
            )
        return self._met


class ClassicalRequirement:
    """N-hat robots inside the b x b square on the largest source and the best within b/2 of it."""

    def __init__(self, largest: FloatArray, side: float, n_hat: int) -> None:
        self.largest = np.asarray(largest, dtype=float)
        self.half = side / 2
        self.n_hat = n_hat

    def __call__(self, engine: ClassicalCSA) -> bool:
        best = engine.best
        if best is None or np.linalg.norm(best[0] - self.largest) > self.half:
            return False
        positions = engine.positions[engine.active]
        inside = (np.abs(positions - self.largest) <= self.half).all(axis=1)
        return int(inside.sum()) >= self.n_hat
