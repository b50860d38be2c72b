"""A point-mass copter stepped in fixed steps of simulated time: guidance goals, limits, battery.

Plain floats and ``math`` rather than numpy: one step is a handful of operations, and numpy's
per-call overhead would dominate when one process flies a hundred vehicles at speed-up 100.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from planner.world.battery import BatteryModel
from planner.world.noise import ou_start, ou_step

GRAVITY = 9.80665


ARDUCOPTER_WP_SPD = 10.0
"""ArduCopter 4.8's WP_SPD default, m/s (arducopter-on-the-wire.md; WPNAV_SPEED 1000 cm/s)."""


@dataclass(frozen=True)
class CopterConfig:
    """Physical limits of the model; the speeds are the initial values of the matching parameters."""

    max_speed: float = 1.0
    """Horizontal cruise speed, m/s (WP_SPD; the paper's 3600 m/h). A fleet from a mission starts
    at ArduCopter's WP_SPD, ``ARDUCOPTER_WP_SPD``: the ground station sets the search speed by
    DO_CHANGE_SPEED, and RTL flies home at WP_SPD again, as ArduCopter's does."""
    max_accel: float = 1.0
    """Horizontal acceleration limit, m/s^2."""
    climb_rate: float = 2.5
    """WP_SPD_UP, m/s."""
    descent_rate: float = 1.5
    """WP_SPD_DN, m/s: also LAND's descent rate above ``land_alt_low``."""
    land_speed: float = 0.5
    """LAND_SPD_MS, m/s: LAND's final descent rate."""
    land_alt_low: float = 10.0
    """LAND_ALT_LOW_M, m: below this LAND slows to ``land_speed``."""
    vertical_accel: float = 2.5
    """Vertical acceleration limit, m/s^2."""
    position_gain: float = 2.0
    """1/s: speed demand per metre of remaining error near a target (a P controller's tail)."""
    battery: BatteryModel = BatteryModel()
    """The pack and its current model (ArduCopter SITL's defaults: 3300 mAh, about 28 A hovering)."""
    gps_noise_m: float = 0.0
    """Standard deviation of the GPS error on each reported horizontal axis, m (vertical 1.5x)."""
    gps_correlation_s: float = 60.0
    """Correlation time of the GPS error, s: the error is the simulation's bounded random walk
    (planner/world/noise.py, as [simulation.navigation] in the in-process simulation)."""

    def __post_init__(self) -> None:
        for name in (
            "max_speed",
            "max_accel",
            "climb_rate",
            "descent_rate",
            "land_speed",
            "vertical_accel",
            "position_gain",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"CopterConfig.{name} must be above 0, got {getattr(self, name)}")
        if self.gps_noise_m < 0:
            raise ValueError(f"CopterConfig.gps_noise_m must be at least 0, got {self.gps_noise_m}")
        if not self.gps_correlation_s > 0:
            raise ValueError(f"CopterConfig.gps_correlation_s must be above 0, got {self.gps_correlation_s}")


class Goal(Enum):
    """What the guidance is doing; the autopilot's flight modes map onto these."""

    IDLE = "idle"
    POSITION = "position"
    VELOCITY = "velocity"
    LAND = "land"
    SINK = "sink"
    """Pilot modes with no RC input: throttle low, the copter sinks (as SITL does without RC)."""


def _approach_speed(distance: float, limit: float, accel: float, gain: float) -> float:
    """Speed demand that reaches a target without overshoot: cruise, braking curve, then a P tail."""
    return min(limit, math.sqrt(2.0 * accel * distance), gain * distance)


