"""Ground-station software nobody here wrote, flying the mock over UDP: MAVProxy and MAVSDK-Python.

MAVProxy runs as its own process with its console on a pipe (``--non-interactive``/``--daemon``
stop it reading commands, so it is driven through stdin the way a user types). MAVSDK runs
in-process through the native library in its wheel.
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from planner.mission import load_mission
from planner.mission.geo import to_geodetic, to_local
from sitl_mock.autopilot import AutopilotConfig, Mode
from sitl_mock.fleet import Fleet, FleetConfig, fleet_from_mission

MISSION = load_mission(Path(__file__).parent / "data" / "mock-site.toml")


def start_fleet(speedup: float, connect: str = "udpin:127.0.0.1:0") -> Fleet:
    config = FleetConfig(speedup=speedup, max_wall_rate_hz=40.0, seed=1, autopilot=AutopilotConfig())
    return fleet_from_mission(MISSION, 1, config, connect=connect).start()


def free_udp_port() -> int:
    """A port the kernel just handed out, for a third-party program that must bind it itself."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate: Callable[[], object], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)  # poll interval of a bounded wait


def target_latlon(east: float, north: float) -> tuple[float, float]:
    lat, lon, _ = (float(v) for v in to_geodetic(MISSION.site.origin, east, north, 0.0))
    return lat, lon


