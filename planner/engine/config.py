"""Parameters of the search engines: one frozen dataclass for the classical and improved CSA and the peers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

from annotated_types import Ge, Gt, Le, Lt


@dataclass(frozen=True, kw_only=True)
class GSOConfig:
    """Glowworm Swarm Optimization's own parameters (Krishnanand & Ghose's standard values).

    Only the ``gso`` engine reads them; docs/algorithm.md says what each does.
    """

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    rho: Annotated[float, Gt(0), Lt(1)] = 0.4
    """Luciferin decay: l <- (1 - rho) l + gamma J."""
    gamma: Annotated[float, Gt(0)] = 0.6
    """Luciferin gain per unit of reading J."""
    beta: Annotated[float, Ge(0)] = 0.08
    """Decision-range gain: r_d <- min(r_s, max(0, r_d + beta (n_t - |N|)))."""
    n_t: Annotated[int, Ge(1)] = 5
    """Desired number of neighbours."""
    step: Annotated[float, Gt(0)] = 1.0
    """s: distance a glowworm moves toward its chosen neighbour per generation, metres."""
    l0: Annotated[float, Ge(0)] = 5.0
    """Initial luciferin of every glowworm."""
    initial_range: Annotated[float, Gt(0)] = 10.0
    """r_0: initial decision range, metres."""
    sensing_range: Annotated[float, Gt(0)] = 10.0
    """r_s: maximum (sensing) range, the cap on the decision range, metres."""

    def __post_init__(self) -> None:
        if self.initial_range > self.sensing_range:
            raise ValueError(
                f"gso.initial_range ({self.initial_range}) must not exceed gso.sensing_range "
                f"({self.sensing_range}): the decision range is capped at the sensing range"
            )


@dataclass(frozen=True, kw_only=True)
class SPSOConfig:
    """The species-based PSO's own parameters (Li 2004; Parrott & Li 2006).

    Only the ``spso`` engine reads them; docs/algorithm.md ("The second peer") says what each does.
    """

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    chi: Annotated[float, Gt(0), Lt(1)] = 0.7298
    """Clerc's constriction factor: v <- chi (v + c1 r1 (p - x) + c2 r2 (s - x))."""
    c1: Annotated[float, Ge(0)] = 2.05
    """Cognitive coefficient: pull toward the particle's own best."""
    c2: Annotated[float, Ge(0)] = 2.05
    """Social coefficient: pull toward the best of the particle's species seed."""
    species_radius: Annotated[float, Gt(0)] = 5.0
    """r_s: a particle within this distance of a (better) seed joins its species, metres."""
    p_max: Annotated[int, Ge(1)] | None = None
    """Most members of one species (its seed included); the worst of the rest are re-initialised
    at random in the area (Parrott & Li). None: N-hat, the members a source needs to be declared,
    so every other particle is free to search (measured best, docs/algorithm.md)."""
    v_max: Annotated[float, Gt(0)] = 4.0
    """Longest velocity, metres per generation: a copter's flight of one generation."""


