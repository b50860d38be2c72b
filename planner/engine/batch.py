"""Many trials of the default engine as one state with a trial axis (issue 18, batched trials).

A ``BatchedCSA`` steps T lanes together, each a whole ``ExtendedCSA`` whose per-robot arrays are
views of the batch's (T, N, ...) arrays. What every generation does to every lane (the Lévy
steps, the local bests, the flight cap, the nest updates, the sides sampled around each nest, the
coverage marks and the test of whether any nest could declare) runs once over all lanes; what is
irregular (the coverage assignment, detours round territories, expulsion, the declaration step)
runs through the lane's own methods, and only in the lanes where it can change something. Each
lane draws from its own generator in the order a lone engine draws, so lane t flies exactly the
trial a lone engine flies from the same generator: the batch changes the cost, not the numbers
(tests/test_batch.py holds them equal, and ``benchmarks/golden_trials.py`` to the last bit).

Synchronous dispatch, every robot active and told every generation (the in-process ideal
world): ``batchable`` says whether an engine can be a lane. Pure: no clock, no socket, no plume.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from planner.engine.extended import ExtendedCSA, cap_flights
from planner.engine.geometry import FloatArray
from planner.engine.levy import mantegna_sigma
from planner.engine.territory import AreaExhausted

LANE_ARRAYS = (
    "positions",
    "readings",
    "nest_positions",
    "nest_fitness",
    "nest_generation",
    "nest_sides",
    "visited",
)
"""The per-robot (and coverage) arrays a lane keeps as views of the batch's."""


def batchable(engine: object) -> bool:
    """Whether ``engine`` can be a lane: the default engine with its extensions on, synchronous,
    exact positions, no settling rule and no readings along the paths."""
    if type(engine) is not ExtendedCSA or not engine._extended or engine.asynchronous:
        return False
    cfg, ext = engine.config, engine.config.extensions
    return (
        ext.position_error_m == 0
        and not ext.path_readings
        and cfg.settle_generations == 0
        and engine.generation < 0
        and bool(engine.active.all())
    )


