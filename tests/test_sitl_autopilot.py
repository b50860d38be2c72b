"""The sans-I/O ArduCopter imitation, message by message, in simulated time (no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.mission.geo import CMAC, to_geodetic, to_local
from planner.world.plume import Plume, PlumeModel, Source
from planner.world.sensor import SensorModel
from sitl_mock.autopilot import Autopilot, AutopilotConfig, Mode
from sitl_mock.dynamics import Copter, CopterConfig
from sitl_mock.frame import HomeFrame
from sitl_mock.sensor import GasConfig, GasSensor, first_order_lag

R = mavlink2
GCS = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
PARSER = mavlink2.MAVLink(None)
HOME_ENU = (10.0, 20.0)
PLUME = Plume((Source(30.0, 25.0, 5.0),), PlumeModel(wind_speed=0.5, diffusion=1.0))


def wire(msg: mavlink2.MAVLink_message) -> mavlink2.MAVLink_message:
    """Round-trip through real MAVLink 2 bytes so the vehicle sees what a socket would deliver."""
    out = PARSER.parse_buffer(msg.pack(GCS))
    assert out and len(out) == 1
    return out[0]


def make(**overrides: object) -> Autopilot:
    cfg = AutopilotConfig(**overrides)  # type: ignore[arg-type]
    lat, lon, alt = (float(v) for v in to_geodetic(CMAC, *HOME_ENU, 0.0))
    sensor = GasSensor(PLUME, SensorModel(), np.random.default_rng(1))
    return Autopilot(cfg, HomeFrame(lat, lon, alt), HOME_ENU, sensor, np.random.default_rng(2))


class Sim:
    """Drives an autopilot in simulated time and keeps everything it sent, with the send time."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self.t = 0.0
        self.sent: list[tuple[float, mavlink2.MAVLink_message]] = []

    def run(self, until: float, step: float = 0.05) -> None:
        while self.t < until - 1e-9:
            self.t = min(until, self.t + step)
            self.sent += [(self.t, m) for m in self.ap.tick(self.t)]

    def send(self, msg: mavlink2.MAVLink_message) -> list[mavlink2.MAVLink_message]:
        out = self.ap.handle(wire(msg), self.t)
        self.sent += [(self.t, m) for m in out]
        return out

    def command(self, command: int, *params: float) -> int:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        out = self.send(R.MAVLink_command_long_message(1, 1, command, 0, *p))
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == command
        return acks[0].result

    def of(self, kind: str, since: float = -1.0) -> list[mavlink2.MAVLink_message]:
        return [m for t, m in self.sent if m.get_type() == kind and t >= since]

    def texts(self) -> list[tuple[int, str]]:
        return [(m.severity, m.text) for m in self.of("STATUSTEXT")]

    def heartbeat(self) -> mavlink2.MAVLink_message:
        return self.ap._heartbeat()

    def guided_armed_in_air(self, alt: float = 10.0) -> None:
        self.run(self.ap.config.position_estimate_s + 0.1)
        assert self.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
        assert self.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED
        assert self.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == R.MAV_RESULT_ACCEPTED
        self.run(self.t + alt / 2.5 + 6)
        assert abs(self.ap.copter.pos[2] - alt) < 0.1

    def guided_armed_in_air_reported(self, alt: float) -> None:
        """As ``guided_armed_in_air``, judged by the reported altitude (the estimate)."""
        self.run(self.ap.config.position_estimate_s + 0.1)
        self.send(R.MAVLink_request_data_stream_message(1, 1, R.MAV_DATA_STREAM_ALL, 4, 1))
        assert self.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
        assert self.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED
        assert self.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == R.MAV_RESULT_ACCEPTED
        self.run(self.t + alt / 2.5 + 6)
        assert abs(self.of("GLOBAL_POSITION_INT")[-1].relative_alt / 1000 - alt) < 0.3


def local_target(x: float, y: float, z: float, mask: int = 3576, vx: float = 0.0) -> mavlink2.MAVLink_message:
    return R.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, R.MAV_FRAME_LOCAL_NED, mask, x, y, z, vx, 0, 0, 0, 0, 0, 0, 0
    )


def global_target(east: float, north: float, rel_alt: float, ap: Autopilot) -> mavlink2.MAVLink_message:
    lat, lon, _ = (float(v) for v in to_geodetic(CMAC, east, north, 0.0))
    return R.MAVLink_set_position_target_global_int_message(
        0,
        1,
        1,
        R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        3576,
        round(lat * 1e7),
        round(lon * 1e7),
        rel_alt,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )


