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
        self.asynchronous = fleet.asynchronous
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
        count, robots = len(self.trials), self.mission.swarm.robots
        batch = BatchedCSA(self.engines)
        fleet = _EventFleet(count, robots, self.speed, self.station_s) if self.asynchronous else None
        lanes = np.arange(count)  # trial slot of each lane still in the batch
        search, deploy, distance, vehicle = (np.zeros(count) for _ in range(4))
        covered: list[float | None] = [None] * count
        found: list[tuple[float, float] | None] = [None] * count
        met = np.array([req(engine) for req, engine in zip(self.requirements, self.engines, strict=True)])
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
        stall = self.stop.stall_generations

        def finish(keep: NDArray[np.bool_], reason: StopReason | list[StopReason]) -> None:
            nonlocal lanes
            for j, slot in enumerate(lanes[~keep]):
                reasons[slot] = reason if isinstance(reason, StopReason) else reason[j]
            batch.retire(keep)
            if fleet is not None:
                fleet.keep(keep)
            lanes = lanes[keep]

        while len(lanes):
            over = batch.generations >= self.stop.max_generations
            if over.any():
                finish(~over, StopReason.MAX_GENERATIONS)
                if not len(lanes):
                    break
            if fleet is None:
                goal, exhausted = batch.ask()
                asked = None
            else:
                asked, goal, exhausted = batch.ask_idle()
            if exhausted.any():
                if asked is None:
                    goal = goal[~exhausted]
                else:
                    goal = goal[~exhausted[np.nonzero(asked)[0]]]
                    asked = asked[~exhausted]
                finish(~exhausted, StopReason.AREA_EXHAUSTED)
                if not len(lanes):
                    break
            deploying = batch.generations < 0
            if fleet is None:
                origin = goal if deploying[0] else batch.positions
                flown = np.sqrt(((goal - origin) ** 2).sum(axis=2))
                elapsed = flown.max(axis=1, initial=0.0) / self.speed
                legs = flown.sum(axis=1)
                stop = goal.reshape(-1, 2)
                readings = self.field.concentration(stop)
                batch.tell(goal, readings.reshape(goal.shape[:2]))
                told = np.ones((len(lanes), robots), dtype=bool)
                on_station = elapsed + self.station_s
            else:
                fleet.dispatch(asked, goal)
                told, stop, elapsed, legs = fleet.report()
                readings = self.field.concentration(stop)
                batch.tell_some(told, stop, readings)
                on_station = elapsed
            distance[lanes] += legs
            deploy[lanes[deploying]] += elapsed[deploying]
            search[lanes[~deploying]] += elapsed[~deploying]
            vehicle[lanes[~deploying]] += on_station[~deploying]
            rows, cols = evidence._cells(stop)
            slots = lanes[np.nonzero(told)[0]]
            sampled[slots, rows, cols] = True
            np.maximum.at(peak, (slots, rows, cols), readings)
            for t in batch.declared_now:
                lane, slot = batch.lanes[t], lanes[t]
                centres = evidence.centres.reshape(-1, 2)
                owned[slot] = in_squares(centres, lane._centres, half).reshape(evidence.shape)
                met[slot] = self.requirements[slot](lane)
                last_progress[slot] = batch.generations[t]
            seen = sampled[lanes] | batch.visited if own_grid else sampled[lanes]
            is_covered = ~(~owned[lanes] & ~seen).any(axis=(1, 2))
            for t in np.flatnonzero(is_covered):
                if covered[lanes[t]] is None:
                    covered[lanes[t]] = float(search[lanes[t]])
            generation = batch.generations
            if self.stop_mode == "mission":
                for t in np.flatnonzero(met[lanes] & (generation > 0)):
                    if found[lanes[t]] is None:
                        found[lanes[t]] = (float(search[lanes[t]]), float(vehicle[lanes[t]]))
            stopping: list[StopReason | None] = [None] * len(lanes)
            judged = generation != 0  # the loop judges nothing in generation 0
            if self.stop_mode == "requirement":
                for t in np.flatnonzero(judged & met[lanes]):
                    stopping[t] = StopReason.REQUIREMENT
            for t in np.flatnonzero(judged & (search[lanes] >= budget_s)):
                stopping[t] = stopping[t] or StopReason.BUDGET
            if self.stop.rule == "evidence":
                for t in np.flatnonzero(judged & is_covered):
                    if stopping[t] is None and self._explained(batch, t, lanes[t]):
                        stopping[t] = StopReason.EVIDENCE
            if stall:
                for t in np.flatnonzero(judged & (generation - last_progress[lanes] >= stall)):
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
        half = lane.config.territory_side / 2
        return self.evidence[slot].assess(lane._centres, half, batch.visited[t]).done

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
