"""A turbulent wind for the puff plume: a steady mean plus a random, divergence-free perturbation.

The perturbation is a sum of ``modes`` Fourier modes carried along by the mean wind (Taylor's
frozen turbulence), each with an amplitude that follows an Ornstein-Uhlenbeck process. Puffs that
are close together (well under the correlation length) are pushed together, so the whole plume
meanders; a puff sees its own velocity decorrelate over the correlation time. It is a pure state
machine: :meth:`step` advances the amplitudes by one fixed time step with draws from the generator
it was given, :meth:`velocity` reads the state and draws nothing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from planner.engine.geometry import FloatArray


class ModeWind:
    """u(x, t) = U + sum_j s_j (a_j(t) cos(k_j . (x - U t)) + b_j(t) sin(k_j . (x - U t))).

    The wavevectors k_j point in ``modes`` directions evenly spread over half a turn (from a random
    offset), with magnitudes (0.5 .. 1.5) / ``length``; s_j is perpendicular to k_j, so every mode is
    divergence-free (no artificial sinks that would pile puffs up). With evenly spread directions,
    each horizontal component of the perturbation has variance exactly ``sigma``^2 when each of the
    2 ``modes`` amplitudes has variance 2 ``sigma``^2 / ``modes`` — so ``sigma`` is the per-component
    turbulent speed and a puff's long-time eddy diffusivity is ``sigma``^2 ``time`` (Taylor).
    """

    def __init__(
        self,
        mean: ArrayLike,
        sigma: float,
        length: float,
        time: float,
        modes: int,
        step_s: float,
        rng: np.random.Generator,
    ) -> None:
        self.mean = np.asarray(mean, dtype=float).reshape(2)
        self.sigma = float(sigma)
        self.rng = rng
        theta = rng.uniform(0.0, np.pi) + np.pi * np.arange(modes) / modes
        k_hat = np.column_stack([np.cos(theta), np.sin(theta)])
        self.wavevectors: FloatArray = k_hat * (rng.uniform(0.5, 1.5, modes) / length)[:, None]
        self.directions: FloatArray = np.column_stack([-k_hat[:, 1], k_hat[:, 0]])
        self._rho = float(np.exp(-step_s / time))
        self._spread = self.sigma * np.sqrt(2.0 / modes)
        self._kick = self._spread * np.sqrt(1.0 - self._rho**2)
        self.amplitudes: FloatArray = self._spread * rng.standard_normal((2, modes))
        """Row 0: the cosine amplitudes a_j; row 1: the sine amplitudes b_j (stationary from the start)."""
        self.step_s = float(step_s)
        self.time = 0.0

    def step(self) -> None:
        """Advance the amplitudes by one time step (the exact OU update, any step length)."""
        if self.sigma > 0:
            noise = self.rng.standard_normal(self.amplitudes.shape)
            self.amplitudes = self._rho * self.amplitudes + self._kick * noise
        self.time += self.step_s

    def velocity(self, points: ArrayLike) -> FloatArray:
        """Wind at (N, 2) points at the current time, (N, 2) m/s."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if self.sigma == 0 or len(pts) == 0:
            return np.broadcast_to(self.mean, pts.shape).copy()
        phase = (pts - self.mean * self.time) @ self.wavevectors.T
        weights = self.amplitudes[0] * np.cos(phase) + self.amplitudes[1] * np.sin(phase)
        return self.mean + weights @ self.directions
