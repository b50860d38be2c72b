"""The in-process fleet: straight flights at one speed, sampling the world model directly.

This is what makes the paper's 100-trial experiments cheap; it shares the mission loop with
the MAVLink and replay fleets. In the paper's ideal world (steady plume, memoryless sensor,
perfect positions) a flight is one evaluation at the target. Otherwise it is time-stepped: every
robot flies its straight line and samples at the ground station's gas rate, all robots at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planner.engine.cuckoo import Targets
from planner.engine.geometry import FloatArray
from planner.fleets.base import FlightReport, PathSamples
from planner.fleets.nest import nest_reading, settled_for
from planner.fleets.path import straight_path_samples
from planner.fleets.schedule import SAMPLE_RATE_HZ, distance_m, leg_s, station_s
from planner.mission.schema import Flight
from planner.world.field import GasField
from planner.world.navigation import NavigationModel, arrival_points, gps_start, gps_step
from planner.world.plume import Plume
from planner.world.sensor import SensorModel, SensorState

NDArrayInt = NDArray[np.int_]


@dataclass(frozen=True)
class _Leg:
    """One robot's flight in the asynchronous ideal world."""

    done_s: float
    origin: FloatArray
    goal: FloatArray
    distance: float


@dataclass
class _SteppedLeg:
    """One robot's flight in the asynchronous time-stepped world, in ticks of the fleet's clock."""

    start: int
    """The tick it began at (its first sample is the next one)."""
    origin: FloatArray
    stop: FloatArray
    """Where the robot really stops (its target, or within the arrival tolerance of it)."""
    travel_s: float
    done: int
    """The tick of its last sample on station."""
    distance: float
    samples: list[tuple[FloatArray, FloatArray, NDArray[np.bool_]]] = field(default_factory=list)
    """Its samples so far, a block per stretch the world was stepped: readings, reported
    positions, and whether it was still flying."""