# --------------------------------------------------------------------------------------- boot
def test_silent_while_booting_then_the_first_heartbeat_is_standby() -> None:
    """As ArduCopter SITL streaming over UDP from its start: nothing before "ArduPilot Ready"."""
    sim = Sim(make(boot_s=2.0))
    sim.run(1.9)
    assert sim.sent == []  # no heartbeat, no timesync, no gas, nothing
    sim.send(R.MAVLink_set_mode_message(1, 1, Mode.GUIDED))
    assert sim.send(R.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)) == []
    assert sim.ap.state().system_status == R.MAV_STATE_BOOT
    sim.run(3.0)
    first = sim.of("HEARTBEAT")[0]
    assert first.system_status == R.MAV_STATE_STANDBY and first.custom_mode == Mode.STABILIZE
    assert min(t for t, _ in sim.sent) == pytest.approx(2.0)
    assert (R.MAV_SEVERITY_INFO, "ArduPilot Ready") in sim.texts()
    assert all(m.get_type() != "HEARTBEAT" or m.system_status != R.MAV_STATE_BOOT for _, m in sim.sent)


def test_commands_right_after_the_first_heartbeat_are_answered_as_arducopter_does() -> None:
    sim = Sim(make())  # default boot: 0.1 s, position estimate at 3 s
    while not sim.of("HEARTBEAT"):
        sim.run(sim.t + 0.05)
    assert sim.t < 0.2 and sim.of("HEARTBEAT")[0].system_status == R.MAV_STATE_STANDBY
    assert sim.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == R.MAV_RESULT_FAILED
    assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_FAILED
    assert (R.MAV_SEVERITY_CRITICAL, "PreArm: Need Position Estimate") in sim.texts()


def test_only_heartbeat_statustext_timesync_home_and_gas_without_a_request() -> None:
    sim = Sim(make())
    sim.run(30.0)
    kinds = {m.get_type() for _, m in sim.sent}
    assert kinds == {
        "HEARTBEAT",
        "STATUSTEXT",
        "TIMESYNC",
        "HOME_POSITION",
        "GPS_GLOBAL_ORIGIN",
        "NAMED_VALUE_FLOAT",
    }
    assert 29 <= len(sim.of("HEARTBEAT")) <= 31
    assert len(sim.of("HOME_POSITION")) == 1
    assert 5 <= len(sim.of("TIMESYNC")) <= 7  # every 5 simulated seconds, for the governor
    hb = sim.of("HEARTBEAT")[-1]
    assert (hb.type, hb.autopilot, hb.base_mode, hb.mavlink_version) == (2, 3, 81, 3)


# ------------------------------------------------------------------------------------- arming
def test_arming_before_position_estimate_fails_with_critical_prearm_text() -> None:
    sim = Sim(make(position_estimate_s=5.0))
    sim.run(2.0)
    assert sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
    assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_FAILED
    assert (R.MAV_SEVERITY_CRITICAL, "PreArm: Need Position Estimate") in sim.texts()
    assert not sim.ap.armed
    sim.run(5.2)
    assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED
    assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED  # already armed
    assert sim.heartbeat().base_mode == 217


def test_auto_disarm_after_disarm_delay_on_the_ground() -> None:
    sim = Sim(make())
    sim.run(3.5)
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED)
    assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED
    armed_at = sim.t
    sim.run(armed_at + 9.8)
    assert sim.ap.armed
    sim.run(armed_at + 10.3)
    assert not sim.ap.armed
    assert sim.heartbeat().base_mode == 89


def test_force_arm_skips_checks_and_disarm_in_flight_needs_force() -> None:
    sim = Sim(make(position_estimate_s=5.0))
    sim.run(1.5)
    assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == R.MAV_RESULT_ACCEPTED
    sim2 = Sim(make())
    sim2.guided_armed_in_air(5.0)
    assert sim2.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 0) == R.MAV_RESULT_FAILED
    assert sim2.ap.armed


def test_set_mode_message_is_not_acknowledged_but_shows_in_heartbeat() -> None:
    sim = Sim(make())
    sim.run(1.5)
    assert sim.send(R.MAVLink_set_mode_message(1, 1, Mode.GUIDED)) == []
    assert sim.heartbeat().custom_mode == Mode.GUIDED and sim.heartbeat().base_mode == 89
    assert sim.send(R.MAVLink_set_mode_message(7, 1, Mode.LAND)) == []  # another vehicle's
    assert sim.heartbeat().custom_mode == Mode.GUIDED
    assert sim.command(R.MAV_CMD_DO_SET_MODE, 1, 99) == R.MAV_RESULT_FAILED


