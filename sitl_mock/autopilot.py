"""ArduCopter 4.x as a ground station sees it, as a sans-I/O state machine.

``handle(msg, now_s)`` takes one decoded pymavlink message and returns the messages the vehicle
answers with; ``tick(now_s)`` advances the copter model to ``now_s`` in fixed physics steps and
returns what is due (heartbeat, requested streams, gas readings, status texts). Time is simulated
seconds since boot and comes only from the caller, so every behaviour here is testable message by
message without sockets or clocks. The endpoint packs the returned messages with the vehicle's
system id. docs/sitl_mock.md lists where this deviates from the real autopilot.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_mock.dynamics import Copter, CopterConfig, Goal
from sitl_mock.frame import HomeFrame
from sitl_mock.sensor import GasConfig, GasEncoder, GasSensor, NamedValueFloatEncoder

Message = mavlink2.MAVLink_message

FORCE_MAGIC = 21196
"""param2 of COMPONENT_ARM_DISARM that skips the checks, as in ArduPilot."""
VERSION = (4, 6, 0)
CAPABILITIES = 0xFBEF
MAX_SPEED = 20.0
"""Largest speed DO_CHANGE_SPEED, DO_REPOSITION or a speed parameter accepts, m/s."""
POSITION_TARGET_TYPEMASK = 65016
"""What ArduCopter puts in POSITION_TARGET_GLOBAL_INT: position valid, everything else ignored."""


class Mode(IntEnum):
    """ArduCopter's custom_mode numbers for the modes this mock flies."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    POSHOLD = 16
    BRAKE = 17


GUIDED_FLAG_MODES = {Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.POSHOLD, Mode.BRAKE}
"""Modes in which ArduCopter sets MAV_MODE_FLAG_GUIDED_ENABLED (position controller active)."""
GPS_MODES = {Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.POSHOLD, Mode.BRAKE}
SINKING_MODES = {Mode.STABILIZE, Mode.ALT_HOLD, Mode.LOITER, Mode.POSHOLD}
"""Pilot modes: with no RC input the throttle sits low and the copter sinks, as in SITL."""


@dataclass(frozen=True)
class AutopilotConfig:
    """Everything about one vehicle that is fixed at boot."""

    sysid: int = 1
    compid: int = 1
    boot_s: float = 0.1
    """Until then ("ArduPilot Ready") the vehicle sends nothing at all and ignores what it receives,
    so the first heartbeat a ground station hears is already STANDBY, as from ArduCopter SITL
    streaming over UDP from its start."""
    position_estimate_s: float = 3.0
    """When the EKF has a position and home is set; arming fails before (about 40 s on real SITL)."""
    physics_dt: float = 0.1
    """Fixed physics step, simulated seconds."""
    min_stream_interval_s: float = 0.0
    """Floor on every periodic message's interval, simulated seconds: the endpoint's wall-rate cap."""
    stream_phase: float = 0.0
    """Where in each interval this vehicle's periodic messages fall, a fraction in [0, 1): a fleet
    spreads its vehicles so they do not all send in the same loop iteration."""
    timesync_period_s: float = 5.0
    """TIMESYNC requests (ArduPilot: every 10 s); the answers feed the fleet's speed-up governor.
    Every 5 s: a 50-vehicle fleet still gets ten round trips a simulated second, while the requests
    and answers cost an eighth of the frames they cost at 1 s (each is logged twice)."""
    timesync_memory: int = 8
    """How many of its latest TIMESYNC requests a vehicle remembers: only answers to those count."""
    copter: CopterConfig = field(default_factory=CopterConfig)
    gas: GasConfig = field(default_factory=GasConfig)
    rtl_alt_m: float = 15.0
    wp_radius_m: float = 2.0
    disarm_delay_s: int = 10
    land_disarm_s: float = 2.0
    """Touchdown to disarm in LAND and RTL."""
    guided_timeout_s: float = 3.0
    battery_low_volt: float = 10.5
    """BATT_LOW_VOLT, ArduCopter's default: a 3S pack under a hover's load is there at about 11 %."""
    battery_fs_action: int = 0
    """BATT_FS_LOW_ACT: 0 warn only (ArduPilot's default), 1 LAND, 2 RTL."""

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"system id must be 1..255, got {self.sysid}")
        if self.physics_dt <= 0 or self.physics_dt > 1:
            raise ValueError(f"physics step must be in (0, 1] s, got {self.physics_dt}")
        if self.boot_s < 0 or self.position_estimate_s < self.boot_s:
            raise ValueError("need 0 <= boot_s <= position_estimate_s")
        if not 0.0 <= self.stream_phase < 1.0:
            raise ValueError(f"stream phase must be in [0, 1), got {self.stream_phase}")
        if self.battery_fs_action not in (0, 1, 2):
            raise ValueError(f"battery failsafe action must be 0, 1 or 2, got {self.battery_fs_action}")


class ParamType(IntEnum):
    INT8 = mavlink2.MAV_PARAM_TYPE_INT8
    INT16 = mavlink2.MAV_PARAM_TYPE_INT16
    INT32 = mavlink2.MAV_PARAM_TYPE_INT32
    REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32


@dataclass
class Param:
    value: float
    type: ParamType
    minimum: float = -math.inf
    """PARAM_SET below this is refused with PARAM_ERROR VALUE_OUT_OF_RANGE."""
    maximum: float = math.inf
    read_only: bool = False


# Stream groups of REQUEST_DATA_STREAM, as ArduPilot assigns its messages to them.
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: (1, 24, 87),
    mavlink2.MAV_DATA_STREAM_POSITION: (33, 32),
    mavlink2.MAV_DATA_STREAM_EXTRA1: (30,),
    mavlink2.MAV_DATA_STREAM_EXTRA2: (74,),
    mavlink2.MAV_DATA_STREAM_EXTRA3: (2, 147, 193),
}
GAS_MSG_ID = mavlink2.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT


@dataclass(frozen=True)
class VehicleState:
    """The true state a test inspects (not what the vehicle reports)."""

    sysid: int
    time_s: float
    east: float
    """Mission frame, metres from the site origin."""
    north: float
    up: float
    """Metres above home."""
    latitude: float
    longitude: float
    altitude: float
    mode: int
    armed: bool
    landed: bool
    battery: float
    """Remaining fraction, 0..1."""
    system_status: int
    home_east: float
    home_north: float


