"""A chunk of Monte-Carlo trials flown as one batch: the trial axis of issue 18.

``run_batch`` flies trials of one mission together through a ``BatchedCSA`` in the paper's ideal
world (steady plume, ideal sensor, exact positions), with synchronous or asynchronous dispatch,
and gives every trial the ``TrialResult`` that ``run_trial`` gives it alone: the mission loop of
``planner.loop`` step for step, with a trial axis, over the ideal ``SimFleet``'s flights. Trial t
of seed S still draws only from ``SeedSequence([S, t])``, so results depend neither on the batch
nor on the number of processes. Any other mission is flown one trial at a time
(``batchable_mission`` says which).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from planner.engine.batch import BatchedCSA, batchable
from planner.engine.extended import ExtendedCSA, coverage_cell
from planner.engine.geometry import FloatArray, in_squares
from planner.evidence import SearchEvidence
from planner.experiments.montecarlo import (
    StopMode,
    TrialResult,
    build_trial,
    requirement_for,
    run_trial,
    score,
)
from planner.loop import MissionOutcome, StopReason
from planner.mission.schema import Mission
from planner.world.plume import Plume


def batchable_mission(mission: Mission) -> bool:
    """Whether trials of ``mission`` can fly as a batch: the default engine in the ideal world."""
    sim = mission.simulation
    if sim is None or sim.sensor.kind != "ideal" or mission.swarm.robots < mission.algorithm.n_hat:
        return False
    engine, fleet, _ = build_trial(mission, 0, 0)
    return (
        batchable(engine) and not fleet.time_stepped and fleet.launch is None and type(fleet.field) is Plume
    )


def run_batch(mission: Mission, seed: int, trials: list[int], stop_mode: StopMode) -> list[TrialResult]:
    """``[run_trial(mission, seed, t, stop_mode) for t in trials]``, flown together when the
    mission is batchable."""
    if len(trials) < 2 or not batchable_mission(mission):
        return [run_trial(mission, seed, t, stop_mode) for t in trials]
    return _Batch(mission, seed, trials, stop_mode).run()


def sums_in_order(values: FloatArray, mask: NDArray[np.bool_]) -> FloatArray:
    """For each row, ``values[row][mask[row]].sum()`` bit for bit: numpy adds fewer than eight
    numbers one after another (as a running sum does, the masked-out zeros changing nothing) and
    eight or more pairwise, so those rows are summed as numpy sums them."""
    out = np.cumsum(np.where(mask, values, 0.0), axis=1)[:, -1]
    for row in np.flatnonzero(mask.sum(axis=1) >= 8):
        out[row] = values[row][mask[row]].sum()
    return out


class _EventFleet:
    """The asynchronous ideal ``SimFleet`` of every lane: each robot flies its own leg (distance /
    speed, then the time on station) from the moment it is given a target; each report is of the
    robots of a lane done first (``SimFleet._fly_asynchronous``)."""

    def __init__(self, lanes: int, robots: int, speed: float, station_s: float) -> None:
        self.speed, self.station_s = speed, station_s
        self.done = np.full((lanes, robots), np.inf)
        self.goal = np.full((lanes, robots, 2), np.nan)
        self.here = np.full((lanes, robots, 2), np.nan)
        self.leg = np.zeros((lanes, robots))
        self.time_s = np.zeros(lanes)

    def keep(self, keep: NDArray[np.bool_]) -> None:
        for name in ("done", "goal", "here", "leg", "time_s"):
            setattr(self, name, getattr(self, name)[keep])

    def dispatch(self, sel: NDArray[np.bool_], goals: FloatArray) -> None:
        lane_of, robot = np.nonzero(sel)
        here = self.here[lane_of, robot]
        placed = np.isfinite(here[:, 0])  # never flown: placed on its target, as the paper deploys
        start = np.where(placed[:, None], here, goals)
        distance = np.hypot(goals[:, 0] - start[:, 0], goals[:, 1] - start[:, 1])
        duration = np.where(placed, distance / self.speed + self.station_s, 0.0)
        self.done[lane_of, robot] = self.time_s[lane_of] + duration
        self.goal[lane_of, robot] = goals
        self.leg[lane_of, robot] = distance

    def report(self) -> tuple[NDArray[np.bool_], FloatArray, FloatArray, FloatArray]:
        """Who reports in each lane, where they are (flat), how long since the lane's last report,
        and the metres their legs flew (summed per lane as the one-trial loop sums them)."""
        first = self.done.min(axis=1)
        reporting = self.done == first[:, None]
        stop = self.goal[reporting]
        self.here[reporting] = stop
        self.done[reporting] = np.inf
        elapsed = first - self.time_s
        self.time_s = first
        return reporting, stop, elapsed, sums_in_order(self.leg, reporting)


class _Step(NamedTuple):
    """One step of every lane: who was told (T, N), where (flat, in that order) and what they read,
    and for each lane the elapsed time, the metres flown and the vehicles' time."""

    told: NDArray[np.bool_]
    stop: FloatArray
    readings: FloatArray
    elapsed: FloatArray
    legs: FloatArray
    vehicle_s: FloatArray