# ------------------------------------------------------------------------------------ takeoff
def test_takeoff_refused_disarmed_and_outside_guided_and_when_flying() -> None:
    sim = Sim(make())
    sim.run(3.5)
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED)
    assert sim.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == R.MAV_RESULT_FAILED  # disarmed
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.STABILIZE)
    sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert sim.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == R.MAV_RESULT_FAILED  # not GUIDED
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED)
    assert sim.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == R.MAV_RESULT_ACCEPTED
    start = sim.t
    while sim.ap.copter.pos[2] < 9.5:
        sim.run(sim.t + 0.1)
    assert 4.0 < sim.t - start < 7.0  # 2.5 m/s climb with acceleration limits
    assert sim.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20) == R.MAV_RESULT_FAILED
    sim.run(sim.t + 3)
    assert abs(sim.ap.copter.pos[2] - 10) < 0.05
    assert sim.heartbeat().system_status == R.MAV_STATE_ACTIVE


# ---------------------------------------------------------------------------- guided targets
def test_local_ned_position_target_reached_in_expected_time_and_held() -> None:
    sim = Sim(make())
    sim.guided_armed_in_air(10.0)
    sim.send(local_target(20.0, 10.0, -10.0))  # 20 m north, 10 m east of home
    start = sim.t
    distance = math.hypot(20, 10)
    while math.hypot(sim.ap.copter.pos[0] - 10, sim.ap.copter.pos[1] - 20) > 0.5:
        sim.run(sim.t + 0.1)
        assert sim.t - start < 60
    elapsed = sim.t - start
    # cruise at WP_SPD 1 m/s plus the acceleration phase, braking ends inside the radius
    assert distance / 1.0 - 1 < elapsed < distance / 1.0 + 2
    speeds = [math.hypot(m.vx, m.vy) / 100 for m in sim.of("GLOBAL_POSITION_INT", start)]
    assert not speeds or max(speeds) <= 1.0 + 1e-6
    sim.run(sim.t + 20)
    e, n, u = sim.ap.copter.pos
    assert math.hypot(e - 10, n - 20) < 0.05 and abs(u - 10) < 0.05


def test_global_target_flies_to_the_mission_frame_point_and_is_echoed() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(8.0)
    sim.send(R.MAVLink_request_data_stream_message(1, 1, R.MAV_DATA_STREAM_ALL, 4, 1))
    sim.send(global_target(25.0, 30.0, 12.0, ap))
    sim.run(sim.t + 40)
    state = ap.state()
    assert math.hypot(state.east - 25.0, state.north - 30.0) < 0.05 and abs(state.up - 12) < 0.05
    echo = sim.of("POSITION_TARGET_GLOBAL_INT")[-1]
    assert echo.type_mask == 65016 and echo.coordinate_frame == R.MAV_FRAME_GLOBAL
    e, n, u = to_local(CMAC, echo.lat_int * 1e-7, echo.lon_int * 1e-7, echo.alt)
    assert math.hypot(float(e) - 25, float(n) - 30) < 0.05 and abs(float(u) - 12) < 0.05


def test_targets_ignored_outside_guided_and_while_disarmed() -> None:
    ap = make()
    sim = Sim(ap)
    sim.run(3.5)
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED)
    sim.send(local_target(10, 10, -10))  # disarmed: nothing happens
    sim.run(10)
    assert ap.copter.pos == [0.0, 0.0, 0.0]
    sim.guided_armed_in_air(5.0)
    assert sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.BRAKE) == R.MAV_RESULT_ACCEPTED
    assert sim.send(local_target(30, 30, -5)) == []
    sim.run(sim.t + 10)
    assert math.hypot(*ap.copter.pos[:2]) < 0.01 and ap.mode == Mode.BRAKE


def test_velocity_target_expires_after_guid_timeout() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    sim.send(local_target(0, 0, 0, mask=3527, vx=1.0))  # 1 m/s north, once
    start = sim.t
    sim.run(start + 2.9)
    assert ap.copter.vel[1] > 0.9
    sim.run(start + 5.0)
    assert abs(ap.copter.vel[1]) < 0.01
    assert 2.0 < ap.copter.pos[1] < 3.5


