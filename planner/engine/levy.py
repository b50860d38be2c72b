"""Lévy-flight steps by Mantegna's algorithm, as Yang & Deb use it in cuckoo search.

step = u / |v|^(1/beta), u ~ N(0, sigma_u^2), v ~ N(0, 1), per coordinate. The tail of |step|
falls as |s|^-(1+beta), the symmetric Lévy-stable law of equation (6) with lambda = 1 + beta.
"""

from __future__ import annotations

from functools import cache
from math import gamma, pi, sin

import numpy as np
from numpy.typing import NDArray


@cache
def mantegna_sigma(beta: float) -> float:
    """sigma_u of Mantegna's algorithm; 0.6966 for beta = 1.5."""
    if not 0.0 < beta < 2.0:
        raise ValueError(f"beta must lie in (0, 2), got {beta}")
    numerator = gamma(1 + beta) * sin(pi * beta / 2)
    denominator = gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2)
    return (numerator / denominator) ** (1 / beta)


def levy_steps(rng: np.random.Generator, shape: tuple[int, ...], beta: float = 1.5) -> NDArray[np.float64]:
    """Unit-scale Lévy steps of the given shape (each entry one coordinate of one step)."""
    u = rng.normal(0.0, mantegna_sigma(beta), shape)
    v = rng.normal(0.0, 1.0, shape)
    return u / np.abs(v) ** (1.0 / beta)


def cap_length(steps: NDArray[np.float64], max_length: float | None) -> NDArray[np.float64]:
    """Scale each step (last axis = coordinates) down to at most ``max_length`` metres."""
    if max_length is None:
        return steps
    length = np.linalg.norm(steps, axis=-1, keepdims=True)
    scale = np.minimum(1.0, max_length / np.maximum(length, 1e-300))
    return steps * scale
