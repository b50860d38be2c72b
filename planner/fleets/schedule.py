"""The asynchronous schedule: when each robot's leg is due, and which legs to report next (pure).

The in-process simulation times every leg by it (distance / speed, then the time on station); the
MAVLink fleet reports the legs its vehicles have finished in the order of these due times, not in
the order their readings happen to reach the ground station. The engine then sees the same
sequence of tells whatever the machine's load, the speed-up or the link's latency, and a mission
flown against the mock follows the seed as the simulation does (docs/algorithm.md,
"Asynchronous dispatch").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.mission.schema import Flight

SAMPLE_RATE_HZ = 4.0
"""Gas samples per second (the mock's and the ArduPilot scripts' GAS rate)."""


def station_s(flight: Flight, sample_rate_hz: float = SAMPLE_RATE_HZ) -> float:
    """A leg's time on station: the dwell, or the time its samples take if that is longer."""
    return max(flight.dwell_s, flight.samples_per_nest * (1.0 / sample_rate_hz))


def leg_s(distance_m: float, speed_m_s: float, on_station_s: float) -> float:
    """A leg's nominal duration: straight at the search speed, then its time on station."""
    return distance_m / speed_m_s + on_station_s


def distance_m(start: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> float:
    """Straight-line metres from ``start`` to ``goal`` (one formula, so equal legs tie exactly)."""
    return float(np.hypot(goal[0] - start[0], goal[1] - start[1]))


@dataclass(frozen=True)
class Pending:
    """One vehicle's leg as the schedule sees it."""

    due_s: float
    """When the leg is due on the schedule's clock (the simulation's time)."""
    done: bool
    """Its nest reading is in."""
    waited_s: float = 0.0
    """How long, on its own vehicle's clock, it has been done and waiting to be reported."""


def next_report(pending: Mapping[int, Pending], slack_s: float) -> tuple[int, ...]:
    """The vehicles to report now, in id order; () while the earliest due leg is still flying.

    The legs due first are reported together once every one of them is done (ties as the
    simulation has them). Once a finished leg has waited ``slack_s`` or more of its vehicle's time
    for one due earlier and still flying, the finished legs go on without it, the earliest due
    first: a vehicle far behind its schedule (a lost target re-sent, a gust, a slow autopilot)
    holds the others up by at most that much, and only then does the order depend on the timing.
    Legs due at the same time wait for each other (the deployment, all due at 0, is reported once)."""
    if not pending:
        return ()
    first = min(p.due_s for p in pending.values())
    due_first = [rid for rid, p in pending.items() if p.due_s == first]
    if all(pending[rid].done for rid in due_first):
        return tuple(sorted(due_first))
    waiting = [p for p in pending.values() if p.done and p.due_s > first]
    if not any(p.waited_s >= slack_s for p in waiting):
        return ()
    earliest = min(p.due_s for p in waiting)
    return tuple(sorted(rid for rid, p in pending.items() if p.done and p.due_s == earliest))


@dataclass
class Schedule:
    """Each vehicle's legs on the simulation's clock: when the open one is due, where it was told."""

    speed_m_s: float
    on_station_s: float
    due: dict[int, float] = field(default_factory=dict)
    """The open leg of each vehicle given a target and not yet told."""
    told: dict[int, tuple[float, tuple[float, float]]] = field(default_factory=dict)
    """Each vehicle's last leg told to the engine: when it was due, and the position told."""

    def start(self, rid: int, goal: tuple[float, float]) -> float:
        """Schedule ``rid``'s leg to ``goal`` from where it was last told; its first leg (the
        deployment) is due at 0, as the simulation places its robots."""
        last = self.told.get(rid)
        due = 0.0
        if last is not None:
            due = last[0] + leg_s(distance_m(last[1], goal), self.speed_m_s, self.on_station_s)
        self.due[rid] = due
        return due

    def tell(self, rid: int, position: tuple[float, float]) -> None:
        """``rid``'s open leg ended with a reading told at ``position``."""
        self.told[rid] = (self.due.pop(rid), position)

    def drop(self, rid: int) -> None:
        """``rid``'s open leg ended without a reading: its next leg starts from its last one told."""
        self.due.pop(rid, None)