def test_do_change_speed_and_wp_spd_parameter_set_the_cruise_speed() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    assert sim.command(R.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0) == R.MAV_RESULT_ACCEPTED
    sim.send(local_target(100, 0, -5))
    sim.run(sim.t + 8)
    assert abs(ap.copter.vel[1] - 3.0) < 1e-6
    out = sim.send(R.MAVLink_param_set_message(1, 1, b"WP_SPD", 0.5, R.MAV_PARAM_TYPE_REAL32))
    assert out[0].get_type() == "PARAM_VALUE" and out[0].param_value == pytest.approx(0.5)
    sim.run(sim.t + 5)
    assert abs(ap.copter.vel[1] - 0.5) < 1e-6


# --------------------------------------------------------------------------------- land / rtl
def test_land_descends_at_both_rates_and_disarms_two_seconds_after_touchdown() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(15.0)
    assert sim.command(R.MAV_CMD_NAV_LAND) == R.MAV_RESULT_ACCEPTED
    sim.run(sim.t + 2.0)
    assert ap.copter.vel[2] == pytest.approx(-1.5, abs=1e-6)
    while ap.copter.pos[2] > 5:
        sim.run(sim.t + 0.1)
    assert ap.copter.vel[2] == pytest.approx(-0.5, abs=1e-6)
    while not ap.copter.landed:
        sim.run(sim.t + 0.1)
    touchdown = sim.t
    assert ap.armed
    while ap.armed:
        sim.run(sim.t + 0.1)
    assert 1.8 < sim.t - touchdown < 2.3
    assert any("Disarming motors" in t for _, t in sim.texts())
    assert sim.heartbeat().system_status == R.MAV_STATE_STANDBY


def test_rtl_climbs_to_rtl_alt_returns_home_lands_and_disarms() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    sim.send(local_target(8, -6, -5))
    sim.run(sim.t + 20)
    assert sim.command(R.MAV_CMD_NAV_RETURN_TO_LAUNCH) == R.MAV_RESULT_ACCEPTED
    assert ap.mode == Mode.RTL
    top = 0.0
    for _ in range(1200):
        sim.run(sim.t + 0.1)
        top = max(top, ap.copter.pos[2])
        if not ap.armed:
            break
    assert not ap.armed and ap.copter.landed
    assert top == pytest.approx(15.0, abs=0.1)  # RTL_ALT_M
    assert math.hypot(*ap.copter.pos[:2]) < 0.3


def test_sinking_without_rc_in_loiter() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.LOITER)
    sim.run(sim.t + 5)
    assert ap.copter.landed


# ------------------------------------------------------------------------- params and mission
def test_param_protocol() -> None:
    sim = Sim(make(sysid=7))
    sim.run(1.5)
    out = sim.send(R.MAVLink_param_request_list_message(7, 1))
    names = [m.param_id for m in out]
    assert {
        "MAV_SYSID",
        "WP_SPD",
        "WP_SPD_UP",
        "WP_SPD_DN",
        "RTL_ALT_M",
        "DISARM_DELAY",
        "GAS_RATE_HZ",
    } <= set(names)
    assert [m.param_index for m in out] == list(range(len(out)))
    assert all(m.param_count == len(out) for m in out)
    sysid = out[names.index("MAV_SYSID")]
    assert sysid.param_value == 7 and sysid.param_type == R.MAV_PARAM_TYPE_INT16
    read = sim.send(R.MAVLink_param_request_read_message(7, 1, b"WP_SPD", -1))
    assert read[0].param_id == "WP_SPD" and read[0].param_value == pytest.approx(1.0)
    by_index = sim.send(R.MAVLink_param_request_read_message(7, 1, b"", 0))
    assert by_index[0].param_id == names[0]
    err = sim.send(R.MAVLink_param_request_read_message(7, 1, b"ARMING_CHECK", -1))
    assert err[0].get_type() == "PARAM_ERROR" and err[0].error == R.MAV_PARAM_ERROR_DOES_NOT_EXIST
    bad = sim.send(R.MAVLink_param_set_message(7, 1, b"WP_SPD", -3.0, R.MAV_PARAM_TYPE_REAL32))
    assert bad[0].get_type() == "PARAM_ERROR" and bad[1].param_value == pytest.approx(1.0)
    ok = sim.send(R.MAVLink_param_set_message(7, 1, b"DISARM_DELAY", 4.4, R.MAV_PARAM_TYPE_INT8))
    assert ok[0].param_value == 4.0
    assert sim.send(R.MAVLink_param_request_list_message(3, 1)) == []  # addressed to another system


