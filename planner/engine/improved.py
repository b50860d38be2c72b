"""The improved CSA of Wu & Wang: the classical search plus territories (8)-(10) and expulsion."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.engine.cuckoo import ClassicalCSA
from planner.engine.geometry import FloatArray, finite_or_zero, in_squares, union_area
from planner.engine.territory import (
    Territory,
    expel,
    find_groups,
    merge_territory,
)


class ImprovedCSA(ClassicalCSA):
    """Declares a territory wherever N-hat robots gather in a b x b square, and searches on outside.

    The current best is taken only from the free area T0 (8), less a margin around each
    territory; every K generations groups declare territories (9) that merge when they
    overlap (10); targets that fall inside a territory are chased out by a large Lévy flight.
    """

    def _init_extension(self) -> None:
        self.territories: list[Territory] = []
        self.expelled = 0
        self._eligible_cache: tuple[int, NDArray[np.bool_]] | None = None
        self.best_history: list[tuple[float, float]] = []
        """Positions of the best in T0 after each of the last ``settle_generations`` tells."""
        self._rebuild_geometry()

    @property
    def declared_sources(self) -> FloatArray:
        return np.array([t.source for t in self.territories], dtype=float).reshape(-1, 2)

    @property
    def square_centres(self) -> FloatArray:
        return self._centres

    def in_territory(self, points: FloatArray) -> NDArray[np.bool_]:
        return in_squares(np.asarray(points, dtype=float).reshape(-1, 2), self._centres, self._half)

    def territory_fraction(self) -> float:
        """Share of the search area covered by territories (exact)."""
        return union_area(self._centres, self._half, self.area) / self.area.area

    # -- hooks into the classical search -----------------------------------------------------

    def _eligible_nests(self) -> NDArray[np.bool_]:
        """T0's nests (8); cached until the nests or territories change (do not write to it)."""
        cached = self._eligible_cache
        if cached is not None and cached[0] == self._version:
            return cached[1]
        eligible = np.isfinite(self.nest_fitness)
        if len(self._centres):
            reach = self._half + self.config.territory_margin
            eligible &= ~in_squares(finite_or_zero(self.nest_positions), self._centres, reach)
        self._eligible_cache = (self._version, eligible)
        return eligible

    def _constrain(self, targets: FloatArray) -> FloatArray:
        cfg = self.config
        moved, expelled = expel(
            targets,
            self._centres,
            cfg.territory_side,
            self.area,
            self.rng,
            cfg.expulsion_step,
            cfg.expulsion_retries,
            cfg.beta,
        )
        self.expelled += int(expelled.sum())
        return moved

    def _after_tell(self) -> None:
        if self.generation > 0 and self.generation % self.config.declaration_period == 0:
            self._declare()
        self._remember_best()

    def _remember_best(self) -> None:
        keep = self.config.settle_generations
        if keep == 0:
            return
        best = self.best
        point = (np.nan, np.nan) if best is None else (float(best[0][0]), float(best[0][1]))
        self.best_history = [*self.best_history, point][-keep:]

    def _settled(self, point: FloatArray) -> bool:
        """Whether ``point`` is where the best has been for the last ``settle_generations``."""
        keep = self.config.settle_generations
        if keep == 0:
            return True
        if len(self.best_history) < keep:
            return False
        history = np.array(self.best_history, dtype=float)
        distance = np.sqrt(((history - point) ** 2).sum(axis=1))
        return bool((distance <= self.config.settle_distance).all())

    def _declare(self) -> None:
        """Algorithm 1's declaration step over the robots' current positions."""
        cfg = self.config
        idx = np.flatnonzero(self.active & np.isfinite(self.readings))
        if len(self._centres):
            reach = self._half + cfg.territory_margin
            idx = idx[~in_squares(self.positions[idx], self._centres, reach)]
        groups = find_groups(self.positions[idx], self.readings[idx], self._group_size, cfg.territory_side)
        self._claim([self._group_peak(idx[members]) for members in groups])

    def _claim(self, peaks: list[tuple[FloatArray, float] | None]) -> None:
        """Declare a territory at each group's peak, in the groups' order (the territory squares,
        and so every peak, are those from before the step: they change once, at its end)."""
        cfg = self.config
        changed = False
        for peak in peaks:
            if peak is None:
                continue
            point, reading = peak
            if cfg.declare_requires_gas and reading < cfg.gas_threshold:
                continue
            if not self._settled(point):
                continue
            square = (float(point[0]), float(point[1]))
            new = Territory(squares=(square,), readings=(reading,), generation=self.generation)
            self.territories = self._merge(new)
            changed = True
        if changed:
            self._rebuild_geometry()
            self._version += 1

    def _merge(self, new: Territory) -> list[Territory]:
        """The territories with ``new`` added: merged with every one it overlaps, equation (10)."""
        return merge_territory(self.territories, new, self.config.territory_side)

    @property
    def _group_size(self) -> int:
        """Robots a group needs to declare: N-hat of (9)."""
        return self.config.n_hat

    def _group_peak(self, members: NDArray[np.intp]) -> tuple[FloatArray, float] | None:
        """G_i,best of (9): the member standing on the highest reading (None: declare nothing)."""
        best = members[np.argmax(self.readings[members])]
        return self.positions[best], float(self.readings[best])

    def _rebuild_geometry(self) -> None:
        self._half = self.config.territory_side / 2
        squares = [s for t in self.territories for s in t.squares]
        self._centres = np.array(squares, dtype=float).reshape(-1, 2)
        self._version += 1

    # -- serialisation -----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        data = super().to_dict()
        data["territories"] = [t.to_dict() for t in self.territories]
        data["expelled"] = self.expelled
        data["best_history"] = [list(p) for p in self.best_history]
        return data

    def _load(self, data: dict[str, Any]) -> None:
        super()._load(data)
        self.territories = [Territory.from_dict(t) for t in data["territories"]]
        self._version += 1
        self.expelled = int(data["expelled"])
        self.best_history = [(float(x), float(y)) for x, y in data["best_history"]]
        self._rebuild_geometry()
