"""The default ``improved`` engine: the paper's improved CSA with short generations, local bests,
coverage-driven exploration and the readings taken along each flight.

The paper charges a generation its slowest flight (t_total = sum_g max_i D_i,g / speed), and
its search sends every robot to one global best (7) and expelled robots on long Lévy flights,
so almost every generation costs a long flight and the sources are found one after another.
Here each robot works the best gas nest near itself, robots with nothing near sweep the cells
no one has sampled, and no flight is longer than ``flight_cap``. A group declares (9) at a best
nest that has stood ``peak_age`` generations with a lower reading on each of ``peak_sides``
sides, and a square merges (10) only territories whose sources are near (``bridge_reach``);
T0 (8) is the paper's. With every extension off this is
exactly ``improved-paper``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.engine.config import SearchConfig
from planner.engine.geometry import FloatArray, distances, finite_or_zero
from planner.engine.improved import ImprovedCSA
from planner.engine.levy import cap_length, levy_steps
from planner.engine.territory import AreaExhausted, Territory, free_fallback_points, merge_near
from planner.engine.uncertain import confirmations, weighted_peak

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix
# scipy's sparse graphs and its assignment are imported where used: with them, importing the engine
# (every CLI command does, for its names) took 0.6 s of the CLI's 0.9 s start


def free_cell_graph(shape: tuple[int, int], free: NDArray[np.bool_], cell: float) -> csr_matrix:
    """The 8-neighbour graph of the ``free`` cells of a row-major grid, edges weighted by length."""
    return free_subgraph(grid_graph(shape, cell), free)


@lru_cache(maxsize=16)
def grid_graph(shape: tuple[int, int], cell: float) -> csr_matrix:
    """The 8-neighbour graph of every cell of a row-major grid, each edge stored both ways
    (made once per grid and shared: do not write to it)."""
    from scipy.sparse import csr_matrix

    rows, cols = shape
    ys, xs = np.indices(shape).reshape(2, -1)
    heads, tails, lengths = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y2, x2 = ys + dy, xs + dx
        valid = (y2 < rows) & (x2 >= 0) & (x2 < cols)
        heads.append(ys[valid] * cols + xs[valid])
        tails.append(y2[valid] * cols + x2[valid])
        lengths.append(np.full(int(valid.sum()), cell * np.hypot(dx, dy)))
    n = rows * cols
    h, t, w = np.concatenate(heads), np.concatenate(tails), np.concatenate(lengths)
    return csr_matrix((np.r_[w, w], (np.r_[h, t], np.r_[t, h])), shape=(n, n))


def free_subgraph(graph: csr_matrix, free: NDArray[np.bool_]) -> csr_matrix:
    """``graph`` with every edge that touches a node not ``free`` weighted inf: no shortest path
    takes such an edge, so the path lengths are those over the free nodes alone, and the graph
    shares its structure with ``graph`` (no sparse matrix is cut out per territory geometry).

    Shortest path lengths over it are the same numbers whatever order the edges are stored in:
    with positive lengths each node's is the least of its neighbours' plus the edge, a fixed point
    that any correct Dijkstra reaches.
    """
    from scipy.sparse import csr_matrix

    ok = np.asarray(free, dtype=bool).reshape(-1)
    heads = np.repeat(np.arange(graph.shape[0]), np.diff(graph.indptr))
    lengths = np.where(ok[heads] & ok[graph.indices], graph.data, np.inf)
    return csr_matrix((lengths, graph.indices, graph.indptr), shape=graph.shape, copy=False)


def coverage_cell(config: SearchConfig) -> float:
    """Side of the coverage cells: the configured one, or b/3 (``ExtensionsConfig.coverage_cell``)."""
    return config.extensions.coverage_cell or config.territory_side / 3


def neighbourhood_radius(n_hat: int, robots: int, area: float) -> float:
    """Twice the radius of the disc that holds N-hat robots of a uniform swarm on average."""
    return 2.0 * float(np.sqrt(n_hat * area / (np.pi * robots)))


def sides_sampled(
    nests: FloatArray, fitness: FloatArray, points: FloatArray, values: FloatArray, half: float, sides: int
) -> NDArray[np.int64]:
    """For each nest, a bit mask of the ``sides`` angular sectors around it in which some of
    ``points`` (within ``half`` of it, Chebyshev, so inside its square) read less than the nest.

    A nest on a plume's flank has higher gas on one side; once readings on every side of it are
    lower, it is a local peak of what the swarm has sampled, whatever the swarm's size.
    """
    mask = np.zeros(len(nests), dtype=np.int64)
    if sides == 0 or len(nests) == 0 or len(points) == 0:
        return mask
    dx = points[None, :, 0] - nests[:, None, 0]
    dy = points[None, :, 1] - nests[:, None, 1]
    near = (np.abs(dx) <= half) & (np.abs(dy) <= half) & ((dx != 0) | (dy != 0))
    rows, cols = np.nonzero(near & (values[None, :] < fitness[:, None]))
    angle = np.arctan2(dy[rows, cols], dx[rows, cols])
    sector = np.floor((angle + np.pi) / (2 * np.pi) * sides).astype(np.int64) % sides
    np.bitwise_or.at(mask, rows, np.left_shift(np.int64(1), sector))
    return mask


def sector_probes(point: FloatArray, half: float, sides: int, per_side: int = 3) -> FloatArray:
    """Points spread over each of the ``sides`` sectors around ``point`` within ``half`` of it:
    shape (sides, per_side * 2, 2), in the sector order of ``sides_sampled``."""
    fractions = (np.arange(sides)[:, None] + (np.arange(per_side)[None, :] + 0.5) / per_side) / sides
    angles = (fractions * 2 * np.pi - np.pi).repeat(2, axis=1)
    radii = np.tile([half / 2, half], (sides, per_side))
    return point + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=-1)


def cap_flights(origins: FloatArray, targets: FloatArray, cap: float | None) -> FloatArray:
    """Bring every target to at most ``cap`` metres from its origin along the straight line."""
    if cap is None:
        return targets
    return origins + cap_length(targets - origins, cap)


class ExtendedCSA(ImprovedCSA):
    """Wu & Wang's improved CSA with the measured changes of docs/algorithm.md, "Beyond the paper"."""

    def _init_extension(self) -> None:
        super()._init_extension()
        ext = self.config.extensions
        self._extended = bool(ext.flight_cap or ext.local_best or ext.coverage)
        self._cell = coverage_cell(self.config)
        self._lower = self.area.lower
        self._shape = (
            max(1, int(np.ceil(self.area.height / self._cell))),
            max(1, int(np.ceil(self.area.width / self._cell))),
        )
        self._grid_graph = grid_graph(self._shape, self._cell)
        """Every cell's neighbours, both ways (``free_subgraph`` takes the free cells' from it)."""
        self.visited = np.zeros(self._shape, dtype=bool)
        """Coverage cells (side b/2) in which some reading has been taken."""
        iy, ix = np.indices(self._shape)
        self._cell_centres = np.column_stack(
            [
                np.minimum(self.area.x_min + (ix.ravel() + 0.5) * self._cell, self.area.x_max),
                np.minimum(self.area.y_min + (iy.ravel() + 0.5) * self._cell, self.area.y_max),
            ]
        )
        self._cells_near = bool(np.abs(self._cell_centres).max() <= 1e11)
        self.nest_generation = np.zeros(len(self.robot_ids), dtype=np.int64)
        """The generation in which each nest was last rebuilt or improved."""
        self.nest_sides = np.zeros(len(self.robot_ids), dtype=np.int64)
        """Sectors around each nest (``sides_sampled``) with a lower reading since it was last set."""
        self.radius = ext.local_radius or neighbourhood_radius(
            self.config.n_hat, len(self.robot_ids), self.area.area
        )
        self._fitness_cache: tuple[int, FloatArray, FloatArray] | None = None
        self._geometry_key: bytes | None = None
        self._geometry_cache: dict[str, Any] = {}
        """What depends only on the territory squares (free points, free cells, their graph and
        path lengths), for the squares whose centres are ``_geometry_key`` (``_per_geometry``)."""
        self.peak_estimates = np.empty((0, 2))
        """The groups' peak estimates of the last declaration step (GPS-aware declaration only)."""
        self.peak_runs = np.empty(0, dtype=np.int64)
        """For each of them, how many declaration steps in a row one has been there."""

    # -- what the robots learn -----------------------------------------------------------------

    def tell(self, robot_ids, positions: ArrayLike, readings: ArrayLike) -> None:  # type: ignore[no-untyped-def]
        super().tell(robot_ids, positions, readings)
        self._visit(self.positions[np.isfinite(self.positions).all(axis=1)])

    @property
    def uses_path_readings(self) -> bool:
        return self.config.extensions.path_readings

    def observe_path(self, robot_ids, positions: ArrayLike, readings: ArrayLike) -> None:  # type: ignore[no-untyped-def]
        """Each robot's best reading on the way replaces its nest if it is better; the cells are covered."""
        if not self.config.extensions.path_readings or len(robot_ids) == 0:
            return
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        values = np.asarray(readings, dtype=float).reshape(-1)
        valid = np.isfinite(values) & np.isfinite(pos).all(axis=1)
        idx = np.array([self._index[int(r)] for r in robot_ids], dtype=np.intp)[valid]
        pos, values = pos[valid], values[valid]
        self._visit(pos)
        if len(idx) == 0:
            return
        order = np.lexsort((-values, idx))  # per robot, its best sample first
        idx, pos, values = idx[order], pos[order], values[order]
        first = np.r_[True, idx[1:] != idx[:-1]]
        idx, pos, values = idx[first], pos[first], values[first]
        better = values > self.nest_fitness[idx]
        self.nest_positions[idx[better]] = pos[better]
        self.nest_fitness[idx[better]] = values[better]
        self.nest_generation[idx[better]] = self.generation
        self.nest_sides[idx[better]] = 0
        self._mark_sides(pos, values)
        self.samples += int(valid.sum())
        self._version += 1

    def _update_nests(self, idx: NDArray[np.intp], pos: FloatArray, values: FloatArray) -> None:
        before = self.nest_positions[idx].copy()
        super()._update_nests(idx, pos, values)
        moved = (self.nest_positions[idx] != before).any(axis=1)
        self.nest_generation[idx[moved]] = self.generation + 1  # the generation being told
        self.nest_sides[idx[moved]] = 0
        self._mark_sides(pos, values)

    def _mark_sides(self, points: FloatArray, values: FloatArray) -> None:
        sides = self.config.extensions.peak_sides
        if sides:
            half = self.config.territory_side / 2
            todo = np.flatnonzero(self.nest_sides != (1 << sides) - 1)  # a full mask cannot gain a side
            self.nest_sides[todo] |= sides_sampled(
                self.nest_positions[todo], self.nest_fitness[todo], points, values, half, sides
            )

    @property
    def _group_size(self) -> int:
        return max(self.config.n_hat, self.config.extensions.min_group)

    def _group_peak(self, members: NDArray[np.intp]) -> tuple[FloatArray, float] | None:
        peak = self._best_of_group(members)
        if peak is None or self.config.extensions.position_error_m == 0:
            return peak
        return self._navigation_peak(peak[0]), peak[1]

    def _navigation_peak(self, point: FloatArray) -> FloatArray:
        """The peak estimate under GPS error: the weighted mean of the best readings around ``point``."""
        current = self.active & np.isfinite(self.readings)
        nests = self._eligible_nests()
        points = np.vstack([self.positions[current], self.nest_positions[nests]])
        values = np.concatenate([self.readings[current], self.nest_fitness[nests]])
        return weighted_peak(points, values, point, self.config.territory_side / 2, self._group_size)

    def _declare(self) -> None:
        self._seen: list[tuple[FloatArray, int]] = []
        if self._no_peak_can_declare():
            return
        super()._declare()
        if self.config.extensions.position_error_m > 0:
            self.peak_estimates = np.array([p for p, _ in self._seen], dtype=float).reshape(-1, 2)
            self.peak_runs = np.array([n for _, n in self._seen], dtype=np.int64)

    def _no_peak_can_declare(self) -> bool:
        """Whether no nest could pass ``_best_of_group``'s gate and age tests, so the declaration
        step would declare nothing (and, without GPS error, change nothing): the groups are not
        looked for at all."""
        ext = self.config.extensions
        if not ext.peak_declaration or ext.position_error_m > 0:
            return False
        gate = ext.declare_gate * self.config.gas_threshold
        fitness, _ = self._eligible_fitness()
        ready = (fitness >= gate) & (self.nest_generation <= self.generation - ext.peak_age)
        return not ready.any()

    def _settled(self, point: FloatArray) -> bool:
        """With GPS error also: a peak estimate has been here for ``confirm_generations`` steps in a row."""
        ext = self.config.extensions
        if ext.position_error_m == 0:
            return super()._settled(point)
        run = confirmations(self.peak_estimates, self.peak_runs, point, ext.position_error_m)
        self._seen.append((np.asarray(point, dtype=float).copy(), run))
        return super()._settled(point) and run >= ext.confirm_generations

    def _best_of_group(self, members: NDArray[np.intp]) -> tuple[FloatArray, float] | None:
        gate = self.config.extensions.declare_gate * self.config.gas_threshold
        if not self.config.extensions.peak_declaration:
            peak = super()._group_peak(members)
            return None if peak is None or peak[1] < gate else peak
        centre = self.positions[members[np.argmax(self.readings[members])]]
        eligible_fitness, nests = self._eligible_fitness()
        offset = np.abs(nests - centre).max(axis=1)
        near = offset <= self.config.territory_side / 2
        fitness = np.where(near, eligible_fitness, -np.inf)
        k = int(np.argmax(fitness))
        ext = self.config.extensions
        if fitness[k] < gate or self.nest_generation[k] > self.generation - ext.peak_age:
            return None
        if ext.peak_sides and self._open_sides(k) < ext.peak_sides:
            return None
        return self.nest_positions[k], float(fitness[k])

    def _eligible_fitness(self) -> tuple[FloatArray, FloatArray]:
        """T0's nest fitness (-inf elsewhere) and the nest positions (NaN as 0), per version."""
        cached = self._fitness_cache
        if cached is None or cached[0] != self._version:
            fitness = np.where(self._eligible_nests(), self.nest_fitness, -np.inf)
            cached = self._fitness_cache = (self._version, fitness, np.nan_to_num(self.nest_positions))
        return cached[1], cached[2]

    def _open_sides(self, k: int) -> int:
        """Sectors around nest ``k`` sampled lower or closed (``_closed_sides``, asked only when needed)."""
        sampled = int(self.nest_sides[k])
        sides = self.config.extensions.peak_sides
        if sampled.bit_count() >= sides:
            return sampled.bit_count()
        return (sampled | self._closed_sides(k)).bit_count()

    def _closed_sides(self, k: int) -> int:
        """Sectors around nest ``k`` where no robot can sample (outside the area or inside a
        territory): they count as sampled, so a peak at the edge or beside a territory can declare."""
        sides = self.config.extensions.peak_sides
        probes = sector_probes(self.nest_positions[k], self.config.territory_side / 2, sides)
        flat = probes.reshape(-1, 2)
        open_ = (self.area.contains(flat) & ~self.in_territory(flat)).reshape(probes.shape[:2]).any(axis=1)
        return int(np.sum(np.left_shift(1, np.flatnonzero(~open_))))

    def _merge(self, new: Territory) -> list[Territory]:
        ext, side = self.config.extensions, self.config.territory_side
        if ext.bridge_reach is None:
            return super()._merge(new)
        return merge_near(self.territories, new, side, ext.bridge_reach * side)

    def _visit(self, points: FloatArray) -> None:
        """Mark the coverage cells of ``points``, clamped to the grid before the integer cast (a
        position far outside the area marks the nearest edge cell, not whatever cell an overflowing
        cast lands on); a position that is not finite marks nothing."""
        points = points[np.isfinite(points).all(axis=1)]
        if len(points):
            self.visited.flat[self._cell_index(points)] = True

    # -- where the robots fly ------------------------------------------------------------------

    def _propose(self, idx: NDArray[np.intp]) -> FloatArray:
        if not self._extended:
            return super()._propose(idx)
        cfg, ext = self.config, self.config.extensions
        origins = self.positions[idx]
        unit = levy_steps(self.rng, (len(idx), 2), cfg.beta)
        attractor = self._attractors(idx)
        has = attractor >= 0
        targets = origins + cfg.explore_step * unit  # the random walk (5)
        centre = self.nest_positions[attractor[has]]
        targets[has] = centre + cfg.exploit_step * unit[has]  # (7) around the local best
        own = has.copy()
        own[has] = attractor[has] == idx[has]
        targets[own] = self.nest_positions[idx[own]]
        idle = np.zeros(len(idx), dtype=bool)
        if ext.coverage:
            idle = ~has | self.in_territory(self.area.clip(targets))
            targets[idle] = self._coverage_targets(origins[idle], targets[idle])
        capped = cap_flights(origins, self.area.clip(targets), ext.flight_cap)
        if ext.coverage_detour:
            capped[idle] = self._detour(origins[idle], targets[idle], capped[idle])
        else:
            self._give_up_blocked_cells(origins[idle], targets[idle], capped[idle])
        return capped

    def _detour(self, origins: FloatArray, goals: FloatArray, capped: FloatArray) -> FloatArray:
        """Coverage flights ending in a territory go round it: to the free point within reach whose
        cell is nearest the goal's cell along free cells (8-neighbour paths that avoid every
        territory). A cell is given up only when no free point within reach gets nearer along such
        a path: it lies where no free path leads (enclosed by territories and the boundary)."""
        inside = self.in_territory(capped)
        if not inside.any():
            return capped
        free = self._free_fallback()
        if len(free) == 0:
            return capped
        o, g = origins[inside], goals[inside]
        along = self._free_path_lengths(self._cell_index(g))  # (k, cells) from each goal's cell
        rows = np.arange(len(o))
        reach = self.config.extensions.flight_cap or np.inf
        # only the free points in the box round the origins can be within reach (in index order,
        # so the first nearest along the free cells is the one the whole list gives)
        box = reach + 1e-6
        ok = ((free >= o.min(axis=0) - box) & (free <= o.max(axis=0) + box)).all(axis=1)
        some = np.flatnonzero(ok) if ok.any() else np.zeros(1, dtype=np.intp)
        near = distances(o, free[some]) <= reach + 1e-9
        to_goal = np.where(near, along[:, self._free_point_cells()[some]], np.inf)
        nearest = to_goal.argmin(axis=1)
        best = to_goal[rows, nearest]
        pick = some[nearest]
        here = along[rows, self._cell_index(o)]
        progress = np.isfinite(best) & (best < here - 1e-9)
        # a free path leads on from the robot's cell but no free point within one flight gets
        # nearer along it (a corridor the free points are too sparse for): one cell along the path
        onward = ~progress & np.isfinite(here)
        # deep in a territory (no free point within one flight) nothing is known about the way on:
        # the robot is expelled first and the cell stays open
        self._visit(g[~progress & ~onward & near.any(axis=1)])
        out = capped.copy()
        index = np.flatnonzero(inside)
        out[index[progress]] = free[pick[progress]]
        if onward.any():
            hops = self._next_hops(o[onward], along[onward])
            out[index[onward]] = cap_flights(o[onward], hops, self.config.extensions.flight_cap)
        return out

    def _next_hops(self, origins: FloatArray, along: FloatArray) -> FloatArray:
        """The centre of the free neighbour of each origin's cell nearest the goal along free cells
        (``along``: each goal's path lengths), or of the goal's cell when the origin is in it."""
        graph = self._per_geometry()["graph"]
        cells = self._cell_index(origins)
        hops = np.empty(len(cells), dtype=np.intp)
        for k, cell in enumerate(cells):
            edges = slice(graph.indptr[cell], graph.indptr[cell + 1])
            options = np.r_[cell, graph.indices[edges][np.isfinite(graph.data[edges])]]
            hops[k] = options[np.argmin(along[k, options])]
        return self._cell_centres[hops]

    def _per_geometry(self) -> dict[str, Any]:
        """The cache of values derived from the current territory squares alone."""
        key = self._centres.tobytes()
        if self._geometry_key != key:
            self._geometry_key, self._geometry_cache = key, {}
        return self._geometry_cache

    def _cell_index(self, points: FloatArray) -> NDArray[np.intp]:
        """Flat index (row-major over ``visited``) of the coverage cell of each point."""
        rows, cols = self._shape
        scaled = np.floor((finite_or_zero(points) - self._lower) / self._cell)
        cell = np.minimum(np.maximum(scaled, 0.0), (cols - 1, rows - 1)).astype(np.intp)
        return cell[:, 1] * cols + cell[:, 0]

    def _free_path_lengths(self, cells: NDArray[np.intp]) -> FloatArray:
        """Shortest 8-neighbour path lengths (metres) from each of ``cells`` to every coverage cell
        through cells whose centres lie outside every territory (inf where none leads)."""
        cache = self._per_geometry()
        graph = cache.get("graph")
        if graph is None:
            graph = cache["graph"] = free_subgraph(self._grid_graph, self._free_cells())
        rows: dict[int, FloatArray] = cache.setdefault("paths", {})
        missing = sorted({int(c) for c in cells} - rows.keys())
        if missing:  # each source's lengths are its own: computing them apart changes no value
            from scipy.sparse.csgraph import dijkstra

            found = np.atleast_2d(dijkstra(graph, directed=True, indices=missing))
            rows.update(zip(missing, found, strict=True))
        return np.array([rows[int(c)] for c in cells]).reshape(len(cells), -1)

    def _free_cells(self) -> NDArray[np.bool_]:
        """Which coverage cells have their centre outside every territory (flat, row-major)."""
        cache = self._per_geometry()
        free = cache.get("free_cells")
        if free is None:
            free = cache["free_cells"] = ~self.in_territory(self._cell_centres)
        return free

    def _give_up_blocked_cells(self, origins: FloatArray, goals: FloatArray, capped: FloatArray) -> None:
        """Mark as sampled the goal cells a robot cannot get nearer to: its capped flight ends in a
        territory and the expulsion's free point is no nearer the goal than the robot is (the cell
        lies behind a territory). Without this a robot at a territory's edge is sent to the same
        cell, and back to the same point, for ever."""
        inside = self.in_territory(capped)
        if not inside.any():
            return
        free = self._nearest_free(capped[inside])
        if free is None:
            return
        gain = np.linalg.norm(origins[inside] - goals[inside], axis=1) - np.linalg.norm(
            free - goals[inside], axis=1
        )
        self._visit(goals[inside][gain < 0.1])

    def _attractors(self, idx: NDArray[np.intp]) -> NDArray[np.intp]:
        """For each robot, the index of the best gas nest in T0 it works around, or -1."""
        fitness = np.where(self._eligible_nests(), self.nest_fitness, -np.inf)
        gas = np.flatnonzero(fitness >= self.config.gas_threshold)
        if len(gas) == 0:
            return np.full(len(idx), -1, dtype=np.intp)
        if not self.config.extensions.local_best:
            return np.full(len(idx), gas[np.argmax(fitness[gas])], dtype=np.intp)
        d = distances(self.positions[idx], self.nest_positions[gas])
        score = np.where(d <= self.radius, fitness[gas][None, :], -np.inf)
        pick = score.argmax(axis=1)
        return np.where(np.isfinite(score[np.arange(len(idx)), pick]), gas[pick], -1)

    def _coverage_targets(
        self, origins: FloatArray, fallback: FloatArray, open_: NDArray[np.bool_] | None = None
    ) -> FloatArray:
        """Distinct unsampled free cells, nearest first (an assignment); ``fallback`` once all are sampled.

        Asynchronous: the cells other robots are already flying to are taken (the assignment that
        keeps a synchronous generation's robots apart). ``open_``: those cells (flat), when the
        caller has them already (``open_cells``)."""
        if len(origins) == 0:
            return fallback
        if open_ is None:
            open_ = self.open_cells()
        open_cells = self._cell_centres[open_]
        if len(open_cells) == 0:
            return fallback
        from scipy.optimize import linear_sum_assignment

        cost = distances(origins, open_cells)
        near = self._cells_near and np.abs(origins).max() <= 1e11  # then every cost is under 3e11
        if not near and not (cost <= 1e12).all():  # absurd reported positions stay feasible
            cost = np.minimum(np.nan_to_num(cost, nan=np.inf), 1e12)
        rows, cols = linear_sum_assignment(cost)
        if len(rows) == len(origins):  # fewer robots than open cells: each has its own
            return open_cells[cols[np.argsort(rows)]]
        out = open_cells[cost.argmin(axis=1)]
        out[rows] = open_cells[cols]
        return out

    def open_cells(self) -> NDArray[np.bool_]:
        """Coverage cells (flat) that are free, not sampled and no robot is flying to."""
        open_ = ~self.visited.ravel() & self._free_cells()
        if self.pending.any():
            open_[self._cell_index(self.pending_targets[self.pending])] = False
        return open_

    def _constrain(self, targets: FloatArray) -> FloatArray:
        """Expulsion: the paper's Lévy flight, or (short generations) the nearest free point."""
        if not self._extended:
            return super()._constrain(targets)
        inside = self.in_territory(targets)
        if not inside.any():
            return targets
        free = self._nearest_free(targets[inside])
        if free is None:
            raise AreaExhausted("territories cover the whole search area")
        out = targets.copy()
        out[inside] = free
        self.expelled += int(inside.sum())
        return out

    def _free_fallback(self) -> FloatArray:
        """The deterministic free points outside every territory (cached per territory geometry)."""
        cache = self._per_geometry()
        free = cache.get("free_points")
        if free is None:
            free = cache["free_points"] = free_fallback_points(
                self.area, self._centres, self.config.territory_side
            )
        return free

    def _free_point_cells(self) -> NDArray[np.intp]:
        """The coverage cell of each free fallback point."""
        cache = self._per_geometry()
        cells = cache.get("free_point_cells")
        if cells is None:
            cells = cache["free_point_cells"] = self._cell_index(self._free_fallback())
        return cells

    def _nearest_free(self, points: FloatArray) -> FloatArray | None:
        """For each point, the nearest of the deterministic free points outside every territory."""
        free = self._free_fallback()
        if len(free) == 0:
            return None
        return free[distances(points, free).argmin(axis=1)]

    # -- serialisation -------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        data = super().to_dict()
        data["visited"] = self.visited.tolist()
        data["nest_generation"] = self.nest_generation.tolist()
        data["nest_sides"] = self.nest_sides.tolist()
        if self.config.extensions.position_error_m > 0:  # GPS-aware declaration's memory only
            data["peak_estimates"] = self.peak_estimates.tolist()
            data["peak_runs"] = self.peak_runs.tolist()
        return data

    def _load(self, data: dict[str, Any]) -> None:
        super()._load(data)
        self.visited = np.array(data["visited"], dtype=bool).reshape(self._shape)
        self.nest_generation = np.array(data["nest_generation"], dtype=np.int64)
        self.nest_sides = np.array(
            data.get("nest_sides", np.zeros_like(self.nest_generation)), dtype=np.int64
        )
        self.peak_estimates = np.array(data.get("peak_estimates", []), dtype=float).reshape(-1, 2)
        self.peak_runs = np.array(data.get("peak_runs", []), dtype=np.int64)