class Copter:
    """True state in the vehicle's own frame: metres east, north, up from its home."""

    __slots__ = (
        "_climb_a",
        "_drag_a",
        "aim",
        "capacity_mah",
        "config",
        "consumed_mah",
        "cruise_steps",
        "goal",
        "gps_error",
        "gps_time",
        "land_alt_low",
        "land_speed",
        "landed",
        "motors",
        "offset",
        "pos",
        "speed",
        "speed_dn",
        "speed_up",
        "target",
        "touchdowns",
        "vel",
    )

    def __init__(self, config: CopterConfig) -> None:
        self.config = config
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.target = [0.0, 0.0, 0.0]
        """Position goal (east, north, up) or velocity goal (ve, vn, vu), depending on ``goal``."""
        self.goal = Goal.IDLE
        self.landed = True
        self.motors = False
        self.speed = config.max_speed
        self.speed_up = config.climb_rate
        self.speed_dn = config.descent_rate
        self.land_speed = config.land_speed
        self.land_alt_low = config.land_alt_low
        pack = config.battery
        self.capacity_mah = pack.capacity_mah
        self.consumed_mah = pack.capacity_mah * (1.0 - pack.start_percent / 100.0)
        """Charge drawn from the pack since it was full, mAh (integrated from ``current_a``)."""
        self._drag_a = pack.forward_current_a / 100.0
        """Extra amps per (m/s)^2 of horizontal speed."""
        self._climb_a = pack.climb_current_a
        self.touchdowns = 0
        self.cruise_steps = 0
        """Steps left in a steady straight cruise, integrated by ``cruise`` without the controller."""
        self.gps_error: np.ndarray | None = None
        """GPS error now, unit standard deviation per axis (east, north, up); None before a fix."""
        self.gps_time = 0.0
        self.offset = [0.0, 0.0, 0.0]
        """The GPS error now, metres (east, north, up): the estimate is ``pos`` plus this."""
        self.aim = [0.0, 0.0, 0.0]
        """A position goal as the autopilot holds it, in its estimate's frame (``goto``)."""

    @property
    def estimate(self) -> tuple[float, float, float]:
        """Where the autopilot believes it is (the EKF's position): the truth plus the GPS error."""
        o = self.offset
        return self.pos[0] + o[0], self.pos[1] + o[1], self.pos[2] + o[2]

    # --- goals -------------------------------------------------------------------------------
    def goto(self, east: float, north: float, up: float) -> None:
        """Fly to a position of the estimate's frame, as ArduCopter's position controller does: the
        estimate converges on it and the true position is off by the GPS error."""
        self.cruise_steps = 0
        self.goal = Goal.POSITION
        self.aim = [east, north, up]
        o = self.offset
        self.target = [east - o[0], north - o[1], up - o[2]]

    def hold(self) -> None:
        """Hold where it believes it is now (BRAKE, end of a velocity target, mode changes in flight)."""
        self.goto(*self.estimate)

    def fly_velocity(self, ve: float, vn: float, vu: float) -> None:
        self.cruise_steps = 0
        self.goal = Goal.VELOCITY
        self.target = [ve, vn, vu]

    def land(self) -> None:
        self.cruise_steps = 0
        self.goal = Goal.LAND
        self.target = [self.pos[0], self.pos[1], 0.0]

    def sink(self) -> None:
        self.cruise_steps = 0
        self.goal = Goal.SINK
        self.target = [self.pos[0], self.pos[1], 0.0]

    def set_speeds(
        self, horizontal: float | None = None, up: float | None = None, down: float | None = None
    ) -> None:
        """WP_SPD / WP_SPD_UP / WP_SPD_DN or DO_CHANGE_SPEED: takes effect on the next step."""
        self.cruise_steps = 0
        if horizontal is not None:
            self.speed = horizontal
        if up is not None:
            self.speed_up = up
        if down is not None:
            self.speed_dn = down

    def horizontal_distance_to(self, east: float, north: float) -> float:
        """From the estimate (what the autopilot judges its arrival by), metres."""
        e, n, _ = self.estimate
        return math.hypot(east - e, north - n)

    # --- physics -----------------------------------------------------------------------------
    def step(self, dt: float) -> bool:
        """Advance by ``dt`` simulated seconds; True on the step that touches down."""
        cfg = self.config
        if not self.motors:
            self._drain(dt)
            if self.landed:
                self.vel = [0.0, 0.0, 0.0]
                return False
            self.vel[2] -= GRAVITY * dt  # motors off in the air: it falls
            return self._integrate(dt)
        if self.landed:
            staying = (
                self.goal in (Goal.IDLE, Goal.LAND, Goal.SINK)
                or (self.goal == Goal.POSITION and self.target[2] <= self.pos[2])
                or (self.goal == Goal.VELOCITY and self.target[2] <= 0)
            )
            if staying:
                self._drain(dt)  # armed on the ground: motors at idle
                return False
            self.landed = False
        self._drain(dt)
        ve_des, vn_des, vu_des = self._demand()
        a = cfg.max_accel * dt
        dve, dvn = ve_des - self.vel[0], vn_des - self.vel[1]
        dh = math.hypot(dve, dvn)
        if dh > a:
            dve, dvn = dve * a / dh, dvn * a / dh
        self.vel[0] += dve
        self.vel[1] += dvn
        av = cfg.vertical_accel * dt
        self.vel[2] += max(-av, min(av, vu_des - self.vel[2]))
        touchdown = self._integrate(dt)
        if self.goal == Goal.POSITION and not touchdown:
            self._enter_cruise(dt)
        return touchdown

    def _enter_cruise(self, dt: float) -> None:
        """At cruise speed on a straight line, level, and far from the target: coast exactly.
        Settled on the target (within 0.1 mm, at rest): hold it exactly.

        The controller would keep commanding the same velocity until the braking curve starts, so
        those steps are pure integration. The decision depends on the state alone, never on how
        many steps the caller asks for at once, so results do not depend on wall-clock ticks.
        """
        cfg, p, v, t = self.config, self.pos, self.vel, self.target
        if (
            abs(t[0] - p[0]) < 1e-4
            and abs(t[1] - p[1]) < 1e-4
            and abs(t[2] - p[2]) < 1e-4
            and abs(v[0]) < 1e-4
            and abs(v[1]) < 1e-4
            and abs(v[2]) < 1e-4
        ):
            # settled on the target: hold it exactly until the goal changes
            p[0], p[1], p[2] = t
            v[0] = v[1] = v[2] = 0.0
            self.cruise_steps = 1 << 62
            return
        speed = self.speed
        if abs(math.hypot(v[0], v[1]) - speed) > 1e-9 or abs(v[2]) > 1e-3 or abs(t[2] - p[2]) > 1e-3:
            return
        de, dn = t[0] - p[0], t[1] - p[1]
        dist = math.hypot(de, dn)
        if dist <= 0 or abs(v[0] * dn - v[1] * de) > 1e-9 * dist * speed:
            return
        brake = max(speed * speed / (2.0 * cfg.max_accel), speed / cfg.position_gain)
        steps = math.floor((dist - brake) / (speed * dt)) - 1
        if steps >= 1:
            v[0], v[1], v[2] = de * speed / dist, dn * speed / dist, 0.0
            p[2] = t[2]
            self.cruise_steps = steps

    def cruise(self, dt: float, n: int) -> None:
        """``n`` cruise steps: the same arithmetic as ``n`` calls of ``step``'s integration."""
        p = self.pos
        de, dn = self.vel[0] * dt, self.vel[1] * dt
        drain, cap = self.current_a * dt / 3.6, self.capacity_mah
        e, north, used = p[0], p[1], self.consumed_mah
        for _ in range(n):
            e += de
            north += dn
            used = min(cap, used + drain)
        p[0], p[1], self.consumed_mah = e, north, used
        self.cruise_steps -= n

    def _demand(self) -> tuple[float, float, float]:
        cfg = self.config
        goal, t, p = self.goal, self.target, self.pos
        if goal == Goal.VELOCITY:
            ve, vn = t[0], t[1]
            h = math.hypot(ve, vn)
            if h > self.speed:
                ve, vn = ve * self.speed / h, vn * self.speed / h
            return ve, vn, max(-self.speed_dn, min(self.speed_up, t[2]))
        de, dn = t[0] - p[0], t[1] - p[1]
        dist = math.hypot(de, dn)
        if dist > 1e-9:
            s = _approach_speed(dist, self.speed, cfg.max_accel, cfg.position_gain) / dist
            ve, vn = de * s, dn * s
        else:
            ve = vn = 0.0
        if goal == Goal.LAND:
            return ve, vn, -(self.speed_dn if p[2] > self.land_alt_low else self.land_speed)
        if goal == Goal.SINK:
            return ve, vn, -cfg.climb_rate
        du = t[2] - p[2]
        limit = self.speed_up if du > 0 else self.speed_dn
        vu = math.copysign(_approach_speed(abs(du), limit, cfg.vertical_accel, cfg.position_gain), du)
        return ve, vn, vu

    def _integrate(self, dt: float) -> bool:
        p, v = self.pos, self.vel
        p[0] += v[0] * dt
        p[1] += v[1] * dt
        p[2] += v[2] * dt
        if p[2] <= 0.0 and not self.landed:
            p[2] = 0.0
            self.vel = [0.0, 0.0, 0.0]
            self.landed = True
            self.touchdowns += 1
            return True
        return False

    def _drain(self, dt: float) -> None:
        """One step's charge at the current drawn now (the same arithmetic as ``cruise``)."""
        self.consumed_mah = min(self.capacity_mah, self.consumed_mah + self.current_a * dt / 3.6)

    def idle_on_ground(self, dt: float, n: int = 1) -> None:
        """``n`` steps parked: armed with motors at idle, or disarmed (the electronics' trickle)."""
        if self.landed:
            drain, cap, used = self.current_a * dt / 3.6, self.capacity_mah, self.consumed_mah
            for _ in range(n):
                used = min(cap, used + drain)
            self.consumed_mah = used

    # --- what the sensors report -------------------------------------------------------------
    @property
    def battery(self) -> float:
        """State of charge, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @battery.setter
    def battery(self, fraction: float) -> None:
        self.consumed_mah = self.capacity_mah * (1.0 - min(1.0, max(0.0, fraction)))

    @property
    def voltage(self) -> float:
        """The pack's voltage as the autopilot measures it: resting voltage minus the sag under load."""
        return self.config.battery.voltage(self.battery, self.current_a)

    @property
    def current_a(self) -> float:
        """Battery current now, A: hover, plus drag growing with the horizontal speed squared and a
        term with the climb rate; idle currents on the ground (armed, or disarmed)."""
        pack = self.config.battery
        if not self.motors:
            return pack.idle_current_a
        if self.landed:
            return pack.armed_current_a
        v = self.vel
        drag = self._drag_a * (v[0] * v[0] + v[1] * v[1])
        return pack.hover_current_a + drag + self._climb_a * max(0.0, v[2])

    def gps_offset(self, rng: np.random.Generator | None, now_s: float = 0.0) -> tuple[float, float, float]:
        """Error added to a position reported at ``now_s``; zero (and no draw) when GPS noise is off.

        The error wanders as an Ornstein-Uhlenbeck process stepped exactly from the previous report,
        so reports at the same time agree and the statistics do not depend on the report rate.
        """
        cfg = self.config
        sigma = cfg.gps_noise_m
        if sigma <= 0 or rng is None:
            return 0.0, 0.0, 0.0
        if self.gps_error is None:
            self.gps_error = ou_start((3,), 1.0, rng)
        elif now_s > self.gps_time:
            self.gps_error = ou_step(self.gps_error, now_s - self.gps_time, 1.0, cfg.gps_correlation_s, rng)
        self.gps_time = max(self.gps_time, now_s)
        e, n, u = self.gps_error
        offset = [float(e) * sigma, float(n) * sigma, float(u) * sigma * 1.5]
        if offset != self.offset:
            self.offset = offset
            if self.goal == Goal.POSITION:  # the controller holds the estimate on its goal
                self.goto(*self.aim)
        return offset[0], offset[1], offset[2]
