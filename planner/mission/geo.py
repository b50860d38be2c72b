"""The local east/north/up frame of a site and WGS-84, through pymap3d's exact ENU conversions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar

import numpy as np
import pymap3d
from annotated_types import Ge, Le
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class GeoPoint:
    """A WGS-84 position: degrees, and metres above mean sea level."""

    __pydantic_config__: ClassVar = {"extra": "forbid"}

    latitude: Annotated[float, Ge(-90), Le(90)]
    longitude: Annotated[float, Ge(-180), Le(180)]
    altitude: Annotated[float, Ge(-500), Le(9000)] = 0.0


CMAC = GeoPoint(-35.3632621, 149.1652374, 584.09)
"""ArduPilot SITL's default home (Canberra Model Aircraft Club)."""


def to_geodetic(
    origin: GeoPoint, east: ArrayLike, north: ArrayLike, up: ArrayLike = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Local ENU metres around ``origin`` -> (latitude, longitude, altitude AMSL)."""
    lat, lon, alt = pymap3d.enu2geodetic(
        np.asarray(east, dtype=float),
        np.asarray(north, dtype=float),
        np.asarray(up, dtype=float),
        origin.latitude,
        origin.longitude,
        origin.altitude,
    )
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def to_local(
    origin: GeoPoint, latitude: ArrayLike, longitude: ArrayLike, altitude: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(latitude, longitude, altitude AMSL) -> local ENU metres around ``origin``."""
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(latitude, dtype=float),
        np.asarray(longitude, dtype=float),
        np.asarray(altitude, dtype=float),
        origin.latitude,
        origin.longitude,
        origin.altitude,
    )
    return np.asarray(e), np.asarray(n), np.asarray(u)
