"""The classical cuckoo search for robots as an ask/tell state machine (the paper's Fig. 1, black path).

Each robot is a cuckoo and keeps one nest: the best position it has sampled and that reading.
``ask()`` returns where every active robot flies next; ``tell()`` takes where each one really
is and what it measured there. No clocks, sockets or plume: the caller owns all I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.engine.config import SearchConfig
from planner.engine.geometry import FloatArray, Rect
from planner.engine.levy import cap_length, levy_steps


@dataclass(frozen=True)
class Targets:
    """The engine's answer to ``ask()``: one target per active robot, in ``robot_ids`` order."""

    generation: int
    """The generation these targets start (0: the initial deployment)."""
    robot_ids: tuple[int, ...]
    positions: FloatArray
    wants_path_readings: bool = False
    """Whether the engine uses the readings taken on the way (``observe_path``): a fleet that must
    compute them (the in-process ideal world) skips them when not."""


class ClassicalCSA:
    """Lévy walk (5) until gas is known, then Lévy flights around the current best (7)."""

    def __init__(
        self,
        config: SearchConfig,
        area: Rect,
        start: Rect,
        robot_ids: Sequence[int],
        rng: np.random.Generator,
    ) -> None:
        if len(set(robot_ids)) != len(robot_ids) or not robot_ids:
            raise ValueError("robot_ids must be a non-empty list of distinct integers")
        self.config = config
        self.area = area
        self.start = start
        self.rng = rng
        self.robot_ids = tuple(int(i) for i in robot_ids)
        self._index = {rid: k for k, rid in enumerate(self.robot_ids)}
        n = len(self.robot_ids)
        self.active = np.ones(n, dtype=bool)
        self.positions = np.full((n, 2), np.nan)
        self.readings = np.full(n, np.nan)
        self.nest_positions = np.full((n, 2), np.nan)
        self.nest_fitness = np.full(n, -np.inf)
        self.generation = -1
        """-1 before the deployment has been told; then the number of generations flown."""
        self.samples = 0
        self.rejected_readings = 0
        self.pending = np.zeros(n, dtype=bool)
        """Asynchronous dispatch: robots asked for a target and not yet told."""
        self.pending_targets = np.full((n, 2), np.nan)
        """Asynchronous dispatch: the target each pending robot was given."""
        self.told_in_generation = 0
        """Asynchronous dispatch: nest readings told since the generation last advanced."""
        self._asked: tuple[int, ...] | None = None
        self._asked_index: NDArray[np.intp] = np.empty(0, dtype=np.intp)
        self._active_ids: tuple[int, ...] | None = None
        self._best_cache: tuple[int, int | None] | None = None
        self._version = 0
        """Bumped whenever nests or territories change, so derived values can be cached."""
        self._init_extension()

    def _init_extension(self) -> None:
        """State a subclass adds (the improved CSA's territories)."""

    # -- the ask/tell interface ------------------------------------------------------------

    @property
    def asynchronous(self) -> bool:
        return self.config.dispatch == "asynchronous"

    def ask(self) -> Targets:
        """Targets for every active robot for the next generation (or the initial deployment);
        asynchronous: for every active robot not already flying to a target (possibly none)."""
        if self.asynchronous:
            return self._ask_idle()
        idx = np.flatnonzero(self.active)
        if len(idx) == 0:
            raise RuntimeError("no active robots left")
        if self.generation < 0:
            targets = self.start.uniform(self.rng, len(idx))
        else:
            placed = np.isfinite(self.positions[idx]).all(axis=1)
            if placed.all():  # as below, without the empty draw (a draw of none leaves the stream)
                targets = self._propose(idx)
            else:
                targets = np.empty((len(idx), 2))
                targets[placed] = self._propose(idx[placed])
                # never told where they are (lost before their first report, then heard again): deployed
                targets[~placed] = self.start.uniform(self.rng, int((~placed).sum()))
            targets = self._constrain(targets)
        ids = self.active_ids
        self._asked, self._asked_index = ids, idx
        return Targets(self.generation + 1, ids, targets, self.uses_path_readings)

    def _ask_idle(self) -> Targets:
        """Asynchronous ask: robots told where they are fly on from there; robots never told
        (the deployment, or lost before their first report) are deployed."""
        if not self.active.any():
            raise RuntimeError("no active robots left")
        idx = np.flatnonzero(self.active & ~self.pending)
        placed = np.isfinite(self.positions[idx]).all(axis=1)
        targets = np.empty((len(idx), 2))
        if placed.any():
            targets[placed] = self._propose(idx[placed])
        if not placed.all():  # a draw of none leaves the stream as it is: not made
            targets[~placed] = self.start.uniform(self.rng, int((~placed).sum()))
        if len(idx):
            targets = self._constrain(targets)
        self.pending[idx] = True
        self.pending_targets[idx] = targets
        ids = tuple(self.robot_ids[k] for k in idx)
        return Targets(self.generation + 1, ids, targets, self.uses_path_readings)

    def tell(self, robot_ids: Sequence[int], positions: ArrayLike, readings: ArrayLike) -> None:
        """Where the robots of the last ``ask()`` really are and what they measured there.

        Robots lost since the ask may be missing. A reading that is not finite is not a
        sample: the position is taken, the nest is left alone, and it is counted as rejected.
        Asynchronous: any robots that are flying to a target, one or many; the generation advances
        (territories are declared, every K generations) once as many nest readings as there are
        active robots have been told since it last advanced.
        """
        idx, pos, values = self._record(robot_ids, positions, readings)
        self._update_nests(idx, pos, values)
        self._version += 1
        if not self.asynchronous:
            self.generation += 1
            self._after_tell()
            return
        self.told_in_generation += len(robot_ids)
        active = int(self.active.sum())
        while active and self.told_in_generation >= active:
            self.told_in_generation -= active
            self.generation += 1
            self._after_tell()

    @property
    def uses_path_readings(self) -> bool:
        """The paper's searches ignore the readings taken on the way."""
        return False

    def observe_path(self, robot_ids: Sequence[int], positions: ArrayLike, readings: ArrayLike) -> None:
        """Readings taken along the last flights (after ``tell``); the paper's searches ignore them."""

    def _record(
        self, robot_ids: Sequence[int], positions: ArrayLike, readings: ArrayLike
    ) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
        """Check a tell against the last ask; keep the valid positions and readings."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        values = np.asarray(readings, dtype=float).reshape(-1)
        if len(robot_ids) != len(pos) or len(pos) != len(values):
            raise ValueError("robot_ids, positions and readings must have the same length")
        if self.asynchronous:
            idx = np.array([self._index.get(int(r), -1) for r in robot_ids], dtype=np.intp)
            if len(set(robot_ids)) != len(robot_ids) or (idx < 0).any() or not self.pending[idx].all():
                flying = {self.robot_ids[k] for k in np.flatnonzero(self.pending)}
                raise ValueError(f"robots {sorted(set(robot_ids) - flying)} are not flying to a target")
            self.pending[idx] = False
        elif self._asked is None:
            raise RuntimeError("tell() without a preceding ask()")
        elif tuple(robot_ids) == self._asked:
            idx = self._asked_index
        else:
            unknown = set(robot_ids) - set(self._asked)
            if unknown:
                raise ValueError(f"robots {sorted(unknown)} were not asked to fly")
            idx = np.array([self._index[int(r)] for r in robot_ids], dtype=np.intp)
        valid = np.isfinite(values) & np.isfinite(pos).all(axis=1)
        if not valid.all():
            self.rejected_readings += int((~valid).sum())
            idx, pos, values = idx[valid], pos[valid], values[valid]
        self.positions[idx] = pos
        self.readings[idx] = values
        self.samples += len(idx)
        self._asked = None
        return idx, pos, values

    def _update_nests(self, idx: NDArray[np.intp], pos: FloatArray, values: FloatArray) -> None:
        # P_a: each told robot's nest is abandoned with this chance and rebuilt where it is;
        # otherwise the nest keeps the better of the old egg and the new one.
        discovered = self.rng.random(len(idx)) < self.config.discovery_rate
        replace = discovered | (values > self.nest_fitness[idx]) | (self.generation < 0)
        self.nest_positions[idx[replace]] = pos[replace]
        self.nest_fitness[idx[replace]] = values[replace]

    def drop(self, robot_ids: Sequence[int]) -> None:
        """Take robots out of the search (lost, low battery); their nests stay as knowledge."""
        for rid in robot_ids:
            self.active[self._index[int(rid)]] = False
            self.pending[self._index[int(rid)]] = False
        self._active_ids = None
        self._version += 1

    def readmit(self, robot_ids: Sequence[int]) -> None:
        """Take robots back into the search (a lost vehicle heard again)."""
        for rid in robot_ids:
            self.active[self._index[int(rid)]] = True
        self._active_ids = None
        self._version += 1

    # -- what the state says ---------------------------------------------------------------

    @property
    def active_ids(self) -> tuple[int, ...]:
        if self._active_ids is None:
            self._active_ids = tuple(self.robot_ids[k] for k in np.flatnonzero(self.active))
        return self._active_ids

    def best_index(self) -> int | None:
        """Index of the current best nest among the eligible ones, or None."""
        if self._best_cache is None or self._best_cache[0] != self._version:
            fitness = np.where(self._eligible_nests(), self.nest_fitness, -np.inf)
            k = int(np.argmax(fitness))
            self._best_cache = (self._version, k if np.isfinite(fitness[k]) else None)
        return self._best_cache[1]

    @property
    def best(self) -> tuple[FloatArray, float] | None:
        k = self.best_index()
        return None if k is None else (self.nest_positions[k].copy(), float(self.nest_fitness[k]))

    @property
    def gas_found(self) -> bool:
        best = self.best
        return best is not None and best[1] >= self.config.gas_threshold

    @property
    def declared_sources(self) -> FloatArray:
        """Declared source positions (S, 2); the classical CSA declares none."""
        return np.empty((0, 2))

    # -- the search itself -----------------------------------------------------------------

    def _eligible_nests(self) -> NDArray[np.bool_]:
        return np.isfinite(self.nest_fitness)

    def _propose(self, idx: NDArray[np.intp]) -> FloatArray:
        """Equation (5) before gas is found, equation (7) after; clipped to the area."""
        cfg = self.config
        unit = levy_steps(self.rng, (len(idx), 2), cfg.beta)
        best = self.best_index()
        if best is None or self.nest_fitness[best] < cfg.gas_threshold:
            targets = self.positions[idx] + cap_length(cfg.explore_step * unit, cfg.max_step)
        else:
            centre = self.nest_positions[best]
            targets = centre + cap_length(cfg.exploit_step * unit, cfg.max_step)
            targets[idx == best] = centre
        return self.area.clip(targets)

    def _constrain(self, targets: FloatArray) -> FloatArray:
        return targets

    def _after_tell(self) -> None:
        pass

    # -- serialisation ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The whole state, JSON-serialisable (the generator's state included)."""
        return {
            "algorithm": self.config.name,
            "config": asdict(self.config),
            "area": asdict(self.area),
            "start": asdict(self.start),
            "robot_ids": list(self.robot_ids),
            "active": self.active.tolist(),
            "positions": _nan_to_none(self.positions),
            "readings": _nan_to_none(self.readings),
            "nest_positions": _nan_to_none(self.nest_positions),
            "nest_fitness": [None if not np.isfinite(f) else float(f) for f in self.nest_fitness],
            "generation": self.generation,
            "samples": self.samples,
            "rejected_readings": self.rejected_readings,
            "asked": None if self._asked is None else list(self._asked),
            "pending": self.pending.tolist(),
            "pending_targets": _nan_to_none(self.pending_targets),
            "told_in_generation": self.told_in_generation,
            "rng": self.rng.bit_generator.state,
        }

    def _load(self, data: dict[str, Any]) -> None:
        self.active = np.array(data["active"], dtype=bool)
        self.positions = _none_to_nan(data["positions"], (len(self.robot_ids), 2))
        self.readings = _none_to_nan(data["readings"], (len(self.robot_ids),))
        self.nest_positions = _none_to_nan(data["nest_positions"], (len(self.robot_ids), 2))
        self.nest_fitness = np.array([-np.inf if f is None else f for f in data["nest_fitness"]], dtype=float)
        self.generation = int(data["generation"])
        self.samples = int(data["samples"])
        self.rejected_readings = int(data["rejected_readings"])
        self._asked = None if data["asked"] is None else tuple(data["asked"])
        self._asked_index = np.array([self._index[r] for r in self._asked or ()], dtype=np.intp)
        n = len(self.robot_ids)
        self.pending = np.array(data.get("pending", [False] * n), dtype=bool)
        self.pending_targets = _none_to_nan(data.get("pending_targets", [[None, None]] * n), (n, 2))
        self.told_in_generation = int(data.get("told_in_generation", 0))
        self._active_ids = None
        self._version += 1
        self.rng.bit_generator.state = data["rng"]


def _nan_to_none(values: NDArray[np.float64]) -> list:
    return np.where(np.isfinite(values), values, None).tolist()


def _none_to_nan(values: list, shape: tuple[int, ...]) -> NDArray[np.float64]:
    return np.array(values, dtype=float).reshape(shape)
