"""The vehicle layer behind one small interface (``Fleet``) that the mission loop talks to."""

from planner.fleets.base import Fleet, FlightReport
from planner.fleets.sim import SimFleet

__all__ = ["Fleet", "FlightReport", "SimFleet"]
