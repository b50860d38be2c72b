"""The mission file as frozen dataclasses: what a field site's plan says, validated on load."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, ClassVar

from annotated_types import Ge, Gt, Len

from planner.engine.config import SearchConfig
from planner.engine.geometry import Rect
from planner.mission.geo import CMAC, GeoPoint
from planner.world.plume import PlumeModel, Source
from planner.world.sensor import SensorModel

FORBID: dict = {"extra": "forbid"}


@dataclass(frozen=True)
class Site:
    __pydantic_config__: ClassVar = FORBID

    name: Annotated[str, Len(1, 200)]
    description: str = ""
    origin: GeoPoint = CMAC
    """WGS-84 origin of the local east/north frame the area is given in."""


@dataclass(frozen=True)
class Swarm:
    __pydantic_config__: ClassVar = FORBID

    robots: Annotated[int, Ge(1)]
    speed: Annotated[float, Gt(0)] = 1.0
    """Horizontal flight speed, m/s (the paper's 3600 m/h)."""
    start: Rect | None = None
    """Where the initial positions are drawn uniformly; the whole area when absent."""
    launch: tuple[float, float] | None = None
    """Launch point (east, north) in metres; the vehicles' homes are spread around it."""


@dataclass(frozen=True)
class StopRules:
    """When a mission without ground truth ends (the benchmark adds the requirement)."""

    __pydantic_config__: ClassVar = FORBID

    flight_time_budget_h: Annotated[float, Gt(0)] = 10.0
    """Search time (the paper's t_total) after which the mission ends, hours."""
    stall_generations: Annotated[int, Ge(1)] | None = None
    """End after this many generations with no new territory (classical: no better best)."""
    max_generations: Annotated[int, Ge(1)] = 100_000


@dataclass(frozen=True)
class Simulation:
    """The world the simulated and mock vehicles fly in; never shown to the search engine."""

    __pydantic_config__: ClassVar = FORBID

    sources: Annotated[tuple[Source, ...], Len(1, 1000)]
    plume: PlumeModel = PlumeModel()
    sensor: SensorModel = SensorModel()


@dataclass(frozen=True)
class Mission:
    __pydantic_config__: ClassVar = FORBID

    site: Site
    area: Rect
    swarm: Swarm
    algorithm: SearchConfig
    stop: StopRules = field(default_factory=StopRules)
    simulation: Simulation | None = None

    def __post_init__(self) -> None:
        if self.swarm.start is not None and not self.area.contains_rect(self.swarm.start):
            raise ValueError("swarm.start must lie inside the search area")
        if self.swarm.launch is not None and not self.area.contains(self.swarm.launch):
            raise ValueError(f"swarm.launch {self.swarm.launch} lies outside the search area")
        if self.algorithm.n_hat > self.swarm.robots:
            raise ValueError(
                f"algorithm.n_hat ({self.algorithm.n_hat}) exceeds swarm.robots "
                f"({self.swarm.robots}): no territory could ever be declared"
            )
        if self.simulation is not None:
            for k, source in enumerate(self.simulation.sources):
                if not self.area.contains([source.x, source.y]):
                    raise ValueError(
                        f"simulation.sources[{k}] at ({source.x}, {source.y}) lies outside the area"
                    )

    @property
    def start(self) -> Rect:
        return self.swarm.start or self.area
