"""Gas sensor models in front of the plume: what a vehicle's sensor reports for a true concentration."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

import numpy as np
from annotated_types import Ge, Gt
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class SensorModel:
    """reading = clip(c * (1 + e_m) + e_a, 0, saturation), zeroed below ``threshold``.

    e_m ~ N(0, multiplicative_noise^2) and e_a ~ N(0, additive_noise^2). "ideal" (the
    paper's scenarios) passes the concentration through untouched and draws nothing.
    """

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    kind: Literal["ideal", "noisy"] = "ideal"
    additive_noise: Annotated[float, Ge(0)] = 0.0
    multiplicative_noise: Annotated[float, Ge(0)] = 0.0
    threshold: Annotated[float, Ge(0)] = 0.0
    """Readings below this report 0 (the sensor's limit of detection)."""
    saturation: Annotated[float, Gt(0)] | None = None
    """Readings above this report this (the sensor's full scale); None for no limit."""

    def read(self, concentration: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        c = np.asarray(concentration, dtype=float)
        if self.kind == "ideal":
            return c.copy()
        reading = c
        if self.multiplicative_noise > 0:
            reading = reading * (1.0 + rng.normal(0.0, self.multiplicative_noise, c.shape))
        if self.additive_noise > 0:
            reading = reading + rng.normal(0.0, self.additive_noise, c.shape)
        reading = np.maximum(reading, 0.0)
        if self.saturation is not None:
            reading = np.minimum(reading, self.saturation)
        return np.where(reading < self.threshold, 0.0, reading)