@dataclass
class _Tally:
    """What the one-trial loop keeps in its locals, for every trial slot of the batch."""

    count: int
    search: FloatArray = field(init=False)
    deploy: FloatArray = field(init=False)
    distance: FloatArray = field(init=False)
    vehicle: FloatArray = field(init=False)
    last_progress: NDArray[np.int64] = field(init=False)
    covered: list[float | None] = field(init=False)
    found: list[tuple[float, float] | None] = field(init=False)
    reasons: list[StopReason | None] = field(init=False)

    def __post_init__(self) -> None:
        self.search, self.deploy, self.distance, self.vehicle = (np.zeros(self.count) for _ in range(4))
        self.last_progress = np.zeros(self.count, dtype=np.int64)
        self.covered = [None] * self.count
        self.found = [None] * self.count
        self.reasons = [None] * self.count


class _EvidenceStack:
    """Every trial's ``SearchEvidence`` over one (T, rows, cols) stack: the coverage test for all
    of them at once; the trial's own object (viewing its slice) for the explained-gas test."""

    def __init__(self, evidence: list[SearchEvidence], half_side: float) -> None:
        self.evidence, self.half = evidence, half_side
        self.sampled = np.stack([e.sampled for e in evidence])
        self.peak = np.stack([e.peak for e in evidence])
        for k, e in enumerate(evidence):
            e.sampled, e.peak = self.sampled[k], self.peak[k]
        self.owned = np.zeros_like(self.sampled)

    def observe(self, slots: NDArray[np.intp], points: FloatArray, readings: FloatArray) -> None:
        """``SearchEvidence.observe`` of each point in its trial's grid."""
        rows, cols = self.evidence[0]._cells(points)
        self.sampled[slots, rows, cols] = True
        np.maximum.at(self.peak, (slots, rows, cols), readings)

    def territories(self, slot: int, centres: FloatArray) -> None:
        """A trial's territory squares changed: the cells they own."""
        grid = self.evidence[0]
        self.owned[slot] = in_squares(grid.centres.reshape(-1, 2), centres, self.half).reshape(grid.shape)

    def covered(self, slots: NDArray[np.intp], visited: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Whether every free cell of each trial is sampled (or marked done by its engine)."""
        seen = self.sampled[slots]
        if visited.shape[1:] == seen.shape[1:]:
            seen = seen | visited
        return ~(~self.owned[slots] & ~seen).any(axis=(1, 2))

    def explained(self, slot: int, centres: FloatArray, visited: NDArray[np.bool_]) -> bool:
        """The evidence rule's second half for a covered trial: every gas reading explained."""
        return self.evidence[slot].assess(centres, self.half, visited).done


class _Batch:
    """The mission loop of ``planner.loop.run_mission`` over a trial axis, for the ideal world's
    ``SimFleet`` (a flight is the straight line to the target, one reading there)."""

    def __init__(self, mission: Mission, seed: int, trials: list[int], stop_mode: StopMode) -> None:
        built = [build_trial(mission, seed, t) for t in trials]
        self.mission, self.trials, self.stop_mode = mission, list(trials), stop_mode
        self.engines: list[ExtendedCSA] = [engine for engine, _, _ in built]  # type: ignore[misc]
        self.plumes = [plume for _, _, plume in built]
        fleet = built[0][1]
        self.field, self.speed, self.station_s = fleet.field, fleet.speed, fleet.station_s
        self.requirements = [requirement_for(mission, plume) for plume in self.plumes]
        self.stop = mission.stop
        if stop_mode == "requirement":  # as run_trial: the requirement or the budget, never a stall
            self.stop = dataclasses.replace(mission.stop, rule="stall", stall_generations=None)
        cfg = mission.search_config
        cell = self.stop.coverage_cell_m or coverage_cell(cfg)
        evidence = [SearchEvidence(mission.area, cell, cfg.gas_threshold) for _ in trials]
        self.evidence = _EvidenceStack(evidence, cfg.territory_side / 2)
        self.batch = BatchedCSA(self.engines)
        count = len(trials)
        self.asynchronous = fleet.asynchronous
        self.fleet = (
            _EventFleet(count, len(self.engines[0].robot_ids), fleet.speed, fleet.station_s)
            if self.asynchronous
            else None
        )
        """The asynchronous event fleet of every lane (synchronous flights need no state)."""
        self.lanes = np.arange(count)
        """The trial slot of each lane still in the batch."""
        self._deploying = np.ones(count, dtype=bool)
        """Which lanes the step being flown deploys (their generation is still -1)."""
        self.tally = _Tally(count)
        self.met = np.array([req(e) for req, e in zip(self.requirements, self.engines, strict=True)])
        """Whether each trial meets its requirement (it changes only with its territories)."""

    def run(self) -> list[TrialResult]:
        batch, tally = self.batch, self.tally
        while len(self.lanes):
            over = batch.generations >= self.stop.max_generations
            if over.any():
                self._finish(~over, StopReason.MAX_GENERATIONS)
                if not len(self.lanes):
                    break
            step = self._fly()
            if step is None:
                continue
            told, stop, readings, elapsed, legs, vehicle_s = step
            lanes, deploying = self.lanes, self._deploying
            tally.distance[lanes] += legs
            tally.deploy[lanes[deploying]] += elapsed[deploying]
            tally.search[lanes[~deploying]] += elapsed[~deploying]
            tally.vehicle[lanes[~deploying]] += vehicle_s[~deploying]
            self.evidence.observe(lanes[np.nonzero(told)[0]], stop, readings)
            for t in batch.declared_now:
                slot = lanes[t]
                self.evidence.territories(slot, batch.lanes[t]._centres)
                self.met[slot] = self.requirements[slot](batch.lanes[t])
                tally.last_progress[slot] = batch.generations[t]
            covered = self.evidence.covered(lanes, batch.visited)
            for t in np.flatnonzero(covered):
                if tally.covered[lanes[t]] is None:
                    tally.covered[lanes[t]] = float(tally.search[lanes[t]])
            if self.stop_mode == "mission":  # FirstMet
                for t in np.flatnonzero(self.met[lanes] & (batch.generations > 0)):
                    if tally.found[lanes[t]] is None:
                        tally.found[lanes[t]] = (
                            float(tally.search[lanes[t]]),
                            float(tally.vehicle[lanes[t]]),
                        )
            stopping = self._stopping(covered)
            keep = np.array([s is None for s in stopping])
            if not keep.all():
                self._finish(keep, [s for s in stopping if s is not None])
        return [self._score(k) for k in range(len(self.trials))]

    def _fly(self) -> _Step | None:
        """Ask, fly and tell one step of every lane (None: no lane is left, the area exhausted)."""
        batch, fleet = self.batch, self.fleet
        if self.asynchronous:
            asked, goal, exhausted = batch.ask_idle()
        else:
            goal, exhausted = batch.ask()
        if exhausted.any():
            goal = goal[~exhausted[np.nonzero(asked)[0]]] if self.asynchronous else goal[~exhausted]
            if self.asynchronous:
                asked = asked[~exhausted]
            self._finish(~exhausted, StopReason.AREA_EXHAUSTED)
            if not len(self.lanes):
                return None
        self._deploying = batch.generations < 0
        if fleet is not None:
            fleet.dispatch(asked, goal)
            told, stop, elapsed, legs = fleet.report()
            readings = self.field.concentration(stop)
            batch.tell_some(told, stop, readings)
            return _Step(told, stop, readings, elapsed, legs, elapsed)
        origin = goal if self._deploying[0] else batch.positions
        flown = np.sqrt(((goal - origin) ** 2).sum(axis=2))
        elapsed = flown.max(axis=1, initial=0.0) / self.speed
        stop = goal.reshape(-1, 2)
        readings = self.field.concentration(stop)
        batch.tell(goal, readings.reshape(goal.shape[:2]))
        told = np.ones(goal.shape[:2], dtype=bool)
        return _Step(told, stop, readings, elapsed, flown.sum(axis=1), elapsed + self.station_s)

    def _stopping(self, covered: NDArray[np.bool_]) -> list[StopReason | None]:
        """The stop rule that ends each lane now, in the one-trial loop's order (None: it flies on)."""
        batch, lanes, tally = self.batch, self.lanes, self.tally
        generation = batch.generations
        stopping: list[StopReason | None] = [None] * len(lanes)
        judged = generation != 0  # the loop judges nothing in generation 0
        if self.stop_mode == "requirement":
            for t in np.flatnonzero(judged & self.met[lanes]):
                stopping[t] = StopReason.REQUIREMENT
        for t in np.flatnonzero(judged & (tally.search[lanes] >= self.stop.flight_time_budget_h * 3600.0)):
            stopping[t] = stopping[t] or StopReason.BUDGET
        if self.stop.rule == "evidence":
            for t in np.flatnonzero(judged & covered):
                lane = batch.lanes[t]
                if stopping[t] is None and self.evidence.explained(lanes[t], lane._centres, batch.visited[t]):
                    stopping[t] = StopReason.EVIDENCE
        stall = self.stop.stall_generations
        if stall:
            for t in np.flatnonzero(judged & (generation - tally.last_progress[lanes] >= stall)):
                stopping[t] = stopping[t] or StopReason.STALL
        return stopping

    def _finish(self, keep: NDArray[np.bool_], reason: StopReason | list[StopReason]) -> None:
        """Retire the lanes not in ``keep``, each stopped by ``reason`` (one, or one each)."""
        for j, slot in enumerate(self.lanes[~keep]):
            self.tally.reasons[slot] = reason if isinstance(reason, StopReason) else reason[j]
        self.batch.retire(keep)
        if self.fleet is not None:
            self.fleet.keep(keep)
        self.lanes = self.lanes[keep]

    def _score(self, k: int) -> TrialResult:
        engine, tally = self.engines[k], self.tally
        reason = tally.reasons[k]
        assert reason is not None
        outcome = MissionOutcome(
            reason,
            engine.generation,
            float(tally.search[k]),
            float(tally.deploy[k]),
            float(tally.distance[k]),
            engine.samples,
            tally.covered[k],
            None,
            float(tally.vehicle[k]),
        )
        if self.stop_mode == "requirement":
            success = reason is StopReason.REQUIREMENT
            when = (outcome.search_time_s, outcome.vehicle_time_s) if success else (None, None)
        else:
            success = self.requirements[k](engine)
            when = tally.found[k] or (None, None)
        return score(self.mission, engine, self.plumes[k], outcome, self.trials[k], success, *when)
