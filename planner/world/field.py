"""The one interface every gas field in the simulation offers: concentration at points and a time.

The steady Gaussian plume ignores the time; time-varying fields (puffs, intermittency) are
advanced to ``t`` on each call, so callers must ask with non-decreasing times per field.
Simulation time is in seconds from the start of the mission.
"""

from __future__ import annotations

from typing import Protocol

from numpy.typing import ArrayLike

from planner.engine.geometry import FloatArray


class GasField(Protocol):
    def concentration(self, points: ArrayLike, t: float) -> FloatArray:
        """Concentration at (..., 2) points (east, north, metres) at simulated time ``t``; shape (...)."""
        ...
