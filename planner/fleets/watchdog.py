"""Which vehicles are in the search: lost links, low batteries, the operator's hand, dead streams.

The operator wins: once the search has begun, a vehicle whose HEARTBEAT shows a mode the planner
did not command (anything but GUIDED; RTL and LAND too while the planner brings the fleet home)
was taken by the operator (a GCS on ``--forward``, an RC pilot, a failsafe): it leaves the search
at once and the planner sends it nothing more. Put back in GUIDED while armed and airborne, it
rejoins from the next generation, as a lost vehicle heard again does.

Silence is measured on the fleet clock (``planner/mavlink/clock.py``): a vehicle is lost when the
other vehicles' clocks moved ``heartbeat_timeout_s`` while it sent no heartbeat. A ground station
that reads late, or a simulator that runs slow, moves every vehicle's clock alike and loses nobody.
When the whole fleet is silent the fleet clock stands still, so a wall-clock cap of
``WALL_SILENCE_FACTOR`` x the timeout is the last resort (the event line says that it fired).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from planner.fleets.battery import ground_distance_m, percent_per_s, reserve
from planner.fleets.leg import RESEND_S
from planner.mavlink import protocol
from planner.mavlink.clock import FleetClock
from planner.mavlink.vehicle import VehicleTracker
from planner.mission.schema import GroundStation

WALL_SILENCE_FACTOR = 3.0
MAX_RTL_SPEED_M_S = 8.75
"""The fastest a vehicle is assumed to fly home: ArduCopter SITL's top speed with WP_SPD 10 m/s."""
DEAF_WALL_S = 0.5
"""A ground station that read none of its links for this long (its own process held up: a full log
pipe, a starved CPU, a laptop's sleep) counts the spell (``ground_station_held_up``) and starts the
wall-clock silence cap afresh. Silence on the fleet clock needs no such help: a vehicle's clock
counts at most ``MAX_STEP_S`` between two of its reports (planner/mavlink/clock.py), and a vehicle
whose frames wait unread on its link is never lost."""
STREAM_STALE_S = 12.0
"""A stream asked for and not heard for this long (fleet clock; over twice the slowest asked for,
SYS_STATUS every 5 s) is asked for again: a lost
SET_MESSAGE_INTERVAL would otherwise leave a vehicle without target confirmations."""
_WANTED = ("GLOBAL_POSITION_INT", "SYS_STATUS")
_WANTED_GUIDED = (*_WANTED, "POSITION_TARGET_GLOBAL_INT")
"""The streams a vehicle must keep sending (the target's only while it holds one in GUIDED)."""
RETIRING_MODES = (protocol.RTL, protocol.LAND)
"""Modes that bring a vehicle down by themselves: the planner's own RTL, or an operator's RTL/LAND."""
COPTER_MODES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    21: "SMART_RTL",
}
"""ArduCopter's custom_mode numbers, for event lines."""


def mode_name(custom_mode: int | None) -> str:
    return COPTER_MODES.get(custom_mode or 0, f"mode {custom_mode}")


def airborne(t: VehicleTracker) -> bool:
    return t.armed and t.landed_s is None and (t.relative_alt or 0.0) >= 0.5


