"""sitl_mock over real sockets on 127.0.0.1, driven by a raw pymavlink client (mavutil).

Every wait is on a condition with a bounded wall-clock timeout; ports come from binding port 0.
"""

from __future__ import annotations

import itertools
import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.mission import load_mission
from planner.mission.geo import to_geodetic, to_local
from planner.mission.links import expand_template
from planner.world.plume import Plume
from sitl_mock.__main__ import main
from sitl_mock.autopilot import AutopilotConfig, Mode
from sitl_mock.endpoint import Faults, Link, LinkSpec
from sitl_mock.fleet import Fleet, FleetConfig, fleet_from_mission

R = mavlink2
MISSION_PATH = Path(__file__).parent / "data" / "mock-site.toml"
MISSION = load_mission(MISSION_PATH)
SPEEDUP = 40.0


def gcs_listening() -> mavutil.mavfile:
    return mavutil.mavlink_connection(
        "udpin:127.0.0.1:0", source_system=255, source_component=190, dialect="ardupilotmega"
    )


def gcs_port(gcs: mavutil.mavfile) -> int:
    return gcs.port.getsockname()[1]


def make_fleet(
    connect: str, count: int = 1, speedup: float = SPEEDUP, rate_cap: float = 0.0, **ap: object
) -> Fleet:
    autopilot = AutopilotConfig(**ap)  # type: ignore[arg-type]
    config = FleetConfig(speedup=speedup, max_wall_rate_hz=rate_cap, seed=3, autopilot=autopilot)
    return fleet_from_mission(MISSION, count, config, connect=connect)


@pytest.fixture
def link() -> Iterator[tuple[mavutil.mavfile, Fleet]]:
    gcs = gcs_listening()
    fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}", position_estimate_s=8.0)
    fleet.start()
    try:
        wait_booted(gcs)
        yield gcs, fleet
    finally:
        fleet.stop()
        gcs.close()
    assert fleet.error is None
    assert fleet.stats.handler_errors == 0, fleet.last_handler_error


def wait_booted(gcs: mavutil.mavfile) -> None:
    """The first heartbeat: the vehicle sends nothing before it is booted, so it is already STANDBY."""
    hb = recv(gcs, "HEARTBEAT", timeout=5)
    assert hb.system_status == R.MAV_STATE_STANDBY


def recv(gcs: mavutil.mavfile, kind: str | list[str], timeout: float = 3.0, cond: str | None = None):
    msg = gcs.recv_match(type=kind, blocking=True, timeout=timeout, condition=cond)
    assert msg is not None, f"no {kind} within {timeout} s"
    return msg


def command_seen(
    gcs: mavutil.mavfile, cmd: int, *params: float, sysid: int = 1, timeout: float = 3.0
) -> tuple[int, list]:
    """Send a COMMAND_LONG; return the ACK's result and every message that arrived before it."""
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    gcs.mav.command_long_send(sysid, 1, cmd, 0, *p)
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = gcs.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "COMMAND_ACK" and m.command == cmd:
            return m.result, seen
        seen.append(m)
    raise AssertionError(f"no COMMAND_ACK for {cmd} within {timeout} s")


def command(gcs: mavutil.mavfile, cmd: int, *params: float, sysid: int = 1, timeout: float = 3.0) -> int:
    return command_seen(gcs, cmd, *params, sysid=sysid, timeout=timeout)[0]


def collect(gcs: mavutil.mavfile, fleet: Fleet, sim_seconds: float) -> list:
    """Everything received while ``sim_seconds`` of simulated time pass."""
    end = fleet.sim_time + sim_seconds
    out = []
    deadline = time.monotonic() + sim_seconds / SPEEDUP * 10 + 2
    while fleet.sim_time < end and time.monotonic() < deadline:
        m = gcs.recv_match(blocking=True, timeout=0.01)
        if m is not None:
            out.append(m)
    return out


def mission_frame(lat_e7: int, lon_e7: int, alt_m: float = 0.0) -> tuple[float, float]:
    e, n, _ = to_local(MISSION.site.origin, lat_e7 * 1e-7, lon_e7 * 1e-7, alt_m)
    return float(e), float(n)


