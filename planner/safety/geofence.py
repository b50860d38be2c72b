"""The site's fence: every target the ground station sends lies inside the area, between the
minimum and maximum altitude. Pure and vectorised, so a property test can drive it directly.

The engines already keep their targets inside the area; the fence is the last line that does not
trust them (or a future engine, or a NaN that slipped through): a target outside is moved to the
nearest point inside, a target that is not a number at all is replaced by the vehicle's own
position (clamped), so the vehicle holds where it is rather than flying somewhere arbitrary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.engine.geometry import FloatArray, Rect
from planner.mission.geo import GeoPoint, to_geodetic, to_local

_NEIGHBOURS = np.array([(0, 0)] + [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0)])


@dataclass(frozen=True)
class FenceResult:
    positions: FloatArray
    """(N, 2) horizontal targets, each inside the fence."""
    altitudes: FloatArray
    """(N,) altitudes above home, each within [min_altitude, max_altitude]."""
    adjusted: int
    """How many targets had to be changed (any coordinate)."""


@dataclass(frozen=True)
class Fence:
    area: Rect
    min_altitude: float
    max_altitude: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.min_altitude) and np.isfinite(self.max_altitude)):
            raise ValueError("fence altitudes must be finite")
        if self.min_altitude > self.max_altitude:
            raise ValueError(
                f"fence min_altitude {self.min_altitude} is above max_altitude {self.max_altitude}"
            )

    def apply(self, positions: FloatArray, altitudes: FloatArray, fallback: FloatArray) -> FenceResult:
        """Clamp ``positions`` (N, 2) and ``altitudes`` (N,) into the fence.

        ``fallback`` (N, 2) replaces non-finite targets (the vehicles' current positions); it is
        clamped too, and when it is not finite either the area's centre is used.
        """
        a = self.area
        pos = np.array(positions, dtype=float).reshape(-1, 2)
        alt = np.array(altitudes, dtype=float).reshape(-1)
        back = np.array(fallback, dtype=float).reshape(-1, 2)
        centre = np.array([(a.x_min + a.x_max) / 2, (a.y_min + a.y_max) / 2])
        back = np.where(np.isfinite(back), back, centre)
        bad = ~np.isfinite(pos).all(axis=1)
        fixed = np.where(bad[:, None], back, pos)
        fixed = np.clip(fixed, a.lower, a.upper)
        alt_fixed = np.where(np.isfinite(alt), alt, self.min_altitude)
        alt_fixed = np.clip(alt_fixed, self.min_altitude, self.max_altitude)
        changed = bad | (fixed != pos).any(axis=1) | (alt_fixed != alt)
        return FenceResult(fixed, alt_fixed, int(changed.sum()))

    def contains(self, positions: FloatArray, altitudes: FloatArray) -> np.ndarray:
        """Which targets lie inside the fence (the check the tests apply to every frame sent)."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        alt = np.asarray(altitudes, dtype=float).reshape(-1)
        return (
            self.area.contains(pos)
            & np.isfinite(alt)
            & (alt >= self.min_altitude)
            & (alt <= self.max_altitude)
        )


def encode_inside(fence: Fence, origin: GeoPoint, positions: FloatArray) -> tuple[np.ndarray, np.ndarray]:
    """Latitude and longitude in 1e-7 degrees (MAVLink's int32 units) that decode inside the fence.

    Rounding to the nearest unit can put a target on the area's edge a few millimetres outside;
    such a target takes the nearest of the neighbouring units whose decoded point is inside.
    """
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    lat, lon, _ = to_geodetic(origin, pos[:, 0], pos[:, 1], 0.0)
    lat_i = np.round(np.asarray(lat, dtype=float).reshape(-1) * 1e7)
    lon_i = np.round(np.asarray(lon, dtype=float).reshape(-1) * 1e7)
    cand_lat = lat_i[:, None] + _NEIGHBOURS[None, :, 0]
    cand_lon = lon_i[:, None] + _NEIGHBOURS[None, :, 1]
    e, n, _ = to_local(origin, cand_lat / 1e7, cand_lon / 1e7, origin.altitude)
    decoded = np.stack([np.asarray(e, dtype=float), np.asarray(n, dtype=float)], axis=-1)
    inside = fence.area.contains(decoded)
    gap = np.linalg.norm(decoded - pos[:, None, :], axis=-1)
    gap = np.where(inside, gap, np.inf)
    gap[:, 0] = np.where(inside[:, 0], -1.0, gap[:, 0])  # the nearest unit when it is inside
    pick = np.argmin(gap, axis=1)
    rows = np.arange(len(pos))
    return cand_lat[rows, pick].astype(np.int64), cand_lon[rows, pick].astype(np.int64)
