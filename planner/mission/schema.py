"""The mission file as frozen dataclasses: what a field site's plan says, validated on load."""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Annotated, ClassVar, Literal

from annotated_types import Ge, Gt, Le, Len
from pydantic import Discriminator, Tag

from planner.engine.config import SearchConfig
from planner.engine.geometry import Rect
from planner.mission.geo import CMAC, GeoPoint
from planner.mission.links import endpoint_key, expand_template
from planner.world.battery import BatteryModel
from planner.world.intermittent import IntermittentModel
from planner.world.navigation import NavigationModel
from planner.world.plume import PlumeModel, Source
from planner.world.puff import PuffModel
from planner.world.sensor import SensorModel

FORBID: dict = {"extra": "forbid"}

StopRule = Literal["evidence", "stall"]
"""How a mission without ground truth decides it is done ([stop] rule)."""

NestReading = Literal["mean", "max", "p90", "settled"]
"""How a vehicle's gas samples on station become its nest's reading (planner/fleets/nest.py)."""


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

    robots: Annotated[int, Ge(1), Le(10_000)]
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

    rule: StopRule = "evidence"
    """"evidence": end once the area is covered, every gas reading is explained by a declared
    source and no robot stands on undeclared gas (planner/evidence.py; docs/algorithm.md).
    "stall": only the budget and ``stall_generations`` (if given) end it, as before the evidence
    rule. Engines that declare no sources (classical) stop by the budget and the stall count."""
    coverage_cell_m: Annotated[float, Gt(0)] | None = None
    """Side of the evidence rule's coverage cells, metres; None: the engine's own coverage cell
    (``algorithm.extensions.coverage_cell``, b/3 by default), which its robots are sent to sample."""
    flight_time_budget_h: Annotated[float, Gt(0)] = 10.0
    """Search time (the paper's t_total) after which the mission ends, hours."""
    stall_generations: Annotated[int, Ge(1)] | None = None
    """End after this many generations with no new territory (classical: no better best); with
    the evidence rule an optional backstop, whichever comes first."""
    max_generations: Annotated[int, Ge(1)] = 100_000


@dataclass(frozen=True)
class Flight:
    """How the vehicles fly the search: altitude layers, arrival, dwell and sampling."""

    __pydantic_config__: ClassVar = FORBID

    altitude: Annotated[float, Gt(0), Le(1000)] = 10.0
    """The lowest layer, metres above each vehicle's home."""
    layer_separation: Annotated[float, Ge(0), Le(100)] = 3.0
    layers: Annotated[int, Ge(1), Le(255)] = 5
    """Vehicle k flies at altitude + (k mod layers) * layer_separation."""
    min_altitude: Annotated[float, Ge(0)] = 5.0
    max_altitude: Annotated[float, Gt(0), Le(1000)] = 60.0
    arrival_tolerance: Annotated[float, Gt(0)] = 0.5
    """A vehicle has arrived when it is this close to its target horizontally, metres."""
    arrival_timeout_s: Annotated[float, Gt(0)] = 180.0
    """Longest a vehicle may take to arrive in one generation, simulated seconds."""
    dwell_s: Annotated[float, Ge(0)] = 1.0
    """Time on station after arrival while gas samples are collected, simulated seconds."""
    order_slack_s: Annotated[float, Ge(0)] = 2.0
    """Asynchronous dispatch: a vehicle's reading is told to the engine in the order the legs are
    due on the simulation's schedule (distance / speed, then the time on station), so the seed, not
    the machine, decides the search; a vehicle done and waiting this long (its own seconds) for a
    leg due earlier is told anyway (planner/fleets/schedule.py). 0: each as soon as it is in."""
    samples_per_nest: Annotated[int, Ge(1)] = 3
    """Gas samples aggregated into one reading (the last ones taken on station)."""
    nest_reading: NestReading = "mean"
    """How those samples become the nest's reading: their mean, maximum or 90th percentile, or
    "settled": the mean exposure over every on-station sample with the sensor's lag undone by the
    constants below (planner/fleets/nest.py; docs/results.md "Field realism" for the choice)."""
    sensor_rise_s: Annotated[float, Ge(0), Le(3600)] = 0.0
    """The gas sensor's rise time constant from its datasheet, s (TGS2620: 3); for "settled"."""
    sensor_decay_s: Annotated[float, Ge(0), Le(3600)] = 0.0
    """The gas sensor's decay time constant from its datasheet, s (TGS2620: 16); for "settled"."""
    sensor_response_exponent: Annotated[float, Gt(0), Le(2)] = 1.0
    """alpha of the sensor's signal ~ c^alpha, through which its calibrated readings lag; for "settled"."""
    gps_error_m: Annotated[float, Ge(0), Le(100)] = 0.0
    """The GNSS receiver's horizontal position error from its datasheet, standard deviation per
    axis, metres (0: positions taken as exact). The engine is told it (``Mission.search_config``)
    and declares sources from several readings when it is above 0; never read from the simulation."""
    transit_speed: Annotated[float, Gt(0), Le(20)] | None = 5.0
    """Horizontal speed of the deployment flight from the launch out to the first targets, m/s
    (DO_CHANGE_SPEED; the search speed ``swarm.speed`` is set again for generation 1). A copter's
    pack lasts minutes: at the paper's 1 m/s the deployment alone took 45 s of 4.4 min. None: the
    search speed throughout."""
    gas_message: Annotated[str, Len(1, 10)] = "GAS"
    """NAMED_VALUE_FLOAT name of the gas reading."""
    max_gas_reading: Annotated[float, Gt(0)] = 1e6
    """Largest plausible reading; above it (or negative, NaN, infinite) a reading is rejected and
    counted by the ground station, never given to the engine."""
    min_separation: Annotated[float, Ge(0), Le(100)] = 1.0
    """Least horizontal distance, metres, between the targets of two vehicles in one altitude layer
    (0: off). 1 m keeps two copters' rotors apart with a GPS error of a few decimetres while
    leaving the search's b x b territories (6 m in the paper) room for n-hat vehicles per layer."""

    def __post_init__(self) -> None:
        top = self.altitude + (self.layers - 1) * self.layer_separation
        if self.altitude < self.min_altitude:
            raise ValueError(
                f"flight.altitude {self.altitude} is below flight.min_altitude {self.min_altitude}"
            )
        if top > self.max_altitude:
            raise ValueError(f"the top layer ({top} m) is above flight.max_altitude {self.max_altitude}")
        if self.nest_reading == "settled" and self.samples_per_nest < 2:
            raise ValueError("flight.nest_reading = 'settled' needs flight.samples_per_nest >= 2")

    def layer_altitude(self, k: int) -> float:
        return self.altitude + (k % self.layers) * self.layer_separation