@dataclass(frozen=True, kw_only=True)
class ExtensionsConfig:
    """The changes of the default ``improved`` engine beyond the paper (``improved-paper`` ignores them).

    Each can be switched off on its own; with all of them off the ``improved`` engine flies
    exactly the paper-faithful search. docs/algorithm.md ("Beyond the paper") measures each.
    """

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    flight_cap: Annotated[float, Gt(0)] | None = 4.0
    """Longest flight of one generation, metres: a target farther from the robot is brought
    along the straight line to this distance. A generation costs its slowest flight, so this
    caps every generation's cost at flight_cap / speed. None: uncapped, as in the paper."""
    local_best: bool = True
    """Each robot flies (7) around the best gas nest in T0 within ``local_radius`` of itself
    instead of the one global best, so several sources are worked at once."""
    local_radius: Annotated[float, Gt(0)] | None = None
    """Radius of a robot's neighbourhood, metres; None: the rule 2 sqrt(N-hat A / (pi N)), twice
    the radius of the disc that holds N-hat robots on average at the start."""
    coverage: bool = True
    """Robots with no gas nest within reach (and expelled robots) fly toward the nearest cell not
    yet sampled (cells of b/2, distinct cells per robot) instead of the random walk (5)."""
    coverage_cell: Annotated[float, Gt(0)] | None = None
    """Side of the coverage cells, metres; None: b/3. Every cell sampled once puts a reading on
    any above-threshold plume that holds a disc of radius sqrt(2) x cell (0.47 b); with b/2 cells
    (the choice before the evidence stop rule) a weak source in a strong wind was missed in up to
    a third of the trials on random layouts (docs/algorithm.md, "Knowing when the search is done")."""
    coverage_detour: bool = True
    """A coverage flight that would end in a territory goes round it (to the free point within
    ``flight_cap`` of the robot nearest its cell) instead of being sent back out by the expulsion;
    a cell is given up as unreachable only when no such point gets the robot nearer. False: the
    robot gives the cell up at the first such flight (before the evidence stop rule), which marked
    cells across a large territory as sampled that no robot had been near."""
    path_readings: bool = False
    """Readings taken along each flight (``observe_path``) update the nests and the coverage.
    Off by default: measured, it saved little time and cost accuracy with 10 robots."""
    min_group: Annotated[int, Ge(1)] = 3
    """A group declares only with at least max(N-hat, min_group) robots. With N-hat = 2 (the
    paper's 12% rule at 10 robots) a pair that meets on a plume's tail declares before anyone
    has sampled upwind of it; a third robot is one more generation of sampling around the best."""
    declare_gate: Annotated[float, Ge(1)] = 1.0
    """A group declares only where its best reading is at least this multiple of ``gas_threshold``
    (1: the gas gate as it is)."""
    bridge_reach: Annotated[float, Gt(0)] | None = 1.5
    """A new square that overlaps several territories merges (10) only those whose sources lie
    within this many territory sides b of the source of the one it is nearest to; the others stay
    apart (``territory.merge_near``), so a chain of squares on the low gas between two sources does
    not make them one declaration. None: always merge, as in the paper."""
    peak_declaration: bool = True
    """A group declares its square at the best nest in T0 within b/2 of its best member (the
    swarm's memory, path readings included, not only where the members stand now), and only
    once that nest is at least ``peak_age`` generations old, so the group has sampled around it."""
    peak_age: Annotated[int, Ge(1)] = 3
    """With ``peak_declaration``: generations the best nest must have stood unimproved."""
    peak_sides: Annotated[int, Ge(0), Le(16)] = 4
    """With ``peak_declaration``: the best nest must also have a lower reading, taken since it
    was set, within b/2 of it in each of this many equal angular sectors around it (4: every
    quadrant), so a nest on a plume's flank, with higher gas on its upwind side, is not declared
    however few robots there are to sample around it. 0: off."""
    position_error_m: Annotated[float, Ge(0), Le(100)] = 0.0
    """How far the reported positions may be off: the GNSS receiver's horizontal error, standard
    deviation per axis, metres. A mission sets it from ``[flight] gps_error_m`` (never from the
    simulation). 0: positions are exact and declaration is the paper's. Above 0 a group declares
    the reading-weighted mean of the ``max(n_hat, min_group)`` best readings within b/2 of its best
    member (nests included), and only once such an estimate has stayed within this distance of the
    same place for ``confirm_generations`` declaration steps in a row (planner/engine/uncertain.py)."""
    confirm_generations: Annotated[int, Ge(1)] = 3
    """Declaration steps in a row a peak estimate must be seen at one place (GPS-aware declaration only)."""


