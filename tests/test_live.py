"""The live view: `planner run --live` and `planner replay LOG --live`, watched by a client speaking the
Foxglove WebSocket protocol as the Foxglove app does, against real mock vehicles over UDP."""

from __future__ import annotations

import contextlib
import io
import json
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.sync.client import ClientConnection, connect

from planner.log.reader import read_log
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "tests" / "data" / "busy-two-sources.toml"
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
"""What the Foxglove app offers."""
CONNECT_S = 90.0
RUN_S = 600.0
MESSAGE_DATA = 1
_MESSAGE_HEAD = struct.Struct("<BIQ")  # opcode, subscription id, timestamp (ns)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _planner(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "planner.cli", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _stop(process: subprocess.Popen[str]) -> tuple[str, str]:
    if process.poll() is None:
        process.kill()
    return process.communicate(timeout=30)


@dataclass
class Client:
    """The app's side of the protocol: advertised channels, subscriptions, decoded message data."""

    ws: ClientConnection
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    topics: dict[str, int] = field(default_factory=dict)
    subscribed: dict[int, str] = field(default_factory=dict)
    """subscription id -> topic"""

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub = len(self.subscribed) + 1
            self.subscribed[sub] = topic
            subs.append({"id": sub, "channelId": self.topics[topic]})
        if subs:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def events(self, deadline: float) -> Iterator[tuple[str, Any]]:
        """("advertise", [topics]) and ("message", (topic, timestamp, json)) until the server closes
        the connection or the deadline passes."""
        while time.monotonic() < deadline:
            try:
                frame = self.ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            except (ConnectionClosed, TimeoutError):
                return
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    new = []
                    for c in op["channels"]:
                        self.channels[c["id"]] = c
                        self.topics[c["topic"]] = c["id"]
                        new.append(c["topic"])
                    yield "advertise", new
                continue
            opcode, sub, stamp = _MESSAGE_HEAD.unpack_from(frame)
            assert opcode == MESSAGE_DATA
            yield "message", (self.subscribed[sub], stamp, json.loads(bytes(frame[_MESSAGE_HEAD.size :])))


def _connect(port: int, process: subprocess.Popen[str]) -> Client:
    """Connect once the server listens (bounded), as a user does after the command prints the address."""
    deadline = time.monotonic() + CONNECT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            _, err = process.communicate()
            pytest.fail(f"the planner ended before its live view listened: {process.returncode}\n{err}")
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=5)  # type: ignore[arg-type]
        except (OSError, InvalidHandshake, InvalidURI, TimeoutError):
            time.sleep(0.1)  # poll interval of a bounded loop waiting for the server to listen
            continue
        assert ws.subprotocol in SUBPROTOCOLS
        return Client(ws)
    pytest.fail(f"no live view on port {port} within {CONNECT_S:g} s")


@dataclass(frozen=True)
class LiveRun:
    log: Path
    result: Path
    topics: frozenset[str]
    fixes: dict[int, dict[str, Any]]
    planner: dict[str, list[Any]]
    """/planner/* topic -> the messages received on it"""
    returncode: int
    stderr: str


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> LiveRun:
    """One mission of 10 mock vehicles watched live from start to end (the server closes the
    connection when the log is finished): every vehicle's fix channel subscribed as it is advertised."""
    tmp = tmp_path_factory.mktemp("live")
    log, result, port = tmp / "flight.mcap", tmp / "result.json", _free_port()
    process = _planner(
        "run",
        str(MISSION),
        "--seed",
        "1",
        "--live",
        f"127.0.0.1:{port}",
        "--log",
        str(log),
        "--result",
        str(result),
    )
    fixes: dict[int, dict[str, Any]] = {}
    planner: dict[str, list[Any]] = {}
    try:
        client = _connect(port, process)
        with client.ws:
            for kind, data in client.events(time.monotonic() + RUN_S):
                if kind == "advertise":
                    client.subscribe([t for t in data if t.endswith("/fix") or t.startswith("/planner/")])
                elif data[0].startswith("/planner/"):
                    planner.setdefault(data[0], []).append(data[2])
                else:
                    topic, _, fix = data
                    fixes.setdefault(int(topic.split("/")[2]), fix)
        _, stderr = process.communicate(timeout=RUN_S)
    finally:
        _, tail = _stop(process)
    return LiveRun(log, result, frozenset(client.topics), fixes, planner, process.returncode, stderr + tail)


def test_run_live_serves_a_fix_of_every_vehicle_near_the_mission_origin(live_run):
    origin = load_mission(MISSION).site.origin
    assert live_run.returncode == 0, live_run.stderr
    assert sorted(live_run.fixes) == list(range(1, 11))
    for sysid, fix in live_run.fixes.items():
        assert fix["frame_id"] == f"vehicle{sysid}"
        assert set(fix) >= {"timestamp", "latitude", "longitude", "altitude", "position_covariance"}
        assert abs(fix["latitude"] - origin.latitude) < 0.001  # the site is 30 m across
        assert abs(fix["longitude"] - origin.longitude) < 0.001


