"""Many trials of the default engine as one state with a trial axis (issue 18, batched trials).

A ``BatchedCSA`` steps T lanes together, each a whole ``ExtendedCSA`` whose per-robot arrays are
views of the batch's (T, N, ...) arrays. What a step does to the robots it concerns (the Lévy
steps, the local bests, equations (5) and (7), the flight cap, the nest updates, the sides sampled
around each nest, the coverage marks and the test of whether any nest could declare) runs once
over every lane; what is irregular (the coverage assignment, detours round territories,
expulsion, the declaration step) runs through the lane's own methods, and only in the lanes where
it can change something. Each lane draws from its own generator in the order a lone engine draws,
so lane t flies exactly the trial a lone engine flies from the same generator: the batch changes
the cost, not the numbers (tests/test_batch.py; ``benchmarks/golden_trials.py --batch``).

Synchronous dispatch (``ask``/``tell``: every robot of every lane) and asynchronous dispatch
(``ask_idle``/``tell_some``: the robots of each lane that are not flying / that a report names),
every robot active (the in-process ideal world, where a reading is a function of the position:
``_mark_sides`` relies on it): ``batchable`` says whether an engine can be a lane. Pure: no clock,
no socket, no plume.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from planner.engine.extended import ExtendedCSA, cap_flights
from planner.engine.geometry import FloatArray, sqrt_bound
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
    "pending",
    "pending_targets",
)
"""The per-robot (and coverage) arrays a lane keeps as views of the batch's."""

Selection = NDArray[np.bool_]
"""(T, N): which robots of which lanes a step concerns; flat arrays of a selection are in its
row-major order (lane by lane, each lane's robots in index order, as a lone engine orders them)."""


