"""Readings along straight flights for the ideal in-process world (until the sensor work fills ``path``).

A vehicle sampling at ``rate_hz`` while flying at ``speed`` takes a reading every
``speed / rate_hz`` metres; this puts those points on each straight segment (the end point
excluded: that reading is the report's own) and reads the plume there.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planner.engine.geometry import FloatArray
from planner.fleets.base import PathSamples
from planner.world.sensor import SensorModel


def straight_path_samples(
    robot_ids: tuple[int, ...],
    origins: FloatArray,
    goals: FloatArray,
    field: Callable[[FloatArray], FloatArray],
    sensor: SensorModel,
    rng: np.random.Generator,
    spacing: float,
) -> PathSamples:
    """Points every ``spacing`` metres from each origin toward its goal, read through ``sensor``."""
    lengths = np.sqrt(((goals - origins) ** 2).sum(axis=1))
    counts = np.ceil(lengths / spacing).astype(int) - 1  # interior points only
    counts = np.maximum(counts, 0)
    owner = np.repeat(np.arange(len(origins)), counts)
    if len(owner) == 0:
        return PathSamples((), np.empty((0, 2)), np.empty(0))
    first = np.cumsum(counts) - counts
    step = np.arange(len(owner)) - np.repeat(first, counts) + 1
    fraction = step * spacing / lengths[owner]
    points = origins[owner] + fraction[:, None] * (goals[owner] - origins[owner])
    ids = tuple(np.asarray(robot_ids)[owner].tolist())
    return PathSamples(ids, points, sensor.read(field(points), rng))