@dataclass(frozen=True)
class VehicleLink:
    __pydantic_config__: ClassVar = FORBID

    connection: Annotated[str, Len(1, 300)]
    """A pymavlink connection string: udpin:0.0.0.0:14550, tcp:127.0.0.1:5760, /dev/ttyUSB0, ..."""
    sysid: Annotated[int, Ge(1), Le(255)]


@dataclass(frozen=True)
class Vehicles:
    """Either a template for ``swarm.robots`` vehicles, or an explicit list of links."""

    __pydantic_config__: ClassVar = FORBID

    connection: Annotated[str, Len(1, 300)] = "udpin:0.0.0.0:{14550+10*i}"
    """Template for vehicle i = 0..N-1 (the arithmetic in braces is evaluated, nothing else)."""
    sysid_base: Annotated[int, Ge(1), Le(255)] = 1
    """Vehicle i has system id sysid_base + i."""
    links: tuple[VehicleLink, ...] | None = None

    def resolve(self, count: int) -> tuple[VehicleLink, ...]:
        if self.links is not None:
            return self.links
        return tuple(
            VehicleLink(expand_template(self.connection, i), self.sysid_base + i) for i in range(count)
        )


@dataclass(frozen=True)
class GroundStation:
    __pydantic_config__: ClassVar = FORBID

    sysid: Annotated[int, Ge(1), Le(255)] = 255
    heartbeat_timeout_s: Annotated[float, Gt(0)] = 5.0
    """A vehicle silent this long (simulated seconds) is lost."""
    arm_timeout_s: Annotated[float, Gt(0)] = 120.0
    """How long arming is retried while the autopilot refuses (simulated seconds)."""
    connect_timeout_s: Annotated[float, Gt(0)] = 60.0
    """How long to wait for every vehicle's first heartbeat, wall-clock seconds."""
    low_battery_percent: Annotated[int, Ge(0), Le(100)] = 20
    """The hard floor: a vehicle whose SYS_STATUS battery_remaining falls to this is sent home and
    leaves the search, whatever the reserve estimate says (or when there is none)."""
    land_reserve_percent: Annotated[float, Ge(0), Le(100)] = 20.0
    """The charge a vehicle must still have when it has landed at home, percent: it is sent home
    when its battery_remaining less what it needs to get home and land falls to this
    (planner/fleets/battery.py)."""
    reserve_factor: Annotated[float, Ge(1), Le(10)] = 1.25
    """The charge the estimate says the way home takes is multiplied by this (headwind, a detour,
    a current that rises as the voltage falls)."""
    signing_key_file: Annotated[str, Len(1, 4096)] | None = None
    """MAVLink 2 signing key: a file of 64 hex characters, relative to the mission file's folder."""
    signing_key_env: Annotated[str, Len(1, 200)] | None = None
    """MAVLink 2 signing key: an environment variable holding 64 hex characters (wins when set)."""

    def __post_init__(self) -> None:
        env = self.signing_key_env
        if env is not None and not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", env):
            raise ValueError(
                f"signing_key_env {env!r} is not an environment variable name "
                "(letters, digits and _, not starting with a digit)"
            )


