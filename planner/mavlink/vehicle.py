"""What the ground station knows of one vehicle, updated from its messages (no I/O, no clock).

The caller passes the wall-clock time of reception; the vehicle's own time is its ``time_boot_ms``,
so with a sped-up mock every duration here is in the vehicle's seconds.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

from planner.mavlink.protocol import GUIDED, Message, mav

SPEED_PARAMS = {"RTL_SPEED": 0.01, "WP_SPD": 1.0, "WPNAV_SPEED": 0.01}
"""ArduCopter's speed parameters RTL flies home at, and their units in m/s (4.8 renamed WPNAV_SPEED
cm/s to WP_SPD m/s; RTL_SPEED 0 means the waypoint speed)."""


@dataclass
class GasSample:
    time_s: float
    value: float
    lat: float | None = None
    lon: float | None = None
    """The vehicle's latest reported position when the reading arrived (None before a fix)."""


POSITION_HISTORY = 512
"""Positions kept per vehicle: a leg scans those it has not seen (tens of seconds of a 10 Hz stream)."""


class Fix(NamedTuple):
    """One GLOBAL_POSITION_INT: where the vehicle said it was at its own time ``time_s`` (a named
    tuple rather than a frozen dataclass: one is made for every position, thousands a second)."""

    time_s: float
    lat: float
    lon: float