@dataclass(frozen=True, kw_only=True)
class SearchConfig:
    """What the engines need; every choice the paper leaves open is a field here.

    docs/algorithm.md explains each one with the paper's equation numbers.
    """

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    name: Literal["classical", "improved", "improved-paper", "gso", "spso"] = "improved"
    beta: Annotated[float, Gt(0), Lt(2)] = 1.5
    """Lévy exponent of Mantegna's algorithm (lambda = 1 + beta in equation (6))."""
    explore_step: Annotated[float, Gt(0)] = 3.0
    """Step size a of the random walk (5) while no gas is known, metres."""
    exploit_step: Annotated[float, Gt(0)] = 1.0
    """Step size a of the flight (7) around the current best once gas is known, metres."""
    max_step: Annotated[float, Gt(0)] | None = None
    """Cap on one Lévy step's length, metres; None keeps the paper's uncapped heavy tail."""
    discovery_rate: Annotated[float, Ge(0), Le(1)] = 0.25
    """P_a: chance per generation that a robot's nest is abandoned and rebuilt where it is."""
    gas_threshold: Annotated[float, Ge(0)]
    """Readings at or above this count as gas: switches (5) to (7) and gates declarations.
    Required: it is in the sensor's units, which only the mission knows."""
    n_hat: Annotated[int, Ge(1)] = 5
    """N-hat: robots needed inside one b x b square to declare a territory."""
    territory_side: Annotated[float, Gt(0)] = 6.0
    """b: side of a territory square (9), metres."""
    declaration_period: Annotated[int, Ge(1)] = 1
    """K: territories are declared every K generations."""
    declare_requires_gas: bool = True
    """Declare only where the group's best reading is at or above ``gas_threshold``."""
    settle_generations: Annotated[int, Ge(0)] = 0
    """Declare only where the swarm's best has stayed within ``settle_distance`` for this many
    generations (0: off, as in the paper): a best still climbing a plume is not yet a source."""
    settle_distance: Annotated[float, Gt(0)] = 1.0
    """How far the best may wander while it counts as settled, metres."""
    territory_margin: Annotated[float, Ge(0)] = 0.0
    """Nests within this distance of a territory are not candidates for the best (8), metres."""
    expulsion_step: Annotated[float, Gt(0)] = 10.0
    """Step size of the large Lévy flight that chases robots out of territories, metres."""
    expulsion_retries: Annotated[int, Ge(1)] = 16
    """Flights tried per expelled robot before the deterministic fallback point is taken."""
    gso: GSOConfig = GSOConfig()
    """Parameters of the Glowworm Swarm Optimization peer (``name = "gso"``); n_hat,
    territory_side and gas_threshold above set how it declares sources."""
    spso: SPSOConfig = SPSOConfig()
    """Parameters of the species-based PSO peer (``name = "spso"``); it declares like GSO."""
    dispatch: Literal["synchronous", "asynchronous"] = "synchronous"
    """synchronous: the paper's generation (every robot is asked, flies and is told together);
    asynchronous: each robot is asked for its next target as soon as it has told its own nest
    reading, and a generation is as many nest readings as there are active robots (the default
    ``improved`` engine only; docs/algorithm.md, "Asynchronous dispatch")."""
    extensions: ExtensionsConfig = ExtensionsConfig()
    """What the default ``improved`` engine changes beyond the paper; ``improved-paper`` is the
    paper-faithful search and ignores this table."""

    def __post_init__(self) -> None:
        if self.dispatch == "asynchronous" and self.name != "improved":
            raise ValueError(
                f'dispatch = "asynchronous" is defined for the default "improved" engine only, not for '
                f"{self.name!r}: the paper's searches and the peers keep the synchronous generation"
            )
        if self.name == "spso" and self.spso.p_max is not None and self.spso.p_max < self.n_hat:
            raise ValueError(
                f"spso.p_max ({self.spso.p_max}) must be at least n_hat ({self.n_hat}): a species "
                "is capped at p_max members, so fewer than N-hat robots would stay on a source to declare it"
            )
        if self.territory_margin >= self.territory_side / 2:
            raise ValueError(
                f"territory_margin ({self.territory_margin}) must be below half the territory side "
                f"({self.territory_side / 2}): at or past it, groups at a territory's edge no longer "
                "overlap it and are declared as new sources instead of merging"
            )
