"""One vehicle's leg of one generation: target confirmed, arrived, dwelt, sampled (no I/O).

Every duration of a leg is measured on the vehicle's own reported time (``VehicleTracker.time_s``):
however late the ground station reads, or however slowly a loaded simulator runs, a vehicle is done
when *its* clock has moved through the dwell with its samples taken. The fleet clock is used only
to notice a vehicle whose own clock stopped while the others' went on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from planner.mavlink.vehicle import VehicleTracker
from planner.mission.geo import GeoPoint
from planner.mission.schema import Flight

CONFIRM_TOLERANCE_M = 0.3
RESEND_S = 1.0
"""Re-send an unconfirmed target or an unanswered command after this many of the vehicle's seconds."""
STATION_GRACE_S = 10.0
"""After the dwell, how long (vehicle's seconds) a vehicle waits for its last samples on station;
then it is told with the samples it has."""
CLOCK_STALL_MARGIN_S = 30.0
"""A leg still open this long (fleet clock) past its own longest possible duration means the
vehicle's clock stopped while the fleet's went on: the leg is given up."""


class Step(Enum):
    WAIT = "wait"
    RESEND = "resend"
    DONE = "done"


@dataclass
class Leg:
    goal: tuple[float, float, float]
    """(lat, lon, altitude above home) as sent, after encoding."""
    goal_local: tuple[float, float]
    start_local: tuple[float, float]
    start_s: float
    """The vehicle's clock when the target was first sent."""
    sent_s: float
    """The vehicle's clock when the target was last sent."""
    confirmed: bool = False
    confirmed_s: float | None = None
    """The vehicle's clock when it was first seen holding this target."""
    arrived_s: float | None = None
    done_s: float | None = None
    timed_out: bool = False
    """No arrival within the arrival timeout: sampled where it stood."""
    short_of_samples: bool = False
    """Told with fewer than samples_per_nest samples after the station grace ran out."""
    given_up: str | None = None
    """Why this leg ended without a reading (the vehicle stays in the search)."""
    notes: list[str] = field(default_factory=list)
    """What happened that an operator should hear of; the caller takes them."""

    def step(
        self,
        tracker: VehicleTracker,
        here: tuple[float, float],
        fleet_s: float,
        flight: Flight,
        origin: GeoPoint,
    ) -> Step:
        """Advance on what the tracker now knows; RESEND asks the caller to send the target again.

        ``fleet_s`` is how far the fleet clock has moved since the leg began."""
        if self.done_s is not None or self.given_up is not None:
            return Step.DONE
        now = tracker.time_s if tracker.time_s is not None else self.start_s
        result = Step.WAIT
        if not self.confirmed:
            if tracker.target is not None and confirms(tracker.target, self.goal, origin):
                self.confirmed, self.confirmed_s = True, now
            elif now - self.sent_s >= RESEND_S:
                self.sent_s = now
                result = Step.RESEND
        if self.arrived_s is None:
            if self.confirmed and math.dist(here, self.goal_local) <= flight.arrival_tolerance:
                self.arrived_s = now
            elif now - self.start_s > flight.arrival_timeout_s:
                self.arrived_s, self.timed_out = now, True
                self.notes.append(f"no arrival within {flight.arrival_timeout_s:g} s; sampling where it is")
        if self.arrived_s is not None and now >= self.arrived_s + flight.dwell_s:
            samples = len(tracker.gas_since(self.arrived_s))
            if samples >= flight.samples_per_nest:
                self.done_s = now
            elif now >= self.arrived_s + flight.dwell_s + STATION_GRACE_S:
                if samples:
                    self.done_s, self.short_of_samples = now, True
                    self.notes.append(
                        f"{samples} of {flight.samples_per_nest} gas samples on station; told with those"
                    )
                else:
                    self.given_up = "no gas readings on station"
        if self.open and fleet_s > longest_leg_s(flight) + CLOCK_STALL_MARGIN_S:
            self.given_up = f"its clock stopped at {now:.1f} s while the fleet's went on"
        return Step.DONE if not self.open else result

    @property
    def open(self) -> bool:
        return self.done_s is None and self.given_up is None


def longest_leg_s(flight: Flight) -> float:
    """The longest a leg can take on the vehicle's clock before every rule above has ended it."""
    return flight.arrival_timeout_s + flight.dwell_s + STATION_GRACE_S


def confirms(
    reported: tuple[float, float, float | None], sent: tuple[float, float, float], origin: GeoPoint
) -> bool:
    """Whether the vehicle's reported target is the one sent, within the confirmation tolerance."""
    metres_per_degree = 111_320.0
    dn = (reported[0] - sent[0]) * metres_per_degree
    de = (reported[1] - sent[1]) * metres_per_degree * math.cos(math.radians(origin.latitude))
    altitude_ok = reported[2] is None or abs(reported[2] - sent[2]) <= 0.5
    return math.hypot(dn, de) <= CONFIRM_TOLERANCE_M and altitude_ok
