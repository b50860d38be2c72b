"""Gaussian dispersion models of the paper, equations (1)-(3), vectorised with numpy.

Units: metres, seconds; concentration is in the source rate's units per the model's
normalisation. Both models are singular (or undefined) at the source itself; the
two-dimensional model caps the range at ``min_range`` so no value is ever inf or NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Annotated, ClassVar, Literal

import numpy as np
from annotated_types import Ge, Gt, Le
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Source:
    """A point source at (x, y) in the local east/north frame, releasing ``rate``."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    x: float
    y: float
    rate: Annotated[float, Gt(0)]
    height: Annotated[float, Ge(0)] = 0.0


@dataclass(frozen=True)
class PlumeModel:
    """Parameters shared by every source: one steady, uniform wind and turbulence."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    kind: Literal["gdm"] = "gdm"
    """This steady model; [simulation.plume] may also choose "puff" or "intermittent" (docs/plumes.md)."""
    wind_speed: Annotated[float, Ge(0), Le(50)] = 0.5
    """u in equation (2), m/s."""
    wind_direction_deg: float = 0.0
    """Direction the wind blows toward, degrees counterclockwise from +x (east); 0 is the paper's +x wind."""
    diffusion: Annotated[float, Gt(0)] = 1.0
    """k in equation (2), the gas diffusion coefficient, m^2/s."""
    min_range: Annotated[float, Gt(0)] = 0.1
    """Distances below this are taken as this, capping the r -> 0 singularity of (2)."""
    dimensions: Literal[2, 3] = 2
    """2: equation (2); 3: equation (1) at height ``sample_height``."""
    sample_height: Annotated[float, Ge(0)] = 0.0
    """z_r for the three-dimensional model, metres above ground."""


def _downwind_crosswind(
    points: FloatArray, sources_xy: FloatArray, direction_rad: float
) -> tuple[FloatArray, FloatArray]:
    """Offsets of every point from every source, rotated into the wind frame: (..., P, S)."""
    offset = points[..., :, None, :] - sources_xy[..., None, :, :]
    cos, sin = np.cos(direction_rad), np.sin(direction_rad)
    downwind = offset[..., 0] * cos + offset[..., 1] * sin
    crosswind = -offset[..., 0] * sin + offset[..., 1] * cos
    return downwind, crosswind


def concentration_2d(
    points: ArrayLike,
    sources_xy: ArrayLike,
    rates: ArrayLike,
    wind_speed: float,
    wind_direction_deg: float,
    diffusion: float,
    min_range: float,
) -> FloatArray:
    """Equation (3) over equation (2): the summed concentration at every point.

    ``points`` is (..., P, 2), ``sources_xy`` (..., S, 2) and ``rates`` (..., S), with leading
    batch dimensions (for example one per trial) broadcast together; the result is (..., P).
    """
    points = np.asarray(points, dtype=float)
    sources_xy = np.asarray(sources_xy, dtype=float)
    rates = np.asarray(rates, dtype=float)
    downwind, crosswind = _downwind_crosswind(points, sources_xy, np.deg2rad(wind_direction_deg))
    distance = np.maximum(np.hypot(downwind, crosswind), min_range)
    exponent = -wind_speed * (distance - downwind) / (2.0 * diffusion)
    per_source = rates[..., None, :] / (2.0 * np.pi * diffusion * distance) * np.exp(exponent)
    return per_source.sum(axis=-1)


def concentration_3d(
    points: ArrayLike,
    sources_xy: ArrayLike,
    rates: ArrayLike,
    heights: ArrayLike,
    sample_height: float,
    wind_speed: float,
    wind_direction_deg: float,
    diffusion: float,
    min_range: float,
) -> FloatArray:
    """Equation (1), the ground-reflected Gaussian plume, summed over sources.

    The paper prints (1) without the wind speed in the denominator; the standard form
    q / (2 pi u sigma_y sigma_z) is used here. The spreads grow with downwind distance x as
    sigma_y = sigma_z = sqrt(2 k x / u) (Fickian diffusion over the travel time x / u);
    upwind of a source (x <= 0) its contribution is zero. ``min_range`` floors x.
    """
    points = np.asarray(points, dtype=float)
    sources_xy = np.asarray(sources_xy, dtype=float)
    rates = np.asarray(rates, dtype=float)
    heights = np.asarray(heights, dtype=float)
    if wind_speed <= 0:
        raise ValueError("the three-dimensional plume needs a wind speed above 0")
    downwind, crosswind = _downwind_crosswind(points, sources_xy, np.deg2rad(wind_direction_deg))
    travel = np.maximum(downwind, min_range)
    sigma_sq = 2.0 * diffusion * travel / wind_speed
    h = heights[..., None, :]
    vertical = np.exp(-((sample_height + h) ** 2) / (2 * sigma_sq)) + np.exp(
        -((sample_height - h) ** 2) / (2 * sigma_sq)
    )
    per_source = (
        rates[..., None, :]
        / (2.0 * np.pi * wind_speed * sigma_sq)
        * np.exp(-(crosswind**2) / (2 * sigma_sq))
        * vertical
    )
    return np.where(downwind > 0, per_source, 0.0).sum(axis=-1)


@dataclass(frozen=True)
class Plume:
    """A plume field: the sources and the model, evaluated at arrays of points."""

    sources: tuple[Source, ...]
    model: PlumeModel = PlumeModel()

    @cached_property
    def sources_xy(self) -> FloatArray:
        return np.array([[s.x, s.y] for s in self.sources], dtype=float).reshape(-1, 2)

    @cached_property
    def rates(self) -> FloatArray:
        return np.array([s.rate for s in self.sources], dtype=float)

    @cached_property
    def heights(self) -> FloatArray:
        return np.array([s.height for s in self.sources], dtype=float)

    def __call__(self, points: ArrayLike) -> FloatArray:
        """Concentration at (..., 2) points, shape (...)."""
        pts = np.asarray(points, dtype=float)
        flat = pts.reshape(-1, 2)
        m = self.model
        if m.dimensions == 2:
            values = concentration_2d(
                flat,
                self.sources_xy,
                self.rates,
                m.wind_speed,
                m.wind_direction_deg,
                m.diffusion,
                m.min_range,
            )
        else:
            values = concentration_3d(
                flat,
                self.sources_xy,
                self.rates,
                self.heights,
                m.sample_height,
                m.wind_speed,
                m.wind_direction_deg,
                m.diffusion,
                m.min_range,
            )
        return values.reshape(pts.shape[:-1])

    def concentration(self, points: ArrayLike, t: float = 0.0) -> FloatArray:
        """The :class:`~planner.world.field.GasField` interface: a steady field ignores ``t``."""
        return self(points)

    def peak(self) -> float:
        """The capped maximum of the field (at a source), for saturation and plots."""
        return float(self(self.sources_xy).max()) if self.sources else 0.0
