"""How much battery a vehicle needs to get home and land, and whether it must go now (pure).

ArduCopter's RTL, with its default parameters: climb to RTL_ALT_M (15 m) if lower, fly home at the
mission's speed, loiter RTL_LOIT_TIME (5 s) over home, descend at WP_SPD_DN (1.5 m/s) to
LAND_ALT_LOW_M (10 m) and at LAND_SPD_MS (0.5 m/s) below it, disarm about 2 s after touchdown.
The charge that takes is the time times what the vehicle draws now (its own current over its own
BATT_CAPACITY), times a safety factor; a vehicle goes home when what it has left less that need
falls to the landing reserve. The watchdog (``watchdog.py``) calls ``reserve`` on every battery
report of every vehicle in the search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ReturnProfile:
    """ArduCopter's RTL and LAND with their default parameters (what the ground station assumes)."""

    rtl_alt_m: float = 15.0
    climb_m_s: float = 2.5
    descent_m_s: float = 1.5
    land_speed_m_s: float = 0.5
    land_alt_low_m: float = 10.0
    loiter_s: float = 5.0
    accel_m_s2: float = 1.0
    """Horizontal acceleration: starting and stopping cost speed / accel more than cruising."""
    disarm_s: float = 2.0


ARDUCOPTER_RTL = ReturnProfile()


def time_home_s(
    distance_m: float, height_m: float, speed_m_s: float, profile: ReturnProfile = ARDUCOPTER_RTL
) -> float:
    """Seconds from switching to RTL ``distance_m`` from home and ``height_m`` above it to disarmed."""
    distance_m, height_m = max(0.0, distance_m), max(0.0, height_m)
    climb = max(0.0, profile.rtl_alt_m - height_m) / profile.climb_m_s
    alt = max(height_m, profile.rtl_alt_m)
    cruise = distance_m / speed_m_s + speed_m_s / profile.accel_m_s2 if distance_m > 0 else 0.0
    low = min(alt, profile.land_alt_low_m)
    descent = (alt - low) / profile.descent_m_s + low / profile.land_speed_m_s
    return climb + cruise + profile.loiter_s + descent + profile.disarm_s


def percent_per_s(current_a: float, capacity_mah: float) -> float:
    """Battery percent drawn per second at ``current_a`` from a pack of ``capacity_mah``."""
    return current_a * 100.0 / (3.6 * capacity_mah)


@dataclass(frozen=True)
class Reserve:
    need_percent: float
    """Charge the way home and the landing take, with the safety factor and the report lag."""
    time_home_s: float
    go_home: bool
    """What is left less the need is at or below the landing reserve."""


def reserve(
    remaining_percent: float,
    draw_percent_per_s: float,
    distance_m: float,
    height_m: float,
    speed_m_s: float,
    land_reserve_percent: float,
    factor: float = 1.25,
    report_interval_s: float = 5.0,
    profile: ReturnProfile = ARDUCOPTER_RTL,
) -> Reserve:
    """Whether a vehicle with ``remaining_percent`` must head home now to land with the reserve.

    The need is ``factor`` x the trip's time x the draw, plus what it draws until the next battery
    report (``report_interval_s``: the decision is taken on reports, so it can be one late) and 1 %
    for battery_remaining being truncated to an integer by the autopilot."""
    if not (speed_m_s > 0 and math.isfinite(speed_m_s)):
        raise ValueError(f"speed must be a positive number, got {speed_m_s}")
    trip = time_home_s(distance_m, height_m, speed_m_s, profile)
    draw = max(0.0, draw_percent_per_s)
    need = factor * trip * draw + report_interval_s * draw + 1.0
    return Reserve(need, trip, remaining_percent - need <= land_reserve_percent)


def ground_distance_m(lat: float, lon: float, home_lat: float, home_lon: float) -> float:
    """Horizontal distance, metres, between two nearby points (equirectangular: plenty for a plan)."""
    north = math.radians(lat - home_lat) * 6_371_000.0
    east = math.radians(lon - home_lon) * 6_371_000.0 * math.cos(math.radians((lat + home_lat) / 2))
    return math.hypot(east, north)
