"""N mock vehicles in one process: one selector loop, one speed-up clock, an in-process API for tests.

One thread runs every vehicle so their simulated clocks stay identical and the per-vehicle cost is
a few function calls, not a thread switch. The API methods take the same lock as the loop, so a
test can inspect the true state or inject a fault at any moment without racing the physics.
"""

from __future__ import annotations

import math
import selectors
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from planner.mission import Mission
from planner.mission.geo import GeoPoint, to_geodetic
from planner.mission.links import expand_template
from planner.world.build import field_rng, gas_field
from planner.world.field import GasField
from planner.world.navigation import NavigationModel
from planner.world.sensor import SensorModel
from sitl_mock.autopilot import Autopilot, AutopilotConfig, VehicleState
from sitl_mock.dynamics import ARDUCOPTER_WP_SPD
from sitl_mock.endpoint import Faults, Link, LinkSpec, SimClock
from sitl_mock.frame import HomeFrame
from sitl_mock.pace import Governor
from sitl_mock.sensor import GasConfig, GasSensor

DEFAULT_CONNECT = "udpout:127.0.0.1:{14550+10*i}"


@dataclass(frozen=True)
class FleetConfig:
    """How a fleet runs; the per-vehicle autopilot settings are a template copied per vehicle."""

    speedup: float = 1.0
    """Requested speed-up: the most the fleet runs at (less when the CPU or a ground station
    cannot keep up)."""
    max_wall_rate_hz: float = 0.0
    """Cap on each periodic message per vehicle in wall-clock terms, 0 (the default): no cap. A cap
    makes the telemetry rates in simulated time depend on the speed-up, so a mission behaves
    differently on the vehicles' clock at different speed-ups; it is for benchmarks, and for tests
    that run the mock in the ground station's own process (one GIL for both), only."""
    seed: int = 0
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    max_work_wall_s: float = 0.03
    """Wall time one loop iteration may spend computing before it goes to read the sockets; when
    that is not enough to reach the clock's target, the clock is rebased (SimClock): the
    simulation slows down instead of jumping ahead of what it computed."""
    govern: bool = True
    """Let ground stations' answers to TIMESYNC lower the speed-up (sitl_mock.pace.Governor)."""

    def __post_init__(self) -> None:
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speed-up must be a finite number above 0, got {self.speedup}")
        if not self.max_work_wall_s > 0:
            raise ValueError(f"max_work_wall_s must be above 0, got {self.max_work_wall_s}")
        if self.max_wall_rate_hz < 0:
            raise ValueError(f"wall-clock rate cap must be at least 0 Hz, got {self.max_wall_rate_hz}")


@dataclass(frozen=True)
class VehicleSpec:
    sysid: int
    link: LinkSpec
    home: GeoPoint
    home_enu: tuple[float, float]


@dataclass
class LoopStats:
    iterations: int = 0
    busy_s: float = 0.0
    started_wall: float = 0.0
    messages_in: int = 0
    steps: int = 0
    """Simulated-time steps computed (each ticks every live vehicle)."""
    handler_errors: int = 0
    """Messages whose handling raised; the message is dropped, the vehicle carries on."""


class Vehicle:
    """One autopilot and its link; ``killed`` vehicles neither step nor answer."""

    def __init__(self, spec: VehicleSpec, autopilot: Autopilot, link: Link) -> None:
        self.spec = spec
        self.autopilot = autopilot
        self.link = link
        self.killed = False
        self.timesync_wall: dict[float, float] = {}
        """Wall time each recent TIMESYNC request left, by its ts1 in seconds (for the governor)."""


def spread_homes(centre: tuple[float, float], count: int, spacing: float) -> list[tuple[float, float]]:
    """A square grid of ``count`` homes ``spacing`` metres apart, centred on ``centre``."""
    cols = math.ceil(math.sqrt(count))
    rows = math.ceil(count / cols)
    out = []
    for k in range(count):
        r, c = divmod(k, cols)
        out.append((centre[0] + (c - (cols - 1) / 2) * spacing, centre[1] + (r - (rows - 1) / 2) * spacing))
    return out