def batchable(engine: object) -> bool:
    """Whether ``engine`` can be a lane: the default engine with its extensions on, fresh, every
    robot active, exact positions, no settling rule and no readings along the paths."""
    if type(engine) is not ExtendedCSA or not engine._extended:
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
    """T lanes of the default engine, asked and told together."""

    def __init__(self, lanes: Sequence[ExtendedCSA]) -> None:
        if not lanes:
            raise ValueError("a batch needs at least one lane")
        first = lanes[0]
        for lane in lanes:
            if not batchable(lane):
                raise ValueError("every lane must be a fresh default engine (see batchable)")
            if (lane.config, lane.area, lane.start, lane.robot_ids) != (
                first.config,
                first.area,
                first.start,
                first.robot_ids,
            ):
                raise ValueError("every lane must fly the same search (config, area, start, robots)")
        self.config, self.area, self.start = first.config, first.area, first.start
        self.asynchronous = first.asynchronous
        self.lanes: list[ExtendedCSA] = list(lanes)
        self.robots = len(first.robot_ids)
        self.generations = np.full(len(lanes), -1, dtype=np.int64)
        """Each lane's generation (synchronous: all the same)."""
        stacked = {name: np.stack([getattr(lane, name) for lane in lanes]) for name in LANE_ARRAYS}
        self._adopt(stacked)
        self._half = self.config.territory_side / 2
        self._reach = self._half + self.config.territory_margin
        self._sigma = mantegna_sigma(self.config.beta)
        self._radius_squared = sqrt_bound(first.radius)
        """``d2 <= this`` is the lone engine's ``distance <= radius``, bit for bit."""
        self._robot = np.arange(self.robots)
        self.declared_now: list[int] = []
        """The lanes whose territories changed in the last tell."""
        self._t0: FloatArray | None = None
        self._refresh_centres()

    @property
    def generation(self) -> int:
        """The lanes' generation (synchronous dispatch, where they are all the same)."""
        return int(self.generations[0])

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
        self._free = self._free[keep]
        self._t0 = None if self._t0 is None else self._t0[keep]
        self.generations = self.generations[keep]
        return gone

    def _refresh_centres(self, lanes: Sequence[int] | None = None) -> None:
        """The territory squares of every lane, padded with NaN to one (T, S, 2) array (a NaN centre
        contains no point)."""
        squares = max((len(lane._centres) for lane in self.lanes), default=0)
        current = getattr(self, "_centres", None)
        if current is None or current.shape[1] < squares or lanes is None:
            self._centres = np.full((len(self.lanes), max(squares, 1), 2), np.nan)
            lanes = range(len(self.lanes))
        if current is None or len(lanes) == len(self.lanes):
            self._free = np.stack([lane._free_cells() for lane in self.lanes])
        for t in lanes:
            lane = self.lanes[t]
            self._centres[t, : len(lane._centres)] = lane._centres
            self._centres[t, len(lane._centres) :] = np.nan
            self._free[t] = lane._free_cells()

    def _in_squares(self, points: FloatArray, lane_of: NDArray[np.intp], half: float) -> NDArray[np.bool_]:
        """(M,): whether each point lies in one of the territory squares of its lane."""
        lanes, robots = len(self.lanes), self.robots
        if len(points) == lanes * robots:  # every robot of every lane: no copy of the squares
            p = points.reshape(lanes, robots, 1, 2)
            c = self._centres[:, None, :, :]
        else:
            p, c = points[:, None, :], self._centres[lane_of]
        near_x = np.abs(p[..., 0] - c[..., 0]) <= half
        near_y = np.abs(p[..., 1] - c[..., 1]) <= half
        return (near_x & near_y).any(axis=-1).reshape(-1)

    def _eligible_fitness(self) -> FloatArray:
        """(T, N): each lane's nest fitness in T0 (8), -inf elsewhere (``ImprovedCSA._eligible_nests``);
        kept from a tell's nest updates until the next tell (do not write to it)."""
        if self._t0 is None:
            self._t0 = self._t0_of(np.arange(len(self.lanes)))
        return self._t0

    def _t0_of(self, lanes: NDArray[np.intp]) -> FloatArray:
        """``_eligible_fitness`` of the given lanes, computed."""
        nests = np.nan_to_num(self.nest_positions[lanes]).reshape(-1, 2)
        inside = self._in_squares(nests, np.repeat(lanes, self.robots), self._reach).reshape(len(lanes), -1)
        fitness = self.nest_fitness[lanes]
        return np.where(np.isfinite(fitness) & ~inside, fitness, -np.inf)

    def _cell_index(self, points: FloatArray) -> NDArray[np.intp]:
        """Flat coverage cells of (..., 2) points, as ``ExtendedCSA._cell_index``."""
        lane = self.lanes[0]
        rows, cols = lane._shape
        scaled = np.floor((np.nan_to_num(points) - lane._lower) / lane._cell)
        cell = np.minimum(np.maximum(scaled, 0.0), (cols - 1, rows - 1)).astype(np.intp)
        return cell[..., 1] * cols + cell[..., 0]

    @staticmethod
    def _blocks(lane_of: NDArray[np.intp], lanes: int) -> NDArray[np.intp]:
        """Where each lane's rows of a flat selection start and end: lane t is ``[b[t], b[t+1])``."""
        return np.r_[0, np.cumsum(np.bincount(lane_of, minlength=lanes))]

    # -- ask ---------------------------------------------------------------------------------------

    def ask(self) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Synchronous: every lane's targets (T, N, 2), and which lanes found the area exhausted
        (their targets are meaningless: a lone engine's ``ask`` raises ``AreaExhausted`` there)."""
        lanes = len(self.lanes)
        if self.generation < 0:
            deployed = [lane.start.uniform(lane.rng, self.robots) for lane in self.lanes]
            return np.stack(deployed), np.zeros(lanes, dtype=bool)
        everyone = np.ones((lanes, self.robots), dtype=bool)
        targets, exhausted = self._targets(everyone)
        return targets.reshape(lanes, self.robots, 2), exhausted

    def ask_idle(self) -> tuple[Selection, FloatArray, NDArray[np.bool_]]:
        """Asynchronous: the robots of every lane not flying to a target, their targets (flat, in
        the selection's order) and which lanes found the area exhausted; the robots asked are
        flying from now on (``ExtendedCSA._ask_idle``)."""
        asked = ~self.pending
        placed = np.isfinite(self.positions).all(axis=2)
        targets, exhausted = self._targets(asked & placed, asked & ~placed)
        self.pending_targets[asked] = targets
        self.pending[asked] = True
        return asked, targets, exhausted

    def _targets(
        self, propose: Selection, deploy: Selection | None = None
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Targets for the ``propose`` robots (from where they are) and the ``deploy`` robots (drawn
        in the start area), flat over their union, and which lanes found the area exhausted."""
        lanes = len(self.lanes)
        union = propose if deploy is None else propose | deploy
        exhausted = np.zeros(lanes, dtype=bool)
        lane_of, robot = np.nonzero(union)
        targets = np.empty((len(robot), 2))
        proposed = propose[lane_of, robot]
        if proposed.any():
            targets[proposed] = self._propose(propose)
        if deploy is not None and deploy.any():
            where = np.flatnonzero(~proposed)
            for t in np.flatnonzero(deploy.any(axis=1)):
                rows = where[lane_of[where] == t]
                targets[rows] = self.lanes[t].start.uniform(self.lanes[t].rng, len(rows))
        if len(robot) == 0:
            return targets, exhausted
        inside = self._in_squares(targets, lane_of, self._half)
        if inside.any():
            blocks = self._blocks(lane_of, lanes)
            for t in np.unique(lane_of[inside]):  # ``_constrain``: expelled to the nearest free point
                rows = slice(blocks[t], blocks[t + 1])
                try:
                    targets[rows] = self.lanes[t]._constrain(targets[rows])
                except AreaExhausted:
                    exhausted[t] = True
        return targets, exhausted

    def _propose(self, sel: Selection) -> FloatArray:
        """``ExtendedCSA._propose`` for the selected robots of every lane, flat."""
        cfg, ext = self.config, self.config.extensions
        lanes = len(self.lanes)
        lane_of, robot = np.nonzero(sel)
        blocks = self._blocks(lane_of, lanes)
        origins = self.positions[lane_of, robot]
        unit = self._levy_steps(blocks)
        attractor = self._attractors(origins, lane_of, self._eligible_fitness())
        has = attractor >= 0
        centre = self.nest_positions[lane_of, np.maximum(attractor, 0)]
        targets = np.where(has[:, None], centre + cfg.exploit_step * unit, origins + cfg.explore_step * unit)
        own = has & (attractor == robot)
        targets[own] = self.nest_positions[lane_of[own], robot[own]]
        idle = np.zeros(len(robot), dtype=bool)
        if ext.coverage:
            idle = ~has | self._in_squares(self.area.clip(targets), lane_of, self._half)
            need = np.unique(lane_of[idle])
            open_ = self._open_cells(need)
            for j, t in enumerate(need):
                rows = np.flatnonzero(idle[blocks[t] : blocks[t + 1]]) + blocks[t]
                targets[rows] = self.lanes[t]._coverage_targets(origins[rows], targets[rows], open_[j])
        capped = cap_flights(origins, self.area.clip(targets), ext.flight_cap)
        blocked = idle & self._in_squares(capped, lane_of, self._half)
        for t in np.unique(lane_of[blocked]):  # elsewhere a detour changes nothing
            rows = np.flatnonzero(idle[blocks[t] : blocks[t + 1]]) + blocks[t]
            lane = self.lanes[t]
            if ext.coverage_detour:
                capped[rows] = lane._detour(origins[rows], targets[rows], capped[rows])
            else:
                lane._give_up_blocked_cells(origins[rows], targets[rows], capped[rows])
        return capped

    def _open_cells(self, lanes: NDArray[np.intp]) -> NDArray[np.bool_]:
        """``ExtendedCSA.open_cells`` of the given lanes, (L, cells)."""
        open_ = ~self.visited[lanes].reshape(len(lanes), self._free.shape[1]) & self._free[lanes]
        pending = self.pending[lanes]
        if pending.any():
            row, robot = np.nonzero(pending)
            open_[row, self._cell_index(self.pending_targets[lanes[row], robot])] = False
        return open_

    def _levy_steps(self, blocks: NDArray[np.intp]) -> FloatArray:
        """``levy_steps`` for each lane's rows from its own generator (u, then v, as a lone engine)."""
        u = np.empty((int(blocks[-1]), 2))
        v = np.empty_like(u)
        for t, lane in enumerate(self.lanes):
            k = int(blocks[t + 1] - blocks[t])
            if k:
                u[blocks[t] : blocks[t + 1]] = lane.rng.normal(0.0, self._sigma, (k, 2))
                v[blocks[t] : blocks[t + 1]] = lane.rng.normal(0.0, 1.0, (k, 2))
        return u / np.abs(v) ** (1.0 / self.config.beta)

    def _attractors(
        self, origins: FloatArray, lane_of: NDArray[np.intp], fitness: FloatArray
    ) -> NDArray[np.intp]:
        """``ExtendedCSA._attractors`` of robots at ``origins`` in lanes ``lane_of`` (-1: no gas nest):
        the best gas nest within ``radius``, measured only to each lane's gas nests."""
        gas = fitness >= self.config.gas_threshold
        if not self.config.extensions.local_best:
            best = np.where(gas, fitness, -np.inf).argmax(axis=1)
            return np.where(gas.any(axis=1), best, -1)[lane_of]
        most = int(gas.sum(axis=1).max(initial=0))
        if most == 0:
            return np.full(len(origins), -1, dtype=np.intp)
        nest = np.argsort(~gas, axis=1, kind="stable")[:, :most]  # each lane's gas nests first, in order
        value = np.take_along_axis(np.where(gas, fitness, -np.inf), nest, axis=1)
        lanes = np.arange(len(self.lanes))[:, None]
        q = self.nest_positions[lanes, nest]  # (T, most, 2)
        if len(origins) == len(self.lanes) * self.robots:  # every robot of every lane: broadcast
            p, q, value = origins.reshape(len(self.lanes), self.robots, 1, 2), q[:, None], value[:, None]
            nest_of = np.repeat(nest, self.robots, axis=0)
        else:
            p, q, value, nest_of = origins[:, None, :], q[lane_of], value[lane_of], nest[lane_of]
        dx = p[..., 0] - q[..., 0]
        dy = p[..., 1] - q[..., 1]
        dx *= dx
        dy *= dy
        dx += dy
        score = np.where(dx <= self._radius_squared, value, -np.inf).reshape(len(origins), most)
        pick = score.argmax(axis=1)
        rows = np.arange(len(pick))
        return np.where(np.isfinite(score[rows, pick]), nest_of[rows, pick], -1)

    # -- tell --------------------------------------------------------------------------------------

    def tell(self, positions: FloatArray, readings: FloatArray) -> None:
        """Synchronous: where every robot of every lane is (T, N, 2) and what it read there (T, N)."""
        everyone = np.ones(readings.shape, dtype=bool)
        self.tell_some(everyone, positions.reshape(-1, 2), readings.reshape(-1))

    def tell_some(self, sel: Selection, positions: FloatArray, readings: FloatArray) -> None:
        """Where the selected robots are (flat, in the selection's order) and what they read there;
        each lane's generation advances as a lone engine's ``tell`` advances it. Finite only."""
        if not (np.isfinite(positions).all() and np.isfinite(readings).all()):
            raise ValueError("a batch is told finite positions and readings only")
        self._t0 = None
        lanes = len(self.lanes)
        lane_of, robot = np.nonzero(sel)
        blocks = self._blocks(lane_of, lanes)
        told = np.diff(blocks)
        flat = lane_of * self.robots + robot
        rows = slice(None) if len(flat) == lanes * self.robots else flat  # everyone: no fancy indexing
        self.positions.reshape(-1, 2)[rows] = positions
        self.readings.reshape(-1)[rows] = readings
        self.pending.reshape(-1)[rows] = False
        discovered = np.empty(len(robot), dtype=bool)
        for t, lane in enumerate(self.lanes):
            if told[t]:
                draws = lane.rng.random(int(told[t]))
                discovered[blocks[t] : blocks[t + 1]] = draws < self.config.discovery_rate
                lane.samples += int(told[t])
        generation = self.generations[lane_of]
        nest_positions, nest_fitness = self.nest_positions.reshape(-1, 2), self.nest_fitness.reshape(-1)
        before = nest_positions[rows].copy()
        fitness = nest_fitness[rows]
        replace = discovered | (readings > fitness) | (generation < 0)
        after = np.where(replace[:, None], positions, before)
        nest_positions[rows] = after
        nest_fitness[rows] = np.where(replace, readings, fitness)
        moved = flat[(after != before).any(axis=1)]
        self.nest_generation.reshape(-1)[moved] = self.generations[moved // self.robots] + 1
        self.nest_sides.reshape(-1)[moved] = 0
        self._mark_sides(positions, readings, blocks)
        for lane in self.lanes:
            lane._version += 1
        advanced = self._advance(told)
        declared = []
        if len(advanced):
            period = self.config.declaration_period
            due = advanced[(self.generations[advanced] > 0) & (self.generations[advanced] % period == 0)]
            declared = self._declare(due[self._may_declare()[due]])
        if declared:
            self._refresh_centres(declared)
            if self._t0 is not None:
                self._t0[declared] = self._t0_of(np.array(declared))
        cells = self._cell_index(positions)
        self.visited.reshape(lanes, -1)[lane_of, cells] = True
        self.declared_now = declared

    def _advance(self, told: NDArray[np.intp]) -> NDArray[np.intp]:
        """Advance each lane's generation as ``ClassicalCSA.tell`` does; the lanes that advanced.
        (Synchronous: every lane, by one. Asynchronous: by one each time as many nest readings as
        there are robots have been told since it last advanced; never twice here, as no lane is
        told more than its robots at once.)"""
        if not self.asynchronous:
            self.generations += 1
            advanced = np.arange(len(self.lanes))
        else:
            advanced = []
            for t in np.flatnonzero(told):
                lane = self.lanes[t]
                lane.told_in_generation += int(told[t])
                if lane.told_in_generation >= self.robots:
                    lane.told_in_generation -= self.robots
                    self.generations[t] += 1
                    advanced.append(t)
            advanced = np.array(advanced, dtype=np.intp)
        for t in advanced:
            self.lanes[t].generation = int(self.generations[t])
        return advanced

    def _may_declare(self) -> NDArray[np.bool_]:
        """Lanes whose declaration step can declare something (``_no_peak_can_declare`` is false)."""
        ext = self.config.extensions
        if not ext.peak_declaration:
            return np.ones(len(self.lanes), dtype=bool)
        gate = ext.declare_gate * self.config.gas_threshold
        old = self.nest_generation <= self.generations[:, None] - ext.peak_age
        return ((self._eligible_fitness() >= gate) & old).any(axis=1)

    def _declare(self, due: NDArray[np.intp]) -> list[int]:
        """The declaration step of the ``due`` lanes (``ImprovedCSA._declare`` with
        ``ExtendedCSA._best_of_group``'s peak test): the groups and their peaks found in every lane
        at once, the territories claimed lane by lane; the lanes whose territories changed."""
        if not len(due):
            return []
        if self.config.extensions.peak_declaration:
            lane_of, members = self._groups(due)
            peaks = self._peaks(lane_of, members)
            some = np.array([peak is not None for peak in peaks], dtype=bool)
            steps = {t: [peaks[g] for g in np.flatnonzero(lane_of == t)] for t in np.unique(lane_of[some])}
        else:
            steps = {t: None for t in due}
        changed = []
        for t, claim in steps.items():
            lane = self.lanes[t]
            centres = lane._centres
            if claim is None:
                lane._declare()
            else:
                lane._claim(claim)
            if lane._centres is not centres:
                changed.append(int(t))
        return changed

    def _groups(self, due: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """``find_groups`` over the robots of each ``due`` lane that have a reading and stand
        outside its territories (and their margin): the lane of each group and its members (G, N),
        lane by lane, each lane's groups in the order a lone engine forms them (its candidates by
        decreasing reading, each taking the free robots of its square)."""
        robots = self.robots
        positions, readings = self.positions[due], self.readings[due]
        outside = ~self._in_squares(positions.reshape(-1, 2), np.repeat(due, robots), self._reach)
        free = np.isfinite(readings) & outside.reshape(len(due), robots)
        x, y = positions[..., 0], positions[..., 1]
        near = np.abs(x[:, :, None] - x[:, None, :]) <= self._half
        near &= np.abs(y[:, :, None] - y[:, None, :]) <= self._half
        near &= free[:, None, :]
        near &= free[:, :, None]
        size = self.lanes[0]._group_size
        remaining = near.sum(axis=2) >= size
        rank = np.empty((len(due), robots), dtype=np.intp)
        order = np.argsort(np.where(remaining, -readings, np.inf), axis=1, kind="stable")
        np.put_along_axis(rank, order, self._robot[None, :], axis=1)
        found_lane, found = [], []
        while True:
            live = np.flatnonzero(remaining.any(axis=1))
            if not len(live):
                break
            centre = np.where(remaining[live], rank[live], robots).argmin(axis=1)
            remaining[live, centre] = False
            row = near[live, centre] & free[live]
            form = row.sum(axis=1) >= size
            formed, row = live[form], row[form]
            free[formed] &= ~row
            remaining[formed] &= free[formed]
            found_lane.append(formed)
            found.append(row)
        if not found:
            return np.empty(0, dtype=np.intp), np.empty((0, robots), dtype=bool)
        rows = np.concatenate(found_lane)
        order = np.argsort(rows, kind="stable")  # lane by lane, each lane's groups as they formed
        return due[rows[order]], np.concatenate(found)[order]

    def _peaks(
        self, lane_of: NDArray[np.intp], members: NDArray[np.bool_]
    ) -> list[tuple[FloatArray, float] | None]:
        """``ExtendedCSA._best_of_group`` of each group (its lane, its members): the best T0 nest
        within b/2 of the member on the highest reading, if it passes the gate, is old enough and
        has a lower reading (or no place to take one) on every side; else None."""
        ext, half = self.config.extensions, self._half
        gate = ext.declare_gate * self.config.gas_threshold
        groups = np.arange(len(lane_of))
        best = np.where(members, self.readings[lane_of], -np.inf).argmax(axis=1)
        centre = self.positions[lane_of, best]
        nests = np.nan_to_num(self.nest_positions[lane_of])
        near = np.abs(nests - centre[:, None, :]).max(axis=2) <= half
        fitness = np.where(near, self._eligible_fitness()[lane_of], -np.inf)
        k = fitness.argmax(axis=1)
        value = fitness[groups, k]
        ready = (value >= gate) & (
            self.nest_generation[lane_of, k] <= self.generations[lane_of] - ext.peak_age
        )
        peaks: list[tuple[FloatArray, float] | None] = [None] * len(lane_of)
        full = (1 << ext.peak_sides) - 1
        for g in np.flatnonzero(ready):
            lane, nest = self.lanes[lane_of[g]], int(k[g])
            unsampled = ext.peak_sides and self.nest_sides[lane_of[g], nest] != full
            if unsampled and lane._open_sides(nest) < ext.peak_sides:
                continue
            peaks[g] = (lane.nest_positions[nest], float(value[g]))
        return peaks

    def _mark_sides(self, points: FloatArray, values: FloatArray, blocks: NDArray[np.intp]) -> None:
        """``ExtendedCSA._mark_sides`` in every lane: for each nest whose mask is not yet full, the
        sectors around it in which one of its lane's told ``points`` read less (``sides_sampled``).

        Only nests in T0 at or above the declaration gate are marked: only such a nest's sides are
        ever read (``_best_of_group`` gates first); a nest in a territory stays there (territories
        only grow) and, in the world a batch flies (a reading is a function of the position), a
        nest's fitness changes only when it moves, which clears its sides. For the other nests a
        lane's ``nest_sides`` can so hold fewer bits than a lone engine's; nothing it asks or
        declares differs."""
        sides = self.config.extensions.peak_sides
        if not sides:
            return
        gate = self.config.extensions.declare_gate * self.config.gas_threshold
        lane_of, nest = np.nonzero((self.nest_sides != (1 << sides) - 1) & (self._eligible_fitness() >= gate))
        told = np.diff(blocks)[lane_of]
        if len(nest) == 0 or not told.any():
            return
        centre = self.nest_positions[lane_of, nest]
        half = self._half
        # the x test first, over every (nest, told point of its lane) pair; the rest on what it leaves
        if len(points) == len(self.lanes) * self.robots:  # every lane told every robot
            xs = points[:, 0].reshape(len(self.lanes), self.robots)[lane_of]
            pair, col = np.nonzero(np.abs(xs - centre[:, None, 0]) <= half)
            point = lane_of[pair] * self.robots + col
        else:
            pair = np.repeat(np.arange(len(nest)), told)
            point = np.repeat(blocks[lane_of] - np.r_[0, np.cumsum(told)[:-1]], told) + np.arange(len(pair))
            close = np.abs(points[point, 0] - centre[pair, 0]) <= half
            pair, point = pair[close], point[close]
        near = points[point] - centre[pair]
        lower = values[point] < self.nest_fitness[lane_of[pair], nest[pair]]
        keep = (np.abs(near[:, 1]) <= half) & ((near[:, 0] != 0) | (near[:, 1] != 0)) & lower
        rows, near = pair[keep], near[keep]
        angle = np.arctan2(near[:, 1], near[:, 0])
        sector = np.floor((angle + np.pi) / (2 * np.pi) * sides).astype(np.int64) % sides
        mask = np.zeros(len(nest), dtype=np.int64)
        np.bitwise_or.at(mask, rows, np.left_shift(np.int64(1), sector))
        self.nest_sides[lane_of, nest] |= mask
