"""Whether the search is done, from what the swarm has sampled (the ``evidence`` stop rule).

A mission in the field has no ground truth. It may stop when two things hold at once:

- **covered**: every coverage cell (side ``cell``, b/2 by default) outside the territories holds
  at least one reading, so any source whose above-threshold plume contains a whole cell has been
  read above the gas threshold somewhere;
- **explained**: every cell read at or above the threshold is joined to a declared territory
  through cells that read at or above it (8-neighbours), so it lies on a declared source's
  plume, not on a plume whose source has not been declared; and nothing joined to a territory
  reads more than the territory does (a territory declared on a plume's tail, with its source
  upwind still undeclared, explains nothing).

Pure numpy over the told positions and readings: no clock, no socket, no plume. docs/algorithm.md
("Knowing when the search is done") states what it guarantees, assumes and how it fails.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from planner.engine.geometry import FloatArray, Rect, in_squares
from planner.engine.territory import Territory

EIGHT_NEIGHBOURS = np.ones((3, 3), dtype=bool)


def territory_centres(territories: Sequence[Territory]) -> FloatArray:
    """The centres of every square of every territory, (M, 2)."""
    return np.array([s for t in territories for s in t.squares], dtype=float).reshape(-1, 2)


@dataclass(frozen=True)
class Completion:
    """The evidence after one generation: what still keeps the mission flying."""

    unsampled_cells: int
    """Cells outside the territories with no reading yet."""
    unexplained_cells: int
    """Cells read at or above the threshold that no gas path joins to a territory."""
    free_cells: int
    """Cells outside the territories (the coverage's denominator)."""

    @property
    def covered(self) -> bool:
        return self.unsampled_cells == 0

    @property
    def done(self) -> bool:
        return self.unsampled_cells == 0 and self.unexplained_cells == 0

    @property
    def coverage(self) -> float:
        return 1.0 if self.free_cells == 0 else 1.0 - self.unsampled_cells / self.free_cells


def unexplained_cells(
    labels: NDArray[np.int32], count: int, owned: NDArray[np.bool_], gas: NDArray[np.bool_], peak: FloatArray
) -> int:
    """Gas cells in no explained component of ``labels`` (1..count): a component is explained when
    a territory is in it and no free cell of it reads more than the territory's cells do."""
    flat = labels.ravel()
    inside = np.full(count + 1, -np.inf)
    outside = np.full(count + 1, -np.inf)
    np.maximum.at(inside, flat[owned.ravel()], peak.ravel()[owned.ravel()])
    np.maximum.at(outside, flat[gas.ravel()], peak.ravel()[gas.ravel()])
    explained = np.isfinite(inside) & (outside <= inside)
    explained[0] = False
    return int((gas.ravel() & ~explained[flat]).sum())


class SearchEvidence:
    """Every reading the swarm has taken, binned in coverage cells: the stop rule's memory."""

    def __init__(self, area: Rect, cell: float, threshold: float) -> None:
        self.area = area
        self.cell = float(cell)
        self.threshold = float(threshold)
        self.shape = (
            max(1, int(np.ceil(area.height / self.cell))),
            max(1, int(np.ceil(area.width / self.cell))),
        )
        self.sampled = np.zeros(self.shape, dtype=bool)
        self.peak = np.full(self.shape, -np.inf)
        """The highest reading taken in each cell."""
        self._owned_cache: tuple[tuple[bytes, float], NDArray[np.bool_]] | None = None
        self._components_cache: tuple[bytes, tuple[NDArray[np.int32], int]] | None = None
        iy, ix = np.indices(self.shape)
        self.centres = np.stack(
            [
                np.minimum(area.x_min + (ix + 0.5) * self.cell, area.x_max),
                np.minimum(area.y_min + (iy + 0.5) * self.cell, area.y_max),
            ],
            axis=-1,
        )

    def observe(self, positions: ArrayLike, readings: ArrayLike) -> None:
        """Bin readings by cell; positions outside the area count for the nearest edge cell."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        values = np.asarray(readings, dtype=float).reshape(-1)
        valid = np.isfinite(values) & np.isfinite(pos).all(axis=1)
        if not valid.any():
            return
        iy, ix = self._cells(pos[valid])
        self.sampled[iy, ix] = True
        np.maximum.at(self.peak, (iy, ix), values[valid])

    def assess(
        self,
        territory_centres: FloatArray,
        half_side: float,
        visited: NDArray[np.bool_] | None = None,
    ) -> Completion:
        """The two conditions against the territories (square centres, half side) declared now.

        ``visited`` is an engine's own coverage grid of the same cells, where it marks cells it
        cannot reach past a territory as done; they count as sampled.
        """
        centres = np.asarray(territory_centres, dtype=float).reshape(-1, 2)
        owned = self._owned(centres, half_side)
        sampled = self.sampled if visited is None or visited.shape != self.shape else self.sampled | visited
        free = ~owned
        gas = free & (self.peak >= self.threshold)
        unexplained = 0
        if gas.any():
            labels, count = self._components(gas | owned)
            unexplained = unexplained_cells(labels, count, owned, gas, self.peak)
        return Completion(
            unsampled_cells=int((free & ~sampled).sum()),
            unexplained_cells=unexplained,
            free_cells=int(free.sum()),
        )

    def _components(self, cells: NDArray[np.bool_]) -> tuple[NDArray[np.int32], int]:
        """8-connected components of ``cells``; the last answer is kept (the gas grows slowly)."""
        key = cells.tobytes()
        if self._components_cache is None or self._components_cache[0] != key:
            labels, count = ndimage.label(cells, structure=EIGHT_NEIGHBOURS)
            self._components_cache = (key, (labels, int(count)))
        return self._components_cache[1]

    def _owned(self, centres: FloatArray, half_side: float) -> NDArray[np.bool_]:
        """Cells whose centre lies in a territory; the last answer is kept (territories rarely change)."""
        key = (centres.tobytes(), half_side)
        if self._owned_cache is None or self._owned_cache[0] != key:
            owned = in_squares(self.centres.reshape(-1, 2), centres, half_side).reshape(self.shape)
            self._owned_cache = (key, owned)
        return self._owned_cache[1]

    def _cells(self, points: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        rows, cols = self.shape
        scaled = np.floor((points - self.area.lower) / self.cell)
        cell = np.minimum(np.maximum(scaled, 0.0), (cols - 1, rows - 1)).astype(np.intp)
        return cell[:, 1], cell[:, 0]
