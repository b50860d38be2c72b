"""A puff (filament) plume in the manner of Farrell et al. (2002): patchy, meandering, time-varying.

Every source releases puffs as a Poisson process of rate ``release_rate``; each puff carries
``rate / release_rate`` of mass, is advected by the mean wind plus a spatially correlated
perturbation (:class:`~planner.world.wind.ModeWind`) and spreads as a Gaussian whose variance grows
by diffusion, sigma^2 = r0^2 + 2 D age. Puffs are three-dimensional, released at the ground and
reflected by it, and sampled in the ground plane: the geometry of the paper's equation (2), whose
steady solution of advection-diffusion is exactly the time average of such puffs in a steady wind
(``docs/plumes.md``). The field advances in fixed internal steps, so the value at a time never
depends on which other times or points were asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

import numpy as np
from annotated_types import Ge, Gt, Le
from numpy.typing import ArrayLike

from planner.engine.geometry import FloatArray, Rect
from planner.world.plume import PlumeModel, Source
from planner.world.wind import ModeWind

_GROUND = 2.0 / (2.0 * np.pi) ** 1.5
"""Peak of a unit-mass 3-D Gaussian puff of unit sigma, doubled by the ground's reflection."""


@dataclass(frozen=True)
class PuffModel:
    """Parameters of the puff plume, shared by every source: one wind field, one turbulence."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    kind: Literal["puff"] = "puff"
    wind_speed: Annotated[float, Ge(0), Le(50)] = 0.5
    """Mean wind U, m/s."""
    wind_direction_deg: float = 0.0
    """Direction the mean wind blows toward, degrees counterclockwise from +x (east)."""
    diffusion: Annotated[float, Gt(0), Le(100)] = 1.0
    """D: a puff's variance grows as r0^2 + 2 D age, m^2/s (the small eddies' mixing)."""
    puff_radius: Annotated[float, Gt(0), Le(100)] = 0.1
    """r0: a puff's standard deviation at release, metres."""
    release_rate: Annotated[float, Gt(0), Le(100)] = 2.0
    """Puffs per second from each source (Poisson); each carries rate / release_rate of mass."""
    turbulence_intensity: Annotated[float, Ge(0), Le(3)] = 0.3
    """sigma_v / U: the perturbation's per-component standard deviation over the mean wind speed."""
    correlation_length: Annotated[float, Gt(0), Le(10_000)] = 10.0
    """L of the perturbation, metres: puffs closer than this meander together."""
    correlation_time_s: Annotated[float, Gt(0), Le(10_000)] = 5.0
    """T_L of the perturbation, seconds: how long a puff remembers its velocity."""
    modes: Annotated[int, Ge(2), Le(256)] = 12
    """Fourier modes of the perturbation."""
    time_step_s: Annotated[float, Gt(0), Le(10)] = 0.25
    """The fixed internal step; queries between steps see the state at the last step."""
    cutoff_radii: Annotated[float, Ge(2), Le(10)] = 4.0
    """A puff contributes nothing beyond this many of its sigmas (exp(-8) ~ 3e-4 of its peak at 4)."""
    max_age_s: Annotated[float, Gt(0), Le(100_000)] = 600.0
    """Puffs older than this are dropped (they have also left any area of a few hundred metres)."""
    thinning_ratio: Annotated[float, Ge(0), Le(100)] = 1.0
    """Old puffs overlap their neighbours many times over; level k of thinning keeps every 2^k-th
    puff of a source, with 2^k times the mass, once sigma exceeds this many spacings of the survivors
    and the age is 4 times their release interval (``docs/plumes.md``). 0 keeps every puff."""

    @property
    def turbulent_speed(self) -> float:
        """sigma_v, m/s."""
        return self.turbulence_intensity * self.wind_speed

    @property
    def eddy_diffusion(self) -> float:
        """K = D + sigma_v^2 T_L: the long-time horizontal diffusivity of the mean plume, m^2/s."""
        return self.diffusion + self.turbulent_speed**2 * self.correlation_time_s

    def equivalent_gdm(self) -> PlumeModel:
        """The steady equation-(2) model with the same mean wind and the horizontal diffusivity K.

        Its crosswind profiles and downwind decay have the shape of this model's time average (far
        enough downwind that the travel time exceeds T_L); its level is lower by sqrt(D / K)
        because the puffs' vertical spread comes from D alone (``docs/plumes.md``).
        """
        return PlumeModel(
            wind_speed=self.wind_speed,
            wind_direction_deg=self.wind_direction_deg,
            diffusion=self.eddy_diffusion,
        )


def _thinning_ages(model: PuffModel, levels: int = 24) -> FloatArray:
    """Age at which thinning level k = 1..levels starts (ascending); empty when thinning is off.

    Level k keeps every 2^k-th puff, so survivors are released 2^k / release_rate apart and lie
    about speed x that interval apart; the level starts when sigma is ``thinning_ratio`` times that
    spacing and the age is 4 times the interval (so a survivor stands in for puffs of similar age).
    """
    if model.thinning_ratio == 0:
        return np.empty(0)
    interval = 2.0 ** np.arange(1, levels + 1) / model.release_rate
    spacing = model.thinning_ratio * (model.wind_speed + model.turbulent_speed) * interval
    spread_age = (spacing**2 - model.puff_radius**2) / (2 * model.diffusion)
    return np.maximum.accumulate(np.maximum(spread_age, 4.0 * interval))


