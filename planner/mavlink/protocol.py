"""The messages the ground station sends, built as ArduCopter 4.x expects them (no I/O here)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

Message = mav.MAVLink_message

GUIDED = 4
RTL = 6
LAND = 9
POSITION_ONLY = 3576
"""type_mask: ignore velocity, acceleration, yaw and yaw rate (ArduCopter's position-only target)."""
AUTOPILOT_COMPONENT = 1
GCS_COMPONENT = mav.MAV_COMP_ID_MISSIONPLANNER

STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 2.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 0.2,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 0.2,
}
"""What the planner asks every vehicle to stream (ArduCopter streams nothing until asked): no more,
since every extra stream costs radio bandwidth and, against a sped-up simulator, CPU. SYS_STATUS
carries battery_remaining, which sends a vehicle home before its battery failsafe must; every 5 s
is plenty for a battery and keeps a sped-up fleet of mocks from crowding the ground station.
BATTERY_STATUS carries the charge consumed in mAh, for the result's battery used."""
BATTERY_REPORT_S = 1.0 / STREAMS_HZ[mav.MAVLINK_MSG_ID_SYS_STATUS]
"""Seconds between battery reports: a decision taken on them may be this late."""


def heartbeat() -> Message:
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
    )


def command(target: int, command_id: int, *params: float, confirmation: int = 0) -> Message:
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    return mav.MAVLink_command_long_message(target, AUTOPILOT_COMPONENT, command_id, confirmation, *p)


def request_streams(target: int, fallback: bool = False) -> list[Message]:
    """MAV_CMD_SET_MESSAGE_INTERVAL per message we need (ArduCopter 4.x honours it, with an ACK).

    With ``fallback``, also REQUEST_DATA_STREAM as MAVProxy sends it, for autopilots that ignore
    the interval command; it brings whole stream groups, so it is not the first choice.
    """
    out = [command(target, mav.MAV_CMD_SET_MESSAGE_INTERVAL, m, 1e6 / hz) for m, hz in STREAMS_HZ.items()]
    if fallback:
        for stream, hz in ((mav.MAV_DATA_STREAM_POSITION, 4), (mav.MAV_DATA_STREAM_EXTENDED_STATUS, 2)):
            out.append(mav.MAVLink_request_data_stream_message(target, AUTOPILOT_COMPONENT, stream, hz, 1))
    return out


def battery_info(target: int) -> list[Message]:
    """Ask for what the battery reserve needs besides the streams: BATT_CAPACITY (the pack the
    percentages are of), the speed RTL flies home at (RTL_SPEED cm/s, 0: the waypoint speed,
    WP_SPD m/s in ArduCopter 4.8 or WPNAV_SPEED cm/s before; an autopilot ignores a name it does
    not have) and HOME_POSITION (where RTL goes)."""
    return [
        mav.MAVLink_param_request_read_message(target, AUTOPILOT_COMPONENT, name, -1)
        for name in (b"BATT_CAPACITY", b"RTL_SPEED", b"WP_SPD", b"WPNAV_SPEED")
    ] + [
        command(target, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION),
    ]


def change_speed(target: int, speed_m_s: float) -> Message:
    return command(target, mav.MAV_CMD_DO_CHANGE_SPEED, 1, speed_m_s, -1)


def set_mode(target: int, custom_mode: int) -> Message:
    return command(target, mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)


def arm(target: int) -> Message:
    return command(target, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def takeoff(target: int, altitude_m: float) -> Message:
    return command(target, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)


def position_target(target: int, time_boot_ms: int, lat: float, lon: float, alt_m: float) -> Message:
    """SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, position only."""
    return mav.MAVLink_set_position_target_global_int_message(
        time_boot_ms & 0xFFFFFFFF,
        target,
        AUTOPILOT_COMPONENT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        POSITION_ONLY,
        round(lat * 1e7),
        round(lon * 1e7),
        alt_m,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def timesync_answer(ts1: int, now_ns: int) -> Message:
    """The answer to a TIMESYNC request (tc1 = 0): our time in tc1, the request's ts1 echoed."""
    return mav.MAVLink_timesync_message(max(1, now_ns), ts1)
