"""What the engine is told per nest: one number from the gas samples a vehicle took on station.

Shared by every fleet that samples over a dwell (the time-stepped simulation and MAVLink), so a
mission's ``flight.nest_reading`` means the same in simulation and in the field.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.mission.schema import Flight, NestReading


def nest_reading(samples: ArrayLike, how: NestReading, valid: ArrayLike | None = None) -> NDArray[np.float64]:
    """Aggregate the last axis of ``samples``; ``valid`` (same shape) masks the samples to use.

    mean: the average (least noise); max: the peak (catches an intermittent plume and the most
    settled sample of a rising, lagging sensor); p90: the 90th percentile (a peak that one outlier
    cannot make). "settled" needs the sample times: use ``station_reading``.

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
    raise ValueError(f"unknown nest reading {how!r}: use mean, max, p90 or settled")


def settled_reading(
    samples: ArrayLike,
    times: ArrayLike,
    rise_s: float,
    decay_s: float,
    exponent: float = 1.0,
    valid: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The mean concentration the sensor was exposed to over the samples (last axis), lag undone.

    A MOX sensor's signal s = c**exponent (times a gain, which cancels) follows a first-order lag
    toward s(c): over a step of h s it moves to s(c) + (s_prev - s(c)) a, a = exp(-h / tau), with
    tau = ``rise_s`` while rising and ``decay_s`` while falling. That step is inverted exactly,
    s(c) = (s - a s_prev) / (1 - a), for every consecutive pair of samples (the direction is the
    sign of s - s_prev), and the concentrations they map back to are averaged. So a vehicle that has just left
    a plume reports the clean air it is in, not the gas it still smells, after a short dwell; and
    in a fluctuating plume it reports the mean exposure over the dwell, which is the steady plume's
    shape. The exposure is taken as held over each step, as the simulated sensor's is.

    The inversion amplifies sample noise by about tau / dwell at the two ends of the window
    (the sum telescopes); a noiseless sensor is recovered exactly. Rows need two valid samples.
    """
    y = np.asarray(samples, dtype=float)
    t = np.broadcast_to(np.asarray(times, dtype=float), y.shape)
    ok = np.ones(y.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    s = np.maximum(y, 0.0) ** exponent
    prev, now = s[..., :-1], s[..., 1:]
    h = np.diff(t, axis=-1)
    pair = ok[..., :-1] & ok[..., 1:] & (h > 0)
    tau = np.where(now > prev, rise_s, decay_s)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        a = np.where(tau > 0, np.exp(-h / np.where(tau > 0, tau, 1.0)), 0.0)
        exposure = np.maximum((now - a * prev) / (1.0 - a), 0.0)
    if not pair.any(axis=-1).all():
        raise ValueError("a settled reading needs two valid samples on station in every row")
    return np.asarray(np.nanmean(np.where(pair, exposure ** (1.0 / exponent), np.nan), axis=-1))


def settled_for(
    flight: Flight, samples: ArrayLike, times: ArrayLike, valid: ArrayLike | None = None
) -> NDArray[np.float64]:
    """``settled_reading`` with the sensor constants the mission's ``flight`` gives (its datasheet)."""
    return settled_reading(
        samples, times, flight.sensor_rise_s, flight.sensor_decay_s, flight.sensor_response_exponent, valid
    )
