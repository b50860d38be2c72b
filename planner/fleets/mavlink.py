"""Real vehicles over MAVLink: ArduCopter 4.x in GUIDED mode, one link each.

One clock: every duration is measured on the vehicles' own reported time (``time_boot_ms``):
a leg's resends, arrival, dwell and samples on that vehicle's clock (``leg.py``), silence and the
overall budgets on the fleet clock made of all of them (``planner/mavlink/clock.py``). Wall-clock
caps remain only as generous last resorts, and an event line says when one fired. The pieces:
bring-up (``bringup.py``), one generation's legs (``leg.py``), who is in the search
(``watchdog.py``) and going home (``homing.py``); this module holds the links and the pump.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.engine.cuckoo import Targets
from planner.engine.geometry import Rect
from planner.fleets import bringup, homing
from planner.fleets.base import FlightReport, PathSamples
from planner.fleets.errors import FleetError, MostVehiclesLost
from planner.fleets.latency import Latencies
from planner.fleets.leg import CLOCK_STALL_MARGIN_S, Leg, Step, longest_leg_s
from planner.fleets.nest import nest_reading, settled_for
from planner.fleets.schedule import Pending, Schedule, next_report, station_s
from planner.fleets.watchdog import Watchdog
from planner.fleets.watchdog import mode_name as watchdog_mode_name
from planner.mavlink import protocol
from planner.mavlink.clock import FleetClock, Mark
from planner.mavlink.forward import Forwarder, OperatorMessage
from planner.mavlink.link import Link, Poller
from planner.mavlink.signing import SigningKey
from planner.mavlink.vehicle import VehicleTracker
from planner.mission.geo import GeoPoint, to_local
from planner.mission.schema import Flight, GroundStation, VehicleLink
from planner.safety import Fence, encode_inside, make_safe

__all__ = ["FleetError", "MavlinkFleet", "MostVehiclesLost"]

POLL_WALL_S = 0.02
POLL_EVERY_WALL_S = 0.02
"""Polls of the links start at most this often (wall clock). Each poll looks at the vehicles read
(the watchdog, the legs) and costs about a millisecond at 250 vehicles whatever it reads; a large
sped-up fleet has frames arriving every tenth of a millisecond, and polled as fast as they came,
two thousand polls a generation of 250 vehicles read two dozen frames each and took most of the
ground station's CPU (docs/ground-station.md, "Capacity"). Nothing is timed by the poll: every
duration is on the vehicles' clocks, stamped by their own frames, so this only delays what the
ground station sees by up to 20 ms, as a busy machine would."""
MOST_LOST = 0.5
"""Losing the link to more than this fraction of the vehicles at once ends the mission (all home)."""
WALL_CAP_FACTOR = 3.0
"""A wait of S seconds on the fleet clock gives up after 3 S + 30 s of wall time at the latest:
only a fleet running at under a third of real time, or one whose clock stands still, meets it."""

_ACCEPTABLE = (protocol.mav.MAV_RESULT_ACCEPTED, protocol.mav.MAV_RESULT_IN_PROGRESS)
_POLLED_KINDS = frozenset(("HEARTBEAT", "TIMESYNC", "STATUSTEXT", "COMMAND_ACK"))
"""The kinds the pump acts on itself, beyond the tracker (positions and gas, most frames, are not)."""


def _enum_name(enum: str, value: int) -> str:
    entry = protocol.mav.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"


@dataclass
class FleetEvents:
    """What happened that a person or a log wants to know, in order."""

    lines: list[str] = field(default_factory=list)
    sink: Callable[[str], None] | None = None

    def __call__(self, text: str) -> None:
        self.lines.append(text)
        if self.sink is not None:
            self.sink(text)


class MavlinkFleet:
    def __init__(
        self,
        links: Sequence[VehicleLink],
        origin: GeoPoint,
        flight: Flight,
        ground_station: GroundStation,
        speed_m_s: float,
        events: Callable[[str], None] | None = None,
        signing_key: SigningKey | None = None,
        area: Rect | None = None,
        asynchronous: bool = False,
        forwarder: Forwarder | None = None,
    ) -> None:
        self.origin = origin
        self.flight = flight
        self.gs = ground_station
        self.speed = speed_m_s
        self.events = FleetEvents(sink=events)
        self.forwarder = forwarder
        """``--forward``: every vehicle frame out to the operators' stations, theirs in to the vehicles."""
        self._operator_seen: set[tuple[int, str]] = set()
        """(vehicle, what) of operator frames already told in an event line (each once)."""
        self._operator_refused = 0
        self.links: dict[int, Link] = {}
        try:
            for k, spec in enumerate(links):  # a signing link id of its own per vehicle link, 1..255
                self.links[spec.sysid] = Link(spec.connection, ground_station.sysid, signing_key, k % 255 + 1)
        except Exception:
            self._close_links()
            raise
        for sysid, link in self.links.items():
            if link.peer is not None:
                link.peer.sysid = sysid
        self._poller = Poller(self.links.values())
        self._heard_since_step: set[int] = set()
        """Vehicles read since a generation's legs were last stepped (``_stepper``)."""
        self._active: tuple[object, list[int]] = (None, [])
        self._reachable: tuple[object, list[int]] = (None, [])
        """``active`` and ``reachable`` for the sets they were made from (asked several times a poll)."""
        self._sysid_of = {id(link): sysid for sysid, link in self.links.items()}
        self._order = {sysid: k for k, sysid in enumerate(self.links)}
        self.trackers = {s: VehicleTracker(s, flight.gas_message, flight.max_gas_reading) for s in self.links}
        self.clock = FleetClock(list(self.links))
        self.watchdog = Watchdog(self.trackers, self.clock, self.send, self.events, ground_station, speed_m_s)
        self.layer = {s: k % flight.layers for k, s in enumerate(self.links)}
        self.altitude = {s: flight.layer_altitude(k) for k, s in enumerate(self.links)}
        unbounded = Rect(-math.inf, math.inf, -math.inf, math.inf)
        self.fence = Fence(area or unbounded, flight.min_altitude, flight.max_altitude)
        self.counts = dict.fromkeys(
            (
                "targets_sent",
                "targets_resent",
                "targets_confirmed",
                "targets_unconfirmed",
                "targets_abandoned",
                "legs_left_out",
                "legs_short_of_samples",
                "timesync_answered",
                "wall_caps_fired",
                "operator_frames_relayed",
                "operator_frames_unroutable",
            ),
            0,
        )
        self.counts.update(fence_adjusted=0, separation_moved=0, order_slack_fired=0)
        self.takeoff_fleet_s: dict[int, float] = {}
        """The fleet clock when each vehicle was first seen airborne."""
        self.landed_fleet_s: dict[int, float] = {}
        """The fleet clock when each vehicle was seen disarmed after its flight (while it is down)."""
        self.left_out: dict[int, int] = {}
        """Generations each vehicle was heard in but came back from without a reading."""
        self._refusals: dict[int, list[protocol.Message]] = {}
        self._local: dict[int, tuple[tuple[float | None, ...], tuple[float, float]]] = {}
        self._last_gcs_heartbeat = -math.inf
        self._last_read_done: float | None = None
        self._last_poll = -math.inf
        self.asynchronous = asynchronous
        self._legs: dict[int, Leg] = {}
        """Asynchronous: each vehicle's leg not yet reported (flying, or done and waiting its turn)."""
        self.schedule = Schedule(speed_m_s, station_s(flight))
        """Asynchronous: when each leg is due, the order in which the engine is told of them."""
        self._leg_marks: dict[int, Mark] = {}
        self._report_mark: Mark | None = None
        """Asynchronous: the fleet clock's mark at the first dispatch; reports are timed from it."""
        self._reported_s = 0.0
        """Asynchronous: the fleet clock (from ``_report_mark``) at the last report."""
        self._done_s: dict[int, float] = {}
        self._done_for_send: dict[int, float] = {}
        """Each vehicle's own time when its last leg was done (its wait for the next target starts)."""
        self.flying_s = 0.0
        """Vehicles' seconds from a target confirmed to its nest reading, summed over legs."""
        self.waited_s = 0.0
        """Vehicles' seconds from a nest reading to the vehicle holding its next target (waiting
        for the others, and for the ground station and the link), summed over legs."""
        self.waited_to_send_s = 0.0
        """The same, to the vehicle's own latest time when its next target went out (a lower bound:
        the confirmation comes on a 2 Hz stream while the vehicle already flies)."""
        self.waited_for_others_s = 0.0
        """Vehicles' seconds from the poll that saw a nest reading done to the poll that told the
        engine of it: the wait for the slowest of the generation (synchronous) or for legs due
        earlier (asynchronous), without the ground station's and the link's own delay."""
        self._seen_done_s: dict[int, float] = {}
        """Each vehicle's own time at the poll that saw its open leg done."""
        self._waited_for_others: dict[int, float] = {}
        """Each reported vehicle's wait for the others, counted when its next target goes out (the
        legs ``waited_to_send_s`` counts, so the one is part of the other)."""
        self._leg_speeds: dict[int, float | None] = {}
        """DO_CHANGE_SPEED sent with each vehicle's current target (``_speed_for``)."""
        self._legs_flown: dict[int, int] = {}
        """Legs each vehicle has been given (asynchronous: its own deployment, then the search)."""
        self.latency = Latencies()
        self._read_wall: dict[int, float] = {}
        """Wall time each vehicle's last nest reading was seen (its wait for the next target)."""
        self._sent_wall: dict[int, float] = {}
        """Wall time each vehicle's current target was first sent."""
        self._report_wall: float | None = None

    # -- plumbing ------------------------------------------------------------------------------

    @property
    def lost(self) -> set[int]:
        return self.watchdog.lost

    @property
    def ever_lost(self) -> set[int]:
        return self.watchdog.ever_lost

    @property
    def retired(self) -> set[int]:
        """Vehicles sent home for a low battery: out for good."""
        return self.watchdog.retired

    @property
    def taken(self) -> set[int]:
        """Vehicles the operator holds now: out of the search until given back in GUIDED."""
        return self.watchdog.taken

    @property
    def active(self) -> list[int]:
        w = self.watchdog
        key = (frozenset(w.lost), frozenset(w.retired), frozenset(w.taken))
        if self._active[0] != key:
            out = [s for s in self.links if s not in w.lost and s not in w.retired and s not in w.taken]
            self._active = (key, out)
        return list(self._active[1])

    @property
    def reachable(self) -> list[int]:
        """Vehicles still heard, in the search or on their way home."""
        lost = self.watchdog.lost
        key = frozenset(lost)
        if self._reachable[0] != key:
            self._reachable = (key, [s for s in self.links if s not in lost])
        return list(self._reachable[1])

    def achieved_speedup(self) -> float | None:
        """The vehicles' seconds per wall second over the mission so far (about 1 for real ones)."""
        return self.clock.achieved_speedup(self.links)

    def counters(self) -> dict[str, int]:
        """What was ignored, rejected or adjusted at the ground station, for the summary and the log."""
        links, trackers = self.links.values(), self.trackers.values()
        return {
            "frames_received": sum(t.received for t in trackers),
            "frames_sent": sum(link.sent for link in links),
            "bad_data": sum(link.bad for link in links),
            "foreign_system_ids": sum(t.foreign for t in trackers),
            "other_address": sum(link.peer.rejected for link in links if link.peer is not None),
            "truncated_frames": sum(link.peer.truncated for link in links if link.peer is not None),
            "rejected_gas_readings": sum(t.rejected_gas for t in trackers),
            "streams_requested": self.watchdog.streams_requested,
            "ground_station_held_up": self.watchdog.deaf_spells,
            **self.counts,
            **(self.forwarder.counters() if self.forwarder is not None else {}),
        }

    def send(self, sysid: int, msg: protocol.Message) -> None:
        self.links[sysid].send(msg)

    def pump(self, timeout: float = POLL_WALL_S) -> None:
        """Read every link with data (waiting up to ``timeout``), heartbeat, and check every vehicle.

        A poll starts no sooner than ``POLL_EVERY_WALL_S`` after the last one began: a rate limit
        (frames wait in the sockets meanwhile), not a wait for anything; the waits are the callers'
        conditions, checked after every poll."""
        called = time.monotonic()
        rest = POLL_EVERY_WALL_S - (called - self._last_poll)
        if rest > 0:
            time.sleep(rest)
        self._last_poll = time.monotonic()
        ready = set(map(id, self._poller.readable(timeout)))
        wall = time.monotonic()
        forward = self.forwarder.send if self.forwarder is not None else None
        heartbeats: set[int] = set()
        read: set[int] = set()
        # A refusal is reported one poll later, with the reason the autopilot sent by then:
        # ArduPilot's STATUSTEXT may follow its COMMAND_ACK in a later datagram.
        for sysid, refusals in self._refusals.items():
            for msg in refusals:
                self.events(
                    f"vehicle {sysid}: refused {_enum_name('MAV_CMD', msg.command)} "
                    f"({_enum_name('MAV_RESULT', msg.result)}): {self.last_text(sysid)}"
                )
        self._refusals.clear()
        sysid_of = self._sysid_of
        for sysid in sorted((sysid_of[k] for k in ready), key=self._order.__getitem__):
            link, tracker = self.links[sysid], self.trackers[sysid]
            for msg in link.receive():
                if forward is not None:
                    forward(msg.get_msgbuf())
                tracker.handle(msg, wall)
                if msg.get_srcSystem() != sysid:
                    continue
                kind = msg.get_type()
                if kind not in _POLLED_KINDS:
                    continue
                if kind == "HEARTBEAT" and tracker.last_heartbeat_wall == wall:
                    heartbeats.add(sysid)
                elif kind == "TIMESYNC":
                    self._answer_timesync(sysid, msg)
                elif kind == "STATUSTEXT":
                    self.events(f"vehicle {sysid}: {tracker.status_texts[-1]}")
                elif (
                    kind == "COMMAND_ACK"
                    and msg.result not in _ACCEPTABLE
                    and not (msg.command == protocol.mav.MAV_CMD_NAV_TAKEOFF and not tracker.armed)
                ):  # a takeoff behind a refused arm says nothing new
                    self._refusals.setdefault(sysid, []).append(msg)
            if tracker.time_s is not None:
                self.clock.report(sysid, tracker.time_s, wall)
            self._note_flight(sysid, tracker)
            read.add(sysid)
        self._heard_since_step |= read
        if self.forwarder is not None:
            self._relay_operator(self.forwarder.receive())
        if wall - self._last_gcs_heartbeat >= 1.0:
            self._last_gcs_heartbeat = wall
            for link in self.links.values():
                link.send(protocol.heartbeat())
        waiting = {sysid_of[id(link)] for link in self._poller.readable(0.0)}
        done = time.monotonic()
        deaf = (done - wall) + (0.0 if self._last_read_done is None else called - self._last_read_done)
        self._last_read_done = done
        self.watchdog.check(heartbeats, wall, waiting, deaf, heard=read)

    def _relay_operator(self, msgs: list[OperatorMessage]) -> None:
        """Each operator frame to the vehicle it names; target 0 or none to every vehicle (MAVProxy
        sends those to its current link; a swarm has no current vehicle). Through the vehicle's
        link, so signed and logged like the planner's own."""
        assert self.forwarder is not None
        refused = sum(e.rejected for e in self.forwarder.endpoints)
        if refused > self._operator_refused:
            if self._operator_refused == 0:
                self.events(
                    "operator: a frame from a --forward endpoint refused (unsigned or not signed with the "
                    "mission's key); such frames are dropped and counted (operator_frames_refused_by_signing)"
                )
            self._operator_refused = refused
        for op in msgs:
            msg = op.message
            if op.target is None or op.target == 0:
                targets = list(self.links)
            elif op.target in self.links:
                targets = [op.target]
            else:
                self.counts["operator_frames_unroutable"] += 1
                continue
            what = msg.get_type()
            if what in ("COMMAND_LONG", "COMMAND_INT"):
                what = _enum_name("MAV_CMD", msg.command)
                if msg.command == protocol.mav.MAV_CMD_DO_SET_MODE:
                    what += f" {watchdog_mode_name(int(msg.param2))}"
            elif what == "SET_MODE":
                what = f"SET_MODE {watchdog_mode_name(msg.custom_mode)}"
            for sysid in targets:
                self.links[sysid].relay(msg)
                self.counts["operator_frames_relayed"] += 1
            key = (0 if len(targets) > 1 else targets[0], what)
            if key not in self._operator_seen:
                self._operator_seen.add(key)
                whom = "every vehicle" if len(targets) > 1 else f"vehicle {targets[0]}"
                self.events(f"operator ({op.endpoint}): {what} passed to {whom}")

    def _note_flight(self, sysid: int, t: VehicleTracker) -> None:
        """Takeoffs and landings on the fleet clock: the vehicles' clocks need not share an epoch."""
        if t.takeoff_s is not None and sysid not in self.takeoff_fleet_s:
            self.takeoff_fleet_s[sysid] = self.clock.elapsed(self.links)
        if t.landed_s is None:
            self.landed_fleet_s.pop(sysid, None)
        elif sysid not in self.landed_fleet_s:
            self.landed_fleet_s[sysid] = self.clock.elapsed(self.links)

    def flight_time_s(self) -> float | None:
        """From the first takeoff to the last landing, on the fleet clock; None until one landed."""
        if not self.takeoff_fleet_s or not self.landed_fleet_s:
            return None
        return max(self.landed_fleet_s.values()) - min(self.takeoff_fleet_s.values())

    def _answer_timesync(self, sysid: int, msg: protocol.Message) -> None:
        """Answer a vehicle's TIMESYNC request as MAVLink's time-synchronisation protocol asks
        (ArduPilot estimates its link's lag from the answers; sitl_mock paces its speed-up by them)."""
        if msg.tc1 == 0:
            self.counts["timesync_answered"] += 1
            self.send(sysid, protocol.timesync_answer(msg.ts1, time.monotonic_ns()))

    def wait(
        self, done: Callable[[], bool], budget_s: float, each: Callable[[], None] | None = None
    ) -> str | None:
        """Pump until ``done()``; None when it held, else which cap fired and where the clocks were.

        ``budget_s`` is on the fleet clock; the wall-clock cap (WALL_CAP_FACTOR) is the last resort."""
        start, start_wall = self.clock.mark(), time.monotonic()
        cap_wall = WALL_CAP_FACTOR * budget_s + 30.0
        while not done():
            elapsed = self.clock.since(start, self.reachable)
            if elapsed > budget_s:
                return f"the fleet clock moved {elapsed:.1f} s"
            if time.monotonic() - start_wall > cap_wall:
                self.counts["wall_caps_fired"] += 1
                clocks = ", ".join(
                    f"{s}: {self.trackers[s].time_s or 0.0:.1f} s" for s in self.reachable[:10]
                )
                return (
                    f"wall-clock cap of {cap_wall:g} s fired with the fleet clock {elapsed:.1f} s on "
                    f"(vehicles' clocks {clocks})"
                )
            self.pump()
            if each is not None:
                each()
        return None

    def last_text(self, sysid: int) -> str:
        texts = self.trackers[sysid].status_texts
        return texts[-1] if texts else "no reason given"

    def local_position(self, sysid: int) -> tuple[float, float]:
        """Where the vehicle last said it was, in local metres (cached: asked every poll per leg)."""
        t = self.trackers[sysid]
        key = (t.lat, t.lon, t.alt_amsl)
        cached = self._local.get(sysid)
        if cached is None or cached[0] != key:
            e, n, _ = to_local(self.origin, t.lat, t.lon, t.alt_amsl)
            cached = self._local[sysid] = (key, (float(e), float(n)))
        return cached[1]

    # -- bringing the vehicles up ----------------------------------------------------------------

    def connect(self) -> None:
        bringup.connect(self)

    def prepare(self) -> None:
        bringup.prepare(self)
        self.watchdog.searching = True
        self.events(
            f"{len(self.active)} vehicle(s) up: the search begins (from now on a mode the planner did not "
            "command takes a vehicle out of the search; GUIDED gives it back)"
        )

    # -- one generation --------------------------------------------------------------------------

    def fly_to(self, targets: Targets) -> FlightReport:
        """Send each active vehicle of ``targets`` its target; synchronous: wait until every one
        has its nest reading; asynchronous: until the leg next on the schedule (these or earlier
        vehicles') has, or a leg ended without one (``_ended_in_order``).

        Each leg ends on its own vehicle's clock (``Leg``). A vehicle that is heard but came back
        without a reading is not lost: it is reported as rejoining, so it flies the next generation."""
        self._check_most_lost()
        new = self._start_legs(targets)
        if not self.asynchronous:
            start = self.clock.mark()
            step = self._stepper(new, dict.fromkeys(new, start))
            step()
            cap = self.wait(lambda: not self._any_open(new), self._leg_budget_s(), step)
            return self._report(new, cap, targets.generation, dropped=None)
        mark = self.clock.mark()
        if self._report_mark is None:
            self._report_mark = mark
        self._legs.update(new)
        self._leg_marks.update(dict.fromkeys(new, mark))
        legs = self._legs
        step = self._stepper(legs, self._leg_marks)
        step()
        ended: dict[int, Leg] = {}

        def some_ended() -> bool:
            ended.clear()
            ended.update(self._ended_in_order(legs))
            return not legs or bool(ended) or bool(self.watchdog.rejoined)

        cap = self.wait(some_ended, self._leg_budget_s(), step)
        if cap is not None:  # nobody ended within the longest leg: every open leg is given up
            ended = dict(legs)
        for rid, leg in ended.items():
            del legs[rid]
            self._leg_marks.pop(rid, None)
            if leg.done_s is not None and rid in self.active:
                self.schedule.tell(rid, self._nest_position(rid, leg))
            else:
                self.schedule.drop(rid)
        skipped = {rid for rid in targets.robot_ids if rid not in new}  # out of the search meanwhile
        gone = tuple(
            sorted(
                skipped | {rid for rid, leg in ended.items() if leg.done_s is None or rid not in self.active}
            )
        )
        return self._report(ended, cap, targets.generation, dropped=gone)

    def _ended_in_order(self, legs: dict[int, Leg]) -> dict[int, Leg]:
        """The legs to report now (asynchronous): any that ended without a reading or whose vehicle
        left the search, at once; else the finished ones in the order of the schedule
        (``schedule.next_report``), so the engine is told what the seed, not the machine, decides."""
        active = set(self.active)
        broken = {rid: leg for rid, leg in legs.items() if rid not in active or leg.given_up is not None}
        if broken or self.watchdog.rejoined:
            return broken
        pending = {}
        for rid, leg in legs.items():
            waited = 0.0
            if leg.done_s is not None:
                waited = (self.trackers[rid].time_s or leg.done_s) - leg.done_s
            pending[rid] = Pending(self.schedule.due[rid], leg.done_s is not None, waited)
        ids = next_report(pending, self.flight.order_slack_s)
        if ids and pending[ids[0]].due_s != min(p.due_s for p in pending.values()):
            self.counts["order_slack_fired"] += 1
        return {rid: legs[rid] for rid in ids}

    def _start_legs(self, targets: Targets) -> dict[int, Leg]:
        ids = [rid for rid in targets.robot_ids if rid in self.links and rid in self.active]
        rows = [k for k, rid in enumerate(targets.robot_ids) if rid in ids]
        positions, altitudes = self.safe_targets(ids, np.asarray(targets.positions, dtype=float)[rows])
        lat, lon = encode_inside(self.fence, self.origin, positions)
        legs: dict[int, Leg] = {}
        for k, rid in enumerate(ids):
            goal = (int(lat[k]) / 1e7, int(lon[k]) / 1e7, float(altitudes[k]))
            now = self.trackers[rid].time_s or 0.0
            goal_local = (float(positions[k, 0]), float(positions[k, 1]))
            legs[rid] = Leg(goal, goal_local, self.local_position(rid), now, now)
            done_s = self._done_for_send.pop(rid, None)
            if done_s is not None and now >= done_s:
                self.waited_to_send_s += now - done_s
                self.waited_for_others_s += self._waited_for_others.pop(rid, 0.0)
            if self.asynchronous:
                self.schedule.start(rid, goal_local)
            flown = self._legs_flown.get(rid, 0)
            self._legs_flown[rid] = flown + 1
            # synchronous: by the generation; asynchronous: by the vehicle's own legs
            self._leg_speeds[rid] = self._speed_for(flown if self.asynchronous else targets.generation)
            self._send_target(rid, goal)
        sent = time.monotonic()
        for rid in legs:
            self._sent_wall[rid] = sent
            read = self._read_wall.pop(rid, None)
            if read is not None:
                self.latency.add("reading_to_target", sent - read)
        if legs and self._report_wall is not None:
            self.latency.add("report_to_targets", sent - self._report_wall)
            self._report_wall = None
        self.counts["targets_sent"] += len(legs)
        return legs

    def _leg_budget_s(self) -> float:
        return longest_leg_s(self.flight) + CLOCK_STALL_MARGIN_S + 5.0

    def _any_open(self, legs: dict[int, Leg]) -> bool:
        return any(leg.open and rid in self.active for rid, leg in legs.items())

    def _stepper(self, legs: dict[int, Leg], marks: dict[int, Mark]) -> Callable[[], None]:
        """One look at every open leg: confirmations, arrivals, dwell, resends."""

        stall_s = longest_leg_s(self.flight) + CLOCK_STALL_MARGIN_S
        first = True
        position = {rid: k for k, rid in enumerate(legs)}
        by_mark: dict[int, tuple[Mark, list[int]]] = {}
        for rid in legs:
            if (leg_mark := marks.get(rid)) is not None:
                by_mark.setdefault(id(leg_mark), (leg_mark, []))[1].append(rid)

        def step() -> None:
            """A leg whose vehicle was not read since the last step has the same tracker to go on:
            only the fleet clock moved it, and that matters only past ``stall_s``."""
            nonlocal first
            reachable = self.reachable
            since: dict[int, float] = {}  # one reading per mark: every leg of a dispatch shares it
            taken = self.watchdog.taken
            lost, retired = self.lost, self.retired
            for rid in taken:
                leg = legs.get(rid)
                if leg is not None and leg.open:  # no re-sends: the operator has it
                    leg.given_up = "taken by the operator"
            heard, self._heard_since_step = self._heard_since_step, set()
            if first:
                first, todo = False, list(legs)
            else:
                due = {rid for rid in heard if rid in legs}
                for key, (mark, rids) in by_mark.items():
                    since[key] = fleet_s = self.clock.since(mark, reachable)
                    if fleet_s > stall_s:
                        due.update(rid for rid in rids if rid in legs)
                todo = sorted(due, key=lambda rid: position.get(rid, math.inf))
            for rid in todo:
                leg = legs[rid]
                if rid in lost or rid in retired or not leg.open:
                    continue
                mark = marks[rid]
                fleet_s = since.get(id(mark))
                if fleet_s is None:
                    fleet_s = since[id(mark)] = self.clock.since(mark, reachable)
                tracker = self.trackers[rid]
                was_confirmed, was_done = leg.confirmed, leg.done_s is not None
                if leg.step(tracker, fleet_s, self.flight, self.origin) is Step.RESEND:
                    self.counts["targets_resent"] += 1
                    self._send_target(rid, leg.goal)
                if leg.done_s is not None and not was_done:
                    self._read_wall[rid] = time.monotonic()
                    self._seen_done_s[rid] = tracker.time_s or leg.done_s
                if leg.confirmed and not was_confirmed:
                    self.counts["targets_confirmed"] += 1
                    sent = self._sent_wall.pop(rid, None)
                    if sent is not None:
                        self.latency.add("target_to_confirmation", time.monotonic() - sent)
                    done_s = self._done_s.pop(rid, None)
                    if done_s is not None and leg.confirmed_s is not None and leg.confirmed_s >= done_s:
                        self.waited_s += leg.confirmed_s - done_s
                for note in leg.notes:
                    self.events(f"vehicle {rid}: {note}")
                leg.notes.clear()

        return step

    def _report(
        self, legs: dict[int, Leg], cap: str | None, generation: int, dropped: tuple[int, ...] | None
    ) -> FlightReport:
        """The report of the ``legs`` that ended: the readings of those done, the rest left out."""
        heard_without_reading = []
        for rid, leg in legs.items():
            if rid not in self.active or leg.done_s is not None:
                continue
            why = leg.given_up or (
                "no confirmed target" if not leg.confirmed else "no gas reading on station"
            )
            what = f"{why}; {cap}" if cap is not None and leg.given_up is None else why
            self.events(f"vehicle {rid}: left out of generation {generation} ({what}); flies the next")
            heard_without_reading.append(rid)
            self.left_out[rid] = self.left_out.get(rid, 0) + 1
        self.counts["legs_left_out"] += len(heard_without_reading)
        self.counts["legs_short_of_samples"] += sum(leg.short_of_samples for leg in legs.values())
        unconfirmed = [rid for rid, leg in legs.items() if not leg.confirmed]
        self.counts["targets_unconfirmed"] += sum(rid in self.active for rid in unconfirmed)
        self.counts["targets_abandoned"] += sum(rid not in self.active for rid in unconfirmed)
        self._check_most_lost()
        done = [rid for rid, leg in legs.items() if leg.done_s is not None and rid in self.active]
        report_pos = np.array([self._nest_position(rid, legs[rid]) for rid in done], dtype=float)
        report_pos = report_pos.reshape(-1, 2)
        readings = np.array([self._nest(rid, legs[rid]) for rid in done], dtype=float)
        distances = np.array(
            [math.dist(legs[rid].start_local, p) for rid, p in zip(done, report_pos, strict=True)]
        )
        for rid in done:
            self._done_s[rid] = self._done_for_send[rid] = legs[rid].done_s
            seen = self._seen_done_s.pop(rid, None)
            now_s = self.trackers[rid].time_s
            if seen is not None and now_s is not None:
                self._waited_for_others[rid] = max(0.0, now_s - seen)
            leg = legs[rid]
            self.flying_s += leg.done_s - (leg.start_s if leg.confirmed_s is None else leg.confirmed_s)
        if dropped is None:
            elapsed = max((legs[rid].done_s - legs[rid].start_s for rid in done), default=0.0)
        else:  # the fleet clock from the previous report to this one, read from one mark: the
            # robust maximum of many short spans would add up to more than the whole
            assert self._report_mark is not None
            now = self.clock.since(self._report_mark, self.reachable)
            elapsed, self._reported_s = max(0.0, now - self._reported_s), max(now, self._reported_s)
        rejoining = (self.watchdog.rejoined | set(heard_without_reading)) - self.lost - set(done)
        self.watchdog.rejoined.clear()
        path = self._path_samples({rid: legs[rid].start_s for rid in done})
        self._report_wall = time.monotonic()
        return FlightReport(
            tuple(done),
            report_pos,
            readings,
            distances,
            float(elapsed),
            tuple(sorted(rejoining)),
            path,
            dropped=dropped,
        )

    def hover_share(self) -> float | None:
        """Share of the vehicles' leg time spent done and waiting for the next target: from each
        nest reading to the vehicle confirming its next target, over that plus confirmation to
        reading. An upper bound: the vehicle flies from the target's arrival, before it confirms."""
        total = self.flying_s + self.waited_s
        return None if total <= 0 else self.waited_s / total

    def hover_share_until_sent(self) -> float | None:
        """``hover_share`` to the vehicle's latest reported time when its next target went out:
        a lower bound, short of the truth by the link and at most one telemetry interval."""
        total = self.flying_s + self.waited_s
        return None if total <= 0 else self.waited_to_send_s / total

    def hover_share_waiting_for_others(self) -> float | None:
        """The part of ``hover_share_until_sent`` spent waiting for other vehicles' readings (issue
        16's measure): the rest is the ground station's pace and the link, in vehicle seconds."""
        total = self.flying_s + self.waited_s
        return None if total <= 0 else self.waited_for_others_s / total

    def _nest_position(self, rid: int, leg: Leg) -> tuple[float, float]:
        """Where the engine is told the nest is: the target the vehicle held within the arrival
        tolerance; where it last said it was if it never arrived.

        Not the position it reported when the ground station happened to look: a vehicle still
        settling moves by centimetres between two looks, and the search would then depend on the
        ground station's latency (so on the machine and the speed-up) rather than on the seed."""
        return self.local_position(rid) if leg.timed_out else leg.goal_local

    def _nest(self, rid: int, leg: Leg) -> float:
        """The leg's nest reading from vehicle ``rid``'s latest gas samples on station (since its
        arrival, up to the report). A vehicle that waited for the slowest has hovered on, and its
        latest samples are the settled ones: the readings of the dwell window alone, taken while a
        vehicle still brakes into the arrival circle, cost the search about 10% more generations
        on paper-4-sources (session 8, docs/ground-station.md)."""
        assert leg.arrived_s is not None
        flight = self.flight
        station = self.trackers[rid].gas_between(leg.arrived_s, math.inf)
        if flight.nest_reading == "settled":
            return float(settled_for(flight, [s.value for s in station], [s.time_s for s in station]))
        values = [s.value for s in station[-flight.samples_per_nest :]]
        return float(nest_reading(values, flight.nest_reading))

    def _path_samples(self, since: dict[int, float]) -> PathSamples:
        """Every gas reading of the flight with the position the vehicle reported as it arrived."""
        samples = [(rid, s) for rid, t in since.items() for s in self.trackers[rid].gas_samples_since(t)]
        lat = np.array([s.lat for _, s in samples], dtype=float)
        lon = np.array([s.lon for _, s in samples], dtype=float)
        east, north, _ = to_local(self.origin, lat, lon, np.full_like(lat, self.origin.altitude))
        positions = np.column_stack([east, north]).reshape(-1, 2)
        readings = np.array([s.value for _, s in samples], dtype=float)
        return PathSamples(tuple(rid for rid, _ in samples), positions, readings)

    def safe_targets(self, ids: Sequence[int], positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The engine's targets for ``ids`` made safe: inside the fence, apart within each layer."""
        here = np.array([self._position_or_nan(rid) for rid in ids], dtype=float).reshape(-1, 2)
        altitudes = np.array([self.altitude[rid] for rid in ids], dtype=float)
        layers = np.array([self.layer[rid] for rid in ids], dtype=int)
        # asynchronous dispatch: the goals of the vehicles still flying are kept clear of too
        flying = [r for r in self._legs if r not in ids and r in self.active]
        occupied = np.array([self._legs[r].goal_local for r in flying], dtype=float).reshape(-1, 2)
        held_layers = np.array([self.layer[r] for r in flying], dtype=int)
        separation = self.flight.min_separation
        safe = make_safe(self.fence, positions, altitudes, here, layers, separation, occupied, held_layers)
        self.counts["fence_adjusted"] += safe.fence_adjusted
        self.counts["separation_moved"] += safe.separation_moved
        return safe.positions, safe.altitudes

    def _position_or_nan(self, sysid: int) -> tuple[float, float]:
        return self.local_position(sysid) if self.trackers[sysid].has_position else (math.nan, math.nan)

    def _check_most_lost(self) -> None:
        if len(self.lost) > MOST_LOST * len(self.links):
            raise MostVehiclesLost(
                f"lost the link to {len(self.lost)} of {len(self.links)} vehicles "
                f"({sorted(self.lost)[:10]}): ending the mission"
            )

    def _speed_for(self, generation: int) -> float | None:
        """The speed to set with this generation's targets: the transit speed for the deployment
        out to the first targets, the search speed again for the first generation; None after."""
        transit = self.flight.transit_speed
        if transit is None or transit == self.speed or generation > 1:
            return None
        return transit if generation == 0 else self.speed

    def _send_target(self, sysid: int, goal: tuple[float, float, float]) -> None:
        """The target, behind the leg's speed change if it has one (re-sent with it: the change is
        not acknowledged before the target is)."""
        speed = self._leg_speeds.get(sysid)
        if speed is not None:
            self.send(sysid, protocol.change_speed(sysid, speed))
        time_ms = int((self.trackers[sysid].time_s or 0.0) * 1000)
        self.send(sysid, protocol.position_target(sysid, time_ms, *goal))

    # -- the end ---------------------------------------------------------------------------------

    def close(self, land_timeout_s: float = 600.0) -> None:
        """Send every reachable vehicle home (RTL), wait until each has landed and disarmed."""
        try:
            homing.bring_home(self, land_timeout_s)
        finally:
            self._close_links()

    def _close_links(self) -> None:
        if hasattr(self, "_poller"):
            self._poller.close()
        for link in self.links.values():
            link.close()