class BatchedCSA:
    """T lanes of the default engine, asked and told together (``ask``: (T, N, 2); ``tell``)."""

    def __init__(self, lanes: Sequence[ExtendedCSA]) -> None:
        if not lanes:
            raise ValueError("a batch needs at least one lane")
        first = lanes[0]
        for lane in lanes:
            if not batchable(lane):
                raise ValueError("every lane must be a fresh synchronous default engine (see batchable)")
            if (lane.config, lane.area, lane.start, lane.robot_ids) != (
                first.config,
                first.area,
                first.start,
                first.robot_ids,
            ):
                raise ValueError("every lane must fly the same search (config, area, start, robots)")
        self.config, self.area, self.start = first.config, first.area, first.start
        self.lanes: list[ExtendedCSA] = list(lanes)
        self.robots = len(first.robot_ids)
        self.generation = -1
        stacked = {name: np.stack([getattr(lane, name) for lane in lanes]) for name in LANE_ARRAYS}
        self._adopt(stacked)
        self._half = self.config.territory_side / 2
        self._reach = self._half + self.config.territory_margin
        self._sigma = mantegna_sigma(self.config.beta)
        self._refresh_centres()

    # -- the lanes' state ------------------------------------------------------------------------

    def _adopt(self, arrays: dict[str, NDArray]) -> None:
        """Make ``arrays`` the batch's state and every lane's arrays views of them."""
        for name, values in arrays.items():
            setattr(self, name, values)
            for t, lane in enumerate(self.lanes):
                setattr(lane, name, values[t])

    def retire(self, keep: NDArray[np.bool_]) -> list[ExtendedCSA]:
        """Take the lanes not in ``keep`` out of the batch (they keep copies of their arrays, so
        they can still be scored and inspected); returns them in lane order."""
        gone = [lane for lane, k in zip(self.lanes, keep, strict=True) if not k]
        for lane in gone:
            for name in LANE_ARRAYS:
                setattr(lane, name, getattr(lane, name).copy())
        self.lanes = [lane for lane, k in zip(self.lanes, keep, strict=True) if k]
        self._adopt({name: np.ascontiguousarray(getattr(self, name)[keep]) for name in LANE_ARRAYS})
        self._centres = self._centres[keep]
        return gone

    def _refresh_centres(self, lanes: Sequence[int] | None = None) -> None:
        """The territory squares of every lane, padded with NaN to one (T, S, 2) array (a NaN centre
        contains no point)."""
        squares = max((len(lane._centres) for lane in self.lanes), default=0)
        current = getattr(self, "_centres", None)
        if current is None or current.shape[1] < squares or lanes is None:
            self._centres = np.full((len(self.lanes), max(squares, 1), 2), np.nan)
            lanes = range(len(self.lanes))
        for t in lanes:
            centres = self.lanes[t]._centres
            self._centres[t, : len(centres)] = centres
            self._centres[t, len(centres) :] = np.nan

    def _in_squares(self, points: FloatArray, half: float) -> NDArray[np.bool_]:
        """(T, M): whether each lane's point lies in one of that lane's territory squares."""
        c = self._centres
        near_x = np.abs(points[:, :, None, 0] - c[:, None, :, 0]) <= half
        near_y = np.abs(points[:, :, None, 1] - c[:, None, :, 1]) <= half
        return (near_x & near_y).any(axis=2)

    def _eligible_fitness(self) -> FloatArray:
        """Each lane's nest fitness in T0 (8), -inf elsewhere (``ImprovedCSA._eligible_nests``)."""
        eligible = np.isfinite(self.nest_fitness) & ~self._in_squares(
            np.nan_to_num(self.nest_positions), self._reach
        )
        return np.where(eligible, self.nest_fitness, -np.inf)

    def _cell_index(self, points: FloatArray) -> NDArray[np.intp]:
        """(T, M) flat coverage cells, as ``ExtendedCSA._cell_index``."""
        lane = self.lanes[0]
        rows, cols = lane._shape
        scaled = np.floor((np.nan_to_num(points) - lane._lower) / lane._cell)
        cell = np.minimum(np.maximum(scaled, 0.0), (cols - 1, rows - 1)).astype(np.intp)
        return cell[..., 1] * cols + cell[..., 0]

    # -- ask ---------------------------------------------------------------------------------------

    def ask(self) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Every lane's targets (T, N, 2), and which lanes found the area exhausted (their targets
        are meaningless: a lone engine's ``ask`` raises ``AreaExhausted`` there)."""
        exhausted = np.zeros(len(self.lanes), dtype=bool)
        if self.generation < 0:
            return np.stack([lane.start.uniform(lane.rng, self.robots) for lane in self.lanes]), exhausted
        cfg, ext = self.config, self.config.extensions
        origins = self.positions
        unit = self._levy_steps()
        attractor = self._attractors(self._eligible_fitness())
        has = attractor >= 0
        lane_rows = np.arange(len(self.lanes))[:, None]
        centre = self.nest_positions[lane_rows, np.maximum(attractor, 0)]
        targets = np.where(
            has[..., None], centre + cfg.exploit_step * unit, origins + cfg.explore_step * unit
        )
        own = has & (attractor == np.arange(self.robots))
        targets[own] = self.nest_positions[own]
        idle = np.zeros(has.shape, dtype=bool)
        if ext.coverage:
            idle = ~has | self._in_squares(self.area.clip(targets), self._half)
            for t in np.flatnonzero(idle.any(axis=1)):
                k = idle[t]
                targets[t, k] = self.lanes[t]._coverage_targets(origins[t, k], targets[t, k])
        capped = cap_flights(origins, self.area.clip(targets), ext.flight_cap)
        blocked = idle & self._in_squares(capped, self._half)
        for t in np.flatnonzero(blocked.any(axis=1)):  # elsewhere a detour changes nothing
            k, lane = idle[t], self.lanes[t]
            if ext.coverage_detour:
                capped[t, k] = lane._detour(origins[t, k], targets[t, k], capped[t, k])
            else:
                lane._give_up_blocked_cells(origins[t, k], targets[t, k], capped[t, k])
        for t in np.flatnonzero(self._in_squares(capped, self._half).any(axis=1)):
            try:
                capped[t] = self.lanes[t]._constrain(capped[t])
            except AreaExhausted:
                exhausted[t] = True
        return capped, exhausted

    def _levy_steps(self) -> FloatArray:
        """``levy_steps`` of every lane from its own generator (u, then v, as a lone engine draws)."""
        shape = (self.robots, 2)
        u = np.empty((len(self.lanes), *shape))
        v = np.empty_like(u)
        for t, lane in enumerate(self.lanes):
            u[t] = lane.rng.normal(0.0, self._sigma, shape)
            v[t] = lane.rng.normal(0.0, 1.0, shape)
        return u / np.abs(v) ** (1.0 / self.config.beta)

    def _attractors(self, fitness: FloatArray) -> NDArray[np.intp]:
        """``ExtendedCSA._attractors`` of every robot of every lane (-1: no gas nest to work)."""
        gas = fitness >= self.config.gas_threshold
        if not self.config.extensions.local_best:
            best = np.where(gas, fitness, -np.inf).argmax(axis=1)
            return np.where(gas.any(axis=1)[:, None], best[:, None], -1).repeat(self.robots, axis=1)
        p, q = self.positions, self.nest_positions
        dx = p[:, :, None, 0] - q[:, None, :, 0]
        dy = p[:, :, None, 1] - q[:, None, :, 1]
        dx *= dx
        dy *= dy
        dx += dy
        d = np.sqrt(dx, out=dx)
        radius = self.lanes[0].radius
        score = np.where((d <= radius) & gas[:, None, :], fitness[:, None, :], -np.inf)
        pick = score.argmax(axis=2)
        best = np.take_along_axis(score, pick[..., None], axis=2)[..., 0]
        return np.where(np.isfinite(best), pick, -1)

    # -- tell --------------------------------------------------------------------------------------

    def tell(self, positions: FloatArray, readings: FloatArray) -> None:
        """Where every robot of every lane is (T, N, 2) and what it read there (T, N): finite."""
        if not (np.isfinite(positions).all() and np.isfinite(readings).all()):
            raise ValueError("a batch is told finite positions and readings only")
        generation = self.generation
        self.positions[...] = positions
        self.readings[...] = readings
        discovered = np.empty(readings.shape, dtype=bool)
        for t, lane in enumerate(self.lanes):
            discovered[t] = lane.rng.random(self.robots) < self.config.discovery_rate
            lane.samples += self.robots
        before = self.nest_positions.copy()
        replace = discovered | (readings > self.nest_fitness) | (generation < 0)
        self.nest_positions[replace] = positions[replace]
        self.nest_fitness[replace] = readings[replace]
        moved = (self.nest_positions != before).any(axis=2)
        self.nest_generation[moved] = generation + 1
        self.nest_sides[moved] = 0
        self._mark_sides(positions, readings)
        self.generation = generation = generation + 1
        for lane in self.lanes:
            lane.generation = generation
            lane._version += 1
        declared = []
        if generation > 0 and generation % self.config.declaration_period == 0:
            for t in np.flatnonzero(self._may_declare()):
                lane = self.lanes[t]
                centres = lane._centres
                lane._declare()
                if lane._centres is not centres:
                    declared.append(int(t))
        if declared:
            self._refresh_centres(declared)
        cells = self._cell_index(positions)
        self.visited.reshape(len(self.lanes), -1)[np.arange(len(self.lanes))[:, None], cells] = True
        self.declared_now = declared
        """The lanes whose territories changed in this tell."""

    def _may_declare(self) -> NDArray[np.bool_]:
        """Lanes whose declaration step can declare something (``_no_peak_can_declare`` is false)."""
        ext = self.config.extensions
        if not ext.peak_declaration:
            return np.ones(len(self.lanes), dtype=bool)
        gate = ext.declare_gate * self.config.gas_threshold
        old = self.nest_generation <= self.generation - ext.peak_age
        return ((self._eligible_fitness() >= gate) & old).any(axis=1)

    def _mark_sides(self, points: FloatArray, values: FloatArray) -> None:
        """``ExtendedCSA._mark_sides`` in every lane: for each nest whose mask is not yet full, the
        sectors around it in which one of the told ``points`` read less (``sides_sampled``)."""
        sides = self.config.extensions.peak_sides
        if not sides:
            return
        lane_of, nest = np.nonzero(self.nest_sides != (1 << sides) - 1)
        if len(nest) == 0:
            return
        centre = self.nest_positions[lane_of, nest]
        half = self._half
        # the x test first, over every pair; the rest only for the few pairs it leaves
        pair, col = np.nonzero(np.abs(points[lane_of, :, 0] - centre[:, None, 0]) <= half)
        near = points[lane_of[pair], col] - centre[pair]
        lower = values[lane_of[pair], col] < self.nest_fitness[lane_of[pair], nest[pair]]
        keep = (np.abs(near[:, 1]) <= half) & ((near[:, 0] != 0) | (near[:, 1] != 0)) & lower
        rows, near = pair[keep], near[keep]
        angle = np.arctan2(near[:, 1], near[:, 0])
        sector = np.floor((angle + np.pi) / (2 * np.pi) * sides).astype(np.int64) % sides
        mask = np.zeros(len(nest), dtype=np.int64)
        np.bitwise_or.at(mask, rows, np.left_shift(np.int64(1), sector))
        self.nest_sides[lane_of, nest] |= mask
