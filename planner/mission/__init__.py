"""The mission file: schema, validation with clear errors."""

from planner.mission.load import MissionError, load_mission, parse_mission
from planner.mission.schema import Mission, Simulation, Site, StopRules, Swarm

__all__ = [
    "Mission",
    "MissionError",
    "Simulation",
    "Site",
    "StopRules",
    "Swarm",
    "load_mission",
    "parse_mission",
]
