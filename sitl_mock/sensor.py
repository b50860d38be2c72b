"""The mock's gas sensor: the mission's plume at the true position, a sensor model, an optional lag,
and the one adapter that turns a reading into a MAVLink message."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.world.plume import Plume
from planner.world.sensor import SensorModel


def first_order_lag(previous: float, target: float, dt: float, tau: float) -> float:
    """Exact step of y' = (c - y) / tau over ``dt`` with c held constant (zero-order hold).

    MOX sensors respond like this; tau <= 0 means no lag. Exact rather than Euler so the
    result does not depend on how often it is sampled when c is constant.
    """
    if tau <= 0 or dt < 0:
        return target
    return target + (previous - target) * math.exp(-dt / tau)


@dataclass(frozen=True)
class GasConfig:
    """How the vehicle's gas sensor reads and reports."""

    name: str = "GAS"
    """NAMED_VALUE_FLOAT name, at most 10 characters."""
    rate_hz: float = 4.0
    """Reports per simulated second (parameter GAS_RATE_HZ); 0 switches the stream off."""
    lag_s: float = 0.0
    """First-order response time constant, simulated seconds (GAS_LAG_S); 0 for none."""

    def __post_init__(self) -> None:
        if not 1 <= len(self.name) <= 10 or not self.name.isascii():
            raise ValueError(f"gas name must be 1 to 10 ASCII characters, got {self.name!r}")
        if self.rate_hz < 0 or not math.isfinite(self.rate_hz):
            raise ValueError(f"gas rate must be a finite number of Hz at least 0, got {self.rate_hz}")
        if self.lag_s < 0:
            raise ValueError(f"gas lag must be at least 0 s, got {self.lag_s}")


class GasSensor:
    """Samples ``plume`` at a point in the mission frame through ``model``; keeps the lag state."""

    def __init__(self, plume: Plume | None, model: SensorModel, rng: np.random.Generator) -> None:
        self.plume = plume
        self.model = model
        self.rng = rng
        self._state: float | None = None
        self._last_t = 0.0

    def true_concentration(self, east: float, north: float) -> float:
        if self.plume is None or not self.plume.sources:
            return 0.0
        return float(self.plume(np.array([east, north])))

    def read(self, east: float, north: float, now_s: float, lag_s: float) -> float:
        """The reported value at simulated time ``now_s``; the lag acts on the sensor's raw output."""
        raw = float(self.model.read(self.true_concentration(east, north), self.rng))
        if self._state is None or lag_s <= 0:
            self._state = raw
        else:
            self._state = first_order_lag(self._state, raw, now_s - self._last_t, lag_s)
        self._last_t = now_s
        return self._state


class GasEncoder(Protocol):
    """Turns one reading into the message that carries it; swap this to change the convention."""

    def encode(self, time_boot_ms: int, value: float) -> mavlink2.MAVLink_message: ...


@dataclass(frozen=True)
class NamedValueFloatEncoder:
    """NAMED_VALUE_FLOAT(name, value) with time_boot_ms on the GLOBAL_POSITION_INT clock."""

    name: str = "GAS"

    def encode(self, time_boot_ms: int, value: float) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_named_value_float_message(time_boot_ms, self.name.encode("ascii"), value)