class PuffField:
    """The puff plume of ``sources`` as a :class:`~planner.world.field.GasField`.

    ``rng`` drives every draw (releases and wind), in step order only. Puffs farther than
    ``cutoff_radii`` of their sigmas outside ``bounds`` (when given) are dropped, as are puffs older
    than ``max_age_s``.
    """

    def __init__(
        self,
        sources: tuple[Source, ...],
        model: PuffModel,
        rng: np.random.Generator,
        bounds: Rect | None = None,
    ) -> None:
        self.sources = tuple(sources)
        self.model = model
        self.bounds = bounds
        self._rng = rng
        direction = math.radians(model.wind_direction_deg)
        mean = model.wind_speed * np.array([math.cos(direction), math.sin(direction)])
        self.wind = ModeWind(
            mean,
            model.turbulent_speed,
            model.correlation_length,
            model.correlation_time_s,
            model.modes,
            model.time_step_s,
            rng,
        )
        self._source_xy = np.array([[s.x, s.y] for s in self.sources], dtype=float).reshape(-1, 2)
        self._source_mass = np.array([s.rate for s in self.sources], dtype=float) / model.release_rate
        self._thresholds = _thinning_ages(model)
        self._released = np.zeros(len(self.sources), dtype=np.int64)
        self.positions: FloatArray = np.empty((0, 2))
        self.ages: FloatArray = np.empty(0)
        self.masses: FloatArray = np.empty(0)
        self.counts = np.empty(0, dtype=np.int64)
        """Each puff's release number at its source (0, 1, ...): thinning keeps multiples of 2^k."""
        self.base_masses: FloatArray = np.empty(0)
        self.steps = 0
        self.sigmas: FloatArray = np.empty(0)
        """Every live puff's standard deviation, metres."""
        self._exponent = self._peak = np.empty(0)

    @property
    def time(self) -> float:
        """Simulated seconds of the current state."""
        return self.steps * self.model.time_step_s

    def advance_to(self, t: float) -> None:
        """Step until the state is the one of time ``t`` (the last step at or before it)."""
        target = math.floor(t / self.model.time_step_s + 1e-9)
        if target < self.steps:
            raise ValueError(
                f"the puff field is at t = {self.time:g} s and cannot go back to t = {t:g} s "
                "(ask with non-decreasing times)"
            )
        while self.steps < target:
            self._step()

    def _step(self) -> None:
        m = self.model
        dt = m.time_step_s
        if len(self.ages):
            self.positions = self.positions + self.wind.velocity(self.positions) * dt
            self.ages = self.ages + dt
        self.wind.step()
        self.steps += 1
        counts = self._rng.poisson(m.release_rate * dt, len(self.sources))
        if counts.any():
            new_mass = np.repeat(self._source_mass, counts)
            first = np.repeat(self._released - (np.cumsum(counts) - counts), counts)
            numbers = first + np.arange(len(new_mass))
            self._released += counts
            self.positions = np.concatenate([self.positions, np.repeat(self._source_xy, counts, axis=0)])
            self.ages = np.concatenate([self.ages, np.zeros(len(new_mass))])
            self.base_masses = np.concatenate([self.base_masses, new_mass])
            self.counts = np.concatenate([self.counts, numbers])
        self._prune()

    def _prune(self) -> None:
        """Thin old puffs, drop the ones too old or out of the area, cache what a query needs."""
        level = np.searchsorted(self._thresholds, self.ages, side="right")
        keep = (self.counts & ((1 << level) - 1)) == 0
        keep &= self.ages <= self.model.max_age_s
        sigma = np.sqrt(self.model.puff_radius**2 + 2.0 * self.model.diffusion * self.ages)
        if self.bounds is not None:
            b, reach = self.bounds, self.model.cutoff_radii * sigma
            x, y = self.positions[:, 0], self.positions[:, 1]
            keep &= (x > b.x_min - reach) & (x < b.x_max + reach)
            keep &= (y > b.y_min - reach) & (y < b.y_max + reach)
        if not keep.all():
            self.positions, self.ages, self.counts = self.positions[keep], self.ages[keep], self.counts[keep]
            self.base_masses, level, sigma = self.base_masses[keep], level[keep], sigma[keep]
        self.masses = self.base_masses * (1 << level)
        self.sigmas = sigma
        self._exponent = -0.5 / sigma**2
        self._peak = _GROUND * self.masses / sigma**3

    def concentration(self, points: ArrayLike, t: float) -> FloatArray:
        """Sum of the puffs at (..., 2) ground points at time ``t`` (non-decreasing per field).

        Dense over points x puffs (thinning keeps the puffs few); a puff contributes exactly 0
        beyond ``cutoff_radii`` of its sigmas.
        """
        self.advance_to(t)
        pts = np.asarray(points, dtype=float)
        flat = pts.reshape(-1, 2)
        dx = flat[:, 0, None] - self.positions[None, :, 0]
        dy = flat[:, 1, None] - self.positions[None, :, 1]
        exponent = (dx * dx + dy * dy) * self._exponent
        weights = np.exp(exponent)
        weights[exponent < -0.5 * self.model.cutoff_radii**2] = 0.0
        return (weights @ self._peak).reshape(pts.shape[:-1])
