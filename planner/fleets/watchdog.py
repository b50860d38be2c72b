"""Which vehicles are in the search: lost links, low batteries, a mode taken by itself, dead streams.

Silence is measured on the fleet clock (``planner/mavlink/clock.py``): a vehicle is lost when the
other vehicles' clocks moved ``heartbeat_timeout_s`` while it sent no heartbeat. A ground station
that reads late, or a simulator that runs slow, moves every vehicle's clock alike and loses nobody.
When the whole fleet is silent the fleet clock stands still, so a wall-clock cap of
``WALL_SILENCE_FACTOR`` x the timeout is the last resort (the event line says that it fired).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from planner.fleets.leg import RESEND_S
from planner.mavlink import protocol
from planner.mavlink.clock import FleetClock
from planner.mavlink.vehicle import VehicleTracker
from planner.mission.schema import GroundStation

WALL_SILENCE_FACTOR = 3.0
DEAF_WALL_S = 0.5
"""A ground station that read none of its links for this long (wall time: its own process held up
by a full log pipe, a starved CPU, a slow generation) restarts every vehicle's silence count: the
vehicles' frames sent meanwhile may have been dropped by its full sockets, which says nothing about
the vehicles. A vehicle really gone is found one heartbeat timeout later."""
STREAM_STALE_S = 12.0
"""A stream asked for and not heard for this long (fleet clock; over twice the slowest asked for,
SYS_STATUS every 5 s) is asked for again: a lost
SET_MESSAGE_INTERVAL would otherwise leave a vehicle without target confirmations."""
RETIRING_MODES = (protocol.RTL, protocol.LAND)
"""Modes a vehicle takes by itself (battery or radio failsafe, a pilot) that take it out of the search."""


def mode_name(custom_mode: int | None) -> str:
    return {protocol.RTL: "RTL", protocol.LAND: "LAND", protocol.GUIDED: "GUIDED"}.get(
        custom_mode or 0, f"mode {custom_mode}"
    )


class Watchdog:
    def __init__(
        self,
        trackers: dict[int, VehicleTracker],
        clock: FleetClock,
        send: Callable[[int, protocol.Message], None],
        events: Callable[[str], None],
        gs: GroundStation,
    ) -> None:
        self.trackers = trackers
        self.clock = clock
        self.send = send
        self.events = events
        self.gs = gs
        self.lost: set[int] = set()
        self.ever_lost: set[int] = set()
        self.retired: set[int] = set()
        """Vehicles sent home for a low battery or gone into RTL/LAND by themselves: out for good."""
        self.rejoined: set[int] = set()
        """Heard again since the fleet last reported; taken by the next report."""
        self.homing_all = False
        self._sent_home: dict[int, float] = {}
        """Vehicles sent home for a low battery, and the vehicle's time of the latest RTL sent."""
        self.streams_requested = 0
        self.deaf_spells = 0
        self._heard_wall = -math.inf
        """When the ground station last came back from being held up: wall silence counts from there."""
        """Times the ground station itself went more than ``DEAF_WALL_S`` without reading."""
        self._heartbeats = clock.table()
        """The fleet clock's mark at each vehicle's latest heartbeat."""
        self._time_seen: dict[int, float] = {}
        self._times = clock.table()
        """The fleet clock's mark when each vehicle's own time last moved (a stopped clock shows)."""
        self._streams_asked: dict[int, float] | None = None
        """Each vehicle's own time when its streams were last asked for again; None until connected."""

    def connected(self) -> None:
        self._streams_asked = {}

    def check(
        self, heartbeats: set[int], wall: float, waiting: set[int] | None = None, deaf_s: float = 0.0
    ) -> None:
        """After a pump in which ``heartbeats`` came from these vehicles; ``waiting``: vehicles whose
        frames wait unread on their links (read next pump), which are not silent whatever the clocks
        say; ``deaf_s``: wall time since the ground station last finished reading its links."""
        self._heartbeats.note(heartbeats)
        if deaf_s > DEAF_WALL_S:
            self.deaf_spells += 1
            self._heartbeats.note(s for s in self.trackers if s not in self.lost)
            self._heard_wall = wall
            if deaf_s >= 2 * DEAF_WALL_S:
                self.events(
                    f"ground station held up {deaf_s:.1f} s without reading its links: "
                    "every vehicle's silence counted afresh"
                )
        self._check_lost(wall, waiting or set())
        self._check_retiring()
        self._keep_streams()

    def _check_lost(self, wall: float, waiting: set[int]) -> None:
        """A ground station held up mid-read (a full log pipe, a starved CPU) reads the links it
        reaches first far ahead of the rest; a vehicle whose frames wait unread is never lost."""
        timeout = self.gs.heartbeat_timeout_s
        reachable = [s for s in self.trackers if s not in self.lost]
        for sysid, quiet_fleet in self._heartbeats.moved(reachable).items():
            t = self.trackers[sysid]
            if t.last_heartbeat_wall is None or (sysid in waiting and sysid not in self.lost):
                continue
            quiet_wall = wall - max(t.last_heartbeat_wall, self._heard_wall)
            silent = quiet_fleet > timeout or quiet_wall > WALL_SILENCE_FACTOR * timeout
            if silent and sysid not in self.lost:
                self.lost.add(sysid)
                self.ever_lost.add(sysid)
                if quiet_fleet > timeout:
                    why = f"no heartbeat while the other vehicles' clocks moved {quiet_fleet:.1f} s"
                else:
                    why = (
                        f"wall-clock cap: no heartbeat for {quiet_wall:.1f} s of wall time, "
                        f"the other vehicles' clocks moving {quiet_fleet:.1f} s meanwhile"
                    )
                self.events(f"vehicle {sysid}: lost ({why})")
            elif not silent and sysid in self.lost:
                self.lost.discard(sysid)
                if sysid in self.retired:  # sent home: it stays out of the search
                    self.events(f"vehicle {sysid}: heard again, on its way home")
                    continue
                self.rejoined.add(sysid)
                self.events(f"vehicle {sysid}: heard again, back in the search")

    def _check_retiring(self) -> None:
        """Low battery: send it home; RTL/LAND taken by itself: let it go. Either leaves the search."""
        for sysid, sent in self._sent_home.items():  # until the vehicle shows RTL (links lose packets)
            t = self.trackers[sysid]
            now = t.time_s or 0.0
            if t.armed and t.custom_mode != protocol.RTL and now - sent >= RESEND_S:
                self._sent_home[sysid] = now
                self.send(sysid, protocol.set_mode(sysid, protocol.RTL))
        if self.homing_all:
            return
        for sysid, t in self.trackers.items():
            if sysid in self.lost or sysid in self.retired or not t.armed:
                continue
            low = t.battery_remaining is not None and t.battery_remaining <= self.gs.low_battery_percent
            if low:
                self.retired.add(sysid)
                self.events(
                    f"vehicle {sysid}: battery at {t.battery_remaining}%, sent home (RTL), left the search"
                )
                self._sent_home[sysid] = t.time_s or 0.0
                self.send(sysid, protocol.set_mode(sysid, protocol.RTL))
            elif t.custom_mode in RETIRING_MODES:
                self.retired.add(sysid)
                self.events(
                    f"vehicle {sysid}: switched to {mode_name(t.custom_mode)} by itself, left the search"
                )

    def _keep_streams(self) -> None:
        """Ask again for the streams of a vehicle that is heard but stopped sending one of them.

        Measured on the vehicle's own clock; when every stream that carries its time stopped (its
        clock stands still while the others' move), that counts as stale too."""
        if self._streams_asked is None:
            return
        asked = self._streams_asked
        moving = [
            s for s, t in self.trackers.items() if t.time_s is not None and self._time_seen.get(s) != t.time_s
        ]
        self._times.note(moving)
        self._time_seen.update((s, self.trackers[s].time_s) for s in moving)
        reachable = [s for s in self.trackers if s not in self.lost]
        still = self._times.moved(reachable)
        for sysid, t in self.trackers.items():
            if sysid in self.lost or t.time_s is None:
                continue
            now = t.time_s
            frozen = still.get(sysid, 0.0) > STREAM_STALE_S
            wanted = ["GLOBAL_POSITION_INT", "SYS_STATUS"]
            if t.guided and t.armed:
                wanted.append("POSITION_TARGET_GLOBAL_INT")
            since = asked.setdefault(sysid, now)
            stale = frozen or any(now - t.heard_at.get(k, since) > STREAM_STALE_S for k in wanted)
            if stale and (now - since > STREAM_STALE_S or frozen):
                asked[sysid] = now
                if frozen:
                    self._times.note([sysid])
                self.streams_requested += 1
                for msg in protocol.request_streams(sysid):
                    self.send(sysid, msg)
