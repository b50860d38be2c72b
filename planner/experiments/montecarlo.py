"""Monte-Carlo trials of a mission in the in-process simulation, scored against ground truth.

Trial t of seed S always draws from the same streams (``SeedSequence(S).spawn``), whatever the
number of worker processes and wherever they run (``executor``), so results are reproducible
and independent of ``jobs`` and of the cluster.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Hashable, Iterator, Mapping
from dataclasses import dataclass
from statistics import median
from typing import Literal, TypeVar

import numpy as np

from planner.engine import ClassicalCSA, make_engine
from planner.experiments.executor import gather, open_executor
from planner.fleets.sim import SimFleet
from planner.loop import Generation, MissionOutcome, StopReason, run_mission
from planner.mission.schema import Mission
from planner.scoring import ClassicalRequirement, ImprovedRequirement, match_sources
from planner.world.build import field_rng, gas_field, mean_plume
from planner.world.plume import Plume

StopMode = Literal["requirement", "mission"]

DECLARING = ("improved", "improved-paper", "gso", "spso")
"""Engines that declare sources and are held to the strict one-to-one requirement."""


@dataclass(frozen=True)
class TrialResult:
    trial: int
    success: bool
    stop_reason: str
    search_time_h: float
    generations: int
    distance_m: float
    samples: int
    localisation_errors_m: tuple[float, ...]
    false_declarations: int
    missed_sources: int
    territory_fraction: float
    declared: tuple[tuple[float, float], ...]
    matched_sources: tuple[int, ...] = ()
    """Indices of the true sources (all of them, in mission order) that a declaration matched
    one to one within b/2 at the end of the trial: the per-source recall. For the classical
    CSA the declaration is its best."""
    true_sources: int = 0
    """How many sources the scenario has (the length of the per-source recall)."""
    found_time_h: float | None = None
    """Search time at which the strict requirement was first met (None: never)."""
    covered_time_h: float | None = None
    """Search time at which every cell outside the territories had first been sampled."""
    vehicle_time_h: float | None = None
    """The search as the vehicles live it, at the stop: time on station included (asynchronous
    dispatch: the same as ``search_time_h``; synchronous: t_total plus each generation's dwell)."""
    found_vehicle_time_h: float | None = None
    """The vehicles' search time at which the strict requirement was first met."""


def with_algorithm(mission: Mission, algorithm: str | None) -> Mission:
    if algorithm is None or algorithm == mission.algorithm.name:
        return mission
    return dataclasses.replace(mission, algorithm=dataclasses.replace(mission.algorithm, name=algorithm))


def with_dispatch(mission: Mission, dispatch: str) -> Mission:
    """The mission flown with ``dispatch`` ("synchronous" or "asynchronous")."""
    return dataclasses.replace(mission, algorithm=dataclasses.replace(mission.algorithm, dispatch=dispatch))


def trial_streams(seed: int, trial: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The engine's and the world's generators for one trial (independent streams)."""
    engine_seq, world_seq = np.random.SeedSequence([seed, trial]).spawn(2)
    return np.random.default_rng(engine_seq), np.random.default_rng(world_seq)


def build_trial(mission: Mission, seed: int, trial: int) -> tuple[ClassicalCSA, SimFleet, Plume]:
    if mission.simulation is None:
        raise ValueError("the mission has no [simulation] block to simulate")
    sim = mission.simulation
    engine_rng, world_rng = trial_streams(seed, trial)
    plume = mean_plume(sim)  # ground truth (the sources) and the steady map; the fleet samples ``field``
    engine = make_engine(
        mission.search_config,
        mission.area,
        mission.start,
        range(1, mission.swarm.robots + 1),
        engine_rng,
    )
    field = gas_field(sim, field_rng(seed, trial), mission.area)
    fleet = SimFleet(
        field,
        sim.sensor,
        mission.swarm.speed,
        world_rng,
        flight=mission.flight,
        navigation=sim.navigation,
        asynchronous=mission.algorithm.dispatch == "asynchronous",
    )
    return engine, fleet, plume


def requirement_for(mission: Mission, plume: Plume) -> Callable[[ClassicalCSA], bool]:
    cfg = mission.algorithm
    if cfg.name in DECLARING:
        return ImprovedRequirement(plume.sources_xy, cfg.territory_side)
    largest = plume.sources_xy[int(np.argmax(plume.rates))]
    return ClassicalRequirement(largest, cfg.territory_side, cfg.n_hat)


def score(
    mission: Mission,
    engine: ClassicalCSA,
    plume: Plume,
    outcome: MissionOutcome,
    trial: int,
    success: bool,
    found_time_s: float | None = None,
    found_vehicle_time_s: float | None = None,
) -> TrialResult:
    cfg = mission.algorithm
    if cfg.name in DECLARING:
        declared, truth = engine.declared_sources, plume.sources_xy
        territory_fraction = getattr(engine, "territory_fraction", None)
        fraction = territory_fraction() if territory_fraction is not None else 0.0
    else:
        best = engine.best
        declared = np.empty((0, 2)) if best is None else best[0][None, :]
        truth = plume.sources_xy[[int(np.argmax(plume.rates))]]
        fraction = 0.0
    m = match_sources(declared, truth, cfg.territory_side / 2)
    recall = match_sources(declared, plume.sources_xy, cfg.territory_side / 2)
    return TrialResult(
        trial=trial,
        success=success,
        stop_reason=outcome.stop_reason.value,
        search_time_h=outcome.search_time_s / 3600.0,
        generations=outcome.generations,
        distance_m=outcome.distance_m,
        samples=outcome.samples,
        localisation_errors_m=m.errors_m,
        false_declarations=m.false_declarations,
        missed_sources=m.missed_sources,
        territory_fraction=fraction,
        declared=tuple((float(x), float(y)) for x, y in declared),
        matched_sources=tuple(sorted(recall.matched_truth)),
        true_sources=len(plume.sources_xy),
        found_time_h=None if found_time_s is None else found_time_s / 3600.0,
        covered_time_h=None if outcome.covered_time_s is None else outcome.covered_time_s / 3600.0,
        vehicle_time_h=None if outcome.vehicle_time_s is None else outcome.vehicle_time_s / 3600.0,
        found_vehicle_time_h=None if found_vehicle_time_s is None else found_vehicle_time_s / 3600.0,
    )


def run_trial(mission: Mission, seed: int, trial: int, stop_mode: StopMode = "requirement") -> TrialResult:
    """One trial; success is the strict requirement, met during the run or (mission mode) at its end."""
    engine, fleet, plume = build_trial(mission, seed, trial)
    requirement = requirement_for(mission, plume)
    if stop_mode == "requirement":  # the benchmark's rule: requirement or budget, never a stall
        stop = dataclasses.replace(mission.stop, rule="stall", stall_generations=None)
        outcome = run_mission(engine, fleet, stop, requirement)
        success = outcome.stop_reason is StopReason.REQUIREMENT
        found = outcome.search_time_s if success else None
        found_vehicle = outcome.vehicle_time_s if success else None
    else:
        watch = FirstMet(requirement, engine)
        outcome = run_mission(engine, fleet, mission.stop, observer=watch)
        found, found_vehicle, success = watch.search_time_s, watch.vehicle_time_s, requirement(engine)
    return score(mission, engine, plume, outcome, trial, success, found, found_vehicle)


class FirstMet:
    """An observer that notes the search time at which the requirement was first met."""

    def __init__(self, requirement: Callable[[ClassicalCSA], bool], engine: ClassicalCSA) -> None:
        self.requirement = requirement
        self.engine = engine
        self.search_time_s: float | None = None
        self.vehicle_time_s: float | None = None

    def __call__(self, generation: Generation) -> None:
        if self.search_time_s is None and self.engine.generation > 0 and self.requirement(self.engine):
            self.search_time_s = generation.search_time_s
            self.vehicle_time_s = generation.vehicle_time_s


def _run_chunk(args: tuple[Mission, int, list[int], StopMode, bool]) -> list[TrialResult]:
    """A chunk of trials of one mission: flown as one batch where the mission allows (``batch``)."""
    from planner.experiments.batch import run_batch

    mission, seed, trials, stop_mode, batch = args
    if not batch:
        return [run_trial(mission, seed, t, stop_mode) for t in trials]
    return run_batch(mission, seed, trials, stop_mode)


BATCH_CHUNK = 64
"""Most trials a chunk of a batchable mission holds: a batch's cost per trial falls with its size
(benchmarks/simulate_speed.py), while the progress bar advances a chunk at a time."""


def chunk_size(mission: Mission, trials: int, slots: int, batch: bool = True) -> int:
    """Trials per task: for a batchable mission the trials split evenly into as few batches per
    worker slot as keep each within ``BATCH_CHUNK`` (100 trials on 2 processes: one batch of 50
    each, a median 0.545 s against 0.573 s as two of 25, 9 repeats); else four chunks per slot,
    so a slow trial holds up little."""
    from planner.experiments.batch import batchable_mission

    if batch and batchable_mission(mission):
        per_slot = math.ceil(trials / (slots * BATCH_CHUNK))
        return max(1, math.ceil(trials / (slots * per_slot)))
    return max(1, math.ceil(trials / (slots * 4)))


K = TypeVar("K", bound=Hashable)


def run_cells(
    missions: Mapping[K, Mission],
    trials: int,
    seed: int,
    jobs: int = 1,
    stop_mode: StopMode = "requirement",
    progress: Callable[[int], None] | None = None,
    scheduler: str | None = None,
    chunk: int | None = None,
    batch: bool = True,
) -> dict[K, list[TrialResult]]:
    """``trials`` trials of every mission (a cell), all on one executor (see ``executor``).

    Trial t of a cell is ``run_trial(mission, seed, t)`` whatever the executor, the number of
    workers or the chunking, so the results (returned in trial order) never depend on them.
    ``progress(n)`` is called as n more trials finish. ``batch=False`` flies every trial on its own
    (the same numbers, slower: for benchmarks and debugging).
    """
    with open_executor(jobs, scheduler) as workers:
        sizes = {
            key: chunk or chunk_size(mission, trials, workers.slots, batch)
            for key, mission in missions.items()
        }
        tasks = [
            (key, mission, seed, list(range(i, min(i + sizes[key], trials))), stop_mode, batch)
            for key, mission in missions.items()
            for i in range(0, trials, sizes[key])
        ]
        done = None if progress is None else lambda _i, part: progress(len(part))
        parts = gather(workers, _run_chunk, [task[1:] for task in tasks], done)
    results: dict[K, list[TrialResult]] = {key: [] for key in missions}
    for task, part in zip(tasks, parts, strict=True):
        results[task[0]].extend(part)
    return results


def run_trials(
    mission: Mission,
    trials: int,
    seed: int,
    jobs: int = 1,
    stop_mode: StopMode = "requirement",
    progress: Callable[[int], None] | None = None,
    scheduler: str | None = None,
    batch: bool = True,
) -> list[TrialResult]:
    """Run ``trials`` trials, in ``jobs`` processes or on the Dask cluster at ``scheduler``."""
    return run_cells({0: mission}, trials, seed, jobs, stop_mode, progress, scheduler, batch=batch)[0]


@dataclass(frozen=True)
class Summary:
    algorithm: str
    trials: int
    successes: int
    success_rate: float
    success_rate_ci95: tuple[float, float]
    median_search_time_h: float | None
    search_time_quartiles_h: tuple[float, float] | None
    mean_localisation_error_m: float | None
    mean_distance_m: float
    median_generations: float
    mean_samples: float
    mean_false_declarations: float
    mean_missed_sources: float
    mean_territory_fraction: float
    per_source_recall: tuple[float, ...] = ()
    """Share of trials in which each true source (mission order) was matched at the end."""
    median_found_time_h: float | None = None
    """Median over successful trials of the search time at which the requirement was first met."""
    median_overrun: float | None = None
    """Median over successful trials of (search time at the stop) / (search time first met)."""
    median_covered_time_h: float | None = None
    """Median over trials whose coverage completed of the search time it took."""
    median_vehicle_time_h: float | None = None
    """Median over successful trials of the vehicles' search time at the stop (``TrialResult``)."""
    median_found_vehicle_time_h: float | None = None
    """Median over successful trials of the vehicles' search time when the requirement was met."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The 95% Wilson score interval of a binomial proportion.

    Five lines instead of scipy.stats.binomtest, whose import alone costs half a second at every
    command start; tests check it against scipy.
    """
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def _quantiles(values: list[float]) -> Iterator[float]:
    return (float(q) for q in np.quantile(values, [0.25, 0.75]))


def summarise(algorithm: str, results: list[TrialResult]) -> Summary:
    """Success with a 95% Wilson interval; search time over the successful trials."""
    n = len(results)
    k = sum(r.success for r in results)
    low, high = wilson_interval(k, n)
    times = [r.search_time_h for r in results if r.success]
    errors = [e for r in results for e in r.localisation_errors_m]
    return Summary(
        algorithm=algorithm,
        trials=n,
        successes=k,
        success_rate=k / n,
        success_rate_ci95=(low, high),
        median_search_time_h=median(times) if times else None,
        search_time_quartiles_h=tuple(_quantiles(times)) if times else None,  # type: ignore[arg-type]
        mean_localisation_error_m=float(np.mean(errors)) if errors else None,
        mean_distance_m=float(np.mean([r.distance_m for r in results])),
        median_generations=float(median(r.generations for r in results)),
        mean_samples=float(np.mean([r.samples for r in results])),
        mean_false_declarations=float(np.mean([r.false_declarations for r in results])),
        mean_missed_sources=float(np.mean([r.missed_sources for r in results])),
        mean_territory_fraction=float(np.mean([r.territory_fraction for r in results])),
        per_source_recall=_recall(results),
        median_found_time_h=_median([r.found_time_h for r in results if r.success]),
        median_overrun=_median(
            [r.search_time_h / r.found_time_h for r in results if r.success and r.found_time_h]
        ),
        median_covered_time_h=_median([r.covered_time_h for r in results]),
        median_vehicle_time_h=_median([r.vehicle_time_h for r in results if r.success]),
        median_found_vehicle_time_h=_median([r.found_vehicle_time_h for r in results if r.success]),
    )


def _median(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(median(known)) if known else None


def _recall(results: list[TrialResult]) -> tuple[float, ...]:
    """Share of trials that matched each true source at the end (trials of one scenario)."""
    count = max((r.true_sources for r in results), default=0)
    return tuple(sum(i in r.matched_sources for r in results) / len(results) for i in range(count))