class Fleet:
    """Start, run and stop N vehicles; inspect their true state and inject faults from a test."""

    def __init__(
        self,
        specs: list[VehicleSpec],
        config: FleetConfig,
        plume: GasField | None = None,
        sensor_model: SensorModel | None = None,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if not specs:
            raise ValueError("a fleet needs at least one vehicle")
        self.config = config
        self.specs = specs
        self.plume = plume
        self.sensor_model = sensor_model or SensorModel()
        self._wall = wall
        self.clock = SimClock(config.speedup, wall)
        self.governor = Governor(config.speedup)
        self._arrived_wall = 0.0
        """Wall time the datagrams being handled were read (when select returned)."""
        self.warning: str | None = None
        """The one line printed on stderr the first time the fleet could not keep up, if it was."""
        self.stats = LoopStats()
        self._lock = threading.RLock()
        self._stepped = threading.Condition(self._lock)
        """Notified after every loop iteration, for ``wait_until``."""
        self._selector = selectors.DefaultSelector()
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.last_handler_error: Exception | None = None
        floor = config.speedup / config.max_wall_rate_hz if config.max_wall_rate_hz > 0 else 0.0
        seeds = np.random.SeedSequence(config.seed).spawn(len(specs))
        self.vehicles: dict[int, Vehicle] = {}
        epoch = time.time()
        try:
            for k, (spec, seq) in enumerate(zip(specs, seeds, strict=True)):
                sensor_seq, gps_seq, link_seq = seq.spawn(3)
                phase = (k * 0.6180339887498949) % 1.0  # golden-ratio spread: no two vehicles in step
                copter = config.autopilot.copter
                pack = copter.battery.for_vehicle(spec.sysid)  # the mission may give one its own pack
                ap_cfg = replace(
                    config.autopilot,
                    sysid=spec.sysid,
                    min_stream_interval_s=floor,
                    stream_phase=phase,
                    copter=copter if pack is copter.battery else replace(copter, battery=pack),
                )
                home = HomeFrame(spec.home.latitude, spec.home.longitude, spec.home.altitude)
                sensor = GasSensor(plume, self.sensor_model, np.random.default_rng(sensor_seq))
                ap = Autopilot(ap_cfg, home, spec.home_enu, sensor, np.random.default_rng(gps_seq), epoch)
                link = Link(
                    spec.link, spec.sysid, ap_cfg.compid, np.random.default_rng(link_seq), self._selector
                )
                self.vehicles[spec.sysid] = Vehicle(spec, ap, link)
        except BaseException:
            self._close_links()
            raise

    # ------------------------------------------------------------------------------ lifecycle
    def start(self) -> Fleet:
        self.clock = SimClock(self.config.speedup, self._wall)
        self.governor = Governor(self.config.speedup)
        self.stats = LoopStats(started_wall=self._wall())
        self._thread = threading.Thread(target=self._run, name="sitl-mock", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        self._close_links()

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _close_links(self) -> None:
        if self._closed:
            return
        self._closed = True
        for v in getattr(self, "vehicles", {}).values():
            v.link.close()
        self._selector.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -------------------------------------------------------------------------------- the loop
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # surfaced to tests and the CLI rather than lost in a thread
            self.error = exc
            self._stop.set()
        finally:
            with self._lock:
                self.clock.freeze()
                self._stepped.notify_all()

    def _loop(self) -> None:
        dt_sim = self.config.autopilot.physics_dt
        wall = self._wall
        while not self._stop.is_set():
            start = wall()
            with self._lock:
                self._compute(start + self.config.max_work_wall_s)
            self.stats.busy_s += wall() - start
            timeout = min(0.02, max(0.0005, dt_sim / self.clock.speedup))
            events = self._selector.select(timeout)
            start = self._arrived_wall = wall()
            with self._lock:
                now = self.clock.now_s
                for key, _ in events:
                    link: Link = key.data
                    msgs = link.receive(key.fileobj, now)  # type: ignore[arg-type]
                    v = self.vehicles[link.sysid]
                    if v.killed:
                        msgs.close()  # what a dead autopilot's socket takes in is never parsed
                        continue
                    for msg in msgs:
                        self.stats.messages_in += 1
                        self._handle(v, msg, now)
                self.stats.iterations += 1
                self._stepped.notify_all()
            self.stats.busy_s += wall() - start

    def _compute(self, deadline: float) -> None:
        """Compute the world up to the clock's target in steps of at most one physics step, each
        ticking every live vehicle, until the target or the wall-time ``deadline``; at the
        deadline the clock is rebased, so simulated time never runs ahead of what was computed."""
        clock = self.clock
        dt = self.config.autopilot.physics_dt
        target = clock.target()
        live = [v for v in self.vehicles.values() if not v.killed]
        while clock.now_s < target:
            grid = (math.floor(clock.now_s / dt + 1e-9) + 1) * dt
            t = min(target, grid)
            for v in live:
                self._step(v, t)
            clock.reach(t)
            self.stats.steps += 1
            if clock.now_s < target and self._wall() >= deadline:
                clock.rebase()
                self._check_pace()
                break
        clock.mark()

    def _step(self, v: Vehicle, t: float) -> None:
        """One vehicle to ``t``: delayed messages, then a tick at every periodic due time before
        ``t`` (each message carries its own due time), then a tick at ``t``."""
        ap, link = v.autopilot, v.link
        for msg in link.release(t):
            self._handle(v, msg, t)
        request = ap.last_timesync_s
        due = ap.next_due
        while due < t - 1e-9:
            due = max(due, ap.clock_s)
            link.send(ap.tick(due), due)
            after = ap.next_due
            if after <= due + 1e-9:
                break  # nothing further before t (defensive: tick always moves next_due on)
            due = after
        link.send(ap.tick(t), t)
        if ap.last_timesync_s != request:
            v.timesync_wall[ap.last_timesync_s] = self._wall()
            if len(v.timesync_wall) > 16:
                del v.timesync_wall[next(iter(v.timesync_wall))]

    def _check_pace(self) -> None:
        """One line on stderr, once, when the CPU cannot give the speed-up asked for."""
        clock = self.clock
        if self.warning is not None or clock.recent_wall_s < 1.0:
            return
        recent = clock.recent_speedup
        if recent < 0.8 * clock.speedup:
            self.warning = (
                f"sitl-mock: cannot keep up with speed-up {clock.speedup:g}: running at {recent:.0f}x"
            )
            print(self.warning, file=sys.stderr, flush=True)

    def _govern(self, v: Vehicle) -> None:
        """Feed the governor the vehicle's answered TIMESYNC round trips, less the injected delay and
        reordering holds.

        A round trip is timed on the wall clock, from the request leaving to the answer's datagram
        being read, and scaled by the speed-up: the time a request waited for its due step to be
        computed is the mock's own discretisation, not the ground station being behind."""
        trips = v.autopilot.round_trips
        if self.config.govern:
            delay = 2 * v.link.faults.delay_s  # injected latency is not a ground station behind
            for sent, answered in trips:
                injected = delay + v.link.reordered_s(sent)  # nor is a reordering link's hold
                left = v.timesync_wall.pop(sent, None)
                if left is None:  # answered from the delay queue, or an unknown request: sim time
                    self.governor.add(sent, max(sent, answered - injected))
                    continue
                trip_s = max(0.0, self._arrived_wall - left) * self.clock.speedup
                self.governor.add(sent, sent + max(0.0, trip_s - injected))
            if self.governor.speedup != self.clock.speedup:
                self.clock.set_speedup(self.governor.speedup)
        trips.clear()

    def _handle(self, v: Vehicle, msg: object, now: float) -> None:
        """One incoming message; a malformed one that still trips the autopilot is counted, not fatal."""
        try:
            replies = v.autopilot.handle(msg, now)  # type: ignore[arg-type]
        except Exception as exc:  # a real autopilot does not reboot on a bad packet either
            self.stats.handler_errors += 1
            self.last_handler_error = exc
            return
        if v.autopilot.round_trips:
            self._govern(v)
        if v.autopilot.signing_request is not None:  # installed at once, as ArduPilot does
            v.link.setup_signing(*v.autopilot.signing_request)
            v.autopilot.signing_request = None
        v.link.send(replies, now)

    def wait_until(self, predicate: Callable[[Fleet], bool], timeout_s: float) -> bool:
        """Block until ``predicate(fleet)`` holds after a loop iteration, or ``timeout_s`` wall seconds.

        The predicate runs under the loop's lock, so it sees a consistent state of every vehicle.
        False on timeout or when the loop has stopped.
        """
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while not predicate(self):
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set() or self._thread is None:
                    return False
                self._stepped.wait(remaining)
            return True

    # ------------------------------------------------------------------------ inspection/faults
    @property
    def sim_time(self) -> float:
        with self._lock:
            return self.clock.now_s

    @property
    def speedup(self) -> float:
        """The speed-up the clock runs at now: the requested one unless a ground station's round
        trips lowered it (the CPU may still deliver less: ``achieved_speedup``)."""
        with self._lock:
            return self.clock.speedup

    @property
    def achieved_speedup(self) -> float:
        """Simulated seconds per wall second since ``start()`` (frozen when the loop stops)."""
        with self._lock:
            return self.clock.achieved_speedup

    @property
    def recent_speedup(self) -> float:
        """Simulated seconds per wall second over the last two wall seconds or so."""
        with self._lock:
            return self.clock.recent_speedup

    def state(self, sysid: int) -> VehicleState:
        with self._lock:
            return self.vehicles[sysid].autopilot.state()

    def address(self, sysid: int) -> tuple[str, int]:
        """The vehicle's local socket address (the port a ``udpin``/``tcpin`` vehicle listens on)."""
        return self.vehicles[sysid].link.local_address

    def set_faults(self, sysid: int, faults: Faults) -> None:
        with self._lock:
            self.vehicles[sysid].link.faults = faults

    def cut_link(self, sysid: int, duration_s: float) -> None:
        """Nothing passes either way for ``duration_s`` simulated seconds from now."""
        with self._lock:
            self.vehicles[sysid].link.cut_until = self.clock.now_s + duration_s

    def kill(self, sysid: int) -> None:
        """The vehicle stops responding and sending, and its state freezes (a dead autopilot)."""
        with self._lock:
            self.vehicles[sysid].killed = True

    def force_low_battery(self, sysid: int, fraction: float = 0.05) -> None:
        with self._lock:
            self.vehicles[sysid].autopilot.force_low_battery(fraction)

    def call(self, sysid: int, fn: Callable[[Autopilot], object]) -> object:
        """Run ``fn`` on a vehicle's autopilot under the loop's lock (for tests that need more)."""
        with self._lock:
            return fn(self.vehicles[sysid].autopilot)


def fleet_from_mission(
    mission: Mission,
    count: int,
    config: FleetConfig,
    connect: str = DEFAULT_CONNECT,
    sysid_base: int = 1,
    home_spacing: float = 3.0,
    gas: GasConfig | None = None,
    gps_noise_m: float | None = None,
) -> Fleet:
    """Vehicles ``sysid_base..`` with homes spread around the launch point (or the area centre).

    The gas sensor and GPS error are the mission's [simulation] sensor and navigation models;
    ``gps_noise_m`` overrides the GPS error's standard deviation."""
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    if not home_spacing > 0:
        raise ValueError(f"home spacing must be above 0 m, got {home_spacing}")
    if not sysid_base >= 1 or sysid_base + count - 1 > 255:
        raise ValueError(f"system ids {sysid_base}..{sysid_base + count - 1} do not fit in 1..255")
    area = mission.area
    centre = mission.swarm.launch or ((area.x_min + area.x_max) / 2, (area.y_min + area.y_max) / 2)
    homes = spread_homes(centre, count, home_spacing)
    specs = []
    for i, (e, n) in enumerate(homes):
        lat, lon, alt = (float(v) for v in to_geodetic(mission.site.origin, e, n, 0.0))
        link = LinkSpec.parse(expand_template(connect, i))
        specs.append(VehicleSpec(sysid_base + i, link, GeoPoint(lat, lon, alt), (e, n)))
    sim = mission.simulation
    nav = sim.navigation if sim is not None else NavigationModel()
    copter = replace(
        config.autopilot.copter,
        max_speed=ARDUCOPTER_WP_SPD,
        gps_noise_m=nav.gps_error_m if gps_noise_m is None else gps_noise_m,
        gps_correlation_s=nav.gps_correlation_s,
        battery=sim.battery if sim is not None else config.autopilot.copter.battery,
    )
    ap = replace(config.autopilot, copter=copter, gas=gas or config.autopilot.gas)
    plume = gas_field(sim, field_rng(config.seed, 0), mission.area) if sim is not None else None
    return Fleet(specs, replace(config, autopilot=ap), plume, sim.sensor if sim is not None else None)
