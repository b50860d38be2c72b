"""Territories of the improved CSA: declaration (9), merging (10), membership and expulsion.

Pure functions over numpy arrays; the engine in ``improved.py`` holds the state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.engine.geometry import FloatArray, Rect, chebyshev_distance, in_squares, within_squares
from planner.engine.levy import levy_steps


@dataclass(frozen=True)
class Territory:
    """One declared source: a union of b x b squares (10) and the best point inside them.

    ``squares`` are the centres of the merged squares, each a group's local best G_i,best (9);
    ``source`` is the one of them with the highest reading, the declared source position.
    """

    squares: tuple[tuple[float, float], ...]
    readings: tuple[float, ...]
    generation: int

    @property
    def best_square(self) -> int:
        return int(np.argmax(self.readings))

    @property
    def source(self) -> tuple[float, float]:
        return self.squares[self.best_square]

    @property
    def source_reading(self) -> float:
        return self.readings[self.best_square]

    def to_dict(self) -> dict:
        return {  # plain floats: numpy scalars pickle and serialise many times slower
            "squares": np.asarray(self.squares, dtype=float).reshape(-1, 2).tolist(),
            "readings": np.asarray(self.readings, dtype=float).reshape(-1).tolist(),
            "generation": int(self.generation),
            "source": [float(v) for v in self.source],
        }

    @classmethod
    def from_dict(cls, data: dict) -> Territory:
        return cls(
            squares=tuple((float(x), float(y)) for x, y in data["squares"]),
            readings=tuple(float(r) for r in data["readings"]),
            generation=int(data["generation"]),
        )


def find_groups(
    positions: FloatArray, readings: FloatArray, n_hat: int, side: float
) -> list[NDArray[np.intp]]:
    """Groups of at least ``n_hat`` robots inside a ``side`` x ``side`` square around one of them.

    Robots are taken as square centres in order of decreasing reading, so the strongest
    groups form first; a robot joins at most one group. Returns member indices per group.
    """
    if len(positions) < n_hat:
        return []
    near = within_squares(positions, positions, side / 2)
    candidates = np.flatnonzero(near.sum(axis=1) >= n_hat)
    free = np.ones(len(positions), dtype=bool)
    groups: list[NDArray[np.intp]] = []
    for centre in candidates[np.argsort(-readings[candidates], kind="stable")]:
        if not free[centre]:
            continue
        row = near[centre] & free
        if row.sum() >= n_hat:
            members = np.flatnonzero(row)
            groups.append(members)
            free[members] = False
    return groups


def squares_overlap(a: FloatArray, b: FloatArray, side: float) -> bool:
    """Whether any square of side ``side`` centred in ``a`` overlaps one centred in ``b``."""
    return bool((chebyshev_distance(np.asarray(a), np.asarray(b)) < side).any())


def merge_territory(territories: list[Territory], new: Territory, side: float) -> list[Territory]:
    """Add ``new``, merging it with every territory it overlaps into one, equation (10)."""
    new_squares = np.asarray(new.squares)
    overlapping = [t for t in territories if squares_overlap(np.asarray(t.squares), new_squares, side)]
    if not overlapping:
        return [*territories, new]
    return _merged(territories, overlapping, new)


def free_fallback_points(area: Rect, centres: FloatArray, side: float) -> FloatArray:
    """Deterministic candidate points outside every square: a grid plus points just off each square.

    The grid spacing is a quarter of the square side, so any free patch of the area at least
    half a square wide contains a candidate.
    """
    half = side / 2
    eps = 1e-6 * max(1.0, side)
    ring = np.array([[dx, dy] for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy], dtype=float)
    off_squares = (centres[:, None, :] + ring[None, :, :] * (half + eps)).reshape(-1, 2)
    candidates = np.vstack([area.grid(side / 4), area.clip(off_squares)])
    return candidates[~in_squares(candidates, centres, half)]


def expel(
    targets: FloatArray,
    centres: FloatArray,
    side: float,
    area: Rect,
    rng: np.random.Generator,
    step: float,
    retries: int,
    beta: float,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Move every target that lies in a territory out of it by a large-step Lévy flight.

    Each such target gets ``retries`` flights from where it fell, drawn at once (so the number
    of random draws does not depend on the outcome); the first one that lands in the free area
    is taken. If none does, the nearest point of ``fallback`` (free, inside the area) is taken,
    so expulsion always terminates. Returns the new targets and which were expelled.
    """
    half = side / 2
    inside = in_squares(targets, centres, half)
    if not inside.any():
        return targets, inside
    out = targets.copy()
    fallen = targets[inside]
    flights = step * levy_steps(rng, (retries, len(fallen), 2), beta)
    candidates = area.clip(fallen[None, :, :] + flights)
    free = ~in_squares(candidates.reshape(-1, 2), centres, half).reshape(retries, len(fallen))
    first = free.argmax(axis=0)
    chosen = candidates[first, np.arange(len(fallen))]
    stuck = ~free.any(axis=0)
    if stuck.any():
        fallback = free_fallback_points(area, centres, side)
        if len(fallback) == 0:
            raise AreaExhausted("territories cover the whole search area")
        nearest = np.linalg.norm(fallen[stuck, None, :] - fallback[None, :, :], axis=-1).argmin(axis=1)
        chosen[stuck] = fallback[nearest]
    out[inside] = chosen
    return out, inside


class AreaExhausted(RuntimeError):
    """No free area is left outside the territories: the search has nowhere to go."""


def merge_near(territories: list[Territory], new: Territory, side: float, reach: float) -> list[Territory]:
    """Equation (10), except that ``new`` never bridges two territories whose sources are far apart.

    ``new`` joins the territory it overlaps nearest (Chebyshev distance between squares) and,
    with it, every other one it overlaps whose source lies within ``reach`` metres of that
    territory's source; the others stay territories of their own. A declaration on a plume's tail
    lies within about one square side of its source (the gas threshold is set so), while two
    sources a few sides apart are often joined by a chain of squares just above the threshold,
    which (10) would merge into one declaration.
    """
    new_squares = np.asarray(new.squares)
    overlapping = [t for t in territories if squares_overlap(np.asarray(t.squares), new_squares, side)]
    if not overlapping:
        return [*territories, new]
    gap = [float(chebyshev_distance(np.asarray(t.squares), new_squares).min()) for t in overlapping]
    anchor = np.asarray(overlapping[int(np.argmin(gap))].source)
    joined = [t for t in overlapping if float(np.hypot(*(np.asarray(t.source) - anchor))) <= reach]
    return _merged(territories, joined, new)


def _merged(territories: list[Territory], joined: list[Territory], new: Territory) -> list[Territory]:
    """``territories`` with ``joined`` (not empty) and ``new`` replaced by their union."""
    others = [t for t in territories if not any(t is j for j in joined)]
    merged = Territory(
        squares=sum((t.squares for t in joined), ()) + new.squares,
        readings=sum((t.readings for t in joined), ()) + new.readings,
        generation=min(t.generation for t in joined),
    )
    return [*others, merged]
