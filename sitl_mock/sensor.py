"""The mock's gas sensor: the mission's gas field at the true position and time through the shared
sensor model (planner/world/sensor.py), and the one adapter that turns a reading into a MAVLink message."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.world.field import GasField
from planner.world.sensor import SensorModel, SensorState


@lru_cache(maxsize=64)
def lag_model(tau: float) -> SensorModel:
    """A plain first-order lag with one time constant: the shared MOX step with a linear response."""
    return SensorModel(kind="mox", rise_s=tau, decay_s=tau, response_exponent=1.0, calibrated=False)


def first_order_lag(previous: float, target: float, dt: float, tau: float) -> float:
    """Exact step of y' = (c - y) / tau over ``dt`` with c held constant (zero-order hold), y, c >= 0.

    MOX sensors respond like this; tau <= 0 means no lag. Exact rather than Euler so the
    result does not depend on how often it is sampled when c is constant.
    """
    if tau <= 0 or dt < 0:
        return target
    state = SensorState(np.array(previous, dtype=float), np.array(0.0))
    return float(lag_model(tau).step(state, target, dt, np.random.default_rng(0))[1])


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
    """Samples ``field`` at a point of the mission frame and a simulated time through ``model``.

    Keeps the sensor's state between reads: a "mox" model lags by its own time constants; the
    GAS_LAG_S parameter adds a plain first-order lag on top of any model's output.
    """

    def __init__(self, field: GasField | None, model: SensorModel, rng: np.random.Generator) -> None:
        self.field = field
        self.model = model
        self.rng = rng
        self._state: SensorState | None = None
        self._lag: SensorState | None = None
        self._last_t = 0.0

    @property
    def plume(self) -> GasField | None:
        return self.field

    def true_concentration(self, east: float, north: float, now_s: float = 0.0) -> float:
        """The field at ``now_s``; a field that only steps forward (the puff plume, shared by every
        vehicle) is read at its current state when a vehicle's reading falls a little before it:
        the fleet ticks vehicle after vehicle within one physics step, each at its own due times."""
        if self.field is None:
            return 0.0
        t = max(now_s, getattr(self.field, "time", now_s))
        return float(self.field.concentration(np.array([east, north]), t))

    def read(self, east: float, north: float, now_s: float, lag_s: float) -> float:
        """The reported value at simulated time ``now_s`` (reads come in non-decreasing time)."""
        c = self.true_concentration(east, north, now_s)
        dt = max(0.0, now_s - self._last_t)
        self._last_t = now_s
        if self._state is None:  # powered up and warmed where it first reads
            self._state = self.model.start(c, self.rng)
            raw = float(self.model.step(self._state, c, 0.0, self.rng)[1])
        else:
            self._state, out = self.model.step(self._state, c, dt, self.rng)
            raw = float(out)
        if lag_s <= 0 or self._lag is None:
            self._lag = SensorState(np.array(raw), np.array(0.0))
            return raw
        self._lag, out = lag_model(lag_s).step(self._lag, raw, dt, self.rng)
        return float(out)


class GasEncoder(Protocol):
    """Turns one reading into the message that carries it; swap this to change the convention."""

    def encode(self, time_boot_ms: int, value: float) -> mavlink2.MAVLink_message: ...


@dataclass(frozen=True)
class NamedValueFloatEncoder:
    """NAMED_VALUE_FLOAT(name, value) with time_boot_ms on the GLOBAL_POSITION_INT clock."""

    name: str = "GAS"

    def encode(self, time_boot_ms: int, value: float) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_named_value_float_message(time_boot_ms, self.name.encode("ascii"), value)