# ------------------------------------------------------------------------------------ MAVProxy
class Console:
    """MAVProxy's console on pipes: type a command, wait for a line matching a pattern."""

    def __init__(self, argv: list[str], cwd: Path) -> None:
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=cwd,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},  # a line it printed is a line we can read
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.transcript: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def type(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def ask(self, command: str, pattern: str, attempts: int = 5, timeout: float = 6.0) -> re.Match[str]:
        """Type ``command`` until a line matches ``pattern``: a MAVProxy on a busy machine can take
        longer than one wait, or answer a ``status`` before the message it shows has arrived."""
        for attempt in range(attempts):
            self.type(command)
            try:
                return self.expect(pattern, timeout)
            except AssertionError:
                if attempt == attempts - 1:
                    raise
        raise AssertionError("no attempts")

    def expect(self, pattern: str, timeout: float = 10.0, anywhere: bool = False) -> re.Match[str]:
        """The next line matching ``pattern``; with ``anywhere``, lines already consumed count too."""
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        if anywhere:
            for line in self.transcript:
                if m := rx.search(line):
                    return m
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                tail = "".join(self.transcript[-30:])
                raise AssertionError(
                    f"MAVProxy never printed /{pattern}/ in {timeout} s; last lines:\n{tail}"
                )
            try:
                line = self.lines.get(timeout=remaining)
            except queue.Empty:
                continue
            self.transcript.append(line)
            if m := rx.search(line):
                return m

    def close(self) -> bool:
        """EOF on the console ends MAVProxy (with status 1, its choice); True if it ended by itself."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
            return True
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return False


def mavproxy_exe() -> str | None:
    return shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) or shutil.which("mavproxy.py")


@pytest.mark.skipif(mavproxy_exe() is None, reason="MAVProxy is not installed (pip install MAVProxy)")
def test_mavproxy_sees_arms_takes_off_and_flies_the_mock(tmp_path: Path) -> None:
    fleet = start_fleet(speedup=10.0)
    port = fleet.address(1)[1]
    console = Console(
        [
            sys.executable,
            mavproxy_exe(),
            f"--master=udpout:127.0.0.1:{port}",
            "--mav20",
            f"--state-basedir={tmp_path}",
        ],
        tmp_path,
    )
    try:
        console.expect(r"online system 1", 20)
        assert fleet.wait_until(lambda f: f.call(1, lambda ap: ap.ekf_ready), 10), "no position estimate"
        console.type("mode guided")
        console.expect(r"Mode GUIDED")
        console.type("arm throttle")
        console.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
        console.expect(r"ARMED")
        console.type("takeoff 10")
        console.expect(r"NAV_TAKEOFF: ACCEPTED")
        assert fleet.wait_until(lambda f: f.state(1).up > 9.5, 10), "no takeoff to 10 m"
        home = fleet.state(1)
        goal = (home.home_east + 12.0, home.home_north + 9.0)
        lat, lon = target_latlon(*goal)
        console.type(f"guided {lat:.7f} {lon:.7f} 10")  # DO_REPOSITION or a current=2 mission item
        console.expect(r"(DO_REPOSITION: ACCEPTED|MISSION_ACK)")
        arrived = fleet.wait_until(
            lambda f: np.hypot(f.state(1).east - goal[0], f.state(1).north - goal[1]) < 0.3, 15
        )
        assert arrived, "the vehicle did not arrive"
        m = console.ask(
            "status GLOBAL_POSITION_INT",
            r"GLOBAL_POSITION_INT \{.*lat : (-?\d+), lon : (-?\d+), alt : (-?\d+), relative_alt : (-?\d+)",
        )
        e, n, _ = to_local(MISSION.site.origin, int(m.group(1)) * 1e-7, int(m.group(2)) * 1e-7, 0.0)
        assert np.hypot(float(e) - goal[0], float(n) - goal[1]) < 1.0  # MAVProxy's view of the position
        assert abs(int(m.group(4)) / 1000 - 10.0) < 0.5
        # parameters came over PARAM_REQUEST_LIST after the mock NAKed MAVProxy's MAVFTP request
        assert int(console.expect(r"Received (\d+) parameters", 10, anywhere=True).group(1)) >= 20
        console.type("mode rtl")
        console.expect(r"Mode RTL")
        state = fleet.state(1)
        assert state.mode == Mode.RTL and state.armed
    finally:
        ended = console.close()
        fleet.stop()
    assert ended, "MAVProxy did not exit on EOF"
    assert fleet.error is None


# -------------------------------------------------------------------------------------- MAVSDK
def test_mavsdk_connects_reads_position_arms_and_goes_to_a_location() -> None:
    """MAVSDK 4 (the native binding): connect, health, position, arm, takeoff, goto_location.

    The conventional direction this time: the mock sends to a ground station listening on UDP.
    """
    pytest.importorskip("mavsdk", reason="MAVSDK-Python is not installed (pip install mavsdk)")
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    port = free_udp_port()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    fleet: Fleet | None = None
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0  # SUCCESS
        fleet = start_fleet(speedup=10.0, connect=f"udpout:127.0.0.1:{port}")
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the mock autopilot"
        telemetry, action = Telemetry(system), Action(system)
        # MAVSDK does not ask ArduPilot for streams on its own (see the reference notes)
        for name in ("position", "health", "home", "in_air", "gps_info", "battery"):
            getattr(telemetry, f"set_rate_{name}")(4.0)
        wait_for(
            lambda: telemetry.health().is_global_position_ok and telemetry.health().is_home_position_ok,
            10,
            "MAVSDK's health: global position and home OK",
        )
        home = fleet.vehicles[1].spec.home
        wait_for(lambda: abs(telemetry.position().latitude_deg - home.latitude) < 1e-6, 5, "a real position")
        first = telemetry.position()
        assert abs(first.longitude_deg - home.longitude) < 1e-6 and abs(first.relative_altitude_m) < 0.1
        action.arm()  # raises ActionError unless ACCEPTED
        action.set_takeoff_altitude(8.0)
        action.takeoff()  # MAVSDK switches to GUIDED and sends NAV_TAKEOFF
        wait_for(lambda: telemetry.position().relative_altitude_m > 7.5, 10, "takeoff to 8 m")
        assert fleet.state(1).mode == Mode.GUIDED and fleet.state(1).armed
        start = fleet.state(1)
        goal = (start.home_east - 10.0, start.home_north + 6.0)
        lat, lon = target_latlon(*goal)
        action.goto_location(lat, lon, MISSION.site.origin.altitude + 8.0, 0.0)  # DO_REPOSITION, AMSL

        def reported_near_goal() -> bool:
            pos = telemetry.position()
            e, n, _ = to_local(MISSION.site.origin, pos.latitude_deg, pos.longitude_deg, 0.0)
            return bool(np.hypot(float(e) - goal[0], float(n) - goal[1]) < 0.5)

        wait_for(reported_near_goal, 15, "MAVSDK to report the vehicle at the goal")
        assert abs(telemetry.position().relative_altitude_m - 8.0) < 0.3
        truth = fleet.state(1)
        assert np.hypot(truth.east - goal[0], truth.north - goal[1]) < 1.0
    finally:
        sdk.destroy()
        if fleet is not None:
            fleet.stop()
    assert fleet is not None and fleet.error is None
