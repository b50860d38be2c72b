"""Where a vehicle really is versus where its GPS says it is, and where it really stops.

The engine is told the GPS position (as a real ground station is), the gas is sampled at the true
one. GPS error is a bounded random walk per axis (an Ornstein-Uhlenbeck process): GNSS errors wander
by about a metre over tens of seconds, they are neither white nor unbounded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar

import numpy as np
from annotated_types import Ge, Gt, Le
from numpy.typing import NDArray

from planner.world.noise import ou_start, ou_step

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NavigationModel:
    """GPS error and arrival of the simulated vehicles; the defaults are the paper's perfect robots."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    gps_error_m: Annotated[float, Ge(0), Le(100)] = 0.0
    """Standard deviation of the GPS error on each horizontal axis, metres (0: perfect positions)."""
    gps_correlation_s: Annotated[float, Gt(0), Le(86400)] = 60.0
    """Correlation time of the GPS error, seconds."""
    imperfect_arrival: bool = False
    """True: a vehicle stops anywhere within its arrival tolerance of the target (uniform over the
    disc), not on it."""

    @property
    def ideal(self) -> bool:
        return self.gps_error_m == 0 and not self.imperfect_arrival


def gps_start(model: NavigationModel, count: int, rng: np.random.Generator) -> FloatArray:
    """(count, 2) GPS errors from the stationary distribution; zeros and no draw when GPS is perfect."""
    return ou_start((count, 2), model.gps_error_m, rng)


def gps_step(model: NavigationModel, error: FloatArray, dt: float, rng: np.random.Generator) -> FloatArray:
    """The GPS errors ``dt`` seconds later (exact step of the process, any dt)."""
    return ou_step(error, dt, model.gps_error_m, model.gps_correlation_s, rng)


def arrival_points(
    model: NavigationModel, targets: FloatArray, tolerance: float, rng: np.random.Generator
) -> FloatArray:
    """Where vehicles sent to (N, 2) ``targets`` stop: on them, or uniformly within ``tolerance``."""
    targets = np.asarray(targets, dtype=float)
    if not model.imperfect_arrival or len(targets) == 0:
        return targets
    radius = tolerance * np.sqrt(rng.random(len(targets)))
    angle = rng.uniform(0.0, 2.0 * np.pi, len(targets))
    return targets + np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