def set_interval(gcs: mavutil.mavfile, msg_id: int, hz: float, sysid: int = 1) -> None:
    result = command(gcs, R.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, sysid=sysid)
    assert result == R.MAV_RESULT_ACCEPTED


# ---------------------------------------------------------------------------------- the flight
def test_full_guided_flight_gas_and_rtl_over_udp(link: tuple[mavutil.mavfile, Fleet]) -> None:
    gcs, fleet = link
    assert gcs.target_system == 1
    # set GUIDED with DO_SET_MODE; arming is refused until the position estimate is ready
    assert command(gcs, R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
    assert fleet.sim_time < 8.0
    assert command(gcs, R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_FAILED
    text = recv(gcs, "STATUSTEXT", cond="STATUSTEXT.severity==2")
    assert text.text == "PreArm: Need Position Estimate"
    recv(gcs, "HOME_POSITION", timeout=5)  # sent once when the EKF origin is set
    assert command(gcs, R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED
    hb = recv(gcs, "HEARTBEAT", cond="HEARTBEAT.base_mode==217")
    assert hb.custom_mode == Mode.GUIDED
    set_interval(gcs, R.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 4)
    set_interval(gcs, R.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 1)
    assert command(gcs, R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == R.MAV_RESULT_ACCEPTED
    recv(gcs, "GLOBAL_POSITION_INT", timeout=10, cond="GLOBAL_POSITION_INT.relative_alt>9800")

    # a global target 30 m east of home (downwind of the source) at 10 m
    home = fleet.state(1)
    target_en = (home.home_east + 30.0, home.home_north + 2.0)
    lat, lon, _ = (float(v) for v in to_geodetic(MISSION.site.origin, *target_en, 0.0))
    gcs.mav.command_long_send(1, 1, R.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, -1, 0, 0, 0, 0)  # the search speed
    recv(gcs, "COMMAND_ACK", timeout=5, cond=f"COMMAND_ACK.command=={R.MAV_CMD_DO_CHANGE_SPEED}")
    sent_at = fleet.sim_time
    gcs.mav.set_position_target_global_int_send(
        0,
        1,
        1,
        R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        3576,
        round(lat * 1e7),
        round(lon * 1e7),
        10.0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    echo = recv(gcs, "POSITION_TARGET_GLOBAL_INT", timeout=5, cond="POSITION_TARGET_GLOBAL_INT.lat_int!=0")
    deadline = time.monotonic() + 10
    gas: dict[int, float] = {}
    positions: dict[int, tuple[int, int, int]] = {}
    arrived_ms = None
    while arrived_ms is None:
        assert time.monotonic() < deadline, "vehicle did not arrive"
        m = recv(gcs, ["GLOBAL_POSITION_INT", "NAMED_VALUE_FLOAT", "POSITION_TARGET_GLOBAL_INT"])
        if m.get_type() == "NAMED_VALUE_FLOAT":
            gas[m.time_boot_ms] = m.value
        elif m.get_type() == "POSITION_TARGET_GLOBAL_INT":
            echo = m
        else:
            positions[m.time_boot_ms] = (m.lat, m.lon, m.relative_alt)
            e, n = mission_frame(m.lat, m.lon)
            if np.hypot(e - target_en[0], n - target_en[1]) < 0.5 and m.time_boot_ms / 1000 > sent_at:
                arrived_ms = m.time_boot_ms
    elapsed = arrived_ms / 1000 - sent_at
    distance = float(np.hypot(30.0, 2.0))
    assert distance - 1.0 < elapsed < distance + 3.0, elapsed  # 1 m/s cruise, 1 m/s^2 accel
    assert echo.type_mask == 65016
    assert np.hypot(*np.subtract(mission_frame(echo.lat_int, echo.lon_int), target_en)) < 0.05
    truth = fleet.state(1)
    assert np.hypot(truth.east - target_en[0], truth.north - target_en[1]) < 0.5

    # GAS readings joined to positions by time_boot_ms match the plume at those positions
    plume = Plume(MISSION.simulation.sources, MISSION.simulation.plume)
    joined = [(gas[t], positions[t]) for t in positions if t in gas]
    assert len(joined) > 20
    for value, (lat_e7, lon_e7, _) in joined:
        expected = float(plume(np.array(mission_frame(lat_e7, lon_e7))))
        assert value == pytest.approx(expected, rel=0.02, abs=1e-9)
    assert max(v for v, _ in joined) > 0.05

    # RTL: climbs, returns, lands, disarms
    assert command(gcs, R.MAV_CMD_NAV_RETURN_TO_LAUNCH) == R.MAV_RESULT_ACCEPTED
    recv(gcs, "HEARTBEAT", timeout=15, cond="HEARTBEAT.base_mode & 128 == 0")
    final = fleet.state(1)
    assert final.landed and not final.armed and final.mode == Mode.RTL
    assert np.hypot(final.east - final.home_east, final.north - final.home_north) < 0.5


def test_refusals_and_ignored_targets_over_udp(link: tuple[mavutil.mavfile, Fleet]) -> None:
    gcs, fleet = link
    recv(gcs, "HOME_POSITION", timeout=5)
    assert command(gcs, R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == R.MAV_RESULT_FAILED  # disarmed
    assert command(gcs, R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED  # STABILIZE
    assert command(gcs, R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == R.MAV_RESULT_FAILED  # not GUIDED
    gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, R.MAV_FRAME_LOCAL_NED, 3576, 10, 10, -10, 0, 0, 0, 0, 0, 0, 0, 0
    )
    collect(gcs, fleet, 5.0)
    s = fleet.state(1)
    assert s.landed and (s.east, s.north) == (s.home_east, s.home_north)
    assert command(gcs, 31000) == R.MAV_RESULT_UNSUPPORTED  # a user command nobody implements


def test_no_streams_until_requested_then_request_data_stream(link: tuple[mavutil.mavfile, Fleet]) -> None:
    gcs, fleet = link
    quiet = {m.get_type() for m in collect(gcs, fleet, 10.0)}
    assert quiet <= {
        "HEARTBEAT",
        "STATUSTEXT",
        "TIMESYNC",
        "HOME_POSITION",
        "GPS_GLOBAL_ORIGIN",
        "NAMED_VALUE_FLOAT",
    }, quiet
    gcs.mav.request_data_stream_send(1, 1, R.MAV_DATA_STREAM_ALL, 4, 1)
    got = [m.get_type() for m in collect(gcs, fleet, 10.0)]
    for kind in (
        "SYS_STATUS",
        "GPS_RAW_INT",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "BATTERY_STATUS",
        "SYSTEM_TIME",
        "EKF_STATUS_REPORT",
    ):
        assert 30 <= got.count(kind) <= 45, (kind, got.count(kind))
    assert "COMMAND_ACK" not in got


def test_param_mission_and_version_protocols(link: tuple[mavutil.mavfile, Fleet]) -> None:
    gcs, _ = link
    gcs.mav.param_request_list_send(1, 1)
    first = recv(gcs, "PARAM_VALUE")
    params = {first.param_id: first.param_value}
    while len(params) < first.param_count:
        m = recv(gcs, "PARAM_VALUE")
        params[m.param_id] = m.param_value
    assert params["MAV_SYSID"] == 1 and params["WP_SPD"] == pytest.approx(10.0)  # ArduCopter 4.8's
    assert params["DISARM_DELAY"] == 10 and params["RTL_ALT_M"] == 15
    gcs.mav.param_set_send(1, 1, b"GAS_RATE_HZ", 2.0, R.MAV_PARAM_TYPE_REAL32)
    assert recv(gcs, "PARAM_VALUE", cond='PARAM_VALUE.param_id=="GAS_RATE_HZ"').param_value == 2.0
    gcs.mav.param_request_read_send(1, 1, b"ARMING_CHECK", -1)
    assert recv(gcs, "PARAM_ERROR").error == R.MAV_PARAM_ERROR_DOES_NOT_EXIST
    gcs.mav.mission_request_list_send(1, 1, 0)
    assert recv(gcs, "MISSION_COUNT").count == 0
    assert (
        command(gcs, R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == R.MAV_RESULT_ACCEPTED
    )
    version = recv(gcs, "AUTOPILOT_VERSION")
    assert version.flight_sw_version >> 24 == 4 and version.capabilities == 0xFBEF


# ----------------------------------------------------------------------- links, swarm, clock
def test_three_vehicles_on_udpin_each_with_its_own_sysid_and_local_origin() -> None:
    fleet = make_fleet("udpin:127.0.0.1:0", count=3)
    with fleet:
        clients = []
        try:
            for sysid in (1, 2, 3):
                port = fleet.address(sysid)[1]
                c = mavutil.mavlink_connection(
                    f"udpout:127.0.0.1:{port}",
                    source_system=255,
                    source_component=190,
                    dialect="ardupilotmega",
                )
                c.mav.heartbeat_send(
                    R.MAV_TYPE_GCS, R.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )  # udpin learns its peer
                clients.append(c)
            homes = set()
            for sysid, c in zip((1, 2, 3), clients, strict=True):
                hb = recv(c, "HEARTBEAT", timeout=5)
                assert hb.system_status == R.MAV_STATE_STANDBY
                assert hb.get_srcSystem() == sysid
                recv(c, "HOME_POSITION", timeout=5)
                set_interval(c, R.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 4, sysid=sysid)
                local = recv(c, "LOCAL_POSITION_NED")
                assert abs(local.x) < 1e-6 and abs(local.y) < 1e-6  # origin = its own home
                s = fleet.state(sysid)
                homes.add((round(s.home_east, 3), round(s.home_north, 3)))
            assert len(homes) == 3
        finally:
            for c in clients:
                c.close()
    assert fleet.error is None


def test_tcpin_link_and_new_client_takes_over() -> None:
    fleet = make_fleet("tcpin:127.0.0.1:0")
    with fleet:
        port = fleet.address(1)[1]
        for _ in range(2):
            c = mavutil.mavlink_connection(
                f"tcp:127.0.0.1:{port}", source_system=255, source_component=190, dialect="ardupilotmega"
            )
            try:
                wait_booted(c)
                assert command(c, R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
            finally:
                c.close()
    assert fleet.error is None


def test_incoming_drops_lose_commands() -> None:
    gcs = gcs_listening()
    fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}")
    try:
        with fleet:
            wait_booted(gcs)
            fleet.set_faults(1, Faults(drop_in=1.0))
            gcs.mav.command_long_send(1, 1, R.MAV_CMD_DO_SET_MODE, 0, 1, Mode.GUIDED, 0, 0, 0, 0, 0)
            assert gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5) is None
            assert fleet.state(1).mode == Mode.STABILIZE
            assert fleet.vehicles[1].link.stats.dropped_in >= 1
            fleet.set_faults(1, Faults())
            assert command(gcs, R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


def test_garbage_on_the_wire_is_skipped(link: tuple[mavutil.mavfile, Fleet]) -> None:
    gcs, fleet = link
    rng = np.random.default_rng(11)
    vehicle = ("127.0.0.1", fleet.address(1)[1])
    for _ in range(50):
        gcs.port.sendto(rng.integers(0, 256, 300, dtype=np.uint8).tobytes(), vehicle)
    gcs.port.sendto(bytes([0xFD, 9, 0, 0, 1]), vehicle)  # a truncated MAVLink 2 header
    assert command(gcs, R.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED) == R.MAV_RESULT_ACCEPTED
    assert fleet.error is None and fleet.running
    assert fleet.vehicles[1].link.stats.bad > 0  # the parser saw it and skipped it


def test_speedup_clock_tracks_wall_time() -> None:
    gcs = gcs_listening()
    fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}", speedup=20.0)
    try:
        with fleet:
            assert gcs.wait_heartbeat(timeout=5) is not None
            sim0, wall0 = fleet.sim_time, time.monotonic()
            assert fleet.wait_until(lambda f: time.monotonic() - wall0 > 0.5, 2)
            rate = (fleet.sim_time - sim0) / (time.monotonic() - wall0)
            assert 17.0 < rate < 21.0
            assert fleet.clock.slipped_s == 0.0
    finally:
        gcs.close()


# -------------------------------------------------------------------------------------- faults
def test_fault_injection_drop_cut_duplicate_delay_kill_low_battery(
    link: tuple[mavutil.mavfile, Fleet],
) -> None:
    gcs, fleet = link
    fleet.set_faults(1, Faults(drop_out=1.0))
    collect(gcs, fleet, 0.5)  # flush what was in flight
    assert [m for m in collect(gcs, fleet, 5.0) if m.get_type() == "HEARTBEAT"] == []
    fleet.set_faults(1, Faults(duplicate=1.0))
    hbs = [m for m in collect(gcs, fleet, 4.0) if m.get_type() == "HEARTBEAT"]
    seqs = [m.get_seq() for m in hbs]
    assert len(hbs) >= 4 and all(seqs.count(s) == 2 for s in seqs[1:-1]), seqs  # window may split a pair
    fleet.set_faults(1, Faults(delay_s=4.0))
    sent = fleet.sim_time
    gcs.mav.command_long_send(1, 1, R.MAV_CMD_DO_SET_MODE, 0, 1, Mode.GUIDED, 0, 0, 0, 0, 0)
    recv(gcs, "COMMAND_ACK", timeout=5)
    assert fleet.sim_time - sent >= 8.0 - 0.2  # delayed on the way in and on the way out
    fleet.set_faults(1, Faults())
    fleet.cut_link(1, 6.0)
    collect(gcs, fleet, 0.3)  # what was already on the wire
    assert collect(gcs, fleet, 4.5) == []
    assert recv(gcs, "HEARTBEAT", timeout=3) is not None  # back after the cut
    fleet.force_low_battery(1)
    recv(gcs, "STATUSTEXT", cond='STATUSTEXT.text.startswith("Battery 1 is low")')
    recv(gcs, "HEARTBEAT", cond="HEARTBEAT.system_status==5")
    before = fleet.state(1)
    fleet.kill(1)
    collect(gcs, fleet, 1.0)
    assert collect(gcs, fleet, 5.0) == []
    assert fleet.state(1).time_s == before.time_s  # frozen


def test_dropping_half_the_packets_is_seeded_and_partial() -> None:
    """Two links with the same seed lose exactly the same packets; about half of them."""
    arrived = []
    for _ in range(2):
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2)
        link = Link(LinkSpec("udpout", "127.0.0.1", rx.getsockname()[1]), 1, 1, np.random.default_rng(42))
        try:
            link.faults = Faults(drop_out=0.5)
            for k in range(200):
                link.send([R.MAVLink_named_value_float_message(k, b"GAS", float(k))], 0.0)
            parser = mavlink2.MAVLink(None)
            got = []
            for _ in range(link.stats.sent):
                got += [m.time_boot_ms for m in parser.parse_buffer(rx.recv(512)) or []]
            arrived.append(got)
            assert link.stats.sent + link.stats.dropped_out == 200
        finally:
            link.close()
            rx.close()
    assert arrived[0] == arrived[1]
    assert 60 < len(arrived[0]) < 140


# ------------------------------------------------------------------------------------------ CLI
def test_link_template_arithmetic_only() -> None:
    assert expand_template("udpout:127.0.0.1:{14550+10*i}", 2) == "udpout:127.0.0.1:14570"
    assert expand_template("tcpin:0.0.0.0:{5760 + 10 * (i)}", 1) == "tcpin:0.0.0.0:5770"
    assert LinkSpec.parse("udpin:0.0.0.0:14550") == LinkSpec("udpin", "0.0.0.0", 14550)
    for bad in ("udpout:x:{__import__('os').system('true')}", "udpout:x:{i**2}", "udpout:x:{2.5}"):
        with pytest.raises(ValueError, match="cannot evaluate"):
            expand_template(bad, 0)
    with pytest.raises(ValueError, match="expected udpout"):
        LinkSpec.parse("serial:/dev/ttyUSB0:57600")


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--mission", "no/such.toml"], "no such mission file"),
        (["--mission", str(MISSION_PATH), "--count", "0"], "count must be at least 1"),
        (["--mission", str(MISSION_PATH), "--speedup", "-1"], "speed-up"),
        (["--mission", str(MISSION_PATH), "--connect", "udpout:h:{os}"], "cannot evaluate"),
        (["--mission", str(MISSION_PATH), "--sysid-base", "250", "--count", "10"], "do not fit"),
        (["--mission", str(MISSION_PATH), "--gas-name", "ELEVENCHARS"], "10 ASCII"),
        (["--count", "two"], "invalid int value"),
        (["--mission", str(MISSION_PATH), "--drop-out", "1.5"], "fraction in [0, 1]"),
        (["--mission", str(MISSION_PATH), "--home-spacing", "0"], "home spacing"),
        (
            ["--mission", str(MISSION_PATH), "--connect", "udpout:no-such-host.invalid:14550"],
            "cannot resolve",
        ),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture
) -> None:
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sitl-mock: error:") and needle in err[0], err


def _two_ports() -> tuple[socket.socket, socket.socket, int]:
    """Two listening UDP sockets on ports P and P+10, so a template can address both."""
    for _ in range(50):
        a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        a.bind(("127.0.0.1", 0))
        port = a.getsockname()[1]
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            b.bind(("127.0.0.1", port + 10))
            return a, b, port
        except OSError:
            a.close()
            b.close()
    raise RuntimeError("no free port pair")


def test_cli_process_runs_two_vehicles_and_stops_cleanly_on_sigterm() -> None:
    a, b, port = _two_ports()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_mock",
            "--mission",
            str(MISSION_PATH),
            "--count",
            "2",
            "--speedup",
            "10",
            "--connect",
            f"udpout:127.0.0.1:{{{port}+10*i}}",
            "--sysid-base",
            "7",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        parser = mavlink2.MAVLink(None)
        for sock, sysid in ((a, 7), (b, 8)):
            sock.settimeout(15)
            while True:
                msgs = parser.parse_buffer(sock.recv(4096)) or []
                hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
                if hbs:
                    assert hbs[0].get_srcSystem() == sysid and hbs[0].type == R.MAV_TYPE_QUADROTOR
                    break
        proc.terminate()
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        # planner/field.py reads the ports from these lines: keep the format
        lines = re.findall(r"^vehicle (\d+): (\S+) \(local ([\d.]+):(\d+)\) home ", out, re.MULTILINE)
        assert [(int(a), link) for a, link, _, _ in lines] == [
            (7, f"udpout:127.0.0.1:{port}"),
            (8, f"udpout:127.0.0.1:{port + 10}"),
        ]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        a.close()
        b.close()


def test_wait_until_sees_the_condition_and_times_out_otherwise() -> None:
    fleet = make_fleet("udpin:127.0.0.1:0")
    assert not fleet.wait_until(lambda f: True is False, 0.1)  # not started
    with fleet:
        assert fleet.wait_until(lambda f: f.sim_time > 2.0, 5)
        started = time.monotonic()
        assert not fleet.wait_until(lambda f: f.state(1).armed, 0.2)
        assert 0.15 < time.monotonic() - started < 1.0
    assert not fleet.wait_until(lambda f: f.sim_time < 0, 0.5)  # stopped: returns at once
    fleet.stop()  # a second stop is harmless


# ---------------------------------------------------------------------------- boot, pace, clock
def test_first_heartbeat_is_standby_and_commands_sent_at_once_are_answered() -> None:
    """As ArduCopter SITL streaming over UDP from its start: nothing before the first heartbeat,
    which is STANDBY; a takeoff sent right after it, disarmed, and an arm before the position
    estimate are both refused at once."""
    gcs = gcs_listening()
    fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}", speedup=10.0, position_estimate_s=20.0)
    try:
        with fleet:
            first = gcs.recv_match(blocking=True, timeout=5)
            while first is not None and first.get_type() == "STATUSTEXT":  # "ArduPilot Ready" may lead
                first = gcs.recv_match(blocking=True, timeout=5)
            assert first is not None and first.get_type() == "HEARTBEAT"
            assert first.system_status == R.MAV_STATE_STANDBY
            result, _ = command_seen(gcs, R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
            assert result == R.MAV_RESULT_FAILED
            assert command(gcs, R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_FAILED
            text = recv(gcs, "STATUSTEXT", cond="STATUSTEXT.severity==2")
            assert text.text == "PreArm: Need Position Estimate"
            assert fleet.sim_time < 20.0 and not fleet.state(1).armed
    finally:
        gcs.close()
    assert fleet.error is None


def readings(gcs: mavutil.mavfile, kind: str, count: int, timeout: float = 20.0) -> list[int]:
    """time_boot_ms of the next ``count`` messages of ``kind``."""
    out: list[int] = []
    deadline = time.monotonic() + timeout
    while len(out) < count and time.monotonic() < deadline:
        m = gcs.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None:
            out.append(m.time_boot_ms)
    assert len(out) == count, f"{len(out)} {kind} of {count} within {timeout} s"
    return out


def test_no_reading_or_position_is_skipped_at_a_high_speedup() -> None:
    """At speed-up 200 (20 simulated seconds per loop's worth of old max step) every gas reading and
    every position is sent, each with its own due time: consecutive time_boot_ms exactly apart."""
    gcs = gcs_listening()
    fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}", speedup=200.0)
    try:
        with fleet:
            wait_booted(gcs)
            set_interval(gcs, R.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10)
            gas = readings(gcs, "NAMED_VALUE_FLOAT", 200)
            assert {b - a for a, b in itertools.pairwise(gas)} == {250}, gas
            positions = readings(gcs, "GLOBAL_POSITION_INT", 300)
            assert {b - a for a, b in itertools.pairwise(positions)} == {100}
    finally:
        gcs.close()
    assert fleet.error is None


class SlowWall:
    """A wall clock that charges ``cost_s`` for every look at it: a CPU far too slow for the speed-up."""

    def __init__(self, cost_s: float) -> None:
        self.cost_s = cost_s
        self.t = 1000.0

    def __call__(self) -> float:
        self.t += self.cost_s
        return self.t


def test_a_loop_that_cannot_keep_up_rebases_and_still_sends_every_reading(
    capsys: pytest.CaptureFixture,
) -> None:
    autopilot = AutopilotConfig()
    config = FleetConfig(speedup=500.0, seed=3, autopilot=autopilot)
    fleet = fleet_from_mission(MISSION, 2, config, connect="udpin:127.0.0.1:0")
    fleet = Fleet(fleet.specs, fleet.config, fleet.plume, fleet.sensor_model, wall=SlowWall(0.004))
    sent: list[tuple[float, object]] = []
    link = fleet.vehicles[1].link
    forward = link.send

    def record(msgs: list, now_s: float) -> None:
        sent.extend((now_s, m) for m in msgs)
        forward(msgs, now_s)

    link.send = record  # type: ignore[method-assign]
    with fleet:
        fleet.call(1, lambda ap: ap._set_stream(R.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0.1))
        assert fleet.wait_until(lambda f: f.sim_time > 60.0, 30)
        achieved = fleet.achieved_speedup
    assert fleet.error is None
    assert fleet.clock.rebases > 0 and fleet.clock.slipped_s > 0
    assert achieved < 250.0  # far below the 500 asked for: the simulation slowed down instead
    gas = [m.time_boot_ms for _, m in sent if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert len(gas) > 200 and {b - a for a, b in itertools.pairwise(gas)} == {250}
    positions = [m.time_boot_ms for _, m in sent if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(positions) > 400 and {b - a for a, b in itertools.pairwise(positions)} == {100}
    assert all(round(t * 1000) == m.time_boot_ms for t, m in sent if m.get_type() == "NAMED_VALUE_FLOAT")
    err = capsys.readouterr().err.splitlines()
    lines = [e for e in err if "cannot keep up" in e]
    assert len(lines) == 1 and lines[0].startswith("sitl-mock: cannot keep up with speed-up 500: running at ")


def answer_timesyncs(
    gcs: mavutil.mavfile,
    fleet: Fleet,
    sim_seconds: float,
    late: bool,
    done: Callable[[int], bool] | None = None,
) -> int:
    """Answer the vehicle's TIMESYNC requests for ``sim_seconds``: at once, or each only when the
    next request arrives (a ground station about a simulated second behind). Returns the count.
    ``done(answered)``, if given, ends it sooner once it holds."""
    end = fleet.sim_time + sim_seconds
    deadline = time.monotonic() + 30
    pending: int | None = None
    answered = 0
    while fleet.sim_time < end and time.monotonic() < deadline:
        if done is not None and done(answered):
            break
        m = gcs.recv_match(type="TIMESYNC", blocking=True, timeout=0.2)
        if m is None or m.tc1 != 0:
            continue
        if late:
            if pending is not None:
                gcs.mav.timesync_send(123_456_789, pending)
                answered += 1
            pending = m.ts1
        else:
            gcs.mav.timesync_send(123_456_789, m.ts1)
            answered += 1
    return answered


def test_round_trips_govern_the_speedup_and_no_answers_change_nothing() -> None:
    for late in (False, True):
        gcs = gcs_listening()
        fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}", speedup=20.0, timesync_period_s=1.0)
        try:
            with fleet:
                wait_booted(gcs)
                # late: over once the governor has stepped down twice (at 1.25x after the second
                # step, the rest of the 30 simulated seconds took ~20 s of wall time for nothing)
                governor = fleet.governor
                slowed = (lambda n: n >= 10 and governor.changes >= 2) if late else None  # noqa: B023
                assert answer_timesyncs(gcs, fleet, 30.0, late, slowed) >= 10
                governed = fleet.speedup
        finally:
            gcs.close()
        assert fleet.error is None
        if late:
            assert governed <= 20.0 * 0.8**2  # answers a second late: slowed down, step by step
            assert fleet.governor.changes >= 2
        else:
            assert governed == 20.0 and fleet.governor.changes == 0  # prompt answers: full speed
    gcs = gcs_listening()
    fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}", speedup=20.0)
    try:
        with fleet:
            wait_booted(gcs)
            collect(gcs, fleet, 20.0)  # a client that never answers
            assert fleet.speedup == 20.0
    finally:
        gcs.close()


def test_a_reordering_link_is_not_taken_for_a_ground_station_behind() -> None:
    """Reordering holds a third of the frames each way half a second: prompt answers still keep
    the full speed-up (the holds are the link's, as an injected delay is), and the holds did reach
    the round trips (the governor would have stepped down without subtracting them)."""
    gcs = gcs_listening()
    fleet = make_fleet(f"udpout:127.0.0.1:{gcs_port(gcs)}", speedup=20.0, timesync_period_s=1.0)
    try:
        with fleet:
            fleet.set_faults(1, Faults(reorder=0.33, reorder_s=0.5))
            wait_booted(gcs)
            assert answer_timesyncs(gcs, fleet, 30.0, late=False) >= 10
            governed, changes = fleet.speedup, fleet.governor.changes
            reordered = fleet.vehicles[1].link.stats.reordered
    finally:
        gcs.close()
    assert fleet.error is None
    assert reordered > 20
    assert governed == 20.0 and changes == 0


def test_cli_asked_for_speedup_500_reports_what_it_achieved() -> None:
    """Forty vehicles at 500x are far beyond one Python loop: the mock says so once on stderr and
    reports the speed-up it achieved when it stops."""
    proc = subprocess.run(
        [
            *(sys.executable, "-m", "sitl_mock", "--mission", str(MISSION_PATH), "--count", "40"),
            *("--speedup", "500", "--connect", "udpin:127.0.0.1:0", "--duration", "3"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    final = proc.stdout.strip().splitlines()[-1]
    match = re.fullmatch(
        r"sitl-mock: stopped at ([\d.]+) simulated s; achieved speed-up ([\d.]+) \(requested 500\)", final
    )
    assert match, final
    assert 0 < float(match.group(2)) < 500
    warnings = [line for line in proc.stderr.splitlines() if "cannot keep up" in line]
    assert len(warnings) == 1 and warnings[0].startswith(
        "sitl-mock: cannot keep up with speed-up 500: running at "
    )
