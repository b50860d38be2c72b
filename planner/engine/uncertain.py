"""Declaring sources when the reported positions are uncertain (GPS error): pure functions.

With a GPS error of sigma per axis every reading is reported sigma * sqrt(pi / 2) away from where its
gas was read on average (1.25 m at 1 m), whatever robot takes it, so a territory declared on the one
best reading inherits all of it. Two things cut it down (docs/results.md, "Field realism"): the
declared point is the reading-weighted mean of the best few readings of different robots near the
peak (their errors are independent, so the mean's shrinks), and a group declares only once a peak
estimate has been found within the navigation uncertainty of the same place for several generations
in a row (so the group has climbed to the peak instead of declaring on its way up).
"""

from __future__ import annotations

import numpy as np

from planner.engine.geometry import FloatArray


def weighted_peak(
    points: FloatArray, values: FloatArray, centre: FloatArray, reach: float, count: int
) -> FloatArray:
    """Reading-weighted mean of the ``count`` best distinct readings within ``reach`` of ``centre``.

    ``reach`` is a Chebyshev distance (the half side of a square, as a territory's).

    ``centre`` itself is returned when nothing valid lies within reach.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    values = np.asarray(values, dtype=float).reshape(-1)
    valid = np.isfinite(values) & np.isfinite(points).all(axis=1)
    points, values = points[valid], values[valid]
    points, first = np.unique(points, axis=0, return_index=True)  # a nest and its own reading once
    values = values[first]
    near = np.abs(points - centre).max(axis=1) <= reach
    points, values = points[near], values[near]
    if len(values) == 0:
        return np.asarray(centre, dtype=float).copy()
    best = np.argsort(-values, kind="stable")[:count]
    weights = np.maximum(values[best], 0.0)
    if weights.sum() <= 0:
        return points[best].mean(axis=0)
    return (points[best] * weights[:, None]).sum(axis=0) / weights.sum()


def confirmations(previous: FloatArray, counts: FloatArray, point: FloatArray, distance: float) -> int:
    """How many generations in a row a peak estimate has been within ``distance`` of ``point``.

    ``previous`` are the last generation's estimates and ``counts`` their own runs; the result is
    one more than the longest run among those within ``distance``, or 1.
    """
    previous = np.asarray(previous, dtype=float).reshape(-1, 2)
    counts = np.asarray(counts, dtype=np.int64).reshape(-1)
    if len(previous) == 0:
        return 1
    close = np.linalg.norm(previous - np.asarray(point, dtype=float), axis=1) <= distance
    return 1 + int(counts[close].max()) if close.any() else 1
