"""Real vehicles over MAVLink: ArduCopter 4.x in GUIDED mode, one link each.

Nothing here relies on a behaviour only sitl_mock has: streams are requested (ArduCopter streams
nothing until asked), arming is retried while the autopilot refuses, takeoff follows arming at
once (ArduCopter disarms 10 s after arming on the ground), and a position target counts as
received only when the vehicle's POSITION_TARGET_GLOBAL_INT stream shows it.

Durations are simulated seconds, read from each vehicle's own time_boot_ms; the ratio of that
clock to the wall clock is estimated as messages arrive, so timeouts scale with a mock's speed-up.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.engine.cuckoo import Targets
from planner.engine.geometry import Rect
from planner.fleets.base import FlightReport, PathSamples
from planner.fleets.nest import nest_reading, settled_for
from planner.mavlink import protocol
from planner.mavlink.link import Link, wait_readable
from planner.mavlink.signing import SigningKey
from planner.mavlink.vehicle import VehicleTracker
from planner.mission.geo import GeoPoint, to_local
from planner.mission.schema import Flight, GroundStation, VehicleLink
from planner.safety import Fence, encode_inside, make_safe

CONFIRM_TOLERANCE_M = 0.3
RESEND_S = 1.0
"""Re-send an unconfirmed target or an unanswered command after this many simulated seconds."""
ARM_RETRY_S = 2.0
POLL_WALL_S = 0.02
STREAM_STALE_S = 5.0
"""A stream the ground station asked for and has not heard for this long (simulated s) is asked for
again: a lost SET_MESSAGE_INTERVAL would otherwise leave a vehicle without target confirmations."""
MOST_LOST = 0.5
"""Losing the link to more than this fraction of the vehicles at once ends the mission (all home)."""
RETIRING_MODES = (protocol.RTL, protocol.LAND)
"""Modes a vehicle takes by itself (battery or radio failsafe, a pilot) that take it out of the search."""


_ACCEPTABLE = (protocol.mav.MAV_RESULT_ACCEPTED, protocol.mav.MAV_RESULT_IN_PROGRESS)


def _mode_name(custom_mode: int | None) -> str:
    return {protocol.RTL: "RTL", protocol.LAND: "LAND", protocol.GUIDED: "GUIDED"}.get(
        custom_mode or 0, f"mode {custom_mode}"
    )


def _enum_name(enum: str, value: int) -> str:
    entry = protocol.mav.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"


class FleetError(RuntimeError):
    """The fleet cannot start the mission (a vehicle never answered, never armed, ...)."""


class MostVehiclesLost(FleetError):
    """The ground station lost the link to most vehicles: the mission ends, the reachable go home."""


@dataclass
class _Flight:
    """One vehicle's progress through one generation."""

    goal: tuple[float, float, float]
    goal_local: tuple[float, float]
    start_s: float
    start_local: tuple[float, float]
    sent_s: float
    confirmed: bool = False
    arrived_s: float | None = None
    done_s: float | None = None
    timed_out: bool = False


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
    ) -> None:
        self.origin = origin
        self.flight = flight
        self.gs = ground_station
        self.speed = speed_m_s
        self.events = FleetEvents(sink=events)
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
        self.trackers = {s: VehicleTracker(s, flight.gas_message, flight.max_gas_reading) for s in self.links}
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
            ),
            0,
        )
        self.counts.update(fence_adjusted=0, separation_moved=0, streams_requested=0)
        self.lost: set[int] = set()
        self.retired: set[int] = set()
        """Vehicles sent home for a low battery or gone into RTL/LAND by themselves: out for good."""
        self._sent_home: dict[int, float] = {}
        """Vehicles we sent home for a low battery, and when the RTL was last sent (simulated s)."""
        self._homing_all = False
        self._streams_asked: dict[int, float] | None = None
        """When each vehicle's streams were last asked for again; None until connected."""
        self.ever_lost: set[int] = set()
        self._rejoined: set[int] = set()
        self._refusals: dict[int, list[protocol.Message]] = {}
        self._last_gcs_heartbeat = -math.inf
        self._rate_anchor: dict[int, tuple[float, float]] = {}
        self.rate = 1.0
        """Estimated simulated seconds per wall second."""

    # -- plumbing ------------------------------------------------------------------------------

    @property
    def active(self) -> list[int]:
        return [s for s in self.links if s not in self.lost and s not in self.retired]

    @property
    def reachable(self) -> list[int]:
        """Vehicles still heard, in the search or on their way home."""
        return [s for s in self.links if s not in self.lost]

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
            **self.counts,
        }

    def _send(self, sysid: int, msg: protocol.Message) -> None:
        self.links[sysid].send(msg)

    def pump(self, timeout: float = POLL_WALL_S) -> None:
        """Read every link once (waiting up to ``timeout``), heartbeat, and detect lost vehicles."""
        wait_readable(self.links.values(), timeout)
        wall = time.monotonic()
        for sysid, link in self.links.items():
            tracker = self.trackers[sysid]
            # A refusal is reported one poll later, with the reason the autopilot sent by then:
            # ArduPilot's STATUSTEXT may follow its COMMAND_ACK in a later datagram.
            for msg in self._refusals.pop(sysid, []):
                self.events(
                    f"vehicle {sysid}: refused {_enum_name('MAV_CMD', msg.command)} "
                    f"({_enum_name('MAV_RESULT', msg.result)}): {self._last_text(sysid)}"
                )
            for msg in link.receive():
                tracker.handle(msg, wall)
                if msg.get_srcSystem() != sysid:
                    continue
                kind = msg.get_type()
                if kind == "STATUSTEXT":
                    self.events(f"vehicle {sysid}: {tracker.status_texts[-1]}")
                elif (
                    kind == "COMMAND_ACK"
                    and msg.result not in _ACCEPTABLE
                    and not (msg.command == protocol.mav.MAV_CMD_NAV_TAKEOFF and not tracker.armed)
                ):  # a takeoff behind a refused arm says nothing new
                    self._refusals.setdefault(sysid, []).append(msg)
            if tracker.time_s is not None:
                self._update_rate(sysid, wall, tracker.time_s)
        if wall - self._last_gcs_heartbeat >= 1.0:
            self._last_gcs_heartbeat = wall
            for link in self.links.values():
                link.send(protocol.heartbeat())
        self._check_lost(wall)
        self._check_retiring()
        self._keep_streams(wall)

    def _keep_streams(self, wall: float) -> None:
        """Ask again for the streams of a vehicle that is heard but stopped sending one of them."""
        if self._streams_asked is None:
            return
        for sysid in self.reachable:
            t = self.trackers[sysid]
            if t.last_heard_wall is None or wall - t.last_heard_wall > 1.0:
                continue  # silent altogether: a link problem, not a stream one
            stale = max(STREAM_STALE_S / self.rate, 5.0 * (t.heartbeat_gap_wall or 0.0), 0.5)
            wanted = ["GLOBAL_POSITION_INT", "SYS_STATUS"]
            if t.guided and t.armed:
                wanted.append("POSITION_TARGET_GLOBAL_INT")
            since = self._streams_asked.setdefault(sysid, wall)
            if wall - since > stale and any(wall - t.heard_wall.get(k, since) > stale for k in wanted):
                self._streams_asked[sysid] = wall
                self.counts["streams_requested"] += 1
                for msg in protocol.request_streams(sysid):
                    self._send(sysid, msg)

    def _check_retiring(self) -> None:
        """Low battery: send it home; RTL/LAND taken by itself: let it go. Either leaves the search."""
        for sysid, sent in self._sent_home.items():  # until the vehicle shows RTL (links lose packets)
            t = self.trackers[sysid]
            if t.armed and t.custom_mode != protocol.RTL and self.sim_now(sysid) - sent >= RESEND_S:
                self._sent_home[sysid] = self.sim_now(sysid)
                self._send(sysid, protocol.set_mode(sysid, protocol.RTL))
        if self._homing_all:
            return
        for sysid in self.active:
            t = self.trackers[sysid]
            if not t.armed:
                continue
            low = t.battery_remaining is not None and t.battery_remaining <= self.gs.low_battery_percent
            if low:
                self.retired.add(sysid)
                level = t.battery_remaining
                self.events(f"vehicle {sysid}: battery at {level}%, sent home (RTL), left the search")
                self._sent_home[sysid] = self.sim_now(sysid)
                self._send(sysid, protocol.set_mode(sysid, protocol.RTL))
            elif t.custom_mode in RETIRING_MODES:
                self.retired.add(sysid)
                mode = _mode_name(t.custom_mode)
                self.events(f"vehicle {sysid}: switched to {mode} by itself, left the search")

    def _update_rate(self, sysid: int, wall: float, sim: float) -> None:
        anchor = self._rate_anchor.setdefault(sysid, (wall, sim))
        if wall - anchor[0] > 0.5 and sim > anchor[1]:
            rates = [
                (self.trackers[s].time_s - a[1]) / max(self.trackers[s].last_heard_wall - a[0], 1e-9)
                for s, a in self._rate_anchor.items()
                if self.trackers[s].last_heard_wall and self.trackers[s].last_heard_wall - a[0] > 0.5
            ]
            if rates:
                self.rate = max(0.1, float(np.median(rates)))

    def sim_now(self, sysid: int) -> float:
        """The vehicle's clock now, extrapolated from its last message at the estimated rate."""
        t = self.trackers[sysid]
        if t.time_s is None or t.last_heard_wall is None:
            return 0.0
        return t.time_s + self.rate * (time.monotonic() - t.last_heard_wall)

    def _check_lost(self, wall: float) -> None:
        for sysid, tracker in self.trackers.items():
            heard = tracker.last_heartbeat_wall
            # The timeout is in the vehicle's seconds; never less than three of its heartbeat
            # intervals, which a sped-up simulator may stretch beyond one simulated second.
            # A floor of one wall second absorbs scheduling jitter on a loaded machine.
            allowed = max(
                self.gs.heartbeat_timeout_s / self.rate, 3.0 * (tracker.heartbeat_gap_wall or 0.0), 1.0
            )
            silent = heard is not None and wall - heard > allowed
            if silent and sysid not in self.lost:
                self.lost.add(sysid)
                self.ever_lost.add(sysid)
                self.events(f"vehicle {sysid}: lost (no heartbeat for {self.gs.heartbeat_timeout_s:g} s)")
            elif not silent and sysid in self.lost and heard is not None:
                self.lost.discard(sysid)
                if sysid in self.retired:  # sent home: it stays out of the search
                    self.events(f"vehicle {sysid}: heard again, on its way home")
                    continue
                self._rejoined.add(sysid)
                self.events(f"vehicle {sysid}: heard again, back in the search")

    def _wall_cap(self, sim_seconds: float) -> float:
        return time.monotonic() + 2.0 * sim_seconds / self.rate + 5.0

    def _wait(
        self, done: Callable[[], bool], sim_seconds: float, each: Callable[[], None] | None = None
    ) -> bool:
        """Pump until ``done()``; gives up after ``sim_seconds`` of the vehicles' clock (or the wall cap)."""
        cap = self._wall_cap(sim_seconds)
        start = self.fleet_clock()
        while not done():
            if time.monotonic() > cap or self.fleet_clock() - start > sim_seconds:
                return False
            self.pump()
            if each is not None:
                each()
        return True

    def fleet_clock(self) -> float:
        return max((self.sim_now(s) for s in self.reachable), default=0.0)

    def _last_text(self, sysid: int) -> str:
        texts = self.trackers[sysid].status_texts
        return texts[-1] if texts else "no reason given"

    def local_position(self, sysid: int) -> tuple[float, float]:
        t = self.trackers[sysid]
        e, n, _ = to_local(self.origin, t.lat, t.lon, t.alt_amsl)
        return float(e), float(n)

    # -- bringing the vehicles up ----------------------------------------------------------------

    def connect(self) -> None:
        """Wait for every vehicle's heartbeat and first position; ask for the streams we need."""
        deadline = time.monotonic() + self.gs.connect_timeout_s
        requested: dict[int, float] = {}
        asked: dict[int, int] = {}
        while True:
            self.pump()
            wall = time.monotonic()
            for sysid, t in self.trackers.items():
                waiting = t.last_heartbeat_wall is not None and not t.has_position
                if waiting and wall - requested.get(sysid, -math.inf) > 1.0:
                    requested[sysid] = wall
                    asked[sysid] = asked.get(sysid, 0) + 1
                    for msg in protocol.request_streams(sysid, fallback=asked[sysid] > 2):
                        self._send(sysid, msg)
            missing = [s for s, t in self.trackers.items() if not t.has_position]
            if not missing:
                self._streams_asked = {}
                return
            if wall > deadline:
                silent = [s for s in missing if self.trackers[s].last_heartbeat_wall is None]
                which = silent or missing
                what = "sent no heartbeat" if silent else "sent no position"
                links = ", ".join(f"{s} ({self.links[s].connection})" for s in which[:5])
                refused = sum(self.links[s].rejected for s in which)
                hint = f"; {refused} of their frames refused by signing: the same key?" if refused else ""
                raise FleetError(f"vehicle(s) {links} {what} within {self.gs.connect_timeout_s:g} s{hint}")

    def prepare(self) -> None:
        """Speed, GUIDED, arm (retrying while refused), take off at once, climb to each layer.

        Each step is driven by the autopilot's COMMAND_ACK, not by its next heartbeat. ArduCopter
        disarms 10 s after arming on the ground, so the takeoff goes out right behind the arm
        command, in the same burst (the autopilot handles them in order): waiting for the arm's
        ACK first loses that race whenever the ground station runs a few seconds late.
        """
        for sysid in self.active:
            self._send(sysid, protocol.change_speed(sysid, self.speed))
        stage = dict.fromkeys(self.active, "mode")
        last_sent: dict[int, float] = {}
        takeoff_at: dict[int, float] = {}
        accepted = protocol.mav.MAV_RESULT_ACCEPTED

        def send(sysid: int, msg: protocol.Message, command_id: int) -> None:
            self.trackers[sysid].acks.pop(command_id, None)
            last_sent[sysid] = self.sim_now(sysid)
            self._send(sysid, msg)

        def step() -> None:
            for sysid in self.active:
                t, now = self.trackers[sysid], self.sim_now(sysid)
                due = now - last_sent.get(sysid, -math.inf)
                if stage[sysid] == "mode":
                    if t.acks.get(protocol.mav.MAV_CMD_DO_SET_MODE) == accepted or t.guided:
                        stage[sysid] = "arm"
                    elif due >= RESEND_S:
                        send(
                            sysid, protocol.set_mode(sysid, protocol.GUIDED), protocol.mav.MAV_CMD_DO_SET_MODE
                        )
                if stage[sysid] == "arm":
                    climbing = t.armed and (t.relative_alt or 0.0) >= 0.5  # its takeoff ACK was lost
                    if t.acks.get(protocol.mav.MAV_CMD_NAV_TAKEOFF) == accepted or climbing:
                        # the vehicle's own clock, not the extrapolation: a loaded mock runs late
                        stage[sysid], takeoff_at[sysid] = "climb", t.time_s or 0.0
                    elif due >= ARM_RETRY_S:
                        if not t.armed:
                            send(sysid, protocol.arm(sysid), protocol.mav.MAV_CMD_COMPONENT_ARM_DISARM)
                        send(
                            sysid,
                            protocol.takeoff(sysid, self.altitude[sysid]),
                            protocol.mav.MAV_CMD_NAV_TAKEOFF,
                        )
                elif stage[sysid] == "climb":
                    if t.relative_alt is not None and t.relative_alt >= self.altitude[sysid] - 0.5:
                        stage[sysid] = "up"
                    elif (t.relative_alt or 0.0) < 0.5 and (t.time_s or 0.0) - takeoff_at[sysid] > 8.0:
                        self.events(f"vehicle {sysid}: not climbing after its takeoff; arming again")
                        stage[sysid] = "arm"
                        last_sent.pop(sysid, None)

        step()
        budget = self.gs.arm_timeout_s + 120.0
        if not self._wait(lambda: all(stage[s] == "up" for s in self.active), budget, step):
            failed = [s for s in self.active if stage[s] != "up"]
            reasons = "; ".join(f"{s} at {stage[s]}: {self._last_text(s)}" for s in failed[:5])
            raise FleetError(f"vehicle(s) {failed[:10]} not airborne within {budget:g} s ({reasons})")

    # -- one generation --------------------------------------------------------------------------

    def fly_to(self, targets: Targets) -> FlightReport:
        self._check_most_lost()
        ids = [rid for rid in targets.robot_ids if rid in self.links and rid in self.active]
        rows = [k for k, rid in enumerate(targets.robot_ids) if rid in ids]
        positions, altitudes = self.safe_targets(ids, np.asarray(targets.positions, dtype=float)[rows])
        lat, lon = encode_inside(self.fence, self.origin, positions)
        flights: dict[int, _Flight] = {}
        for k, rid in enumerate(ids):
            goal = (int(lat[k]) / 1e7, int(lon[k]) / 1e7, float(altitudes[k]))
            now = self.sim_now(rid)
            flights[rid] = _Flight(
                goal, (float(positions[k, 0]), float(positions[k, 1])), now, self.local_position(rid), now
            )
            self._send_target(rid, goal)
        self.counts["targets_sent"] += len(flights)
        flight = self.flight
        longest = flight.arrival_timeout_s + flight.dwell_s + 30.0

        def step() -> None:
            for rid, f in flights.items():
                if rid in self.lost or rid in self.retired or f.done_s is not None:
                    continue
                t = self.trackers[rid]
                now = t.time_s or 0.0
                if not f.confirmed:
                    if t.target is not None and _close(t.target, f.goal, self.origin):
                        f.confirmed = True
                        self.counts["targets_confirmed"] += 1
                    elif self.sim_now(rid) - f.sent_s >= RESEND_S:
                        f.sent_s = self.sim_now(rid)
                        self.counts["targets_resent"] += 1
                        self._send_target(rid, f.goal)
                if f.arrived_s is None:
                    here = self.local_position(rid)
                    if f.confirmed and math.dist(here, f.goal_local) <= flight.arrival_tolerance:
                        f.arrived_s = now
                    elif now - f.start_s > flight.arrival_timeout_s:
                        f.arrived_s, f.timed_out = now, True
                        self.events(f"vehicle {rid}: no arrival within {flight.arrival_timeout_s:g} s")
                elif (
                    now >= f.arrived_s + flight.dwell_s
                    and len(t.gas_since(f.arrived_s)) >= flight.samples_per_nest
                ):
                    f.done_s = now

        def finished() -> bool:
            return all(f.done_s is not None or rid not in self.active for rid, f in flights.items())

        if not self._wait(finished, longest, step):
            for rid, f in flights.items():
                if f.done_s is None and rid in self.active:
                    what = "no confirmed target" if not f.confirmed else "no gas readings on station"
                    self.events(f"vehicle {rid}: left out of generation {targets.generation} ({what})")
        unconfirmed = [rid for rid, f in flights.items() if not f.confirmed]
        self.counts["targets_unconfirmed"] += sum(rid in self.active for rid in unconfirmed)
        self.counts["targets_abandoned"] += sum(rid not in self.active for rid in unconfirmed)
        self._check_most_lost()
        done = [rid for rid, f in flights.items() if f.done_s is not None and rid in self.active]
        report_pos = np.array([self.local_position(rid) for rid in done], dtype=float).reshape(-1, 2)
        readings = np.array([self._nest(rid, flights[rid].arrived_s) for rid in done], dtype=float)
        distances = np.array(
            [math.dist(flights[rid].start_local, p) for rid, p in zip(done, report_pos, strict=True)]
        )
        elapsed = max((flights[rid].done_s - flights[rid].start_s for rid in done), default=0.0)
        rejoined = tuple(sorted(self._rejoined - self.lost - set(done)))
        self._rejoined.clear()
        path = self._path_samples({rid: flights[rid].start_s for rid in done})
        return FlightReport(tuple(done), report_pos, readings, distances, float(elapsed), rejoined, path)

    def _nest(self, rid: int, arrived_s: float) -> float:
        """The flight's nest reading from vehicle ``rid``'s gas samples since it arrived."""
        flight, gas = self.flight, self.trackers[rid].gas
        if flight.nest_reading == "settled":
            station = [s for s in gas if s.time_s >= arrived_s]
            return float(settled_for(flight, [s.value for s in station], [s.time_s for s in station]))
        values = self.trackers[rid].gas_since(arrived_s)[-flight.samples_per_nest :]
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
        safe = make_safe(self.fence, positions, altitudes, here, layers, self.flight.min_separation)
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

    def _send_target(self, sysid: int, goal: tuple[float, float, float]) -> None:
        time_ms = int((self.trackers[sysid].time_s or 0.0) * 1000)
        self._send(sysid, protocol.position_target(sysid, time_ms, *goal))

    # -- the end ---------------------------------------------------------------------------------

    def close(self, land_timeout_s: float = 600.0) -> None:
        """Send every reachable vehicle home (RTL), wait until each has landed and disarmed."""
        self._homing_all = True
        try:
            reachable = [s for s in self.reachable if self.trackers[s].armed]
            if reachable:
                self.events(f"returning {len(reachable)} vehicle(s) to launch")
                last: dict[int, float] = {}

                def send_home() -> None:
                    # every reachable vehicle, including one heard again while the others land
                    for s in self.reachable:
                        t, now = self.trackers[s], self.sim_now(s)
                        if (
                            t.armed
                            and t.custom_mode not in RETIRING_MODES
                            and now - last.get(s, -1e18) >= RESEND_S
                        ):
                            last[s] = now
                            self._send(s, protocol.set_mode(s, protocol.RTL))

                send_home()
                if not self._wait(
                    lambda: all(not self.trackers[s].armed for s in self.reachable), land_timeout_s, send_home
                ):
                    still = [s for s in self.reachable if self.trackers[s].armed]
                    reasons = "; ".join(f"{s}: {self._last_text(s)}" for s in still[:5])
                    self.events(f"vehicle(s) {still[:10]} not landed within {land_timeout_s:g} s ({reasons})")
        finally:
            self._close_links()

    def _close_links(self) -> None:
        for link in self.links.values():
            link.close()


def _close(
    reported: tuple[float, float, float | None], sent: tuple[float, float, float], origin: GeoPoint
) -> bool:
    """Whether the vehicle's reported target is the one sent, within the confirmation tolerance."""
    metres_per_degree = 111_320.0
    dn = (reported[0] - sent[0]) * metres_per_degree
    de = (reported[1] - sent[1]) * metres_per_degree * math.cos(math.radians(origin.latitude))
    altitude_ok = reported[2] is None or abs(reported[2] - sent[2]) <= 0.5
    return math.hypot(dn, de) <= CONFIRM_TOLERANCE_M and altitude_ok
