"""The one bounded random walk of the world models: an Ornstein-Uhlenbeck process, stepped exactly.

GPS error and sensor baseline drift both wander slowly and stay within a few standard deviations;
the exact discretisation makes their statistics independent of how often they are sampled.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def ou_start(shape: tuple[int, ...], sigma: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """A draw from the stationary distribution N(0, sigma^2); zeros (and no draw) when sigma is 0."""
    if sigma <= 0:
        return np.zeros(shape)
    return rng.normal(0.0, sigma, shape)


def ou_step(
    x: NDArray[np.float64], dt: float, sigma: float, tau: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """x(t + dt) given x(t) for dx = -x / tau dt + sigma sqrt(2 / tau) dW (stationary std ``sigma``).

    Exact for any ``dt`` >= 0: x * a + sigma * sqrt(1 - a^2) * N(0, 1) with a = exp(-dt / tau).
    ``tau`` <= 0 means white noise (a fresh stationary draw every step).
    """
    if sigma <= 0:
        return np.zeros_like(x)
    a = float(np.exp(-dt / tau)) if tau > 0 else 0.0
    return x * a + sigma * np.sqrt(1.0 - a * a) * rng.standard_normal(x.shape)
