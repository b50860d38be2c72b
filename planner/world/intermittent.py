"""Intermittency on top of the steady GDM: gas arrives in Poisson-distributed hits (Vergassola et al. 2007).

In a window of ``hit_duration_s`` a sensor in a patch of ``patch_size`` metres meets a
Poisson(c / c_hit) number of hits, where c is the steady field of equation (2) there, and reads
c_hit per hit: the time average is c, but far from a source most windows read 0 and a few read
c_hit or more. Much cheaper than puffs (no state to advance). The draws are a hash of the field's
key, the window and the patch, so a value depends only on where and when it is asked for, never on
what else was asked before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from annotated_types import Gt, Le
from numpy.typing import ArrayLike

from planner.engine.geometry import FloatArray
from planner.world.plume import Plume, PlumeModel, Source


@dataclass(frozen=True)
class IntermittentModel(PlumeModel):
    """The GDM's parameters (its mean field) plus the hits' size, duration and patch."""

    kind: Literal["intermittent"] = "intermittent"  # type: ignore[assignment]
    hit_concentration: Annotated[float, Gt(0), Le(1e6)] = 0.5
    """c_hit: what one hit reads, in the field's units (compare with the gas threshold)."""
    hit_duration_s: Annotated[float, Gt(0), Le(3600)] = 0.5
    """The window one draw of hits lasts, seconds."""
    patch_size: Annotated[float, Gt(0), Le(1000)] = 1.0
    """Side of the square patches that see the same hits in a window, metres."""


_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_ODD = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9))


def _uniform(key: np.uint64, window: int, ix: np.ndarray, iy: np.ndarray) -> FloatArray:
    """A uniform in [0, 1) per (window, patch): splitmix64 of the combined integers (wraps mod 2^64)."""
    h = key ^ (np.uint64(window & (2**64 - 1)) * _ODD[0])
    h = h ^ (ix.astype(np.uint64) * _ODD[1]) ^ (iy.astype(np.uint64) * _ODD[2])
    h = (h ^ (h >> np.uint64(30))) * _M1
    h = (h ^ (h >> np.uint64(27))) * _M2
    h = h ^ (h >> np.uint64(31))
    return (h >> np.uint64(11)).astype(np.float64) * 2.0**-53


class IntermittentField:
    """The intermittent field of ``sources`` as a :class:`~planner.world.field.GasField`."""

    def __init__(self, sources: tuple[Source, ...], model: IntermittentModel, rng: np.random.Generator):
        self.sources = tuple(sources)
        self.model = model
        self.mean = Plume(self.sources, model)
        self._key = np.uint64(rng.integers(0, 2**63, dtype=np.int64))

    def concentration(self, points: ArrayLike, t: float) -> FloatArray:
        """c_hit times the number of hits in the window holding ``t``, at (..., 2) points."""
        pts = np.asarray(points, dtype=float)
        m = self.model
        expected = self.mean(pts) / m.hit_concentration
        window = math.floor(t / m.hit_duration_s + 1e-9)
        cells = np.floor(pts / m.patch_size).astype(np.int64)
        with np.errstate(over="ignore"):
            u = _uniform(self._key, window, cells[..., 0], cells[..., 1])
        return m.hit_concentration * _poisson_quantile(u, expected)


def _poisson_quantile(u: FloatArray, mean: FloatArray) -> FloatArray:
    """The smallest k with P(Poisson(mean) <= k) >= u, as scipy.stats.poisson.ppf but cheap.

    Means up to 10 (almost every point of a plume) sum the probabilities directly, a few terms for
    most points; larger means invert the incomplete gamma function (scipy's own method).
    """
    u, mean = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(mean, dtype=float))
    k = np.zeros(u.shape)
    small = mean <= 10.0
    term = np.exp(-np.where(small, mean, 0.0))
    cdf = term.copy()
    active = small & (u > cdf)
    j = 0
    while active.any() and j < 80:  # P(Poisson(10) > 80) < 1e-40: u < 1 always stops before
        j += 1
        k += active
        term = term * mean / j
        cdf = cdf + term
        active &= u > cdf
    if not small.all():
        from scipy.special import pdtr, pdtrik  # only here: scipy.special is 50 ms of every CLI start

        big_u, big_mean = u[~small], mean[~small]
        upper = np.ceil(pdtrik(big_u, big_mean))
        lower = np.maximum(upper - 1, 0)
        k[~small] = np.where(pdtr(lower, big_mean) >= big_u, lower, np.maximum(upper, 0))
    return k
