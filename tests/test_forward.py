"""``planner run --forward``: every vehicle seen by an operator's ground station, and the operator wins.

sitl_mock over real UDP on 127.0.0.1; the "operator" is a raw pymavlink codec on a UDP socket, or a
real MAVProxy process on the forward endpoint. Missions are cut to a few generations.
"""

from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_reliability import links_to, start_mock
from test_sitl_interop import Console, mavproxy_exe

from planner.field import fly
from planner.log import records as r
from planner.log.process import LogProcess
from planner.log.reader import iter_frames
from planner.loop import StopReason
from planner.mavlink import signing
from planner.mavlink.forward import Forwarder, parse_forward
from planner.mavlink.signing import SigningKey
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "busy-two-sources.toml"
COUNT = 10
OPERATOR_SYSID = 250
LOITER, RTL, GUIDED, BRAKE = 5, 6, 4, 17
HEARTBEAT, GLOBAL_POSITION_INT = mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


def mission_file(tmp_path: Path, generations: int, dispatch: str = "synchronous", extra: str = "") -> Path:
    """busy-two-sources cut to ``generations``, with the given dispatch (the replay reads this file)."""
    text = SITE.read_text()
    text = text.replace(
        "[stop]\nflight_time_budget_h = 1.0\nstall_generations = 30",
        f"[stop]\nflight_time_budget_h = 1.0\nmax_generations = {generations}",
    )
    text = text.replace('name = "improved"', f'name = "improved"\ndispatch = "{dispatch}"')
    path = tmp_path / "mission.toml"
    path.write_text(text + extra)
    return path