class Watchdog:
    def __init__(
        self,
        trackers: dict[int, VehicleTracker],
        clock: FleetClock,
        send: Callable[[int, protocol.Message], None],
        events: Callable[[str], None],
        gs: GroundStation,
        speed_m_s: float = 1.0,
    ) -> None:
        self.trackers = trackers
        self.speed = speed_m_s
        """The mission's speed: RTL's speed home when the vehicle has not told its own."""
        self.clock = clock
        self.send = send
        self.events = events
        self.gs = gs
        self.lost: set[int] = set()
        self.ever_lost: set[int] = set()
        self.retired: set[int] = set()
        """Vehicles sent home for a low battery: out for good, whatever mode they show later."""
        self.reasons: dict[int, str] = {}
        """Why each vehicle out of the search left it: "battery reserve", "low battery" or "taken by
        the operator (mode X)" (the result's landed_reason)."""
        self.searching = False
        """Set once every vehicle is up: the bring-up's own mode changes are behind."""
        self.taken: set[int] = set()
        """Vehicles the operator holds now (out of the search)."""
        self.ever_taken: set[int] = set()
        self.given_back: set[int] = set()
        """Vehicles the operator put back in GUIDED after taking them."""
        self._seen_guided: set[int] = set()
        """Vehicles seen in GUIDED since the search began: a mode shown before is the bring-up's."""
        self._shown_rtl: set[int] = set()
        """Vehicles sent home for their battery that have shown RTL: the RTL is re-sent only if the
        operator puts one back in GUIDED (the planner's again, and still going home)."""
        self._judged: dict[int, int] = {}
        """The battery report each vehicle's reserve was last judged on (one decision per report)."""
        self._info_asked: dict[int, float] = {}
        """Each vehicle's own time when BATT_CAPACITY and HOME_POSITION were last asked for again."""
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
        self._order = {s: k for k, s in enumerate(trackers)}
        self._sysid_array = np.array(list(clock._index), dtype=int)
        """The vehicles in the fleet clock's order, which its arrays are in."""
        self._streams_looked: dict[int, int] = {}
        """Each vehicle's messages (``received``) when its streams were last judged: with nothing
        heard since and its clock not frozen, the verdict is the one it had then."""
        self._flags_seen: tuple[bool, bool] | None = None
        self._out_seen: tuple[frozenset[int], frozenset[int], frozenset[int]] = (
            frozenset(),
            frozenset(),
            frozenset(),
        )
        """``searching``, ``homing_all`` and the vehicles lost, retired and taken at the last check."""
        self._streams_unseen = True
        """No look at every vehicle yet since connecting: the next one looks at all of them."""

    def connected(self) -> None:
        self._streams_asked = {}
        self._streams_looked = {}
        self._streams_unseen = True

    def check(
        self,
        heartbeats: set[int],
        wall: float,
        waiting: set[int] | None = None,
        deaf_s: float = 0.0,
        heard: set[int] | None = None,
    ) -> None:
        """After a pump in which ``heartbeats`` came from these vehicles; ``waiting``: vehicles whose
        frames wait unread on their links (read next pump), which are not silent whatever the clocks
        say; ``deaf_s``: wall time since the ground station last finished reading its links;
        ``heard``: the vehicles read since the last check (None: any may have been)."""
        self._heartbeats.note(heartbeats)
        if deaf_s > DEAF_WALL_S:
            self.deaf_spells += 1
            self._heard_wall = wall
            if deaf_s >= 2 * DEAF_WALL_S:
                self.events(f"ground station held up {deaf_s:.1f} s without reading its links")
        self._check_lost(wall, waiting or set())
        flags = (self.searching, self.homing_all)
        full = heard is None or flags != self._flags_seen
        self._flags_seen = flags
        self._check_operator(None if full else self._changed(heard))
        self._check_retiring(None if full else self._changed(heard))
        self._out_seen = (frozenset(self.lost), frozenset(self.retired), frozenset(self.taken))
        self._keep_streams(heard)

    def _changed(self, heard: set[int]) -> list[int]:
        """The vehicles whose verdicts (operator, battery) may differ from the last check's, in the
        fleet's order: those read since, and those that went out of or back into the search. The
        rest have the trackers and standing they were last judged on, and those verdicts acted on."""
        lost, retired, taken = self._out_seen
        moved = heard | (self.lost ^ lost) | (self.retired ^ retired) | (self.taken ^ taken)
        return sorted((s for s in moved if s in self._order), key=self._order.__getitem__)

    def _check_lost(self, wall: float, waiting: set[int]) -> None:
        """A ground station held up mid-read (a full log pipe, a starved CPU) reads the links it
        reaches first far ahead of the rest; a vehicle whose frames wait unread is never lost."""
        timeout = self.gs.heartbeat_timeout_s
        lost, trackers, heard_wall = self.lost, self.trackers, self._heard_wall
        wall_cap = WALL_SILENCE_FACTOR * timeout
        reachable = [s for s in trackers if s not in lost]
        quiet = self._heartbeats.moved_array(reachable)
        table = self._heartbeats
        # Only a vehicle lost, silent on the fleet clock, or possibly silent on the wall can change:
        # the earliest heartbeat bounds every vehicle's wall silence.
        beats = [w for t in trackers.values() if (w := t.last_heartbeat_wall) is not None]
        look = quiet > timeout
        if lost:
            look |= np.isin(self._sysid_array, list(lost))
        if beats and wall - max(min(beats), heard_wall) > wall_cap:
            look[:] = True
        look &= table.noted
        sysids = self._sysid_array[look].tolist()
        for sysid, quiet_fleet in zip(sysids, quiet[look].tolist(), strict=True):
            t = trackers[sysid]
            if t.last_heartbeat_wall is None or (sysid in waiting and sysid not in lost):
                continue
            quiet_wall = wall - max(t.last_heartbeat_wall, heard_wall)
            if quiet_fleet <= timeout and quiet_wall <= wall_cap and sysid not in lost:
                continue  # heard, and not lost: nothing to do (the common case, kept cheap)
            silent = quiet_fleet > timeout or quiet_wall > wall_cap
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
                if sysid in self.taken:
                    self.events(f"vehicle {sysid}: heard again, held by the operator")
                    continue
                self.rejoined.add(sysid)
                self.events(f"vehicle {sysid}: heard again, back in the search")

    def _check_operator(self, among: list[int] | None = None) -> None:
        """A mode the planner did not command: the operator took the vehicle; GUIDED again while
        airborne: given back. While the fleet goes home the planner commands RTL, so RTL and LAND
        are its own then. ``among``: the vehicles to look at (None: all)."""
        if not self.searching:
            return
        own = (protocol.GUIDED, *RETIRING_MODES) if self.homing_all else (protocol.GUIDED,)
        trackers = self.trackers
        for sysid, t in trackers.items() if among is None else ((s, trackers[s]) for s in among):
            mode = t.custom_mode
            if sysid in self.lost or sysid in self.retired or mode is None:
                continue
            if sysid in self.taken:
                if mode == protocol.GUIDED and airborne(t):
                    self.taken.discard(sysid)
                    self.given_back.add(sysid)
                    self.reasons.pop(sysid, None)
                    self._seen_guided.add(sysid)
                    if self.homing_all:
                        self.events(f"vehicle {sysid}: given back by the operator (GUIDED), brought home")
                    else:
                        self.rejoined.add(sysid)
                        self.events(
                            f"vehicle {sysid}: given back by the operator (GUIDED), "
                            "back in the search from the next generation"
                        )
                continue
            if mode == protocol.GUIDED:
                self._seen_guided.add(sysid)
                continue
            if mode in own or (sysid not in self._seen_guided and not self.homing_all) or not t.armed:
                continue
            self.taken.add(sysid)
            self.ever_taken.add(sysid)
            self.reasons[sysid] = f"taken by the operator ({mode_name(mode)})"
            self.events(f"vehicle {sysid}: taken by the operator (mode {mode_name(mode)}), left the search")

    def held(self) -> list[int]:
        """Vehicles the operator holds in flight in a mode that does not land by itself: the planner
        neither sends them home nor waits for them to land."""
        out = []
        for sysid, t in self.trackers.items():
            retired = sysid in self._shown_rtl and sysid in self.retired and t.custom_mode != protocol.GUIDED
            if (sysid in self.taken or retired) and t.armed and t.custom_mode not in RETIRING_MODES:
                out.append(sysid)
        return out

    def _check_retiring(self, among: list[int] | None = None) -> None:
        """Battery at its reserve or the hard floor: send it home, and it leaves the search.
        ``among``: the vehicles whose battery to judge (None: all)."""
        for sysid, sent in self._sent_home.items():  # until the vehicle shows RTL (links lose packets)
            t = self.trackers[sysid]
            now = t.time_s or 0.0
            if t.custom_mode == protocol.RTL:
                self._shown_rtl.add(sysid)  # from here on another mode is the operator's: not fought
            elif (
                t.armed
                and t.custom_mode not in RETIRING_MODES
                and (sysid not in self._shown_rtl or t.custom_mode == protocol.GUIDED)  # GUIDED: given back
                and now - sent >= RESEND_S
            ):
                self._sent_home[sysid] = now
                self.send(sysid, protocol.set_mode(sysid, protocol.RTL))
        if self.homing_all:
            return
        low, judged, trackers = self.gs.low_battery_percent, self._judged, self.trackers
        for sysid, t in trackers.items() if among is None else ((s, trackers[s]) for s in among):
            if sysid in self.lost or sysid in self.retired or sysid in self.taken or not t.armed:
                continue
            left = t.battery_remaining
            if left is None or (left > low and judged.get(sysid) == t.battery_reports):
                continue  # what _battery_verdict answers at once: None
            battery = self._battery_verdict(sysid, t)
            if battery is not None:
                reason, text = battery
                self.retired.add(sysid)
                self.reasons[sysid] = reason
                self.events(f"vehicle {sysid}: {text}, sent home (RTL), left the search")
                self._sent_home[sysid] = t.time_s or 0.0
                self.send(sysid, protocol.set_mode(sysid, protocol.RTL))

    def _battery_verdict(self, sysid: int, t: VehicleTracker) -> tuple[str, str] | None:
        """("low battery" | "battery reserve", the event's words) when the vehicle must go home now.

        The hard floor (``low_battery_percent``) on every look; the reserve (``battery.reserve``)
        once per battery report, in flight, when the vehicle's current, capacity and home are known
        (without its current or BATT_CAPACITY: from the rate its battery_remaining fell since the
        first report, once it fell 5 %)."""
        gs, left = self.gs, t.battery_remaining
        if left is None:
            return None
        if left <= gs.low_battery_percent:
            return "low battery", f"battery at {left}%"
        if self._judged.get(sysid) == t.battery_reports or t.takeoff_s is None or t.landed_s is not None:
            return None
        self._judged[sysid] = t.battery_reports
        draw = self._draw_percent_per_s(t)
        if draw is None or t.home is None or t.lat is None or t.lon is None:
            return None
        distance = ground_distance_m(t.lat, t.lon, *t.home)
        height = t.relative_alt or 0.0
        need = reserve(
            left,
            draw,
            distance,
            height,
            min(t.rtl_speed_m_s or self.speed, MAX_RTL_SPEED_M_S),
            gs.land_reserve_percent,
            gs.reserve_factor,
            protocol.BATTERY_REPORT_S,
        )
        if not need.go_home:
            return None
        return "battery reserve", (
            f"battery at {left}%, needs {need.need_percent:.1f}% to get home from {distance:.0f} m "
            f"and {height:.0f} m up ({need.time_home_s:.0f} s) and land with {gs.land_reserve_percent:g}%"
        )

    @staticmethod
    def _draw_percent_per_s(t: VehicleTracker) -> float | None:
        draw_a = t.draw_a
        if draw_a is not None and t.capacity_mah is not None:
            return percent_per_s(draw_a, t.capacity_mah)
        if t.battery_first is None or t.battery_remaining is None or t.takeoff_s is None:
            return None
        fell, flown = t.battery_first - t.battery_remaining, (t.time_s or 0.0) - t.takeoff_s
        return fell / flown if fell >= 5 and flown > 0 else None

    def _keep_streams(self, heard: set[int] | None = None) -> None:
        """Ask again for the streams of a vehicle that is heard but stopped sending one of them.

        Measured on the vehicle's own clock; when every stream that carries its time stopped (its
        clock stands still while the others' move), that counts as stale too. A vehicle not heard
        since it was last judged, whose clock is not frozen, has the verdict it had then."""
        if self._streams_asked is None:
            return
        asked = self._streams_asked
        trackers = self.trackers
        if self._streams_unseen:
            heard, self._streams_unseen = None, False
        looking = trackers if heard is None else [s for s in heard if s in trackers]
        moving = [
            s for s in looking if (now := trackers[s].time_s) is not None and self._time_seen.get(s) != now
        ]
        self._times.note(moving)
        self._time_seen.update((s, trackers[s].time_s) for s in moving)
        reachable = [s for s in trackers if s not in self.lost]
        still = self._times.moved_array(reachable)
        frozen_ids = set(self._sysid_array[self._times.noted & (still > STREAM_STALE_S)].tolist())
        if heard is not None:
            looking = sorted(frozen_ids.union(looking), key=self._order.__getitem__)
        looked = self._streams_looked
        for sysid in looking:
            t = trackers[sysid]
            if sysid in self.lost or t.time_s is None:
                continue
            frozen = sysid in frozen_ids
            if not frozen and looked.get(sysid) == t.received:
                continue
            looked[sysid] = t.received
            now = t.time_s
            wanted = _WANTED_GUIDED if t.guided and t.armed else _WANTED
            if (t.capacity_mah is None or not t.home_reported) and (
                now - self._info_asked.get(sysid, -1e18) > STREAM_STALE_S
            ):
                self._info_asked[sysid] = now
                for msg in protocol.battery_info(sysid):
                    self.send(sysid, msg)
            since = asked.setdefault(sysid, now)
            stale = frozen
            if not stale:
                heard_at = t.heard_at
                for k in wanted:
                    if now - heard_at.get(k, since) > STREAM_STALE_S:
                        stale = True
                        break
            if stale and (now - since > STREAM_STALE_S or frozen):
                asked[sysid] = now
                if frozen:
                    self._times.note([sysid])
                self.streams_requested += 1
                for msg in protocol.request_streams(sysid):
                    self.send(sysid, msg)