class Autopilot:
    """One vehicle's protocol and flight logic; see the module docstring for the contract."""

    def __init__(
        self,
        config: AutopilotConfig,
        home: HomeFrame,
        home_enu: tuple[float, float],
        sensor: GasSensor,
        rng: np.random.Generator,
        unix_epoch_s: float = 0.0,
        gas_encoder: GasEncoder | None = None,
    ) -> None:
        self.config = config
        self.home = home
        self.home_enu = home_enu
        self.sensor = sensor
        self.rng = rng
        self.unix_epoch_s = unix_epoch_s
        self.gas_encoder = gas_encoder or NamedValueFloatEncoder(config.gas.name)
        self.copter = Copter(config.copter)
        self.mode = Mode.STABILIZE
        self.armed = False
        self.signing_request: tuple[bytes, int] | None = None
        """A SETUP_SIGNING accepted (key, initial timestamp), until the fleet installs it on the link."""
        self.time_s = 0.0
        """Simulated time of the last physics step (a multiple of ``physics_dt``)."""
        self.clock_s = 0.0
        """The vehicle's clock: the latest time it was ticked or handed a message, at or after
        ``time_s`` (less than a physics step after it). Every time stamp sent is this clock, so a
        message ticked at its due time carries its due time."""
        self.round_trips: list[tuple[float, float]] = []
        """(sent, answered) simulated times of TIMESYNC requests a ground station answered, for the
        fleet's governor to take."""
        self._timesync_sent: deque[int] = deque(maxlen=max(1, config.timesync_memory))
        self.last_timesync_s: float | None = None
        """ts1 of the latest TIMESYNC request sent, in seconds (``round_trips`` uses the same value)."""
        self._steps = 0
        self.params = self._make_params()
        self._outbox: list[Message] = []
        self._booted = False
        self._ekf_ready = False
        self._ground_since: float | None = None
        self._touched_down_at: float | None = None
        self._velocity_since = 0.0
        self._rtl_phase = ""
        self._rtl_alt = 0.0
        self._heading = 0.0
        self._battery_failsafe = False
        self._intervals: dict[int, float] = {}
        self._due: dict[int, float] = {}
        self._next_heartbeat = 0.0
        self._next_timesync = 0.0
        self._next_gas = 0.0
        self._next_event = 0.0
        """Earliest due time of any periodic message; 0 forces a full check on the next tick."""
        self._builders: dict[int, Callable[[], Message | None]] = {
            1: self._sys_status,
            2: self._system_time,
            24: self._gps_raw_int,
            30: self._attitude,
            32: self._local_position_ned,
            33: self._global_position_int,
            74: self._vfr_hud,
            87: self._position_target_global_int,
            147: self._battery_status,
            148: self._autopilot_version,
            193: self._ekf_status_report,
            242: self._home_position,
            49: self._gps_global_origin,
            245: self._extended_sys_state,
        }
        self._streamable = {1, 2, 24, 30, 32, 33, 49, 74, 87, 147, 148, 193, 242, 245, GAS_MSG_ID}

    # ----------------------------------------------------------------------------------- params
    def _make_params(self) -> dict[str, Param]:
        c, cc = self.config, self.config.copter
        i8, i16, i32, f = ParamType.INT8, ParamType.INT16, ParamType.INT32, ParamType.REAL32
        table = {
            "MAV_SYSID": Param(c.sysid, i16, 1, read_only=True),
            "MAV_GCS_SYSID": Param(255, i16, 1),
            "WP_SPD": Param(cc.max_speed, f, 0.01, MAX_SPEED),
            "WP_SPD_UP": Param(cc.climb_rate, f, 0.01, MAX_SPEED),
            "WP_SPD_DN": Param(cc.descent_rate, f, 0.01, MAX_SPEED),
            "WP_RADIUS_M": Param(c.wp_radius_m, f, 0.05),
            "LAND_SPD_MS": Param(cc.land_speed, f, 0.01, MAX_SPEED),
            "LAND_ALT_LOW_M": Param(cc.land_alt_low, f, 0),
            "RTL_ALT_M": Param(c.rtl_alt_m, f, 0),
            "DISARM_DELAY": Param(c.disarm_delay_s, i8, 0, 127),
            "GUID_TIMEOUT": Param(c.guided_timeout_s, f, 0.1),
            "ARMING_SKIPCHK": Param(0, i32),
            "FS_GCS_ENABLE": Param(0, i8),
            "FS_THR_ENABLE": Param(1, i8),
            "FENCE_ENABLE": Param(0, i8),
            "BATT_CAPACITY": Param(round(cc.battery.capacity_mah), i32, 0),
            "BATT_LOW_VOLT": Param(c.battery_low_volt, f, 0),
            "BATT_FS_LOW_ACT": Param(c.battery_fs_action, i8, 0),
            "GAS_RATE_HZ": Param(c.gas.rate_hz, f, 0, 1000),
            "GAS_LAG_S": Param(c.gas.lag_s, f, 0),
        }
        return table

    def param(self, name: str) -> float:
        return self.params[name].value

    def _param_value(self, name: str) -> Message:
        names = list(self.params)
        p = self.params[name]
        return mavlink2.MAVLink_param_value_message(
            name.encode("ascii"), float(p.value), int(p.type), len(names), names.index(name)
        )

    def _apply_param(self, name: str) -> None:
        """Parameters that change behaviour take effect at once."""
        v = self.params[name].value
        if name == "WP_SPD":
            self.copter.set_speeds(horizontal=v)
        elif name == "WP_SPD_UP":
            self.copter.set_speeds(up=v)
        elif name == "WP_SPD_DN":
            self.copter.set_speeds(down=v)
        elif name == "LAND_SPD_MS":
            self.copter.land_speed = v
        elif name == "LAND_ALT_LOW_M":
            self.copter.land_alt_low = v
        elif name == "GAS_RATE_HZ":
            self._next_gas = 0.0
            self._next_event = 0.0

    # ------------------------------------------------------------------------------- interface
    def handle(self, msg: Message, now_s: float) -> list[Message]:
        """React to one message from a ground station at simulated time ``now_s``."""
        self.clock_s = max(self.clock_s, now_s)
        self._advance(now_s)
        if not self._booted:
            return []
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.config.sysid):
            return self._drain()
        handler = _HANDLERS.get(msg.get_type())
        out = handler(self, msg) if handler else []
        # the direct reply (COMMAND_ACK, PARAM_VALUE) first; texts and requested messages follow, as
        # ArduPilot queues those for its next send slot
        return out + self._drain()

    def tick(self, now_s: float) -> list[Message]:
        """Advance to ``now_s`` and return every periodic message that has come due.

        Each message due is sent once, stamped ``now_s``: a caller that ticks at every
        ``next_due`` (as the fleet does) gets every message with its own due time; a late tick
        sends what is due once, not a burst. Before boot nothing is sent."""
        self.clock_s = max(self.clock_s, now_s)
        self._advance(now_s)
        now = self.clock_s
        if not self._booted:
            return []
        if now < self._next_event - 1e-6 and not self._outbox:
            return []  # the common case in a big fleet: nothing due on this step
        out = self._drain()
        phase = self.config.stream_phase
        if now >= self._next_heartbeat - 1e-6:
            out.append(self._heartbeat())
            self._next_heartbeat = _next(self._capped(1.0), phase, now)
        if now >= self._next_timesync - 1e-6:
            ts1 = round(now * 1e9)
            self._timesync_sent.append(ts1)
            self.last_timesync_s = ts1 * 1e-9
            out.append(mavlink2.MAVLink_timesync_message(0, ts1))
            self._next_timesync = _next(self._capped(self.config.timesync_period_s), phase, now)
        for msg_id, due in self._due.items():
            if now >= due - 1e-6:
                m = self._builders[msg_id]()
                if m is not None:
                    out.append(m)
                self._due[msg_id] = _next(self._capped(self._intervals[msg_id]), phase, now)
        rate = self.params["GAS_RATE_HZ"].value
        gas_on = rate > 0
        if gas_on and now >= self._next_gas - 1e-6:
            out.append(self._gas())
            self._next_gas = _next(self._capped(1.0 / rate), phase, now)
        self._next_event = min(
            self._next_heartbeat,
            self._next_timesync,
            self._next_gas if gas_on else math.inf,
            *self._due.values(),
        )
        return out

    @property
    def next_due(self) -> float:
        """Earliest simulated time a periodic message is due (infinite before boot: booting is a
        physics event, seen by the next tick; 0 when a stream changed and any tick recomputes it)."""
        return self._next_event if self._booted else math.inf

    def _capped(self, interval: float) -> float:
        return max(interval, self.config.min_stream_interval_s)

    def state(self) -> VehicleState:
        e, n, u = self.copter.pos
        lat, lon, alt = self.home.to_geodetic(e, n, u)
        return VehicleState(
            sysid=self.config.sysid,
            time_s=self.time_s,
            east=self.home_enu[0] + e,
            north=self.home_enu[1] + n,
            up=u,
            latitude=lat,
            longitude=lon,
            altitude=alt,
            mode=int(self.mode),
            armed=self.armed,
            landed=self.copter.landed,
            battery=self.copter.battery,
            system_status=self._system_status(),
            home_east=self.home_enu[0],
            home_north=self.home_enu[1],
        )

    def force_low_battery(self, fraction: float = 0.05) -> None:
        """Fault injection: the battery is suddenly at ``fraction`` of its charge (the default is
        below BATT_LOW_VOLT even at rest, so the failsafe follows on the next step)."""
        self.copter.battery = min(self.copter.battery, max(0.0, fraction))

    @property
    def battery_remaining(self) -> int:
        """battery_remaining as ArduPilot reports it: the charge left of BATT_CAPACITY, percent,
        truncated to an integer; -1 for a capacity of 10 mAh or less (unknown)."""
        capacity = self.param("BATT_CAPACITY")
        if capacity <= 10:
            return -1
        left = 100.0 * (capacity - self.copter.consumed_mah) / capacity
        return int(min(100.0, max(0.0, left)))

    @property
    def ekf_ready(self) -> bool:
        return self._ekf_ready

    # ---------------------------------------------------------------------------------- physics
    def _advance(self, now_s: float) -> None:
        dt = self.config.physics_dt
        target = max(self._steps, math.floor((now_s + 1e-9) / dt) - 1)
        while (target + 1) * dt <= now_s + 1e-9:  # the exact grid test, at most a step or two
            target += 1
        c = self.copter
        while self._steps < target:
            n = target - self._steps
            if c.cruise_steps > 0 and c.motors:
                n = min(n, c.cruise_steps)
                c.cruise(dt, n)  # steady straight flight or hover: integration only, same arithmetic
                if self.mode == Mode.RTL:
                    self._rtl_step()
            elif c.landed and (not c.motors or c.goal in (Goal.IDLE, Goal.LAND, Goal.SINK)):
                c.idle_on_ground(dt, n)  # parked: nothing moves
            else:
                n = 1
                self._step(dt)
            self._steps += n
            self.time_s = self._steps * dt
        self._events()

    def _step(self, dt: float) -> None:
        c = self.copter
        before = c.pos[0], c.pos[1]
        touchdown = c.step(dt)
        de, dn = c.pos[0] - before[0], c.pos[1] - before[1]
        if de * de + dn * dn > 1e-8:
            self._heading = math.atan2(de, dn)
        if touchdown:
            self._touchdown()
        elif self.mode == Mode.RTL:
            self._rtl_step()

    def _events(self) -> None:
        """Things that happen at a time rather than on a message: boot, EKF, disarm, failsafe."""
        now, cfg = self.time_s, self.config
        if not self._booted and now >= cfg.boot_s:
            self._booted = True
            self._next_event = 0.0
            rate = self.params["GAS_RATE_HZ"].value
            if rate > 0:  # the first reading on its grid, like every later one
                self._next_gas = _first(self._capped(1.0 / rate), cfg.stream_phase, now)
            major, minor, patch = VERSION
            self._text(mavlink2.MAV_SEVERITY_INFO, f"ArduCopter V{major}.{minor}.{patch} (sitl_mock)")
            self._text(mavlink2.MAV_SEVERITY_INFO, "ArduPilot Ready")
        if not self._ekf_ready and now >= cfg.position_estimate_s:
            self._ekf_ready = True
            self._text(mavlink2.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")
            self._outbox += [self._home_position(), self._gps_global_origin()]
        c = self.copter
        if self.armed and c.landed:
            if self._ground_since is None:
                self._ground_since = now
            in_landing = self.mode in (Mode.LAND, Mode.RTL) and self._touched_down_at is not None
            delay = cfg.land_disarm_s if in_landing else self.param("DISARM_DELAY")
            if delay > 0 and now - self._ground_since >= delay - 1e-9:
                self._disarm()
                if in_landing:
                    self._text(mavlink2.MAV_SEVERITY_INFO, "Disarming motors")
        elif not c.landed:
            self._ground_since = None
        if c.goal == Goal.VELOCITY and now - self._velocity_since > self.param("GUID_TIMEOUT"):
            c.fly_velocity(0.0, 0.0, 0.0)
        if self.armed and c.battery <= 0.0:
            self._text(mavlink2.MAV_SEVERITY_EMERGENCY, "Battery 1 exhausted: motors stopped")
            self._disarm()  # in the air it falls
        if not self._battery_failsafe and c.voltage < self.param("BATT_LOW_VOLT"):
            self._battery_failsafe = True
            self._text(
                mavlink2.MAV_SEVERITY_CRITICAL,
                f"Battery 1 is low {c.voltage:.2f}V used {c.consumed_mah:.0f} mAh",
            )
            action = int(self.param("BATT_FS_LOW_ACT"))
            if self.armed and not c.landed and action in (1, 2):
                self._set_mode(Mode.LAND if action == 1 else Mode.RTL)

    def _touchdown(self) -> None:
        self._touched_down_at = self.time_s
        self._ground_since = self.time_s
        self._rtl_phase = ""
        if self.mode in (Mode.LAND, Mode.RTL):
            self._text(mavlink2.MAV_SEVERITY_INFO, "SIM Hit ground at 0.50 m/s")
        self.copter.goal = Goal.IDLE

    def _rtl_step(self) -> None:
        c = self.copter
        if self._rtl_phase == "climb" and c.estimate[2] >= self._rtl_alt - 0.1:
            self._rtl_phase = "return"
            c.goto(0.0, 0.0, self._rtl_alt)
        elif (
            self._rtl_phase == "return"
            and c.horizontal_distance_to(0.0, 0.0) < 0.2
            and math.hypot(c.vel[0], c.vel[1]) < 0.2
        ):
            self._rtl_phase = "land"
            c.land()
            c.target = [0.0 - c.offset[0], 0.0 - c.offset[1], 0.0]  # down onto home, as it believes

    # ------------------------------------------------------------------------------ vehicle ops
    def _system_status(self) -> int:
        if not self._booted:
            return mavlink2.MAV_STATE_BOOT
        if self._battery_failsafe:
            return mavlink2.MAV_STATE_CRITICAL
        return mavlink2.MAV_STATE_STANDBY if self.copter.landed else mavlink2.MAV_STATE_ACTIVE

    def _text(self, severity: int, text: str) -> None:
        self._outbox.append(mavlink2.MAVLink_statustext_message(severity, text[:50].encode("ascii")))

    def _drain(self) -> list[Message]:
        out, self._outbox = self._outbox, []
        return out

    def _disarm(self) -> None:
        self.copter.cruise_steps = 0
        self.armed = False
        self.copter.motors = False
        self.copter.goal = Goal.IDLE
        self._ground_since = None
        self._touched_down_at = None

    def _arm(self, force: bool) -> tuple[int, str | None]:
        if self.armed:
            return mavlink2.MAV_RESULT_ACCEPTED, None
        if not force:
            if not self._ekf_ready:
                return mavlink2.MAV_RESULT_FAILED, "PreArm: Need Position Estimate"
            if self.mode in (Mode.RTL, Mode.LAND):
                return mavlink2.MAV_RESULT_FAILED, "Arm: Mode not armable"
            if self.mode == Mode.AUTO:
                return mavlink2.MAV_RESULT_FAILED, "Arm: Mission not loaded"
            if self._battery_failsafe:
                return mavlink2.MAV_RESULT_FAILED, "PreArm: Battery 1 low voltage failsafe"
        self.armed = True
        self.copter.motors = True
        self.copter.goal = Goal.IDLE
        self._ground_since = self.time_s if self.copter.landed else None
        self._touched_down_at = None
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _set_mode(self, mode: int) -> bool:
        """ArduCopter's set_mode: False when the mode is unknown or cannot be entered now."""
        try:
            new = Mode(mode)
        except ValueError:
            return False
        if new == self.mode:
            return True  # as ArduCopter: no re-entry, so a repeated GUIDED keeps the current target
        if new == Mode.AUTO and self.armed:
            return False
        if new in GPS_MODES and self.armed and not self._ekf_ready:
            return False
        if new == Mode.RTL and not self._ekf_ready:
            return False
        self.mode = new
        c = self.copter
        self._rtl_phase = ""
        if not self.armed or c.landed:
            if new not in (Mode.GUIDED,) and self.armed:
                c.goal = Goal.IDLE
            return True
        if new in (Mode.GUIDED, Mode.BRAKE, Mode.AUTO):
            c.hold()
        elif new == Mode.LAND:
            c.land()
        elif new == Mode.RTL:  # ArduCopter's RTL flies at WP_SPD, whatever DO_CHANGE_SPEED set
            c.set_speeds(horizontal=self.param("WP_SPD"))
            e, n, u = c.estimate
            self._rtl_alt = max(u, self.param("RTL_ALT_M"))
            self._rtl_phase = "climb"
            c.goto(e, n, self._rtl_alt)
        elif new in SINKING_MODES:
            c.sink()
        return True

    def _takeoff(self, alt: float) -> int:
        c = self.copter
        if not (self.armed and self.mode == Mode.GUIDED and c.landed) or not alt > 0:
            return mavlink2.MAV_RESULT_FAILED
        e, n, _ = c.estimate
        c.goto(e, n, alt)
        return mavlink2.MAV_RESULT_ACCEPTED

    def _guided_ok(self) -> bool:
        """Targets move the vehicle only armed, flying, in GUIDED; otherwise they are dropped."""
        return self.mode == Mode.GUIDED and self.armed and not self.copter.landed

    def _global_to_local(self, frame: int, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """A global target to (east, north, up) from home; terrain is flat at home's altitude."""
        e, n, u = self.home.to_local(lat, lon, alt)
        if frame in (
            mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT,
            mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        ):
            u = alt
        return e, n, u

    # ------------------------------------------------------------------------------ messages in
    def _on_setup_signing(self, msg: Message) -> list[Message]:
        """ArduPilot's handle_setup_signing (GCS_Signing.cpp): refused while armed, with a text;
        otherwise the key and timestamp are taken, for the link to install (``signing_request``).
        The frame has already passed the link's signature check, as every frame does."""
        if self.armed:
            self._text(mavlink2.MAV_SEVERITY_ERROR, "ERROR: Won't setup signing when armed")
        else:
            self.signing_request = (bytes(msg.secret_key), int(msg.initial_timestamp))
        return []

    def _on_heartbeat(self, msg: Message) -> list[Message]:
        return []

    def _on_set_mode(self, msg: Message) -> list[Message]:
        if msg.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._set_mode(msg.custom_mode)
        return []

    def _on_command_long(self, msg: Message) -> list[Message]:
        if msg.target_component not in (0, self.config.compid):
            return []
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        result = self._command(msg.command, p, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, is_int=False)
        return [self._ack(msg, result)]

    def _on_command_int(self, msg: Message) -> list[Message]:
        if msg.target_component not in (0, self.config.compid):
            return []
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        return [self._ack(msg, self._command(msg.command, p, frame=msg.frame, is_int=True))]

    def _ack(self, msg: Message, result: int) -> Message:
        return mavlink2.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _command(self, command: int, p: tuple[float, ...], frame: int, is_int: bool) -> int:
        R = mavlink2
        if command == R.MAV_CMD_COMPONENT_ARM_DISARM:
            force = _i(p[1]) == FORCE_MAGIC
            if p[0] == 1:
                result, why = self._arm(force)
                if why:
                    self._text(R.MAV_SEVERITY_CRITICAL, why)
                return result
            if p[0] == 0:
                if self.armed and not self.copter.landed and not force:
                    return R.MAV_RESULT_FAILED
                self._disarm()
                return R.MAV_RESULT_ACCEPTED
            return R.MAV_RESULT_FAILED
        if command == R.MAV_CMD_DO_SET_MODE:
            if not _i(p[0]) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return R.MAV_RESULT_FAILED
            return R.MAV_RESULT_ACCEPTED if self._set_mode(_i(p[1])) else R.MAV_RESULT_FAILED
        if command == R.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6])
        if command == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return R.MAV_RESULT_ACCEPTED if self._set_mode(Mode.RTL) else R.MAV_RESULT_FAILED
        if command == R.MAV_CMD_NAV_LAND:
            return R.MAV_RESULT_ACCEPTED if self._set_mode(Mode.LAND) else R.MAV_RESULT_FAILED
        if command == R.MAV_CMD_DO_CHANGE_SPEED:
            kind, speed = _i(p[0]), p[1]
            if not 0 < speed <= MAX_SPEED:
                return R.MAV_RESULT_FAILED
            if kind in (0, 1):
                self.copter.set_speeds(horizontal=speed)
            elif kind == 2:
                self.copter.set_speeds(up=speed)
            elif kind == 3:
                self.copter.set_speeds(down=speed)
            else:
                return R.MAV_RESULT_FAILED
            return R.MAV_RESULT_ACCEPTED
        if command == R.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, frame if is_int else R.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        if command == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(_i(p[0]), p[1])
        if command == R.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _i(p[0])
            interval = self._intervals.get(msg_id, -1.0)
            us = int(interval * 1e6) if interval > 0 else (0 if msg_id in self._streamable else -1)
            self._outbox.append(R.MAVLink_message_interval_message(msg_id, us))
            return R.MAV_RESULT_ACCEPTED
        if command == R.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(_i(p[0]))
        if command == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(R.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if command == R.MAV_CMD_GET_HOME_POSITION:
            return self._request_message(R.MAVLINK_MSG_ID_HOME_POSITION)
        return R.MAV_RESULT_UNSUPPORTED

    def _reposition(self, p: tuple[float, ...], frame: int) -> int:
        R = mavlink2
        if self.mode != Mode.GUIDED:
            if not _i(p[1]) & R.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                return R.MAV_RESULT_DENIED
            if not self._set_mode(Mode.GUIDED):
                return R.MAV_RESULT_FAILED
        if 0 < p[0] <= MAX_SPEED:
            self.copter.set_speeds(horizontal=p[0])
        c = self.copter
        here = self.home.to_geodetic(*c.estimate)
        lat = p[4] if p[4] and math.isfinite(p[4]) else here[0]
        lon = p[5] if p[5] and math.isfinite(p[5]) else here[1]
        e, n, u = self._global_to_local(frame, lat, lon, p[6])
        if not math.isfinite(p[6]):
            u = c.estimate[2]
        if self._guided_ok() and _finite(e, n, u):
            c.goto(e, n, u)
        return R.MAV_RESULT_ACCEPTED

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        R = mavlink2
        if not math.isfinite(interval_us):
            return R.MAV_RESULT_DENIED
        if msg_id not in self._streamable:
            self._text(R.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})")
            return R.MAV_RESULT_DENIED
        if msg_id == GAS_MSG_ID:
            if interval_us > 0:
                self.params["GAS_RATE_HZ"].value = 1e6 / interval_us
            elif interval_us < 0:
                self.params["GAS_RATE_HZ"].value = 0.0
            else:
                self.params["GAS_RATE_HZ"].value = self.config.gas.rate_hz
            self._apply_param("GAS_RATE_HZ")
            return R.MAV_RESULT_ACCEPTED
        self._set_stream(msg_id, interval_us * 1e-6 if interval_us > 0 else None)
        return R.MAV_RESULT_ACCEPTED

    def _set_stream(self, msg_id: int, interval_s: float | None) -> None:
        if interval_s is None:
            self._intervals.pop(msg_id, None)
            self._due.pop(msg_id, None)
        else:
            self._intervals[msg_id] = interval_s
            self._due[msg_id] = _first(self._capped(interval_s), self.config.stream_phase, self.clock_s)
        self._next_event = 0.0

    def _request_message(self, msg_id: int) -> int:
        builder = self._builders.get(msg_id)
        if builder is None:
            return mavlink2.MAV_RESULT_FAILED
        m = builder()
        if m is None:
            return mavlink2.MAV_RESULT_FAILED
        self._outbox.append(m)
        return mavlink2.MAV_RESULT_ACCEPTED

    def _on_request_data_stream(self, msg: Message) -> list[Message]:
        groups = (
            list(STREAM_GROUPS.values())
            if msg.req_stream_id == mavlink2.MAV_DATA_STREAM_ALL
            else [STREAM_GROUPS.get(msg.req_stream_id, ())]
        )
        interval = 1.0 / msg.req_message_rate if msg.start_stop and msg.req_message_rate > 0 else None
        for group in groups:
            for msg_id in group:
                self._set_stream(msg_id, interval)
        return []

    def _on_set_position_target_global_int(self, msg: Message) -> list[Message]:
        if not self._guided_ok():
            return []
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        e, n, u = self._global_to_local(msg.coordinate_frame, lat, lon, msg.alt)
        self._apply_target(msg.type_mask, (e, n, u), (msg.vy, msg.vx, -msg.vz))
        return []

    def _on_set_position_target_local_ned(self, msg: Message) -> list[Message]:
        if not self._guided_ok():
            return []
        R = mavlink2
        pos_ned, vel_ned = (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
        c, f = self.copter, msg.coordinate_frame
        if f in (R.MAV_FRAME_BODY_NED, R.MAV_FRAME_BODY_OFFSET_NED):
            # forward/right/down relative to the vehicle's heading
            ch, sh = math.cos(self._heading), math.sin(self._heading)
            pos_ned = (msg.x * ch - msg.y * sh, msg.x * sh + msg.y * ch, msg.z)
            if f == R.MAV_FRAME_BODY_OFFSET_NED:
                vel_ned = (msg.vx * ch - msg.vy * sh, msg.vx * sh + msg.vy * ch, msg.vz)
        elif f not in (R.MAV_FRAME_LOCAL_NED, R.MAV_FRAME_LOCAL_OFFSET_NED):
            return []
        pos = (pos_ned[1], pos_ned[0], -pos_ned[2])
        if f != R.MAV_FRAME_LOCAL_NED:
            here = c.estimate
            pos = (here[0] + pos[0], here[1] + pos[1], here[2] + pos[2])
        self._apply_target(msg.type_mask, pos, (vel_ned[1], vel_ned[0], -vel_ned[2]))
        return []

    def _apply_target(
        self, type_mask: int, pos: tuple[float, float, float], vel: tuple[float, float, float]
    ) -> None:
        """ArduCopter's reading of type_mask: position if given, else velocity, else nothing."""
        pos_ignored = type_mask & 0b111 == 0b111
        vel_ignored = type_mask & 0b111000 == 0b111000
        c = self.copter
        if not pos_ignored:
            if _finite(*pos):  # ArduCopter drops NaN/inf targets too
                c.goto(*pos)
        elif not vel_ignored and _finite(*vel):
            c.fly_velocity(*vel)
            self._velocity_since = self.time_s

    def _on_mission_item_int(self, msg: Message) -> list[Message]:
        """MAVProxy's ``guided`` sends a mission item with current=2: a guided-mode goto."""
        R = mavlink2
        if msg.current != 2:
            return [self._mission_ack(msg, R.MAV_MISSION_UNSUPPORTED)]
        if self.mode != Mode.GUIDED:
            return [self._mission_ack(msg, R.MAV_MISSION_ERROR)]
        scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
        e, n, u = self._global_to_local(msg.frame, msg.x * scale, msg.y * scale, msg.z)
        if not _finite(e, n, u):
            return [self._mission_ack(msg, R.MAV_MISSION_INVALID)]
        if self._guided_ok():
            self.copter.goto(e, n, u)
        return [self._mission_ack(msg, R.MAV_MISSION_ACCEPTED)]

    def _mission_ack(self, msg: Message, result: int) -> Message:
        return mavlink2.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, getattr(msg, "mission_type", 0)
        )

    def _on_mission_request_list(self, msg: Message) -> list[Message]:
        return [
            mavlink2.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)
            )
        ]

    def _on_mission_count(self, msg: Message) -> list[Message]:
        result = mavlink2.MAV_MISSION_ACCEPTED if msg.count == 0 else mavlink2.MAV_MISSION_UNSUPPORTED
        return [self._mission_ack(msg, result)]

    def _on_mission_clear_all(self, msg: Message) -> list[Message]:
        return [self._mission_ack(msg, mavlink2.MAV_MISSION_ACCEPTED)]

    def _on_mission_request(self, msg: Message) -> list[Message]:
        return [self._mission_ack(msg, mavlink2.MAV_MISSION_INVALID_SEQUENCE)]

    def _on_param_request_list(self, msg: Message) -> list[Message]:
        return [self._param_value(name) for name in self.params]

    def _param_error(self, msg: Message, name: str, index: int, error: int) -> Message:
        return mavlink2.MAVLink_param_error_message(
            msg.get_srcSystem(), msg.get_srcComponent(), name.encode("ascii", "replace"), index, error
        )

    def _on_param_request_read(self, msg: Message) -> list[Message]:
        names = list(self.params)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                return [self._param_value(names[msg.param_index])]
            return [self._param_error(msg, "", msg.param_index, mavlink2.MAV_PARAM_ERROR_DOES_NOT_EXIST)]
        if msg.param_id in self.params:
            return [self._param_value(msg.param_id)]
        return [self._param_error(msg, msg.param_id, -1, mavlink2.MAV_PARAM_ERROR_DOES_NOT_EXIST)]

    def _on_param_set(self, msg: Message) -> list[Message]:
        name = msg.param_id
        p = self.params.get(name)
        if p is None:
            return [self._param_error(msg, name, -1, mavlink2.MAV_PARAM_ERROR_DOES_NOT_EXIST)]
        if p.read_only:
            return [
                self._param_error(msg, name, -1, mavlink2.MAV_PARAM_ERROR_READ_ONLY),
                self._param_value(name),
            ]
        value = float(msg.param_value)
        if not math.isfinite(value) or not p.minimum <= value <= p.maximum:
            return [
                self._param_error(msg, name, -1, mavlink2.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
                self._param_value(name),
            ]
        p.value = value if p.type == ParamType.REAL32 else float(round(value))
        self._apply_param(name)
        return [self._param_value(name)]

    def _on_file_transfer_protocol(self, msg: Message) -> list[Message]:
        """MAVFTP is not implemented: every request is NAKed at once so a ground station falls back
        (MAVProxy downloads parameters with PARAM_REQUEST_LIST instead) rather than timing out."""
        if msg.target_component not in (0, self.config.compid):
            return []
        seq, session, opcode = struct.unpack_from("<HBB", bytes(msg.payload[:4]))
        if opcode in (1, 2):  # TerminateSession, ResetSessions: nothing to do, ACK
            reply, data = 128, b""
        else:  # list, open, CRC of a path: FileNotFound; anything needing a session: Fail
            reply, data = 129, bytes([10 if opcode in (3, 4, 8, 10, 11, 13, 14) else 1])
        header = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply, len(data), opcode, 0, 0, 0)
        payload = list((header + data).ljust(251, b"\0"))
        return [
            mavlink2.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), payload
            )
        ]

    def _on_timesync(self, msg: Message) -> list[Message]:
        if msg.tc1 != 0:
            # an answer: counts only if it echoes one of our own recent requests, and only once
            if msg.ts1 in self._timesync_sent:
                self._timesync_sent.remove(msg.ts1)
                self.round_trips.append((msg.ts1 * 1e-9, self.clock_s))
            return []
        return [mavlink2.MAVLink_timesync_message(round(self.clock_s * 1e9), msg.ts1)]

    # ----------------------------------------------------------------------------- messages out
    def _time_ms(self) -> int:
        return round(self.clock_s * 1000)

    def _heartbeat(self) -> Message:
        R = mavlink2
        base = R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | R.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= R.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in GUIDED_FLAG_MODES:
            base |= R.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= R.MAV_MODE_FLAG_SAFETY_ARMED
        return R.MAVLink_heartbeat_message(
            R.MAV_TYPE_QUADROTOR,
            R.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            int(self.mode),
            self._system_status(),
            3,
        )

    def _reported_position(self) -> tuple[float, float, float]:
        """Position as the GPS/EKF reports it: the true one plus the GPS noise (if any), the
        noise stepped to now (the controller then holds this estimate on its goal)."""
        c = self.copter
        c.gps_offset(self.rng, self.clock_s)
        return c.estimate

    def _global_position_int(self) -> Message:
        c = self.copter
        if not self._ekf_ready:
            return mavlink2.MAVLink_global_position_int_message(self._time_ms(), 0, 0, 0, 0, 0, 0, 0, 0)
        e, n, u = self._reported_position()
        lat, lon, alt = self.home.to_geodetic(e, n, u)
        return mavlink2.MAVLink_global_position_int_message(
            self._time_ms(),
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            round(u * 1000),
            round(c.vel[1] * 100),
            round(c.vel[0] * 100),
            round(-c.vel[2] * 100),
            round(math.degrees(self._heading) % 360 * 100) % 36000,
        )

    def _local_position_ned(self) -> Message | None:
        if not self._ekf_ready:
            return None
        c = self.copter
        e, n, u = self._reported_position()
        return mavlink2.MAVLink_local_position_ned_message(
            self._time_ms(), n, e, -u, c.vel[1], c.vel[0], -c.vel[2]
        )

    def _gps_raw_int(self) -> Message:
        if not self._ekf_ready:
            return mavlink2.MAVLink_gps_raw_int_message(
                round(self.clock_s * 1e6), 1, 0, 0, 0, 65535, 65535, 0, 65535, 0
            )
        c = self.copter
        e, n, u = self._reported_position()
        lat, lon, alt = self.home.to_geodetic(e, n, u)
        ground = math.hypot(c.vel[0], c.vel[1])
        cog = round(math.degrees(math.atan2(c.vel[0], c.vel[1])) % 360 * 100) % 36000 if ground > 0.1 else 0
        return mavlink2.MAVLink_gps_raw_int_message(
            round(self.clock_s * 1e6),
            6,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            121,
            200,
            round(ground * 100),
            cog,
            10,
        )

    def _attitude(self) -> Message:
        yaw = math.atan2(math.sin(self._heading), math.cos(self._heading))
        return mavlink2.MAVLink_attitude_message(self._time_ms(), 0.0, 0.0, yaw, 0.0, 0.0, 0.0)

    def _vfr_hud(self) -> Message:
        c = self.copter
        ground = math.hypot(c.vel[0], c.vel[1])
        throttle = 0 if not c.motors else (15 if c.landed else 50)
        heading = round(math.degrees(self._heading)) % 360
        return mavlink2.MAVLink_vfr_hud_message(
            ground, ground, heading, throttle, self.home.altitude + c.estimate[2], c.vel[2]
        )

    def _sys_status(self) -> Message:
        c = self.copter
        sensors = 0x0160_FC2F  # gyro, accel, mag, baro, GPS, AHRS, motors, battery, ...
        # like ArduPilot, the fence reports healthy (no breach) even though it is not present
        health = sensors | mavlink2.MAV_SYS_STATUS_GEOFENCE
        if not self._ekf_ready:
            health &= ~mavlink2.MAV_SYS_STATUS_SENSOR_GPS
        return mavlink2.MAVLink_sys_status_message(
            sensors,
            sensors,
            health,
            200,
            round(c.voltage * 1000),
            round(c.current_a * 100),
            self.battery_remaining,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _battery_status(self) -> Message:
        """As ArduPilot's GCS_MAVLINK::send_battery_status fills it for an analog monitor (what SITL
        has): function and type unknown, no temperature, the pack voltage in the first cell, energy
        in hJ, and time_remaining 0 (only smart batteries report one)."""
        c = self.copter
        voltages = [min(65534, round(c.voltage * 1000))] + [65535] * 9
        charge = (
            mavlink2.MAV_BATTERY_CHARGE_STATE_LOW
            if self._battery_failsafe
            else (mavlink2.MAV_BATTERY_CHARGE_STATE_OK)
        )
        energy_hj = round(self.config.copter.battery.energy_wh(c.battery) * 36)
        return mavlink2.MAVLink_battery_status_message(
            0,
            mavlink2.MAV_BATTERY_FUNCTION_UNKNOWN,
            mavlink2.MAV_BATTERY_TYPE_UNKNOWN,
            32767,
            voltages,
            min(32767, round(c.current_a * 100)),
            round(c.consumed_mah),
            energy_hj,
            self.battery_remaining,
            0,
            charge,
            [0, 0, 0, 0],
            0,
            0,
        )

    def _system_time(self) -> Message:
        return mavlink2.MAVLink_system_time_message(
            round((self.unix_epoch_s + self.clock_s) * 1e6), self._time_ms()
        )

    def _ekf_status_report(self) -> Message:
        flags = 0x33F if self._ekf_ready else 0x0A7
        return mavlink2.MAVLink_ekf_status_report_message(flags, 0.01, 0.01, 0.01, 0.01, 0.0, 0.0)

    def _position_target_global_int(self) -> Message | None:
        c = self.copter
        if self.mode != Mode.GUIDED or c.goal != Goal.POSITION:
            return None
        lat, lon, alt = self.home.to_geodetic(*c.aim)  # the target it holds, in its own frame
        return mavlink2.MAVLink_position_target_global_int_message(
            self._time_ms(),
            mavlink2.MAV_FRAME_GLOBAL,
            POSITION_TARGET_TYPEMASK,
            round(lat * 1e7),
            round(lon * 1e7),
            alt,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _home_position(self) -> Message | None:
        if not self._ekf_ready:
            return None
        h = self.home
        return mavlink2.MAVLink_home_position_message(
            round(h.latitude * 1e7),
            round(h.longitude * 1e7),
            round(h.altitude * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            round(self.clock_s * 1e6),
        )

    def _gps_global_origin(self) -> Message | None:
        if not self._ekf_ready:
            return None
        h = self.home
        return mavlink2.MAVLink_gps_global_origin_message(
            round(h.latitude * 1e7),
            round(h.longitude * 1e7),
            round(h.altitude * 1000),
            round(self.clock_s * 1e6),
        )

    def _extended_sys_state(self) -> Message:
        R = mavlink2
        c = self.copter
        if c.landed:
            landed = R.MAV_LANDED_STATE_ON_GROUND
        elif c.goal == Goal.LAND or (self.mode == Mode.RTL and self._rtl_phase == "land"):
            landed = R.MAV_LANDED_STATE_LANDING
        else:
            landed = R.MAV_LANDED_STATE_IN_AIR
        return R.MAVLink_extended_sys_state_message(R.MAV_VTOL_STATE_UNDEFINED, landed)

    def _autopilot_version(self) -> Message:
        major, minor, patch = VERSION
        uid = self.config.sysid
        return mavlink2.MAVLink_autopilot_version_message(
            CAPABILITIES,
            (major << 24) | (minor << 16) | (patch << 8) | 255,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0x1209,
            0x5740,
            uid,
            [0] * 18,
        )

    def _gas(self) -> Message:
        e, n = self.home_enu[0] + self.copter.pos[0], self.home_enu[1] + self.copter.pos[1]
        value = self.sensor.read(e, n, self.clock_s, self.param("GAS_LAG_S"))
        return self.gas_encoder.encode(self._time_ms(), value)


def _i(x: float) -> int:
    """A command parameter as an integer; NaN and infinity become 0, which every check refuses."""
    return int(x) if math.isfinite(x) else 0


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _next(interval: float, phase: float, now: float) -> float:
    """The first point after ``now`` on the grid (k + phase) * interval from boot.

    Every stream sits on its own grid from time zero, so a vehicle's streams with the same rate
    come due on the same physics step (a gas reading and a position share a time_boot_ms) and a
    late tick never sends a burst to catch up.
    """
    return (math.floor(now / interval - phase + 1e-6) + 1 + phase) * interval


def _first(interval: float, phase: float, now: float) -> float:
    """The first grid point at or after ``now``."""
    return (math.ceil(now / interval - phase - 1e-6) + phase) * interval


_HANDLERS: dict[str, Callable[[Autopilot, Message], list[Message]]] = {
    "HEARTBEAT": Autopilot._on_heartbeat,
    "SET_MODE": Autopilot._on_set_mode,
    "COMMAND_LONG": Autopilot._on_command_long,
    "COMMAND_INT": Autopilot._on_command_int,
    "REQUEST_DATA_STREAM": Autopilot._on_request_data_stream,
    "SET_POSITION_TARGET_GLOBAL_INT": Autopilot._on_set_position_target_global_int,
    "SET_POSITION_TARGET_LOCAL_NED": Autopilot._on_set_position_target_local_ned,
    "MISSION_ITEM_INT": Autopilot._on_mission_item_int,
    "MISSION_ITEM": Autopilot._on_mission_item_int,
    "MISSION_REQUEST_LIST": Autopilot._on_mission_request_list,
    "MISSION_COUNT": Autopilot._on_mission_count,
    "MISSION_CLEAR_ALL": Autopilot._on_mission_clear_all,
    "MISSION_REQUEST": Autopilot._on_mission_request,
    "MISSION_REQUEST_INT": Autopilot._on_mission_request,
    "PARAM_REQUEST_LIST": Autopilot._on_param_request_list,
    "PARAM_REQUEST_READ": Autopilot._on_param_request_read,
    "PARAM_SET": Autopilot._on_param_set,
    "TIMESYNC": Autopilot._on_timesync,
    "FILE_TRANSFER_PROTOCOL": Autopilot._on_file_transfer_protocol,
    "SETUP_SIGNING": Autopilot._on_setup_signing,
}
