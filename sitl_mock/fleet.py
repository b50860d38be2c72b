"""N mock vehicles in one process: one selector loop, one speed-up clock, an in-process API for tests.

One thread runs every vehicle so their simulated clocks stay identical and the per-vehicle cost is
a few function calls, not a thread switch. The API methods take the same lock as the loop, so a
test can inspect the true state or inject a fault at any moment without racing the physics.
"""

from __future__ import annotations

import math
import selectors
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
from sitl_mock.endpoint import Faults, Link, LinkSpec, SimClock
from sitl_mock.frame import HomeFrame
from sitl_mock.sensor import GasConfig, GasSensor

DEFAULT_CONNECT = "udpout:127.0.0.1:{14550+10*i}"


@dataclass(frozen=True)
class FleetConfig:
    """How a fleet runs; the per-vehicle autopilot settings are a template copied per vehicle."""

    speedup: float = 1.0
    max_wall_rate_hz: float = 50.0
    """Cap on each periodic message per vehicle in wall-clock terms (0: no cap); see docs."""
    seed: int = 0
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    max_lag_wall_s: float = 0.05
    """Most wall time one loop iteration may cover before the clock slips (SimClock): beyond it the
    simulation slows down instead of jumping ahead."""

    def __post_init__(self) -> None:
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speed-up must be a finite number above 0, got {self.speedup}")
        if not self.max_lag_wall_s > 0:
            raise ValueError(f"max_lag_wall_s must be above 0, got {self.max_lag_wall_s}")
        if self.max_wall_rate_hz < 0:
            raise ValueError(f"wall-clock rate cap must be at least 0 Hz, got {self.max_wall_rate_hz}")

    @property
    def max_step_s(self) -> float:
        return max(self.autopilot.physics_dt, self.max_lag_wall_s * self.speedup)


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
    handler_errors: int = 0
    """Messages whose handling raised; the message is dropped, the vehicle carries on."""


class Vehicle:
    """One autopilot and its link; ``killed`` vehicles neither step nor answer."""

    def __init__(self, spec: VehicleSpec, autopilot: Autopilot, link: Link) -> None:
        self.spec = spec
        self.autopilot = autopilot
        self.link = link
        self.killed = False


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
    ) -> None:
        if not specs:
            raise ValueError("a fleet needs at least one vehicle")
        self.config = config
        self.specs = specs
        self.plume = plume
        self.sensor_model = sensor_model or SensorModel()
        self.clock = SimClock(config.speedup, config.max_step_s)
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
                ap_cfg = replace(
                    config.autopilot, sysid=spec.sysid, min_stream_interval_s=floor, stream_phase=phase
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
        self.clock = SimClock(self.config.speedup, self.config.max_step_s)
        self.stats = LoopStats(started_wall=time.monotonic())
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
                self._stepped.notify_all()

    def _loop(self) -> None:
        dt_sim = self.config.autopilot.physics_dt
        timeout = min(0.02, max(0.0005, dt_sim / self.config.speedup))
        while not self._stop.is_set():
            start = time.monotonic()
            with self._lock:
                now = self.clock.advance()
                for v in self.vehicles.values():
                    if v.killed:
                        continue
                    for msg in v.link.release(now):
                        self._handle(v, msg, now)
                    v.link.send(v.autopilot.tick(now), now)
            self.stats.busy_s += time.monotonic() - start
            events = self._selector.select(timeout)
            start = time.monotonic()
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
            self.stats.busy_s += time.monotonic() - start

    def _handle(self, v: Vehicle, msg: object, now: float) -> None:
        """One incoming message; a malformed one that still trips the autopilot is counted, not fatal."""
        try:
            replies = v.autopilot.handle(msg, now)  # type: ignore[arg-type]
        except Exception as exc:  # a real autopilot does not reboot on a bad packet either
            self.stats.handler_errors += 1
            self.last_handler_error = exc
            return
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

    def force_low_battery(self, sysid: int, fraction: float = 0.15) -> None:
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
        max_speed=mission.swarm.speed,
        gps_noise_m=nav.gps_error_m if gps_noise_m is None else gps_noise_m,
        gps_correlation_s=nav.gps_correlation_s,
    )
    ap = replace(config.autopilot, copter=copter, gas=gas or config.autopilot.gas)
    plume = gas_field(sim, field_rng(config.seed, 0), mission.area) if sim is not None else None
    return Fleet(specs, replace(config, autopilot=ap), plume, sim.sensor if sim is not None else None)