def test_mission_list_is_empty_and_autopilot_version_on_request() -> None:
    sim = Sim(make())
    sim.run(1.5)
    out = sim.send(R.MAVLink_mission_request_list_message(1, 1, 0))
    assert [(m.get_type(), m.count, m.target_system) for m in out] == [("MISSION_COUNT", 0, 255)]
    assert sim.command(R.MAV_CMD_REQUEST_MESSAGE, 148) == R.MAV_RESULT_ACCEPTED
    version = sim.of("AUTOPILOT_VERSION")[-1]
    assert version.capabilities == 0xFBEF and version.flight_sw_version >> 24 == 4
    assert sim.command(R.MAV_CMD_REQUEST_MESSAGE, 242) == R.MAV_RESULT_FAILED  # home not yet set
    sim.run(3.5)
    assert sim.command(R.MAV_CMD_REQUEST_MESSAGE, 242) == R.MAV_RESULT_ACCEPTED
    assert sim.command(R.MAV_CMD_DO_MOTOR_TEST, 1, 0, 0, 0) == R.MAV_RESULT_UNSUPPORTED
    assert sim.command(R.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == R.MAV_RESULT_UNSUPPORTED


# -------------------------------------------------------------------------------------- streams
def test_request_data_stream_starts_the_standard_streams_at_the_rate() -> None:
    sim = Sim(make())
    sim.run(4.0)
    assert sim.send(R.MAVLink_request_data_stream_message(1, 1, R.MAV_DATA_STREAM_ALL, 4, 1)) == []
    start = sim.t
    sim.run(start + 10.0)
    for kind in (
        "SYS_STATUS",
        "GPS_RAW_INT",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "BATTERY_STATUS",
        "SYSTEM_TIME",
        "EKF_STATUS_REPORT",
        "VFR_HUD",
    ):
        assert 39 <= len(sim.of(kind, start)) <= 41, kind
    assert sim.of("POSITION_TARGET_GLOBAL_INT") == []  # not in GUIDED
    sim.send(R.MAVLink_request_data_stream_message(1, 1, R.MAV_DATA_STREAM_ALL, 0, 0))
    stop = sim.t + 0.01
    sim.run(stop + 5)
    assert sim.of("GLOBAL_POSITION_INT", stop) == []


def test_set_message_interval_is_acknowledged_and_sets_the_rate_with_the_cap() -> None:
    sim = Sim(make())
    sim.run(4.0)
    assert sim.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100_000) == R.MAV_RESULT_ACCEPTED
    start = sim.t
    sim.run(start + 10)
    assert 99 <= len(sim.of("GLOBAL_POSITION_INT", start)) <= 101
    assert sim.of("ATTITUDE") == []
    assert sim.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000) == R.MAV_RESULT_DENIED
    capped = Sim(make(min_stream_interval_s=0.5))
    capped.run(4.0)
    capped.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100_000)
    capped.run(14.0)
    assert 19 <= len(capped.of("GLOBAL_POSITION_INT", 4.0)) <= 21
    assert 7 <= len(capped.of("NAMED_VALUE_FLOAT", 10.0)) <= 9  # gas 4 Hz capped to 2 Hz


# ------------------------------------------------------------------------------------------ gas
def test_gas_matches_the_plume_at_the_true_position_on_the_position_clock() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    sim.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 250_000)
    sim.send(global_target(34.0, 25.5, 5.0, ap))
    start = sim.t
    sim.run(start + 30)
    gas = {m.time_boot_ms: m.value for m in sim.of("NAMED_VALUE_FLOAT", start)}
    joined = 0
    for pos in sim.of("GLOBAL_POSITION_INT", start):
        if pos.time_boot_ms in gas:
            e, n, _ = to_local(CMAC, pos.lat * 1e-7, pos.lon * 1e-7, pos.alt / 1000)
            expected = float(PLUME(np.array([float(e), float(n)])))
            assert gas[pos.time_boot_ms] == pytest.approx(expected, rel=1e-2)  # positions are 1 cm
            joined += 1
    assert joined > 50
    assert all(m.name == "GAS" for m in sim.of("NAMED_VALUE_FLOAT"))
    assert max(gas.values()) > 0.1


