"""What the engine is told per nest: one number from the gas samples a vehicle took on station.

Shared by every fleet that samples over a dwell (the time-stepped simulation and MAVLink), so a
mission's ``flight.nest_reading`` means the same in simulation and in the field.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.mission.schema import NestReading


def nest_reading(samples: ArrayLike, how: NestReading, valid: ArrayLike | None = None) -> NDArray[np.float64]:
    """Aggregate the last axis of ``samples``; ``valid`` (same shape) masks the samples to use.

    mean: the average (least noise); max: the peak (catches an intermittent plume and the most
    settled sample of a rising, lagging sensor); p90: the 90th percentile (a peak that one outlier
    cannot make).

    Every row must keep at least one valid sample.
    """
    values = np.asarray(samples, dtype=float)
    if valid is not None:
        values = np.where(valid, values, np.nan)
        mean, peak, percentile = np.nanmean, np.nanmax, np.nanpercentile
    else:
        mean, peak, percentile = np.mean, np.max, np.percentile
    if how == "mean":
        return np.asarray(mean(values, axis=-1))
    if how == "max":
        return np.asarray(peak(values, axis=-1))
    if how == "p90":
        return np.asarray(percentile(values, 90.0, axis=-1))
    raise ValueError(f"unknown nest reading {how!r}: use mean, max or p90")
