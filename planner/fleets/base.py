"""The one small interface between the mission loop and whatever flies: simulated, MAVLink or replayed."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from planner.engine.cuckoo import Targets
from planner.engine.geometry import FloatArray


@dataclass(frozen=True)
class FlightReport:
    """What came back from one generation's flights, for the robots still flying.

    ``positions`` are where the robots really are, ``readings`` what they measured there;
    ``distances`` are the metres each flew and ``elapsed_s`` the generation's duration
    (all robots fly at once, so it is the slowest robot's flight).
    """

    robot_ids: tuple[int, ...]
    positions: FloatArray
    readings: FloatArray
    distances: FloatArray
    elapsed_s: float
    rejoined: tuple[int, ...] = ()
    """Robots lost earlier that can fly again from the next generation on."""


class Fleet(Protocol):
    def fly_to(self, targets: Targets) -> FlightReport:
        """Fly every robot of ``targets`` to its target, sample there, and report."""
        ...

    def close(self) -> None:
        """Bring the robots home (or stop the simulation) and release every resource."""
        ...