def test_first_order_lag_is_exact_and_the_gas_stream_lags() -> None:
    assert first_order_lag(0.0, 1.0, 2.0, 2.0) == pytest.approx(1 - math.exp(-1))
    assert first_order_lag(0.5, 1.0, 1.0, 0.0) == 1.0
    two_halves = first_order_lag(first_order_lag(0.0, 1.0, 0.5, 2.0), 1.0, 0.5, 2.0)
    assert two_halves == pytest.approx(first_order_lag(0.0, 1.0, 1.0, 2.0))
    sensor = GasSensor(PLUME, SensorModel(), np.random.default_rng(0))
    first = sensor.read(30.0, 25.5, 0.0, 3.0)
    later = sensor.read(30.0, 25.5, 3.0, 3.0)
    assert first == later  # starts settled; constant input stays constant
    sensor2 = GasSensor(PLUME, SensorModel(), np.random.default_rng(0))
    sensor2.read(0.0, 0.0, 0.0, 3.0)
    step = sensor2.read(30.0, 25.5, 3.0, 3.0)
    assert step == pytest.approx(first * (1 - math.exp(-1)), rel=1e-6)
    with pytest.raises(ValueError, match="10 ASCII"):
        GasConfig(name="WAY_TOO_LONG_NAME")


def test_noisy_sensor_is_seeded() -> None:
    model = SensorModel(kind="noisy", additive_noise=0.1)
    a = [GasSensor(PLUME, model, np.random.default_rng(5)).read(30, 26, 0, 0) for _ in range(2)]
    assert a[0] == a[1]
    b = GasSensor(PLUME, model, np.random.default_rng(6)).read(30, 26, 0, 0)
    assert b != a[0]


# ---------------------------------------------------------------------------------- battery etc
def test_battery_drains_and_forced_low_battery_triggers_rtl_failsafe() -> None:
    ap = make(battery_fs_action=2)
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    full = ap.copter.battery
    sim.run(sim.t + 100)
    assert ap.copter.battery < full
    ap.force_low_battery()
    sim.run(sim.t + 0.2)
    assert ap.mode == Mode.RTL
    assert sim.heartbeat().system_status == R.MAV_STATE_CRITICAL
    assert any(
        sev == R.MAV_SEVERITY_CRITICAL and text.startswith("Battery 1 is low") for sev, text in sim.texts()
    )


def test_gps_noise_is_seeded_and_off_by_default() -> None:
    c = Copter(CopterConfig())
    assert c.gps_offset(np.random.default_rng(0)) == (0.0, 0.0, 0.0)
    noisy = Copter(CopterConfig(gps_noise_m=1.0))
    assert noisy.gps_offset(np.random.default_rng(3)) == noisy.gps_offset(np.random.default_rng(3))
    assert noisy.gps_offset(np.random.default_rng(3)) != (0.0, 0.0, 0.0)


def test_with_gps_noise_the_estimate_reaches_the_target_and_the_truth_is_off_by_the_error() -> None:
    # ArduCopter's position controller steers its EKF estimate: the reported position converges on
    # the target whatever the GPS error, and the vehicle really stands off by that error
    sim = Sim(make(copter=CopterConfig(gps_noise_m=1.0, gps_correlation_s=60.0)))
    sim.guided_armed_in_air_reported(10.0)
    sim.send(global_target(25.0, 30.0, 12.0, sim.ap))
    sim.run(sim.t + 45)
    fix = sim.of("GLOBAL_POSITION_INT")[-1]
    e, n, _ = to_local(CMAC, fix.lat * 1e-7, fix.lon * 1e-7, 0.0)
    reported = (float(e), float(n), fix.relative_alt / 1000)
    # within a quarter metre (the error moves between reports: 0.09 m a report at 4 Hz, the
    # controller follows), where before the reported position stood off by the whole error
    assert math.hypot(reported[0] - 25.0, reported[1] - 30.0) < 0.25 and abs(reported[2] - 12.0) < 0.3
    state, offset = sim.ap.state(), sim.ap.copter.offset
    assert math.hypot(offset[0], offset[1]) > 0.5  # the draw of rng 2: a real error to stand off by
    assert math.hypot(state.east + offset[0] - 25.0, state.north + offset[1] - 30.0) < 0.25


