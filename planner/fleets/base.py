"""The one small interface between the mission loop and whatever flies: simulated, MAVLink or replayed."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from planner.engine.cuckoo import Targets
from planner.engine.geometry import FloatArray


@dataclass(frozen=True)
class PathSamples:
    """Gas readings taken on the way to the targets (and on station), one row per reading.

    Optional extra information for engines that use it; the nest readings stay in the report.
    """

    robot_ids: tuple[int, ...]
    """Which robot took each reading."""
    positions: FloatArray
    """(M, 2) where each reading was taken, as the vehicle reported it."""
    readings: FloatArray
    """(M,) what was read there."""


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
    path: PathSamples | None = None
    """Readings along the flight paths, when the fleet records them."""
    vehicle_s: float | None = None
    """The vehicles' time the report covers, time on station included (the paper's t_total in
    ``elapsed_s`` leaves it out for the ideal world); None: ``elapsed_s``."""
    dropped: tuple[int, ...] | None = None
    """Robots that left the search since the last report (lost, sent home, a leg without a
    reading); None: the robots given a target that are not in this report (synchronous)."""


class Fleet(Protocol):
    def fly_to(self, targets: Targets) -> FlightReport:
        """Fly every robot of ``targets`` to its target, sample there, and report.

        Synchronous: report when every one of them is done. Asynchronous (the engine's targets
        are for the robots it was just told about): send them on, and report as soon as any
        robot in flight, these or earlier ones, is done."""
        ...

    def close(self) -> None:
        """Bring the robots home (or stop the simulation) and release every resource."""
        ...