def _plume_kind(value: object) -> str:
    """The union tag of a [simulation.plume] table from its ``kind``; absent means the steady GDM."""
    kind = value.get("kind", "gdm") if isinstance(value, dict) else getattr(value, "kind", "gdm")
    return f"kind={kind}"


PlumeConfig = Annotated[
    Annotated[PlumeModel, Tag("kind=gdm")]
    | Annotated[PuffModel, Tag("kind=puff")]
    | Annotated[IntermittentModel, Tag("kind=intermittent")],
    Discriminator(
        _plume_kind,
        custom_error_type="plume_kind",
        custom_error_message="kind must be 'gdm' (equation (2), the default), 'puff' or 'intermittent'",
    ),
]
"""The gas field of a simulation: kind = "gdm" (equation (2), the default), "puff" or "intermittent"."""


@dataclass(frozen=True)
class Simulation:
    """The world the simulated and mock vehicles fly in; never shown to the search engine."""

    __pydantic_config__: ClassVar = FORBID

    sources: Annotated[tuple[Source, ...], Len(1, 1000)]
    plume: PlumeConfig = PlumeModel()
    sensor: SensorModel = SensorModel()
    navigation: NavigationModel = NavigationModel()
    """GPS error and imperfect arrival of the simulated vehicles (default: perfect)."""
    battery: BatteryModel = BatteryModel()
    """The mock vehicles' packs and current model (default: ArduCopter SITL's, about 7 minutes of
    hover); ``[[simulation.battery.vehicles]]`` gives one vehicle a pack of its own."""
    speedup: Annotated[float, Gt(0), Le(10000)] = 50.0
    """Simulated seconds per wall-clock second for the mock vehicles."""


@dataclass(frozen=True)
class Mission:
    __pydantic_config__: ClassVar = FORBID

    site: Site
    area: Rect
    swarm: Swarm
    algorithm: SearchConfig
    stop: StopRules = field(default_factory=StopRules)
    flight: Flight = field(default_factory=Flight)
    vehicles: Vehicles | None = None
    """Where the vehicles are; without it ``planner run`` starts mock vehicles (sitl_mock)."""
    ground_station: GroundStation = field(default_factory=GroundStation)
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
        if self.algorithm.extensions.position_error_m != 0:
            raise ValueError(
                "algorithm.extensions.position_error_m is set from flight.gps_error_m "
                "(the GNSS receiver's datasheet error): set that instead"
            )
        if self.vehicles is not None:
            try:
                links = self.vehicle_links
            except ValueError as exc:
                raise ValueError(f"vehicles.connection: {exc}") from None
            if len(links) != self.swarm.robots:
                raise ValueError(
                    f"vehicles.links lists {len(links)} vehicles but swarm.robots is {self.swarm.robots}"
                )
            _no_duplicates("system id", [str(link.sysid) for link in links])
            if max(link.sysid for link in links) > 255:
                raise ValueError(
                    f"vehicles: system ids run up to {max(link.sysid for link in links)} "
                    "(sysid_base + swarm.robots - 1): MAVLink allows 1 to 255"
                )
            _no_duplicates("port", [k for k in (endpoint_key(link.connection) for link in links) if k])
            if self.ground_station.sysid in {link.sysid for link in links}:
                raise ValueError(f"ground_station.sysid {self.ground_station.sysid} is also a vehicle's")
        if self.simulation is not None:
            for k, source in enumerate(self.simulation.sources):
                if not self.area.contains([source.x, source.y]):
                    raise ValueError(
                        f"simulation.sources[{k}] at ({source.x}, {source.y}) lies outside the area"
                    )

    @property
    def start(self) -> Rect:
        return self.swarm.start or self.area

    @property
    def search_config(self) -> SearchConfig:
        """What the engine is built with: ``[algorithm]``, told the navigation error of ``[flight]``."""
        if self.flight.gps_error_m == 0:
            return self.algorithm
        ext = replace(self.algorithm.extensions, position_error_m=self.flight.gps_error_m)
        return replace(self.algorithm, extensions=ext)

    @property
    def vehicle_links(self) -> tuple[VehicleLink, ...]:
        return (self.vehicles or Vehicles()).resolve(self.swarm.robots)


def _no_duplicates(what: str, values: list[str]) -> None:
    seen: set[str] = set()
    for value in values:
        if value in seen:
            shown = value.removeprefix("listen:").removeprefix("to:")
            raise ValueError(f"vehicles: duplicate vehicle {what} {shown}")
        seen.add(value)