def test_home_frame_agrees_with_pymap3d_within_a_centimetre_at_500_m() -> None:
    lat, lon, alt = (float(v) for v in to_geodetic(CMAC, 0.0, 0.0, 0.0))
    frame = HomeFrame(lat, lon, alt)
    glat, glon, galt = frame.to_geodetic(400.0, -300.0, 20.0)
    e, n, _ = to_local(CMAC, glat, glon, galt)
    assert math.hypot(float(e) - 400, float(n) + 300) < 0.01
    assert frame.to_local(*frame.to_geodetic(12.0, 34.0, 5.0)) == pytest.approx((12.0, 34.0, 5.0))


def test_unknown_config_is_rejected_clearly() -> None:
    with pytest.raises(ValueError, match="system id"):
        AutopilotConfig(sysid=0)
    with pytest.raises(ValueError, match="max_speed"):
        CopterConfig(max_speed=0)


def test_physics_does_not_depend_on_how_often_it_is_ticked() -> None:
    """Wall-clock jitter changes only how the ticks fall; fixed physics steps give the same flight."""
    runs = []
    for pattern in ([0.05], [0.013, 0.31, 0.002, 0.7]):
        ap = make()
        sim = Sim(ap)
        sim.guided_armed_in_air(5.0)
        sim.send(local_target(7, 3, -6))
        start, k = sim.t, 0
        while sim.t < start + 12:
            sim.run(min(start + 12, sim.t + pattern[k % len(pattern)]), step=1.0)
            k += 1
        runs.append(tuple(ap.copter.pos) + tuple(ap.copter.vel))
    assert runs[0] == runs[1]


def test_timesync_is_answered_with_the_vehicle_clock() -> None:
    sim = Sim(make())
    sim.run(5.0)
    out = sim.send(R.MAVLink_timesync_message(0, 123456789))
    assert [(m.get_type(), m.ts1) for m in out] == [("TIMESYNC", 123456789)]
    assert out[0].tc1 == 5_000_000_000
    assert sim.send(R.MAVLink_timesync_message(42, 1)) == []  # a reply, not a request
    assert sim.ap.round_trips == []  # ... to nothing the vehicle sent: ignored


def test_answers_to_its_own_timesync_requests_give_round_trips_once_each() -> None:
    sim = Sim(make(timesync_memory=8, timesync_period_s=1.0))
    sim.run(12.0)
    sent = [m.ts1 for m in sim.of("TIMESYNC")]
    assert sent[:3] == [100_000_000, 1_000_000_000, 2_000_000_000] and len(sent) == 13
    assert all(m.tc1 == 0 for m in sim.of("TIMESYNC"))
    last = sent[-1]
    sim.run(12.2)
    # the answer, a duplicate of it, a value never sent, one sent too long ago (not remembered)
    for ts1 in (last, last, last + 1, sent[0]):
        sim.send(R.MAVLink_timesync_message(7, ts1))
    assert len(sim.ap.round_trips) == 1
    sent_s, answered_s = sim.ap.round_trips[0]
    assert sent_s == pytest.approx(12.0) and answered_s == pytest.approx(12.2)


def test_global_int_frame_is_amsl_and_local_offset_is_relative() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(6.0)
    lat, lon, _ = (float(v) for v in to_geodetic(CMAC, HOME_ENU[0] + 4.0, HOME_ENU[1] - 3.0, 0.0))
    amsl = ap.home.altitude + 9.0
    sim.send(
        R.MAVLink_set_position_target_global_int_message(
            0,
            1,
            1,
            R.MAV_FRAME_GLOBAL_INT,
            3576,
            round(lat * 1e7),
            round(lon * 1e7),
            amsl,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
    )
    sim.run(sim.t + 20)
    assert ap.copter.pos == pytest.approx([4.0, -3.0, 9.0], abs=0.02)
    sim.send(
        R.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, R.MAV_FRAME_LOCAL_OFFSET_NED, 3576, 2.0, 1.0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    sim.run(sim.t + 15)
    assert ap.copter.pos == pytest.approx([5.0, -1.0, 8.0], abs=0.02)


def test_reposition_needs_guided_or_the_change_mode_flag() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.BRAKE)
    lat, lon, _ = (float(v) for v in to_geodetic(CMAC, HOME_ENU[0] + 5.0, HOME_ENU[1], 0.0))
    cmd_int = R.MAVLink_command_int_message(
        1,
        1,
        R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        R.MAV_CMD_DO_REPOSITION,
        0,
        0,
        -1,
        0,
        0,
        0,
        round(lat * 1e7),
        round(lon * 1e7),
        5.0,
    )
    assert sim.send(cmd_int)[0].result == R.MAV_RESULT_DENIED
    cmd_int.param2 = R.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    assert sim.send(cmd_int)[0].result == R.MAV_RESULT_ACCEPTED
    assert ap.mode == Mode.GUIDED
    sim.run(sim.t + 15)
    assert ap.copter.pos == pytest.approx([5.0, 0.0, 5.0], abs=0.02)


def test_mavproxy_style_guided_mission_item() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    lat, lon, _ = (float(v) for v in to_geodetic(CMAC, HOME_ENU[0], HOME_ENU[1] + 6.0, 0.0))
    item = R.MAVLink_mission_item_int_message(
        1,
        1,
        0,
        R.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        R.MAV_CMD_NAV_WAYPOINT,
        2,
        0,
        0,
        0,
        0,
        0,
        round(lat * 1e7),
        round(lon * 1e7),
        7.0,
    )
    assert sim.send(item)[0].type == R.MAV_MISSION_ACCEPTED
    sim.run(sim.t + 15)
    assert ap.copter.pos == pytest.approx([0.0, 6.0, 7.0], abs=0.02)
    sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.BRAKE)
    assert sim.send(item)[0].type == R.MAV_MISSION_ERROR


