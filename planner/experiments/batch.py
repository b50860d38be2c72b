"""A chunk of Monte-Carlo trials flown as one batch: the trial axis of issue 18.

``run_batch`` flies trials of one mission together through a ``BatchedCSA`` in the paper's ideal
world (steady plume, ideal sensor, exact positions, synchronous dispatch), and gives every trial
the ``TrialResult`` that ``run_trial`` gives it alone: the same mission loop (``planner.loop``),
step for step, with a trial axis. Trial t of seed S still draws only from ``SeedSequence([S, t])``,
so results depend neither on the batch nor on the number of processes. Any other mission is
flown one trial at a time (``batchable_mission`` says which).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from planner.engine.batch import BatchedCSA, batchable
from planner.engine.extended import ExtendedCSA, coverage_cell
from planner.engine.geometry import in_squares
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
        batchable(engine)
        and not fleet.time_stepped
        and not fleet.asynchronous
        and fleet.launch is None
        and type(fleet.field) is Plume
    )


def run_batch(mission: Mission, seed: int, trials: list[int], stop_mode: StopMode) -> list[TrialResult]:
    """``[run_trial(mission, seed, t, stop_mode) for t in trials]``, flown together when the
    mission is batchable."""
    if len(trials) < 2 or not batchable_mission(mission):
        return [run_trial(mission, seed, t, stop_mode) for t in trials]
    return _Batch(mission, seed, trials, stop_mode).run()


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
        self.evidence = [
            SearchEvidence(mission.area, self.stop.coverage_cell_m or coverage_cell(cfg), cfg.gas_threshold)
            for _ in trials
        ]

    def run(self) -> list[TrialResult]:
        count = len(self.trials)
        batch = BatchedCSA(self.engines)
        lanes = np.arange(count)  # trial slot of each lane still in the batch
        search, deploy, distance, vehicle = (np.zeros(count) for _ in range(4))
        covered: list[float | None] = [None] * count
        found: list[tuple[float, float] | None] = [None] * count
        met = np.array([req(engine) for req, engine in zip(self.requirements, self.engines, strict=True)])
        squares = np.zeros(count, dtype=np.int64)
        last_progress = np.zeros(count, dtype=np.int64)
        reasons: list[StopReason | None] = [None] * count
        evidence = self.evidence[0]
        sampled = np.stack([e.sampled for e in self.evidence])
        peak = np.stack([e.peak for e in self.evidence])
        for k, e in enumerate(self.evidence):
            e.sampled, e.peak = sampled[k], peak[k]
        owned = np.zeros_like(sampled)
        half = self.mission.search_config.territory_side / 2
        own_grid = batch.visited.shape[1:] == evidence.shape
        budget_s = self.stop.flight_time_budget_h * 3600.0
        declaring_rule = self.stop.rule == "evidence"

        def finish(keep: np.ndarray, reason: StopReason | list[StopReason]) -> None:
            nonlocal lanes
            for j, slot in enumerate(lanes[~keep]):
                reasons[slot] = reason if isinstance(reason, StopReason) else reason[j]
            batch.retire(keep)
            lanes = lanes[keep]

        while len(lanes):
            if batch.generation >= self.stop.max_generations:
                finish(np.zeros(len(lanes), dtype=bool), StopReason.MAX_GENERATIONS)
                break
            goal, exhausted = batch.ask()
            if exhausted.any():
                goal = goal[~exhausted]
                finish(~exhausted, StopReason.AREA_EXHAUSTED)
                if not len(lanes):
                    break
            deploying = batch.generation < 0
            origin = goal if deploying else batch.positions
            flown = np.sqrt(((goal - origin) ** 2).sum(axis=2))
            readings = self.field.concentration(goal.reshape(-1, 2)).reshape(goal.shape[:2])
            elapsed = flown.max(axis=1, initial=0.0) / self.speed
            batch.tell(goal, readings)
            distance[lanes] += flown.sum(axis=1)
            if deploying:
                deploy[lanes] += elapsed
            else:
                search[lanes] += elapsed
                vehicle[lanes] += elapsed + self.station_s
            rows, cols = evidence._cells(goal.reshape(-1, 2))
            slots = np.repeat(lanes, goal.shape[1])
            sampled[slots, rows, cols] = True
            np.maximum.at(peak, (slots, rows, cols), readings.reshape(-1))
            for t in batch.declared_now:
                lane = batch.lanes[t]
                owned[lanes[t]] = in_squares(evidence.centres.reshape(-1, 2), lane._centres, half).reshape(
                    evidence.shape
                )
                squares[lanes[t]] = len(lane._centres)
                met[lanes[t]] = self.requirements[lanes[t]](lane)
            seen = sampled[lanes] | batch.visited if own_grid else sampled[lanes]
            is_covered = ~(~owned[lanes] & ~seen).any(axis=(1, 2))
            for t in np.flatnonzero(is_covered):
                if covered[lanes[t]] is None:
                    covered[lanes[t]] = float(search[lanes[t]])
            generation = batch.generation
            if self.stop_mode == "mission" and generation > 0:
                for t in np.flatnonzero(met[lanes]):
                    if found[lanes[t]] is None:
                        found[lanes[t]] = (float(search[lanes[t]]), float(vehicle[lanes[t]]))
            if generation == 0:
                continue
            stopping: list[StopReason | None] = [None] * len(lanes)
            if self.stop_mode == "requirement":
                for t in np.flatnonzero(met[lanes]):
                    stopping[t] = StopReason.REQUIREMENT
            for t in np.flatnonzero(search[lanes] >= budget_s):
                stopping[t] = stopping[t] or StopReason.BUDGET
            if declaring_rule:
                for t in np.flatnonzero(is_covered):
                    if stopping[t] is None and self._explained(batch, t, lanes[t]):
                        stopping[t] = StopReason.EVIDENCE
            for t in batch.declared_now:
                last_progress[lanes[t]] = generation
            stall = self.stop.stall_generations
            if stall:
                for t in np.flatnonzero(generation - last_progress[lanes] >= stall):
                    stopping[t] = stopping[t] or StopReason.STALL
            keep = np.array([s is None for s in stopping])
            if not keep.all():
                finish(keep, [s for s in stopping if s is not None])
        return [
            self._score(k, reasons[k], search, deploy, distance, vehicle, covered, found)
            for k in range(count)
        ]

    def _explained(self, batch: BatchedCSA, t: int, slot: int) -> bool:
        """The evidence rule's second half for a covered lane: every gas reading explained."""
        lane = batch.lanes[t]
        completion = self.evidence[slot].assess(
            lane._centres, lane.config.territory_side / 2, batch.visited[t]
        )
        return completion.done

    def _score(self, k, reason, search, deploy, distance, vehicle, covered, found) -> TrialResult:  # type: ignore[no-untyped-def]
        engine = self.engines[k]
        outcome = MissionOutcome(
            reason,
            engine.generation,
            float(search[k]),
            float(deploy[k]),
            float(distance[k]),
            engine.samples,
            covered[k],
            None,
            float(vehicle[k]),
        )
        if self.stop_mode == "requirement":
            success = reason is StopReason.REQUIREMENT
            when = (outcome.search_time_s, outcome.vehicle_time_s) if success else (None, None)
        else:
            success = self.requirements[k](engine)
            when = found[k] or (None, None)
        return score(self.mission, engine, self.plumes[k], outcome, self.trials[k], success, *when)
