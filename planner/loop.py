"""THE mission loop: ask -> fleet -> tell until a stop rule fires.

The in-process simulation, the MAVLink missions and the log replay all run this one loop;
only the fleet differs. Observers see every generation (for logs and live views).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from planner.engine import AreaExhausted, ClassicalCSA, Targets
from planner.engine.extended import coverage_cell
from planner.evidence import Completion, SearchEvidence, territory_centres
from planner.fleets.base import Fleet, FlightReport
from planner.mission.schema import StopRules


class StopReason(StrEnum):
    REQUIREMENT = "requirement met"
    EVIDENCE = "done: area covered, every gas reading explained"
    BUDGET = "flight-time budget spent"
    STALL = "stalled: no new territory"
    MAX_GENERATIONS = "generation limit"
    AREA_EXHAUSTED = "territories cover the whole area"
    NO_ROBOTS = "no robots left"
    TOO_FEW = "fewer robots left than n_hat: no territory can be declared"


@dataclass(frozen=True)
class Generation:
    """One pass of the loop, as an observer sees it."""

    targets: Targets
    report: FlightReport
    search_time_s: float
    completion: Completion | None = None
    """The evidence stop rule's view after this generation (engines that declare sources)."""
    vehicle_time_s: float | None = None
    """The vehicles' search time so far, time on station included (``FlightReport.vehicle_s``)."""


@dataclass(frozen=True)
class MissionOutcome:
    stop_reason: StopReason
    generations: int
    """Generations flown after the deployment."""
    search_time_s: float
    """The paper's t_total: the sum over generations of the slowest robot's flight time."""
    deploy_time_s: float
    distance_m: float
    """Total distance flown by all robots, deployment included."""
    samples: int
    covered_time_s: float | None = None
    """Search time at which every cell outside the territories had first been sampled."""
    completion: Completion | None = None
    """The evidence at the end (engines that declare sources)."""
    vehicle_time_s: float | None = None
    """The search as the vehicles live it: their time from the first search target to the stop,
    time on station included (asynchronous dispatch: the same as ``search_time_s``)."""


Requirement = Callable[[ClassicalCSA], bool]
Observer = Callable[[Generation], None]


def run_mission(
    engine: ClassicalCSA,
    fleet: Fleet,
    stop: StopRules,
    requirement: Requirement | None = None,
    observer: Observer | None = None,
) -> MissionOutcome:
    """Fly the search until the requirement (benchmarks only), the budget or a stall rule ends it."""
    budget_s = stop.flight_time_budget_h * 3600.0
    search_time = deploy_time = distance = vehicle_time = 0.0
    covered_time: float | None = None
    last_progress, progress_mark = 0, _progress_mark(engine)
    reason = StopReason.MAX_GENERATIONS
    needed = robots_needed(engine)
    evidence = evidence_for(engine, stop)
    completion: Completion | None = None
    while engine.generation < stop.max_generations:
        if not engine.active_ids:
            reason = StopReason.NO_ROBOTS
            break
        if len(engine.active_ids) < needed:
            reason = StopReason.TOO_FEW
            break
        try:
            targets = engine.ask()
        except AreaExhausted:
            reason = StopReason.AREA_EXHAUSTED
            break
        deploying = engine.generation < 0
        report = fleet.fly_to(targets)
        if report.dropped is None:
            lost = set(targets.robot_ids) - set(report.robot_ids)
        else:
            lost = set(report.dropped)
        if lost:
            engine.drop(sorted(lost))
        engine.tell(report.robot_ids, report.positions, report.readings)
        if report.path is not None:
            engine.observe_path(report.path.robot_ids, report.path.positions, report.path.readings)
        if report.rejoined:
            engine.readmit(report.rejoined)
        distance += float(report.distances.sum())
        if deploying:
            deploy_time += report.elapsed_s
        else:
            search_time += report.elapsed_s
            vehicle_time += report.elapsed_s if report.vehicle_s is None else report.vehicle_s
        if evidence is not None:
            completion = assess(evidence, engine, report)
            if covered_time is None and completion.covered:
                covered_time = search_time
        if observer is not None:
            observer(Generation(targets, report, search_time, completion, vehicle_time))
        if engine.generation == 0:
            continue
        if requirement is not None and requirement(engine):
            reason = StopReason.REQUIREMENT
            break
        if search_time >= budget_s:
            reason = StopReason.BUDGET
            break
        if stop.rule == "evidence" and completion is not None and completion.done:
            reason = StopReason.EVIDENCE
            break
        mark = _progress_mark(engine)
        if mark != progress_mark:
            progress_mark, last_progress = mark, engine.generation
        elif stop.stall_generations and engine.generation - last_progress >= stop.stall_generations:
            reason = StopReason.STALL
            break
    return MissionOutcome(
        reason,
        engine.generation,
        search_time,
        deploy_time,
        distance,
        engine.samples,
        covered_time,
        completion,
        vehicle_time,
    )


def evidence_for(engine: ClassicalCSA, stop: StopRules) -> SearchEvidence | None:
    """The evidence tracker for engines that declare sources (None for the classical CSA)."""
    if getattr(engine, "territories", None) is None:
        return None
    cfg = engine.config
    return SearchEvidence(engine.area, stop.coverage_cell_m or coverage_cell(cfg), cfg.gas_threshold)


def assess(evidence: SearchEvidence, engine: ClassicalCSA, report: FlightReport) -> Completion:
    """Add the generation's readings to the evidence and judge it against the territories now.

    Readings along the paths count only for an engine that uses them: a simulated fleet records
    them only then, so the rule stops a simulated and a MAVLink mission at the same generation.
    """
    evidence.observe(report.positions, report.readings)
    if report.path is not None and getattr(engine, "uses_path_readings", False):
        evidence.observe(report.path.positions, report.path.readings)
    return evidence.assess(
        territory_centres(engine.territories),  # type: ignore[attr-defined]
        engine.config.territory_side / 2,
        getattr(engine, "visited", None),
    )


def robots_needed(engine: ClassicalCSA) -> int:
    """Fewest robots the search can still succeed with: a territory needs n_hat robots in it.

    Below that the mission ends cleanly (every vehicle home) rather than flying a search that can
    declare nothing new; the classical CSA, which declares no territories, needs one robot.
    """
    if getattr(engine, "territories", None) is None:
        return 1
    return int(engine.config.n_hat)


def _progress_mark(engine: ClassicalCSA) -> object:
    """What counts as progress for the stall rule: a new territory, or (classical) a better best."""
    territories = getattr(engine, "territories", None)
    if territories is not None:
        return sum(len(t.squares) for t in territories)
    best = engine.best
    return None if best is None else float(np.round(best[1], 12))
