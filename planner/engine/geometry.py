"""The search area and axis-aligned squares: the only geometry the engines need."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle [x_min, x_max] x [y_min, y_max] in the local frame, metres."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def __post_init__(self) -> None:
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(
                f"empty rectangle: needs x_min < x_max and y_min < y_max, got "
                f"x [{self.x_min}, {self.x_max}], y [{self.y_min}, {self.y_max}]"
            )

    @property
    def width(self) -> float:
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        return self.y_max - self.y_min

    @property
    def area(self) -> float:
        return self.width * self.height

    @cached_property
    def lower(self) -> FloatArray:
        """(x_min, y_min), made once: the engines ask for it every generation (do not write to it)."""
        return np.array([self.x_min, self.y_min])

    @cached_property
    def upper(self) -> FloatArray:
        """(x_max, y_max), made once (do not write to it)."""
        return np.array([self.x_max, self.y_max])

    def contains(self, points: FloatArray) -> NDArray[np.bool_]:
        p = np.asarray(points, dtype=float)
        return (
            (p[..., 0] >= self.x_min)
            & (p[..., 0] <= self.x_max)
            & (p[..., 1] >= self.y_min)
            & (p[..., 1] <= self.y_max)
        )

    def contains_rect(self, other: Rect) -> bool:
        return (
            self.x_min <= other.x_min
            and other.x_max <= self.x_max
            and self.y_min <= other.y_min
            and other.y_max <= self.y_max
        )

    def clip(self, points: FloatArray) -> FloatArray:
        return np.clip(points, self.lower, self.upper)

    def uniform(self, rng: np.random.Generator, count: int) -> FloatArray:
        return rng.uniform(self.lower, self.upper, size=(count, 2))

    def grid(self, spacing: float) -> FloatArray:
        """Points of a regular grid covering the rectangle, edges included (made once per
        rectangle and spacing, read-only: the free points are drawn from it at every declaration)."""
        return _grid(self, spacing)


@lru_cache(maxsize=64)
def _grid(rect: Rect, spacing: float) -> FloatArray:
    nx = max(2, int(np.ceil(rect.width / spacing)) + 1)
    ny = max(2, int(np.ceil(rect.height / spacing)) + 1)
    gx, gy = np.meshgrid(np.linspace(rect.x_min, rect.x_max, nx), np.linspace(rect.y_min, rect.y_max, ny))
    points = np.column_stack([gx.ravel(), gy.ravel()])
    points.flags.writeable = False
    return points


def finite_or_zero(values: FloatArray) -> FloatArray:
    """``np.nan_to_num(values)`` without its cost when every value is finite (then ``values``
    itself: do not write to the result)."""
    return values if np.isfinite(values).all() else np.nan_to_num(values)


def distances(points: FloatArray, others: FloatArray) -> FloatArray:
    """(P, Q) Euclidean distances, bit for bit ``np.linalg.norm(points[:, None] - others[None], axis=-1)``
    (the same sum of two squares, without its overhead and its reduction over a length-2 axis)."""
    dx = points[:, None, 0] - others[None, :, 0]
    dy = points[:, None, 1] - others[None, :, 1]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def sqrt_bound(radius: float) -> float:
    """The largest x with ``np.sqrt(x) <= radius``: ``d2 <= sqrt_bound(r)`` is exactly
    ``np.sqrt(d2) <= r`` (sqrt is correctly rounded, so monotone), without the square root."""
    if not np.isfinite(radius):
        return float(radius)
    if radius < 0:
        return -np.inf
    x = np.float64(radius) * np.float64(radius)
    while np.sqrt(np.nextafter(x, np.inf)) <= radius:
        x = np.nextafter(x, np.inf)
    while np.sqrt(x) > radius:
        x = np.nextafter(x, -np.inf)
    return float(x)


def chebyshev_distance(points: FloatArray, centres: FloatArray) -> FloatArray:
    """max(|dx|, |dy|) from every point (P, 2) to every centre (S, 2): (P, S)."""
    offset = np.abs(points[:, None, :] - centres[None, :, :])
    return offset.max(axis=-1)


def within_squares(points: FloatArray, centres: FloatArray, half_side: float) -> NDArray[np.bool_]:
    """(P, S): whether point p lies in the closed square of the given half side around centre s."""
    near_x = np.abs(points[:, 0, None] - centres[None, :, 0]) <= half_side
    near_y = np.abs(points[:, 1, None] - centres[None, :, 1]) <= half_side
    return near_x & near_y


def in_squares(points: FloatArray, centres: FloatArray, half_side: float) -> NDArray[np.bool_]:
    """Whether each point lies in any closed square of the given half side around a centre."""
    if len(centres) == 0:
        return np.zeros(len(points), dtype=bool)
    return within_squares(points, centres, half_side).any(axis=1)


def union_area(centres: FloatArray, half_side: float, bounds: Rect) -> float:
    """Exact area of the union of squares inside ``bounds`` (coordinate compression)."""
    if len(centres) == 0:
        return 0.0
    xs = _edges(centres[:, 0], half_side, bounds.x_min, bounds.x_max)
    ys = _edges(centres[:, 1], half_side, bounds.y_min, bounds.y_max)
    cx, cy = np.meshgrid((xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2)
    inside = in_squares(np.column_stack([cx.ravel(), cy.ravel()]), centres, half_side)
    cell = np.outer(np.diff(ys), np.diff(xs)).ravel()
    return float(cell[inside].sum())


def _edges(centres: FloatArray, half_side: float, low: float, high: float) -> FloatArray:
    """Sorted square edges along one axis, clipped to [low, high], the bounds included."""
    return np.unique(
        np.clip(np.concatenate([centres - half_side, centres + half_side, [low, high]]), low, high)
    )