@dataclass
class VehicleTracker:
    sysid: int
    gas_name: str = "GAS"
    max_gas: float = math.inf
    """Readings above this (or negative, NaN, infinite) are implausible: counted, never kept."""
    last_heard_wall: float | None = None
    last_heartbeat_wall: float | None = None
    heartbeat_gap_wall: float | None = None
    """Smoothed wall-clock interval between heartbeats (a sped-up mock may cap its rate)."""
    custom_mode: int | None = None
    armed: bool = False
    system_status: int | None = None
    time_s: float | None = None
    """The vehicle's clock (time_boot_ms / 1000) at its latest message that carries one."""
    lat: float | None = None
    lon: float | None = None
    alt_amsl: float | None = None
    relative_alt: float | None = None
    fixes: deque[Fix] = field(default_factory=lambda: deque(maxlen=POSITION_HISTORY))
    """The latest positions in the order they arrived, so a leg times its arrival by the vehicle's
    own message, not by when the ground station looked."""
    target: tuple[float, float, float | None] | None = None
    """The vehicle's current guided target from POSITION_TARGET_GLOBAL_INT: (lat, lon, altitude
    above home); the altitude is None when the frame is one we cannot relate to home (terrain)."""
    target_since_s: float | None = None
    """The vehicle's clock at the first POSITION_TARGET_GLOBAL_INT that reported ``target``."""
    gas: list[GasSample] = field(default_factory=list)
    """The latest readings, in the order of their time_boot_ms."""
    acks: dict[int, int] = field(default_factory=dict)
    """Latest COMMAND_ACK result per command id."""
    status_texts: list[str] = field(default_factory=list)
    battery_remaining: int | None = None
    """SYS_STATUS battery_remaining, percent (None until reported or when the autopilot sends -1)."""
    battery_reports: int = 0
    """SYS_STATUS messages taken: the watchdog decides on each new one."""
    current_a: float | None = None
    """SYS_STATUS current_battery, A (None until reported or when the autopilot sends -1)."""
    current_avg_a: float | None = None
    """The current smoothed over the reports in flight (a mean that one quiet report cannot lower)."""
    consumed_mah: float | None = None
    """BATTERY_STATUS current_consumed, mAh since the autopilot booted."""
    capacity_mah: float | None = None
    """The autopilot's BATT_CAPACITY (PARAM_VALUE), mAh."""
    speeds: dict[str, float] = field(default_factory=dict)
    """The autopilot's RTL and waypoint speed parameters heard (``SPEED_PARAMS``), m/s."""
    home: tuple[float, float] | None = None
    """Where RTL goes: HOME_POSITION (lat, lon), else where the vehicle was when it armed."""
    home_reported: bool = False
    """``home`` came from HOME_POSITION, not from where it armed."""
    battery_first: int | None = None
    """battery_remaining in the first report heard."""
    consumed_first: float | None = None
    takeoff_s: float | None = None
    """The vehicle's clock when it was first seen armed and 0.5 m above home."""
    landed_s: float | None = None
    """The vehicle's clock when it was seen disarmed after its flight (None while it flies)."""
    battery_at_landing: int | None = None
    consumed_at_landing: float | None = None
    heard_at: dict[str, float] = field(default_factory=dict)
    """The vehicle's own time when each message type was last heard (how a stream stop is noticed)."""
    received: int = 0
    foreign: int = 0
    rejected_gas: int = 0

    def handle(self, msg: Message, wall: float) -> None:
        if msg.get_srcSystem() != self.sysid:
            self.foreign += 1
            return
        self.received += 1
        self.last_heard_wall = wall
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":  # the most frequent kinds first
            self.time_s = msg.time_boot_ms / 1000.0
            self.lat, self.lon = msg.lat / 1e7, msg.lon / 1e7
            self.fixes.append(Fix(self.time_s, self.lat, self.lon))
            self.alt_amsl, self.relative_alt = msg.alt / 1000.0, msg.relative_alt / 1000.0
            if self.takeoff_s is None and self.armed and self.relative_alt >= 0.5:
                self.takeoff_s = self.time_s
        elif kind == "NAMED_VALUE_FLOAT":
            if _name(msg.name) == self.gas_name:
                value = float(msg.value)
                if not 0.0 <= value <= self.max_gas:  # False for NaN as well
                    self.rejected_gas += 1
                    return
                sample_s = msg.time_boot_ms / 1000.0
                self.time_s = max(self.time_s or 0.0, sample_s)
                sample = GasSample(sample_s, value, self.lat, self.lon)
                if not self.gas or sample_s >= self.gas[-1].time_s:
                    self.gas.append(sample)
                else:  # a reordered datagram: kept in time order, which gas_between relies on
                    bisect.insort(self.gas, sample, key=lambda g: g.time_s)
                del self.gas[:-1024]
        elif kind == "POSITION_TARGET_GLOBAL_INT":
            self.time_s = max(self.time_s or 0.0, msg.time_boot_ms / 1000.0)
            target = (msg.lat_int / 1e7, msg.lon_int / 1e7, self._relative(msg.coordinate_frame, msg.alt))
            if target != self.target:
                self.target, self.target_since_s = target, msg.time_boot_ms / 1000.0
        elif kind == "HEARTBEAT":
            if msg.get_srcComponent() != 1 or msg.type == mav.MAV_TYPE_GCS:
                return
            if self.last_heartbeat_wall is not None:
                gap = wall - self.last_heartbeat_wall
                self.heartbeat_gap_wall = (
                    gap if self.heartbeat_gap_wall is None else 0.8 * self.heartbeat_gap_wall + 0.2 * gap
                )
            self.last_heartbeat_wall = wall
            self.custom_mode = msg.custom_mode
            armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed and not self.armed:
                self.landed_s = None
                if not self.home_reported and self.lat is not None and self.lon is not None:
                    self.home = (self.lat, self.lon)  # ArduCopter sets home where it arms
            elif not armed and self.armed and self.takeoff_s is not None:
                self.landed_s = self.time_s
                self.battery_at_landing, self.consumed_at_landing = self.battery_remaining, self.consumed_mah
            self.armed = armed
            self.system_status = msg.system_status
        elif kind == "SYS_STATUS":
            self.battery_remaining = msg.battery_remaining if msg.battery_remaining >= 0 else None
            self.current_a = msg.current_battery / 100.0 if msg.current_battery >= 0 else None
            self.battery_reports += 1
            if self.battery_first is None:
                self.battery_first = self.battery_remaining
            if self.current_a is not None and self.armed and (self.relative_alt or 0.0) >= 0.5:
                avg = self.current_avg_a
                self.current_avg_a = self.current_a if avg is None else 0.7 * avg + 0.3 * self.current_a
            if self.landed_s is not None:  # on the ground after the flight: the latest is the landing's
                self.battery_at_landing = self.battery_remaining
        elif kind == "BATTERY_STATUS":
            if msg.id == 0 and msg.current_consumed >= 0:
                self.consumed_mah = float(msg.current_consumed)
                if self.consumed_first is None:
                    self.consumed_first = self.consumed_mah
                if self.landed_s is not None:
                    self.consumed_at_landing = self.consumed_mah
        elif kind == "PARAM_VALUE":
            name, value = _name(msg.param_id), float(msg.param_value)
            if name == "BATT_CAPACITY" and math.isfinite(value):
                self.capacity_mah = value if value > 10 else None
            elif name in SPEED_PARAMS and math.isfinite(value) and value >= 0:
                self.speeds[name] = value * SPEED_PARAMS[name]
        elif kind == "HOME_POSITION":
            self.home, self.home_reported = (msg.latitude / 1e7, msg.longitude / 1e7), True
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "STATUSTEXT":
            self.status_texts.append(_name(msg.text))
            del self.status_texts[:-50]
        elif kind == "SYSTEM_TIME":
            self.time_s = max(self.time_s or 0.0, msg.time_boot_ms / 1000.0)
        if self.time_s is not None:
            self.heard_at[kind] = self.time_s

    def _relative(self, frame: int, alt: float) -> float | None:
        """ArduCopter reports its target in MAV_FRAME_GLOBAL (AMSL) whatever frame it was sent in."""
        if frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return float(alt)
        if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT) and self.home_amsl is not None:
            return float(alt) - self.home_amsl
        return None

    @property
    def home_amsl(self) -> float | None:
        if self.alt_amsl is None or self.relative_alt is None:
            return None
        return self.alt_amsl - self.relative_alt

    @property
    def draw_a(self) -> float | None:
        """The current to plan with: the latest report or the smoothed one, whichever is larger."""
        if self.current_a is None:
            return self.current_avg_a
        return max(self.current_a, self.current_avg_a or 0.0)

    @property
    def rtl_speed_m_s(self) -> float | None:
        """The horizontal speed RTL flies home at, from the autopilot's parameters (None: unknown)."""
        return self.speeds.get("RTL_SPEED") or self.speeds.get("WP_SPD") or self.speeds.get("WPNAV_SPEED")

    @property
    def guided(self) -> bool:
        return self.custom_mode == GUIDED

    @property
    def has_position(self) -> bool:
        return self.lat is not None

    def fixes_after(self, time_s: float) -> list[Fix]:
        """The positions stamped after ``time_s``, in the order they arrived (read from the newest end)."""
        out = []
        for f in reversed(self.fixes):
            if f.time_s <= time_s:
                break
            out.append(f)
        out.reverse()
        return out

    def gas_between(self, start_s: float, end_s: float) -> list[GasSample]:
        """The readings stamped from ``start_s`` to ``end_s`` inclusive, oldest first (read from the
        newest end: it is called often)."""
        out = []
        for s in reversed(self.gas):
            if s.time_s < start_s:
                break
            if s.time_s <= end_s:
                out.append(s)
        out.reverse()
        return out

    def gas_samples_since(self, time_s: float) -> list[GasSample]:
        """The readings from ``time_s`` on that came with a position (for the flight-path samples)."""
        return [s for s in self.gas if s.time_s >= time_s and s.lat is not None]


def _name(value: str | bytes) -> str:
    if isinstance(value, bytes):
        value = value.decode("ascii", "replace")
    return value.split("\x00", 1)[0]