class Operator:
    """An operator's ground station: a UDP socket on 127.0.0.1 that records what the planner forwards
    (a thread that only peeks at each frame's header, so it costs the planner little CPU) and sends
    commands with a pymavlink codec of its own, signed when given the key."""

    def __init__(self, key: SigningKey | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.codec = mav.MAVLink(None, srcSystem=OPERATOR_SYSID, srcComponent=mav.MAV_COMP_ID_MISSIONPLANNER)
        self.unsigned = mav.MAVLink(
            None, srcSystem=OPERATOR_SYSID, srcComponent=mav.MAV_COMP_ID_MISSIONPLANNER
        )
        if key is not None:
            signing.enable(self.codec, key, link_id=9)
        self.seen: Counter[tuple[int, int]] = Counter()
        """(system id, message id) of every frame received."""
        self.kept: list[bytes] = []
        """The HEARTBEAT and GLOBAL_POSITION_INT frames received, as received."""
        self.peer: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            if len(data) >= 10 and data[0] == 0xFD:
                msgid = data[7] | data[8] << 8 | data[9] << 16
                self.seen[(data[5], msgid)] += 1
                if msgid in (HEARTBEAT, GLOBAL_POSITION_INT):
                    self.kept.append(data)

    def send(self, msg: mav.MAVLink_message, signed: bool = True) -> None:
        """Signed when the operator has the key, unless ``signed`` is False."""
        assert self.peer is not None, "nothing forwarded to the operator yet"
        codec = self.codec if signed else self.unsigned
        self.sock.sendto(msg.pack(codec), self.peer)
        codec.seq = (codec.seq + 1) % 256

    def set_mode(self, sysid: int, mode: int, command: bool = True, signed: bool = True) -> None:
        """DO_SET_MODE in a COMMAND_LONG (what MAVProxy's ``mode`` sends), or the older SET_MODE."""
        flag = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if command:
            msg = mav.MAVLink_command_long_message(
                sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, flag, mode, 0, 0, 0, 0, 0
            )
        else:
            msg = mav.MAVLink_set_mode_message(sysid, flag, mode)
        self.send(msg, signed)

    def wait_for_frames(self, timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        while self.peer is None and time.monotonic() < deadline:
            self._stop.wait(0.05)
        return self.peer is not None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()


def fly_forwarded(path: Path, log_path: Path, forwarder: Forwarder, observer):  # type: ignore[no-untyped-def]
    """Fly the mission against COUNT mock vehicles, logged as ``planner run`` logs, forwarding."""
    mission = load_mission(path)
    mock = start_mock(mission, COUNT, speedup=50.0)
    events: list[str] = []
    info = r.RunInfo(1, tuple(range(1, COUNT + 1)), "test", str(path), "2026-01-01T00:00:00Z")
    try:
        with LogProcess(log_path, mission, path.read_text(), info) as log:
            result = fly(
                mission,
                links_to(mock, COUNT),
                1,
                events=events.append,
                observer=lambda g: observer(g, events, mock),
                log=log,
                forwarder=forwarder,
            )
    finally:
        mock.stop()
    return mission, result, events


def planner_run(mission: Path, tmp_path: Path, *extra: str) -> Console:
    """``planner run`` as a user starts it (embedded mock vehicles), its output read line by line."""
    argv = [sys.executable, "-m", "planner.cli", "run", str(mission), "--log", str(tmp_path / "run.mcap")]
    return Console([*argv, "--result", str(tmp_path / "result.json"), *extra], ROOT)


def finish(console: Console, timeout: float) -> int:
    """Wait for the process to end by itself (bounded); its exit status."""
    try:
        return console.proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        tail = "".join(console.transcript[-20:])
        raise AssertionError(f"still running after {timeout} s; last lines:\n{tail}") from None


def stop(console: Console) -> None:
    if console.proc.poll() is None:
        console.proc.kill()
    console.proc.wait(timeout=10)
    if console.proc.stdin is not None:
        console.proc.stdin.close()


def drain(console: Console) -> None:
    """Every line the process printed, into its transcript."""
    while True:
        try:
            console.transcript.append(console.lines.get(timeout=1.0))
        except queue.Empty:
            return


@pytest.fixture(autouse=True)
def wide_output(monkeypatch):
    """rich wraps the planner's event lines at the terminal width; a pipe's default is 80."""
    monkeypatch.setenv("COLUMNS", "400")


@pytest.mark.parametrize("dispatch", ["synchronous", "asynchronous"])
def test_an_operator_sees_every_vehicle_takes_three_gives_one_back_and_the_search_goes_on(tmp_path, dispatch):
    """LOITER (SET_MODE), BRAKE and RTL (DO_SET_MODE) from the operator: each vehicle leaves the search at
    once; BRAKE then GUIDED: that one rejoins; RTL: that one lands. The rest finish the mission."""
    # asynchronous: a generation is ten readings, about 7 reports; what the operator does is over
    # by about the third generation (reports 10-19 measured), and 20 leave the rest to fly on
    path = mission_file(tmp_path, 10 if dispatch == "synchronous" else 20, dispatch)
    log_path = tmp_path / "forwarded.mcap"
    op = Operator()
    reports: list[tuple[int, ...]] = []
    marks: dict[str, int] = {}

    def observer(g, events, mock):  # type: ignore[no-untyped-def]
        reports.append(g.report.robot_ids)
        if g.targets.generation >= 2 and "taken" not in marks:
            marks["taken"] = len(reports)
            op.set_mode(3, LOITER, command=False)
            op.set_mode(5, BRAKE)
            op.set_mode(7, RTL)
            mock.force_low_battery(9, 0.155)  # the planner sends 9 home itself
        if "back" not in marks and any(e.startswith("vehicle 5: taken by the operator") for e in events):
            marks["back"] = len(reports)
            op.set_mode(5, GUIDED)
        if "nine" not in marks and any(e.startswith("vehicle 9: battery at") for e in events):
            marks["nine"] = len(reports)
            op.set_mode(9, GUIDED)  # the operator cannot put a vehicle sent home back in the search

    try:
        with Forwarder([parse_forward(f"udpout:127.0.0.1:{op.port}")]) as forwarder:
            mission, result, events = fly_forwarded(path, log_path, forwarder, observer)
    finally:
        op.close()
    data = result.to_dict(mission)
    assert data["stopped_by"] in (StopReason.MAX_GENERATIONS.value, StopReason.EVIDENCE.value), events[-10:]
    for sysid in range(1, COUNT + 1):  # every vehicle's own frames reached the operator
        assert op.seen[(sysid, HEARTBEAT)] > 0 and op.seen[(sysid, GLOBAL_POSITION_INT)] > 0, sysid
    logged_in = {f.data for f in iter_frames(log_path, ("in",))}
    assert op.kept and set(op.kept) <= logged_in  # unchanged: byte for byte what the vehicles sent
    for sysid, mode in ((3, "LOITER"), (5, "BRAKE"), (7, "RTL")):
        assert f"vehicle {sysid}: taken by the operator (mode {mode}), left the search" in events, events
    assert any(
        e.startswith("vehicle 5: given back by the operator (GUIDED), back in the search") for e in events
    )
    assert any(
        e.startswith(f"operator (udpout:127.0.0.1:{op.port}): SET_MODE LOITER passed to vehicle 3")
        for e in events
    )
    assert data["vehicles_taken_by_operator"] == [3, 5, 7]
    assert data["vehicles_given_back_by_operator"] == [5]
    assert data["vehicles_held_by_operator"] == [3, 7]
    assert data["vehicles_sent_home"] == [9] and data["vehicles_lost"] == []
    assert 9 in data["vehicles_landed"] and data["per_vehicle"]["9"]["landed_reason"] == "low battery"
    assert not any(9 in ids for ids in reports[marks["nine"] :])
    assert (
        7 in data["vehicles_landed"]
        and data["per_vehicle"]["7"]["landed_reason"] == "taken by the operator (RTL)"
    )
    assert {3, 7, 9}.isdisjoint(result.engine.active_ids) and 5 in result.engine.active_ids
    assert any(5 in ids for ids in reports[marks["back"] :])  # flew the search again
    assert data["ground_station"]["operator_frames_relayed"] >= 4
    # after its LOITER heartbeat, the planner sent vehicle 3 no target and no mode (the log, read back)
    parser, loitering, relayed = mav.MAVLink(None), False, 0
    for frame in iter_frames(log_path):
        if frame.sysid != 3:
            continue
        msg = parser.decode(bytearray(frame.data))
        if frame.direction == "in" and msg.get_type() == "HEARTBEAT" and msg.custom_mode == LOITER:
            loitering = True
        elif frame.direction == "out" and msg.get_srcSystem() == OPERATOR_SYSID:
            relayed += 1
        elif frame.direction == "out" and loitering:
            assert msg.get_type() not in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_MODE"), msg
            assert not (msg.get_type() == "COMMAND_LONG" and msg.command == mav.MAV_CMD_DO_SET_MODE), msg
    assert loitering and relayed >= 1  # the operator's SET_MODE is in the log as an "out" frame
    replay = subprocess.run(
        [sys.executable, "-m", "planner.cli", "replay", str(log_path), "--verify"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert replay.returncode == 0, replay.stdout[-2000:] + replay.stderr[-2000:]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("nonsense", "'nonsense' is not a forward endpoint: expected udpout:HOST:PORT"),
        ("udpout:127.0.0.1:70000", "port 70000 is out of range (1 to 65535)"),
        ("udpout:127.0.0.1:0", "port 0 is out of range (1 to 65535)"),
        ("udpout:127.0.0.1:port", "the port 'port' is not a number"),
        ("udpin:127.0.0.1:14550", "expected udpout:HOST:PORT"),
        ("udpout:no-such-host.invalid:14550", "cannot resolve 'no-such-host.invalid'"),
        ("udpout:255.255.255.255:14550", "cannot send to 255.255.255.255 (Permission denied)"),
    ],
)
def test_a_bad_forward_value_is_one_line_and_no_vehicle_is_started(tmp_path, value, message):
    log = tmp_path / "run.mcap"
    run = subprocess.run(
        [sys.executable, "-m", "planner.cli", "run", str(SITE), "--log", str(log), "--forward", value],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("planner run: error:"), lines
    assert not log.exists()  # nothing was flown, no log begun


def test_with_signing_an_unsigned_operator_command_is_dropped_and_a_signed_one_passed(tmp_path):
    key = SigningKey(bytes(range(32)))
    path = mission_file(tmp_path, 6, extra='\n[ground_station]\nsigning_key_file = "gcs.key"\n')
    (tmp_path / "gcs.key").write_text(key.secret.hex() + "\n")
    op = Operator(key)
    planner = planner_run(path, tmp_path, "--forward", f"udpout:127.0.0.1:{op.port}")
    try:
        planner.expect(r"the search begins", 120)
        assert op.wait_for_frames(), "nothing forwarded"
        op.set_mode(4, LOITER, signed=False)
        planner.expect(r"operator: a frame from a --forward endpoint refused", 30)
        op.set_mode(6, BRAKE)
        planner.expect(r"vehicle 6: taken by the operator \(mode BRAKE\), left the search", 30)
        assert finish(planner, 300) == 0, "".join(planner.transcript[-20:])
        drain(planner)
        kept = list(op.kept)
    finally:
        stop(planner)
        op.close()
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["vehicles_taken_by_operator"] == [6]  # vehicle 4 stayed in the search
    assert data["ground_station"]["operator_frames_refused_by_signing"] >= 1
    assert data["vehicles_held_by_operator"] == [6] and 6 not in data["vehicles_landed"]
    assert any(
        "vehicle 6: held by the operator (BRAKE), not sent home" in line for line in planner.transcript
    )
    # what the operator received is signed (the vehicles' own signatures, forwarded unchanged)
    assert kept and all(frame[2] & mav.MAVLINK_IFLAG_SIGNED for frame in kept)
    # the signed command reached vehicle 6 re-signed by the planner's link (the log's "out" frame)
    parser = mav.MAVLink(None)
    relayed = [
        f.data
        for f in iter_frames(tmp_path / "run.mcap", ("out",))
        if f.sysid == 6 and parser.decode(bytearray(f.data)).get_srcSystem() == OPERATOR_SYSID
    ]
    assert relayed and all(frame[2] & mav.MAVLINK_IFLAG_SIGNED for frame in relayed)
    assert not [
        f
        for f in iter_frames(tmp_path / "run.mcap", ("out",))
        if f.sysid == 4
        and parser.decode(bytearray(f.data)).get_srcSystem() == OPERATOR_SYSID
        and parser.decode(bytearray(f.data)).get_type() == "COMMAND_LONG"
    ]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(mavproxy_exe() is None, reason="MAVProxy is not installed (pip install MAVProxy)")
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_mavproxy_on_the_forward_endpoint_sees_every_vehicle_and_its_rtl_takes_one_home(tmp_path, signed):
    """Signed: the key given to MAVProxy as docs/forwarding.md says, from the passphrase it hashes
    (without ``signing key`` MAVProxy's RTL is refused and this test fails: checked)."""
    port = free_udp_port()
    extra, options = "", []
    if signed:
        passphrase = "field-team-passphrase"
        (tmp_path / "gcs.key").write_text(SigningKey.from_passphrase(passphrase).secret.hex() + "\n")
        extra = '\n[ground_station]\nsigning_key_file = "gcs.key"\n'
        options = [f"--cmd=signing key {passphrase}"]
    path = mission_file(tmp_path, 6, extra=extra)
    mavproxy = Console(
        [
            sys.executable,
            mavproxy_exe(),
            f"--master=udpin:127.0.0.1:{port}",
            "--mav20",
            "--streamrate=-1",  # the planner asks the vehicles for their streams, not MAVProxy
            f"--state-basedir={tmp_path}",
            *options,
        ],
        tmp_path,
    )
    planner = None
    try:
        planner = planner_run(path, tmp_path, "--forward", f"udpout:127.0.0.1:{port}", "--speedup", "20")
        detected: set[int] = set()
        while len(detected) < COUNT:
            detected.add(int(mavproxy.expect(r"Detected vehicle (\d+):1 ", 60).group(1)))
        planner.expect(r"the search begins", 120)
        mavproxy.type("vehicle 3")
        mavproxy.type("mode RTL")
        planner.expect(r"operator \(udpout:[\d.:]+\): MAV_CMD_DO_SET_MODE RTL passed to vehicle 3", 60)
        planner.expect(r"vehicle 3: taken by the operator \(mode RTL\), left the search", 60)
        assert finish(planner, 300) == 0, "".join(planner.transcript[-20:])
    finally:
        if planner is not None:
            stop(planner)
        mavproxy.close()
    assert detected == set(range(1, COUNT + 1))
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["stopped_by"] in (StopReason.MAX_GENERATIONS.value, StopReason.EVIDENCE.value)
    assert data["vehicles_taken_by_operator"] == [3] and 3 in data["vehicles_landed"]
    assert data["per_vehicle"]["3"]["landed_reason"] == "taken by the operator (RTL)"
    assert data["ground_station"]["operator_frames_relayed"] > 0
