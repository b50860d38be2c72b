"""Horizontal separation between vehicles that share an altitude layer. Pure and deterministic.

Vehicles are placed in the order given (the ground station passes them in system-id order), after
any goals already held by vehicles still flying (asynchronous dispatch re-tasks some while others
fly). A target closer than ``min_distance`` to one already placed in its layer is moved to the nearest
point found that is clear of every placed target and inside the area: first on circles just
outside the conflicting targets, and if none of those is clear, on a grid of pitch
``min_distance`` over the area (always enough points when the area can hold the layer: an open
disc of radius d covers at most four points of a grid of pitch d). Targets with no conflict are
not touched, so the adjustment is as small as this search can make it.
"""

from __future__ import annotations

import numpy as np

from planner.engine.geometry import FloatArray, Rect

_ANGLES = 48
_MARGIN = 1e-6
"""Candidates sit this far (relative) beyond the separation, so rounding cannot undo it."""


def separate(
    positions: FloatArray,
    layers: np.ndarray,
    area: Rect,
    min_distance: float,
    occupied: FloatArray | None = None,
    occupied_layers: np.ndarray | None = None,
) -> tuple[FloatArray, int]:
    """Targets (N, 2) moved apart within each layer; returns them and how many were moved.

    ``occupied`` (M, 2) in ``occupied_layers`` are goals already given and not to be moved: the
    targets of vehicles still flying when others are re-tasked (asynchronous dispatch). They are
    placed first, so every new target keeps clear of them too."""
    pos = np.array(positions, dtype=float).reshape(-1, 2)
    layer = np.asarray(layers).reshape(-1)
    held = np.empty((0, 2)) if occupied is None else np.asarray(occupied, dtype=float).reshape(-1, 2)
    held_layer = np.asarray([] if occupied_layers is None else occupied_layers, dtype=int).reshape(-1)
    if min_distance <= 0 or len(pos) + len(held) < 2 or len(pos) == 0:
        return pos, 0
    moved = 0
    for value in np.unique(layer):
        members = np.flatnonzero(layer == value)
        base = held[held_layer == value]
        if not _any_conflict(pos[members], base, min_distance):
            continue  # the usual case: placing them in order would move none
        placed = np.empty((len(base) + len(members), 2))
        placed[: len(base)] = base
        count = len(base)
        for k in members:
            point = pos[k]
            if count and _too_close(point[None], placed[:count], min_distance)[0]:
                pos[k] = _nearest_clear(point, placed[:count], area, min_distance)
                moved += 1
            placed[count] = pos[k]
            count += 1
    return pos, moved


def _any_conflict(targets: np.ndarray, held: np.ndarray, d: float) -> bool:
    """Whether any target is closer than ``d`` to another target or to a held goal (held goals are
    never checked against each other: they are not moved)."""
    if len(targets) > 1:
        gaps = np.linalg.norm(targets[:, None, :] - targets[None, :, :], axis=-1)
        if (gaps[np.triu_indices(len(targets), 1)] < d).any():
            return True
    return bool(len(held)) and bool(_too_close(targets, held, d).any())


def _too_close(points: np.ndarray, placed: np.ndarray, d: float) -> np.ndarray:
    gaps = np.linalg.norm(points[:, None, :] - placed[None, :, :], axis=-1)
    return (gaps < d).any(axis=1)


def _nearest_clear(point: np.ndarray, placed: np.ndarray, area: Rect, d: float) -> np.ndarray:
    r = d * (1.0 + _MARGIN)
    conflicts = placed[np.linalg.norm(placed - point, axis=1) < d]
    theta = np.linspace(0.0, 2.0 * np.pi, _ANGLES, endpoint=False)
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1) * r
    candidates = (conflicts[:, None, :] + ring[None, :, :]).reshape(-1, 2)
    best = _closest_valid(point, candidates, placed, area, d)
    if best is not None or not np.isfinite([area.x_min, area.x_max, area.y_min, area.y_max]).all():
        return point if best is None else best
    xs = np.arange(area.x_min, area.x_max + 1e-9, r)
    ys = np.arange(area.y_min, area.y_max + 1e-9, r)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    best = _closest_valid(point, grid, placed, area, d)
    return point if best is None else best  # an area too small for its layer: leave it


def _closest_valid(
    point: np.ndarray, candidates: np.ndarray, placed: np.ndarray, area: Rect, d: float
) -> np.ndarray | None:
    ok = area.contains(candidates) & ~_too_close(candidates, placed, d)
    if not ok.any():
        return None
    valid = candidates[ok]
    return valid[np.argmin(np.linalg.norm(valid - point, axis=1))]