def test_run_live_advertises_the_logs_json_channels_and_no_raw_frames(live_run):
    assert "live view: ws://127.0.0.1:" in live_run.stderr
    for topic in ("/planner/map", "/planner/generation", "/planner/event", "/planner/result"):
        assert topic in live_run.topics
    for sysid in range(1, 11):
        assert f"/vehicle/{sysid}/in/NAMED_VALUE_FLOAT" in live_run.topics
        assert f"/vehicle/{sysid}/in/SYS_STATUS" in live_run.topics
    assert not [t for t in live_run.topics if "/mavlink/" in t]
    logged = read_log(live_run.log)
    assert not logged.truncated
    json_topics = {c.topic for c in logged.channels if c.encoding == "json"}
    assert live_run.topics == json_topics


def test_run_live_serves_the_map_and_every_generation_as_the_log_has_them(live_run):
    logged = read_log(live_run.log)
    maps = live_run.planner["/planner/map"]
    assert maps and all(json.loads(m["geojson"])["type"] == "FeatureCollection" for m in maps)
    assert any("declared source" in json.dumps(m) for m in maps)
    # A client subscribes only after the channel is advertised, i.e. after the first generation was
    # published: what came before its subscription reached the server is missed, except the newest,
    # which is sent again (latched) on subscribing and may arrive beside or after a live one.
    # From the first generation the client holds on, every generation must come, in order.
    received = [g["generation"] for g in live_run.planner["/planner/generation"]]
    logged_numbers = [g.generation for g in logged.generations]
    first = min(received)
    assert sorted(set(received)) == [n for n in logged_numbers if n >= first]
    assert first <= logged_numbers[len(logged_numbers) // 2], (received, logged_numbers)
    live = [n for i, n in enumerate(received) if n > max(received[:i], default=-1)]
    assert live == sorted(set(received))


def test_a_latched_topic_is_sent_again_to_a_client_that_subscribes_after_it_was_published():
    from planner.log import records as r
    from planner.log.live import FoxgloveSink, LiveAddress

    sink = FoxgloveSink(LiveAddress("127.0.0.1", _free_port()))
    schema = json.dumps(r.RESULT_SCHEMA).encode()
    sink.publish(r.RESULT_TOPIC, "planner.Result", schema, "json", b'{"stopped_by": "done"}', 5)
    sink.start()
    try:
        with connect(f"ws://127.0.0.1:{sink.address.port}", subprotocols=SUBPROTOCOLS) as ws:  # type: ignore[arg-type]
            client = Client(ws)
            received = []
            for kind, data in client.events(time.monotonic() + CONNECT_S):
                if kind == "advertise":
                    client.subscribe(data)
                    assert sink.wait_for_subscriber(CONNECT_S)
                    sink.close()  # the resend happens here, before the server stops
                else:
                    received.append(data)
    finally:
        sink.close()
    assert received == [(r.RESULT_TOPIC, 5, {"stopped_by": "done"})]


def test_replay_live_publishes_every_generation_of_the_log(live_run):
    logged = read_log(live_run.log)
    assert logged.generations
    port = _free_port()
    process = _planner("replay", str(live_run.log), "--live", str(port), "--rate", "20")
    received = []
    try:
        client = _connect(port, process)
        with client.ws:
            for kind, data in client.events(time.monotonic() + RUN_S):
                if kind == "advertise" and "/planner/generation" in data:
                    client.subscribe(["/planner/generation"])
                elif kind == "message":
                    received.append(data[2])
        _, stdout_err = process.communicate(timeout=RUN_S)
        assert process.returncode == 0, stdout_err
    finally:
        _stop(process)
    assert [g["generation"] for g in received] == [g.generation for g in logged.generations]


def test_the_log_writer_without_live_never_imports_foxglove(tmp_path):
    code = (
        "import sys; from planner.log.process import LogProcess; "
        "from planner.log.writer import MissionLog; print('foxglove' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


@pytest.mark.parametrize(
    "value, words",
    [
        ("70000", "port 70000 out of range"),
        ("0", "port 0 out of range"),
        ("localhost:http", "expected PORT or HOST:PORT"),
        ("host:", "expected PORT or HOST:PORT"),
    ],
)
def test_a_bad_live_address_is_one_line_and_exit_2(value, words, tmp_path):
    for command in (["run", str(MISSION)], ["replay", str(tmp_path / "none.mcap")]):
        run = subprocess.run(
            [sys.executable, "-m", "planner.cli", *command, "--live", value],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert run.returncode == 2
        assert words in run.stderr and len(run.stderr.strip().splitlines()) == 1
        assert "Traceback" not in run.stderr


def test_live_written_before_the_mission_file_says_to_put_the_file_first():
    from planner.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as ended:
        main(["run", "--live", str(MISSION)])
    assert ended.value.code == 2
    assert "is a file: write the file before --live" in err.getvalue()
    assert f"planner run {MISSION} --live" in err.getvalue()


def test_a_live_port_in_use_stops_run_before_any_vehicle_starts(tmp_path, live_run):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        for command in (
            ["run", str(MISSION), "--log", str(tmp_path / "x.mcap")],
            ["replay", str(live_run.log)],
        ):
            run = subprocess.run(
                [sys.executable, "-m", "planner.cli", *command, "--live", f"127.0.0.1:{port}"],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert run.returncode == 2, run.stderr
            lines = run.stderr.strip().splitlines()
            assert len(lines) == 1 and f"--live 127.0.0.1:{port}: cannot listen there" in lines[0], lines
            assert "Traceback" not in run.stderr
            assert "mock vehicles" not in run.stdout + run.stderr
        assert not (tmp_path / "x.mcap").exists()


def test_a_port_taken_after_the_check_is_reported_by_the_writer_and_leaves_no_log(tmp_path):
    """The race the early check cannot close: the writer's server fails to listen, the planner hears
    it on the status pipe before any vehicle flies, and the empty log file is removed."""
    from planner import __version__
    from planner.log.live import LiveAddress, LiveError
    from planner.log.process import LogProcess
    from planner.log.records import RunInfo

    mission = load_mission(MISSION)
    info = RunInfo(1, (1,), __version__, str(MISSION), "2026-01-01T00:00:00Z")
    path = tmp_path / "flight.mcap"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LiveError, match=f"--live 127.0.0.1:{port}: cannot listen there"):
            LogProcess(path, mission, MISSION.read_text(), info, live=LiveAddress("127.0.0.1", port))
    assert not path.exists()


def test_the_planners_and_every_vehicles_map_channels_are_advertised_before_anything_is_logged(tmp_path):
    """A client that connects as soon as the live view listens is told of the planner's channels and
    every vehicle's fix in the first advertise: channels made later raced the client's subscription
    in foxglove-sdk 0.30.3 ("Unknown channel ID"), and that client never got them."""
    from planner import __version__
    from planner.log import records as r
    from planner.log.live import LiveAddress
    from planner.log.process import LogProcess
    from planner.log.records import RunInfo, fix_topic

    mission = load_mission(MISSION)
    info = RunInfo(1, (3, 1, 7), __version__, str(MISSION), "2026-01-01T00:00:00Z")
    port = _free_port()
    with LogProcess(
        tmp_path / "flight.mcap", mission, MISSION.read_text(), info, live=LiveAddress("127.0.0.1", port)
    ):
        ws = connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=30)  # type: ignore[arg-type]
        with ws:
            client = Client(ws)
            first = next(data for kind, data in client.events(time.monotonic() + 30) if kind == "advertise")
    planner = {r.EVENT_TOPIC, r.GENERATION_TOPIC, r.RESULT_TOPIC, r.MAP_TOPIC}
    assert {fix_topic(s) for s in (1, 3, 7)} | planner <= set(first), first


def test_the_shipped_layout_is_json_and_names_only_topics_the_live_view_serves(live_run):
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    paths = [p["value"] for c in panels.values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in panels.values() if "topicPath" in c]
    paths += [t for c in panels.values() for t in c.get("topicColors", {})]
    assert len(paths) >= 20

    def served(path: str) -> bool:
        return any(path == t or path.startswith((f"{t}.", f"{t}{{")) for t in live_run.topics)

    assert [p for p in paths if not served(p)] == []

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else [*leaves(node["first"]), *leaves(node["second"])]

    assert sorted(leaves(layout["layout"])) == sorted(panels)


def test_live_without_the_foxglove_sdk_is_one_line_and_exit_2(tmp_path):
    blocked = (
        "import sys; sys.modules['foxglove'] = None; from planner.cli import main; raise SystemExit(main())"
    )
    run_it = ["run", str(MISSION), "--log", str(tmp_path / "x.mcap")]
    for command in (run_it, ["replay", str(tmp_path / "x")]):
        run = subprocess.run(
            [sys.executable, "-c", blocked, *command, "--live"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert run.returncode == 2, run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and "--live needs the Foxglove SDK" in lines[0], lines
    assert not (tmp_path / "x.mcap").exists()


def test_an_unknown_live_host_is_one_line_and_exit_2(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "planner.cli", "run", str(MISSION), "--live", "no-such-host.invalid:8765"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "--live no-such-host.invalid:8765: unknown host" in lines[0], lines


def test_replay_to_and_live_together_is_refused_in_one_line(live_run):
    both = ["replay", str(live_run.log), "--to", "udpout:127.0.0.1:9", "--live"]
    run = subprocess.run(
        [sys.executable, "-m", "planner.cli", *both],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2
    assert run.stderr.strip() == (
        "planner replay: error: --to and --live cannot be used together (run one replay for each)"
    )