class SimFleet:
    """Robots flying straight at ``speed``; before the first flight they have no position.

    The first (deployment) flight places them where they are asked, in zero flight time, as the
    paper's initial distribution does, unless a ``launch`` point is given, from which they fly out.

    Ideal world (``time_stepped`` False): a robot arrives exactly on its target, reads there once,
    and a flight takes distance / speed seconds. Time-stepped: the robot stops where the navigation
    model puts it, samples every 1 / ``sample_rate_hz`` s on the way and on station, stays
    ``flight.dwell_s`` and at least ``flight.samples_per_nest`` samples on station, and reports the
    ``flight.nest_reading`` of its last ``samples_per_nest`` samples (for "settled": of all its
    samples on station) at the position its GPS gives;
    the generation lasts until the slowest robot is done. ``time_stepped=None`` chooses by the world.
    """

    def __init__(
        self,
        field: GasField,
        sensor: SensorModel,
        speed: float,
        rng: np.random.Generator,
        launch: FloatArray | None = None,
        flight: Flight | None = None,
        navigation: NavigationModel | None = None,
        time_stepped: bool | None = None,
        sample_rate_hz: float = SAMPLE_RATE_HZ,
        asynchronous: bool = False,
    ) -> None:
        self.field = field
        self.sensor = sensor
        self.speed = speed
        self.rng = rng
        self.launch = None if launch is None else np.asarray(launch, dtype=float)
        self.flight = flight or Flight()
        self.navigation = navigation or NavigationModel()
        if time_stepped is None:
            time_stepped = not isinstance(field, Plume) or sensor.stateful or not self.navigation.ideal
        self.time_stepped = time_stepped
        self.asynchronous = asynchronous
        self.dt = 1.0 / sample_rate_hz
        self.station_s = station_s(self.flight, sample_rate_hz)
        """A leg's time on station in the ideal world's vehicle time: the dwell, or the samples'."""
        self._legs: dict[int, _Leg] = {}
        """Asynchronous: each robot in flight, and when it will be done."""
        self._stepped: dict[int, _SteppedLeg] = {}
        """Asynchronous and time-stepped: each robot's leg not yet reported."""
        self._tick = 0
        """Asynchronous and time-stepped: ticks of ``dt`` since the first flight began."""
        self.time_s = 0.0
        """Simulated seconds since the first flight began (the field's clock)."""
        self._ids: tuple[int, ...] = ()
        self._positions = np.empty((0, 2))
        self._slots: dict[int, int] = {}
        """Row of each robot in the per-robot world state below."""
        self._sensor_state = SensorState(np.empty(0), np.empty(0))
        self._gps_error = np.empty((0, 2))
        self._path_rng = rng.spawn(1)[0]  # path readings draw apart: the nest readings' stream is unchanged
        self._here: dict[int, FloatArray] = {}
        """Asynchronous: where each robot that has flown is."""

    @property
    def plume(self) -> GasField:
        return self.field

    @property
    def positions(self) -> dict[int, FloatArray]:
        return dict(zip(self._ids, self._positions, strict=True))

    def _origins(self, ids: tuple[int, ...], goal: FloatArray) -> FloatArray:
        if ids == self._ids:
            return self._positions
        known = self.positions
        fallback = goal if self.launch is None else np.broadcast_to(self.launch, goal.shape)
        return np.array([known.get(rid, fallback[k]) for k, rid in enumerate(ids)]).reshape(-1, 2)

    def fly_to(self, targets: Targets) -> FlightReport:
        if self.asynchronous and self.time_stepped:
            return self._fly_stepped_asynchronous(targets)
        if self.asynchronous:
            return self._fly_asynchronous(targets)
        if self.time_stepped:
            return self._fly_stepped(targets)
        goal = np.asarray(targets.positions, dtype=float)
        origin = self._origins(targets.robot_ids, goal)
        distances = np.sqrt(((goal - origin) ** 2).sum(axis=1))
        self._ids, self._positions = targets.robot_ids, goal
        readings = self.sensor.read(self.field.concentration(goal, self.time_s), self.rng)
        elapsed = float(distances.max(initial=0.0)) / self.speed
        path = None
        if targets.wants_path_readings:
            spacing = self.speed * self.dt
            path = straight_path_samples(
                targets.robot_ids, origin, goal, self.field, self.sensor, self._path_rng, spacing
            )
        vehicle_s = elapsed + self.station_s
        return FlightReport(
            targets.robot_ids, goal, readings, distances, elapsed, path=path, vehicle_s=vehicle_s
        )

    def _fly_asynchronous(self, targets: Targets) -> FlightReport:
        """Event-driven ideal world: each robot flies its own leg (distance / speed, then
        ``station_s`` on station) from the moment it is given its target; the report is of the
        robot(s) done first, and lasts from the previous report to then."""
        goal = np.asarray(targets.positions, dtype=float).reshape(-1, 2)
        for k, rid in enumerate(targets.robot_ids):
            here = self._here.get(rid)
            if here is None:
                here = goal[k] if self.launch is None else self.launch
            distance = distance_m(here, goal[k])
            deploy = rid not in self._here and self.launch is None  # placed, as the paper deploys
            duration = 0.0 if deploy else leg_s(distance, self.speed, self.station_s)
            self._legs[rid] = _Leg(self.time_s + duration, np.asarray(here, float), goal[k].copy(), distance)
        if not self._legs:
            return FlightReport((), np.empty((0, 2)), np.empty(0), np.empty(0), 0.0, dropped=())
        first = min(leg.done_s for leg in self._legs.values())
        ids = tuple(sorted(rid for rid, leg in self._legs.items() if leg.done_s == first))
        legs = [self._legs.pop(rid) for rid in ids]
        stop = np.array([leg.goal for leg in legs]).reshape(-1, 2)
        origin = np.array([leg.origin for leg in legs]).reshape(-1, 2)
        readings = self.sensor.read(self.field.concentration(stop, first), self.rng)
        for rid, leg in zip(ids, legs, strict=True):
            self._here[rid] = leg.goal
        elapsed, self.time_s = first - self.time_s, first
        path = None
        if targets.wants_path_readings:
            spacing = self.speed * self.dt
            path = straight_path_samples(ids, origin, stop, self.field, self.sensor, self._path_rng, spacing)
        distances = np.array([leg.distance for leg in legs])
        return FlightReport(ids, stop, readings, distances, elapsed, path=path, dropped=(), vehicle_s=elapsed)

    # -- the time-stepped world -------------------------------------------------------------------

    def _rows(self, ids: tuple[int, ...], origin: FloatArray) -> NDArrayInt:
        """Rows of the world state for ``ids``, starting the sensors and GPS of robots seen first."""
        new = [rid for rid in ids if rid not in self._slots]
        if new:
            where = np.array([ids.index(rid) for rid in new])
            c = self.field.concentration(origin[where], self.time_s)
            start = self.sensor.start(c, self.rng)
            self._sensor_state = SensorState(
                np.concatenate([self._sensor_state.level, start.level]),
                np.concatenate([self._sensor_state.drift, start.drift]),
            )
            errors = gps_start(self.navigation, len(new), self.rng)
            self._gps_error = np.concatenate([self._gps_error, errors])
            for rid in new:
                self._slots[rid] = len(self._slots)
        return np.array([self._slots[rid] for rid in ids], dtype=int)

    def _schedule(self, travel_s: FloatArray) -> tuple[int, NDArrayInt]:
        """Ticks in the generation and each robot's last tick on station (both counted from 1)."""
        eps = 1e-9
        dt, flight = self.dt, self.flight
        first = np.maximum(1, np.ceil(travel_s / dt - eps)).astype(int)
        dwell_end = np.ceil((travel_s + flight.dwell_s) / dt - eps).astype(int)
        done = np.maximum(first + flight.samples_per_nest - 1, dwell_end)
        return int(done.max(initial=0)), done

    def _fly_stepped(self, targets: Targets) -> FlightReport:
        ids = targets.robot_ids
        goal = np.asarray(targets.positions, dtype=float).reshape(-1, 2)
        stop = arrival_points(self.navigation, goal, self.flight.arrival_tolerance, self.rng)
        origin = self._origins(ids, stop)
        rows = self._rows(ids, origin)
        distances = np.sqrt(((stop - origin) ** 2).sum(axis=1))
        travel = distances / self.speed
        ticks, done = self._schedule(travel)
        times = self.dt * np.arange(1, ticks + 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(travel > 0, times[:, None] / travel[None, :], 1.0)
        moving = frac < 1.0
        true = np.where(moving[..., None], origin[None] + (stop - origin)[None] * frac[..., None], stop[None])

        gas = self._concentrations(true, moving, times)
        readings, errors = self._sense(rows, gas)
        reported = true + errors

        robots = np.arange(len(ids))
        if self.flight.nest_reading == "settled":
            on_station = ~moving & (np.arange(ticks)[:, None] < done[None, :])
            nest = settled_for(self.flight, readings.T, times, on_station.T)
        else:
            last = self.flight.samples_per_nest
            window = done[:, None] - 1 - np.arange(last)[None, :]  # (N, last) tick indices, 0-based
            nest = nest_reading(readings[window, robots[:, None]], self.flight.nest_reading)
        positions = reported[done - 1, robots]
        path = (
            PathSamples(tuple(ids) * ticks, reported.reshape(-1, 2), readings.reshape(-1)) if ticks else None
        )
        self._ids, self._positions = ids, stop
        elapsed = ticks * self.dt
        self.time_s += elapsed
        return FlightReport(ids, positions, nest, distances, elapsed, path=path, vehicle_s=elapsed)

    def _fly_stepped_asynchronous(self, targets: Targets) -> FlightReport:
        """Each robot flies, dwells and samples on its own leg, every robot in flight stepped
        together tick by tick (sensor lag, GPS drift and a changing plume carry on between legs);
        the report is of the robot(s) whose last sample on station comes first. A leg takes what it
        takes in the synchronous time-stepped world; with one robot the two are the same run."""
        ids = targets.robot_ids
        goal = np.asarray(targets.positions, dtype=float).reshape(-1, 2)
        stop = arrival_points(self.navigation, goal, self.flight.arrival_tolerance, self.rng)
        if ids:
            placed = stop if self.launch is None else np.broadcast_to(self.launch, stop.shape)
            origin = np.array([self._here.get(rid, placed[k]) for k, rid in enumerate(ids)]).reshape(-1, 2)
            self._rows(ids, origin)
            distances = np.sqrt(((stop - origin) ** 2).sum(axis=1))
            travel = distances / self.speed
            _, done = self._schedule(travel)
            for k, rid in enumerate(ids):
                end = self._tick + int(done[k])
                self._stepped[rid] = _SteppedLeg(
                    self._tick, origin[k], stop[k], float(travel[k]), end, float(distances[k])
                )
        if not self._stepped:
            return FlightReport((), np.empty((0, 2)), np.empty(0), np.empty(0), 0.0, dropped=())
        flying = tuple(sorted(self._stepped))  # one order for the world's draws
        legs = [self._stepped[rid] for rid in flying]
        end = min(leg.done for leg in legs)
        ticks = end - self._tick
        times = self.dt * np.arange(1, ticks + 1)
        start = np.array([leg.start for leg in legs])
        origin = np.array([leg.origin for leg in legs])
        stop = np.array([leg.stop for leg in legs])
        travel = np.array([leg.travel_s for leg in legs])
        since = self.dt * ((self._tick + np.arange(1, ticks + 1))[:, None] - start[None, :])
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(travel > 0, since / travel[None, :], 1.0)
        moving = frac < 1.0
        true = np.where(moving[..., None], origin[None] + (stop - origin)[None] * frac[..., None], stop[None])
        readings, errors = self._sense(self._rows(flying, origin), self._concentrations(true, moving, times))
        reported = true + errors
        for j, leg in enumerate(legs):
            leg.samples.append((readings[:, j], reported[:, j], moving[:, j]))
        self._tick, self.time_s = end, end * self.dt
        done_ids = tuple(rid for rid, leg in zip(flying, legs, strict=True) if leg.done == end)
        nests, positions, path_ids, path_pos, path_read, flown = [], [], [], [], [], []
        for rid in done_ids:
            leg = self._stepped.pop(rid)
            values = np.concatenate([b[0] for b in leg.samples])
            where = np.concatenate([b[1] for b in leg.samples])
            airborne = np.concatenate([b[2] for b in leg.samples])
            if self.flight.nest_reading == "settled":
                leg_times = self.dt * np.arange(1, len(values) + 1)
                nests.append(settled_for(self.flight, values[None, :], leg_times, ~airborne[None, :])[0])
            else:  # the last samples, latest first, as the synchronous world takes them
                last = values[::-1][: self.flight.samples_per_nest]
                nests.append(nest_reading(last[None, :], self.flight.nest_reading)[0])
            positions.append(where[-1])
            path_ids += [rid] * len(values)
            path_pos.append(where)
            path_read.append(values)
            flown.append(leg.distance)
            self._here[rid] = leg.stop
        path = PathSamples(tuple(path_ids), np.concatenate(path_pos), np.concatenate(path_read))
        elapsed = ticks * self.dt
        return FlightReport(
            done_ids,
            np.array(positions).reshape(-1, 2),
            np.array(nests, dtype=float),
            np.array(flown),
            elapsed,
            path=path,
            dropped=(),
            vehicle_s=elapsed,
        )

    def _concentrations(self, points: FloatArray, moving: NDArray[np.bool_], times: FloatArray) -> FloatArray:
        """True concentration at (K, N, 2) points. A steady plume is evaluated once per robot on
        station and once per point in flight; any other field is asked tick by tick at its time."""
        if isinstance(self.field, Plume):
            gas = np.broadcast_to(self.field.concentration(points[-1], self.time_s), moving.shape).copy()
            gas[moving] = self.field.concentration(points[moving], self.time_s)
            return gas
        at = self.time_s + times
        return np.stack([self.field.concentration(p, t) for p, t in zip(points, at, strict=True)])

    def _sense(self, rows: NDArrayInt, gas: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(K, N) sensor outputs and (K, N, 2) GPS errors, stepping only the models that have state."""
        ticks = gas.shape[0]
        if self.sensor.stateful:
            state = SensorState(self._sensor_state.level[rows], self._sensor_state.drift[rows])
            state, readings = self.sensor.steps(state, gas, self.dt, self.rng)
            self._sensor_state.level[rows] = state.level
            self._sensor_state.drift[rows] = state.drift
        else:
            readings = self.sensor.read(gas, self.rng)
        errors = np.zeros((*gas.shape, 2))
        if self.navigation.gps_error_m > 0:
            error = self._gps_error[rows]
            for k in range(ticks):
                error = gps_step(self.navigation, error, self.dt, self.rng)
                errors[k] = error
            self._gps_error[rows] = error
        return readings, errors

    def close(self) -> None:
        self._ids, self._positions = (), np.empty((0, 2))
