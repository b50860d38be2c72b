"""A simulated vehicle's battery: a LiPo pack drained by the current its flight draws.

The defaults are ArduCopter SITL's with default parameters (``BATT_CAPACITY`` 3300 mAh, a 3S pack
of 12.6 V full, about 28 A drawn in a 10 m hover and while flying short hops): a full pack lasts
about 7 minutes in hover. Charge is integrated from the current (``current_a``); the voltage is the
pack's open-circuit voltage at its state of charge (a LiPo discharge curve) minus the sag of the
current through its internal resistance. The mission's ``[simulation.battery]`` table; sitl_mock's
``dynamics.Copter`` flies it.
"""

from __future__ import annotations

import bisect
import itertools
from dataclasses import dataclass, replace
from typing import Annotated, ClassVar

from annotated_types import Ge, Gt, Le

CELL_CURVE: tuple[tuple[float, float], ...] = (
    (0.00, 3.30),
    (0.05, 3.45),
    (0.10, 3.60),
    (0.15, 3.66),
    (0.20, 3.71),
    (0.30, 3.77),
    (0.40, 3.80),
    (0.50, 3.84),
    (0.60, 3.88),
    (0.70, 3.95),
    (0.80, 4.03),
    (0.90, 4.11),
    (1.00, 4.20),
)
"""Open-circuit volts of one LiPo cell against its state of charge (a typical discharge curve, flat
in the middle and steep below 10 %)."""
_SOC = [s for s, _ in CELL_CURVE]


@dataclass(frozen=True)
class VehicleBattery:
    """One vehicle's pack where it differs from the fleet's: ``[[simulation.battery.vehicles]]``."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    sysid: Annotated[int, Ge(1), Le(255)]
    capacity_mah: Annotated[float, Gt(0), Le(1e6)] | None = None
    """This vehicle's pack, mAh (its BATT_CAPACITY too)."""
    start_percent: Annotated[float, Gt(0), Le(100)] | None = None
    """Its charge at boot, percent of its capacity."""


@dataclass(frozen=True)
class BatteryModel:
    """The pack and the current model of every simulated vehicle (ArduCopter SITL's defaults)."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    capacity_mah: Annotated[float, Gt(0), Le(1e6)] = 3300.0
    """Pack capacity, mAh; also the vehicles' BATT_CAPACITY, from which battery_remaining is reported."""
    cells: Annotated[int, Ge(1), Le(14)] = 3
    """Cells in series: 3S is 12.6 V full."""
    hover_current_a: Annotated[float, Gt(0), Le(1000)] = 28.0
    """Current drawn hovering (and flying slowly), A: ArduCopter SITL draws about 28 A."""
    forward_current_a: Annotated[float, Ge(0), Le(1000)] = 4.0
    """Extra current at 10 m/s horizontal, A; it grows with the square of the speed (drag)."""
    climb_current_a: Annotated[float, Ge(0), Le(1000)] = 3.0
    """Extra current per m/s of climb, A (a descent is counted as a hover)."""
    armed_current_a: Annotated[float, Ge(0), Le(1000)] = 3.0
    """Armed on the ground, motors spinning at idle, A."""
    idle_current_a: Annotated[float, Ge(0), Le(100)] = 0.3
    """Disarmed: autopilot, GPS and radio, A."""
    internal_resistance_ohm: Annotated[float, Ge(0), Le(10)] = 0.012
    """Of the whole pack: the voltage sags by current x this under load (0.34 V at 28 A)."""
    start_percent: Annotated[float, Gt(0), Le(100)] = 100.0
    """Charge at boot, percent of the capacity."""
    vehicles: tuple[VehicleBattery, ...] = ()
    """Vehicles whose pack differs (by system id)."""

    def __post_init__(self) -> None:
        seen = [v.sysid for v in self.vehicles]
        if len(seen) != len(set(seen)):
            raise ValueError("simulation.battery.vehicles names a system id twice")

    def for_vehicle(self, sysid: int) -> BatteryModel:
        """The pack of vehicle ``sysid``: the fleet's, with that vehicle's overrides."""
        for v in self.vehicles:
            if v.sysid == sysid:
                return replace(
                    self,
                    capacity_mah=self.capacity_mah if v.capacity_mah is None else v.capacity_mah,
                    start_percent=self.start_percent if v.start_percent is None else v.start_percent,
                    vehicles=(),
                )
        return self if not self.vehicles else replace(self, vehicles=())

    @property
    def full_v(self) -> float:
        return self.cells * CELL_CURVE[-1][1]

    def open_circuit_v(self, soc: float) -> float:
        """The pack's resting voltage at state of charge ``soc`` (0..1)."""
        return self.cells * cell_volts(soc)

    def voltage(self, soc: float, current_a: float) -> float:
        """The voltage the autopilot measures: resting voltage minus the sag under ``current_a``."""
        return max(0.0, self.open_circuit_v(soc) - current_a * self.internal_resistance_ohm)

    def energy_wh(self, soc: float) -> float:
        """Energy taken from a full pack down to ``soc``, Wh (the open-circuit curve integrated)."""
        soc = min(1.0, max(0.0, soc))
        cap_ah = self.capacity_mah / 1000.0
        total = 0.0
        for (s0, _), (s1, _) in itertools.pairwise(CELL_CURVE):
            lo = max(s0, soc)
            if s1 > lo:  # the curve is linear between its points: the trapezoid is exact
                total += (s1 - lo) * (cell_volts(lo) + cell_volts(s1)) / 2.0
        return total * self.cells * cap_ah


def cell_volts(soc: float) -> float:
    """One cell's open-circuit voltage at ``soc`` (linear between the table's points)."""
    if soc <= 0.0:
        return CELL_CURVE[0][1]
    if soc >= 1.0:
        return CELL_CURVE[-1][1]
    k = bisect.bisect_right(_SOC, soc)
    (s0, v0), (s1, v1) = CELL_CURVE[k - 1], CELL_CURVE[k]
    return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