def test_mavftp_requests_are_naked_at_once() -> None:
    import struct

    sim = Sim(make())
    sim.run(1.5)
    name = b"@PARAM/param.pck"
    payload = list((struct.pack("<HBBBBBBI", 7, 0, 4, len(name), 0, 0, 0, 0) + name).ljust(251, b"\0"))
    out = sim.send(R.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
    assert len(out) == 1 and out[0].target_system == 255
    seq, _, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(out[0].payload))
    assert (seq, opcode, size, req_opcode, out[0].payload[12]) == (8, 129, 1, 4, 10)  # NAK FileNotFound


def test_repeated_guided_keeps_the_target_and_an_empty_battery_stops_the_motors() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    sim.send(local_target(6, 0, -5))
    sim.run(sim.t + 2)
    assert sim.command(R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
    sim.run(sim.t + 12)
    assert ap.copter.pos[1] == pytest.approx(6.0, abs=0.02)
    ap.force_low_battery(0.0)
    sim.run(sim.t + 3)
    assert not ap.armed and ap.copter.landed
    assert any(sev == R.MAV_SEVERITY_EMERGENCY for sev, _ in sim.texts())


def test_nan_and_infinite_inputs_are_refused_not_fatal() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(5.0)
    nan, inf = float("nan"), float("inf")
    assert sim.command(R.MAV_CMD_DO_SET_MODE, nan, nan) == R.MAV_RESULT_FAILED
    assert sim.command(R.MAV_CMD_DO_CHANGE_SPEED, 1, inf) == R.MAV_RESULT_FAILED
    assert sim.command(R.MAV_CMD_DO_CHANGE_SPEED, nan, 2.0) == R.MAV_RESULT_ACCEPTED  # type 0: ground
    assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, nan, nan) == R.MAV_RESULT_FAILED
    assert sim.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, 33, nan) == R.MAV_RESULT_DENIED
    assert sim.command(R.MAV_CMD_REQUEST_MESSAGE, inf) == R.MAV_RESULT_FAILED
    assert sim.send(local_target(nan, 1.0, -5.0)) == []
    sim.send(
        R.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, R.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, inf, 0, 0, 0, 0, 0, 0, 0
        )
    )
    bad = sim.send(R.MAVLink_param_set_message(1, 1, b"WP_SPD", 1e30, R.MAV_PARAM_TYPE_REAL32))
    assert bad[0].get_type() == "PARAM_ERROR"
    sim.run(sim.t + 5)
    assert all(math.isfinite(v) for v in ap.copter.pos + ap.copter.vel)
    assert ap.armed and ap.mode == Mode.GUIDED


def test_land_parameters_change_the_descent() -> None:
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(6.0)
    sim.send(R.MAVLink_param_set_message(1, 1, b"LAND_SPD_MS", 0.25, R.MAV_PARAM_TYPE_REAL32))
    sim.send(R.MAVLink_param_set_message(1, 1, b"LAND_ALT_LOW_M", 8.0, R.MAV_PARAM_TYPE_REAL32))
    sim.command(R.MAV_CMD_NAV_LAND)
    sim.run(sim.t + 3)
    assert ap.copter.vel[2] == pytest.approx(-0.25, abs=1e-6)
