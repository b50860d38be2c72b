"""Gas sensor models in front of the gas field: what a vehicle's sensor reports for a true concentration.

One implementation for the in-process simulation and sitl_mock. The models are pure, vectorised step
functions ``step(state, concentration, dt, rng) -> (state, output)`` over any number of sensors at
once (one per vehicle); the caller keeps the state.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Annotated, ClassVar, Literal

import numpy as np
from annotated_types import Ge, Gt, Le
from numpy.typing import ArrayLike, NDArray

from planner.world.noise import ou_start, ou_step

FloatArray = NDArray[np.float64]

MOX_ONLY = ("rise_s", "decay_s", "response_exponent", "response_gain", "drift_std", "drift_correlation_s")
"""Settings that mean something only for kind = "mox"."""


@dataclass(frozen=True)
class SensorState:
    """Per-sensor memory of a lagging sensor: the slow response and the baseline offset (signal units)."""

    level: FloatArray
    drift: FloatArray


@dataclass(frozen=True)
class SensorModel:
    """What a sensor reports for a concentration c.

    - "ideal" (the paper's scenarios): c itself, no draw, no memory.
    - "noisy": clip(c * (1 + e_m) + e_a, 0, saturation), zeroed below ``threshold``, no memory;
      e_m ~ N(0, multiplicative_noise^2), e_a ~ N(0, additive_noise^2).
    - "mox": a metal-oxide sensor (TGS2620-like). Its signal follows the static power law
      s(c) = response_gain * c ** response_exponent through a first-order lag that rises with
      ``rise_s`` and decays with ``decay_s``; a bounded baseline drift (Ornstein-Uhlenbeck) and the
      two noises are added to the signal; a calibrated sensor then reports the concentration the
      nominal power law maps that signal back to, and threshold and saturation apply to the report.
    """

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    kind: Literal["ideal", "noisy", "mox"] = "ideal"
    additive_noise: Annotated[float, Ge(0)] = 0.0
    multiplicative_noise: Annotated[float, Ge(0)] = 0.0
    threshold: Annotated[float, Ge(0)] = 0.0
    """Readings below this report 0 (the sensor's limit of detection)."""
    saturation: Annotated[float, Gt(0)] | None = None
    """Readings above this report this (the sensor's full scale); None for no limit."""
    rise_s: Annotated[float, Ge(0), Le(3600)] = 3.0
    """Time constant while the signal rises, s (TGS2620: about 3 s); 0 for an instant response."""
    decay_s: Annotated[float, Ge(0), Le(3600)] = 16.0
    """Time constant while the signal falls back, s (TGS2620: about 16 s); 0 for an instant response."""
    response_exponent: Annotated[float, Gt(0), Le(2)] = 0.6
    """alpha of the power law s = gain * c^alpha (MOX conductance grows sub-linearly, 0.5-0.7)."""
    response_gain: Annotated[float, Gt(0)] = 1.0
    """Signal for a unit concentration."""
    drift_std: Annotated[float, Ge(0)] = 0.0
    """Standard deviation of the baseline drift, signal units (0: no drift)."""
    drift_correlation_s: Annotated[float, Gt(0)] = 600.0
    """Correlation time of the baseline drift, s."""
    calibrated: bool = True
    """mox: report the concentration through the inverse power law (True) or the raw signal (False)."""

    def __post_init__(self) -> None:
        if self.kind != "mox":
            defaults = {f.name: f.default for f in fields(self)}
            for name in (*MOX_ONLY, "calibrated"):
                if getattr(self, name) != defaults[name]:
                    raise ValueError(f"{name} applies only to kind = 'mox' (kind is {self.kind!r})")

    @property
    def stateful(self) -> bool:
        """True when a reading depends on the sensor's history (then only ``step`` is faithful)."""
        return self.kind == "mox"

    # -- the memoryless models --------------------------------------------------------------------

    def read(self, concentration: ArrayLike, rng: np.random.Generator) -> FloatArray:
        """One reading with no history: for "mox" the settled response (as after a long exposure)."""
        c = np.asarray(concentration, dtype=float)
        if self.kind == "ideal":
            return c.copy()
        if self.kind == "mox":
            return self._report(self.response(c), rng)
        return self._finish(self._noisy(c, rng))

    def _noisy(self, value: FloatArray, rng: np.random.Generator) -> FloatArray:
        if self.multiplicative_noise > 0:
            value = value * (1.0 + rng.normal(0.0, self.multiplicative_noise, value.shape))
        if self.additive_noise > 0:
            value = value + rng.normal(0.0, self.additive_noise, value.shape)
        return value

    def _finish(self, reading: FloatArray) -> FloatArray:
        reading = np.maximum(reading, 0.0)
        if self.saturation is not None:
            reading = np.minimum(reading, self.saturation)
        return np.where(reading < self.threshold, 0.0, reading)

    # -- the metal-oxide sensor -------------------------------------------------------------------

    def response(self, concentration: ArrayLike) -> FloatArray:
        """The static response curve: the signal a constant concentration settles to."""
        c = np.maximum(np.asarray(concentration, dtype=float), 0.0)
        return self.response_gain * c**self.response_exponent

    def calibrate(self, signal: ArrayLike) -> FloatArray:
        """The concentration the nominal response curve maps ``signal`` to (raw signal if uncalibrated)."""
        s = np.asarray(signal, dtype=float)
        if not self.calibrated:
            return s
        return (np.maximum(s, 0.0) / self.response_gain) ** (1.0 / self.response_exponent)

    def _report(self, signal: FloatArray, rng: np.random.Generator) -> FloatArray:
        return self._finish(self.calibrate(self._noisy(signal, rng)))

    def start(self, concentration: ArrayLike, rng: np.random.Generator) -> SensorState:
        """Sensors settled in ``concentration`` (warmed up where they start), drift at a stationary draw."""
        c = np.asarray(concentration, dtype=float)
        if not self.stateful:
            return SensorState(np.zeros(c.shape), np.zeros(c.shape))
        return SensorState(self.response(c), ou_start(c.shape, self.drift_std, rng))

    def step(
        self, state: SensorState, concentration: ArrayLike, dt: float, rng: np.random.Generator
    ) -> tuple[SensorState, FloatArray]:
        """Advance every sensor by ``dt`` s with ``concentration`` held over the step; report at its end."""
        state, outputs = self.steps(state, np.asarray(concentration, dtype=float)[None], dt, rng)
        return state, outputs[0]

    def steps(
        self, state: SensorState, concentrations: ArrayLike, dt: float, rng: np.random.Generator
    ) -> tuple[SensorState, FloatArray]:
        """``len(concentrations)`` steps of ``dt`` s in a row, one report at the end of each: (K, ...).

        The lag is the exact solution of s' = (s(c) - s) / tau over each step, tau = ``rise_s`` while
        the signal is below its target and ``decay_s`` above: the signal never crosses the target
        within a step, so for constant input the result does not depend on how time is cut into steps.
        Only the recursion loops over steps; the response curve, noise and calibration are vectorised.
        """
        c = np.asarray(concentrations, dtype=float)
        if not self.stateful:
            return state, self.read(c, rng)
        targets = self.response(c)
        rise = float(np.exp(-dt / self.rise_s)) if self.rise_s > 0 else 0.0
        decay = float(np.exp(-dt / self.decay_s)) if self.decay_s > 0 else 0.0
        levels = np.empty_like(targets)
        level = state.level
        for k, target in enumerate(targets):
            level = target + (level - target) * np.where(target > level, rise, decay)
            levels[k] = level
        drift = state.drift
        if self.drift_std > 0:
            drifts = np.empty_like(targets)
            for k in range(len(targets)):
                drift = ou_step(drift, dt, self.drift_std, self.drift_correlation_s, rng)
                drifts[k] = drift
            levels_seen = levels + drifts
        else:
            levels_seen = levels
        return SensorState(level, drift), self._report(levels_seen, rng)
