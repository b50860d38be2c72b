"""The flight log of a closed-loop mission against sitl_mock over real UDP: nothing the links carried
is missing, byte for byte, and the logged mission re-runs exactly."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from closed_loop_sites import write_quick_site
from mcap.reader import make_reader

from planner.field import fly
from planner.log import MissionLog
from planner.log import records as r
from planner.log.reader import read_log
from planner.log.replay import verify
from planner.mission import load_mission
from planner.mission.schema import VehicleLink
from sitl_mock.fleet import FleetConfig, fleet_from_mission

ROOT = Path(__file__).resolve().parent.parent
SEED = 1


class Recorder:
    """What one mock vehicle put on the wire and what it took off it, frame by frame."""

    def __init__(self, link) -> None:  # type: ignore[no-untyped-def]
        self.link = link
        self.sent: list[bytes] = []
        self.received: list[bytes] = []
        write, receive = link._write, link.receive

        def recording_write(data: bytes, now_s: float) -> None:
            before = link.stats.sent
            write(data, now_s)
            if link.stats.sent > before:  # only what really left the socket
                self.sent.append(bytes(data))

        def recording_receive(ready, now_s):  # type: ignore[no-untyped-def]
            msgs = list(receive(ready, now_s))  # the mock yields them datagram by datagram
            self.received.extend(bytes(m.get_msgbuf()) for m in msgs)
            return msgs

        link._write, link.receive = recording_write, recording_receive


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """One logged mission of the closed-loop test site against 16 mock vehicles, at 3 m/s with a stall
    backstop of 15 (tests/closed_loop_sites.py: the same vehicles, sources and engine)."""
    site = write_quick_site(tmp_path_factory.mktemp("site"))
    mission = load_mission(site)
    # the mock shares this process (and its GIL) with the ground station and an in-process log: the
    # old 50 Hz wall-clock cap and no governor keep this near its old quarter minute (what is tested
    # here is the log, not the pace)
    quick = FleetConfig(speedup=100, seed=SEED, max_wall_rate_hz=50.0, govern=False)
    mock = fleet_from_mission(mission, mission.swarm.robots, quick, connect="udpin:127.0.0.1:0")
    recorders = {s: Recorder(v.link) for s, v in mock.vehicles.items()}
    mock.start()
    path = tmp_path_factory.mktemp("flight") / "mission.mcap"
    try:
        links = [VehicleLink(f"udpout:127.0.0.1:{mock.address(s)[1]}", s) for s in range(1, 17)]
        info = r.RunInfo(SEED, tuple(v.sysid for v in links), "test", str(site), "2026-01-01T00:00:00Z")
        with MissionLog(path, mission, site.read_text(), info) as log:
            result = fly(mission, links, SEED, events=lambda text: None, log=log)
        contents = read_log(path, keep_frames=True)
        out_counts = {s: len(contents.frames.get(r.frame_topic(s, "out"), [])) for s in recorders}
        # every datagram the ground station sent is on loopback: wait (bounded) until the mock read it
        settled: Callable[[object], bool] = lambda fleet: all(  # noqa: E731
            len(recorders[s].received) >= n for s, n in out_counts.items()
        )
        assert mock.wait_until(settled, timeout_s=10.0)
    finally:
        mock.stop()
    return result, contents, recorders, path


def test_every_frame_sent_and_received_is_in_the_log_byte_for_byte(flown):
    result, log, recorders, _ = flown
    # the 50 Hz wall-clock cap makes the gas readings on the vehicles' clock as sparse as the machine
    # is busy, so a starved run may spend its flight-time budget before the stall rule ends it
    assert result.stopped_by in ("stalled: no new territory", "flight-time budget spent")
    assert not log.truncated and log.indexed
    for sysid, rec in recorders.items():
        out = log.frames[r.frame_topic(sysid, "out")]
        # what the ground station sent = what the mock received: same count, same bytes, same order
        assert [data for _, data in out] == rec.received, sysid
        assert len(out) == rec.link.stats.received
        # what the ground station received: every frame its link delivered (the link's own count) ...
        got = [data for _, data in log.frames[r.frame_topic(sysid, "in")]]
        link = result.fleet.links[sysid]
        assert len(got) == link.received and link.bad == 0, sysid
        # ... and those are the mock's frames, byte for byte and in order. A frame the mock sent and the
        # log lacks was lost before the ground station's socket (a full UDP buffer on a loaded machine:
        # the link counts it as a sequence gap) or sent after the link was closed (the tail). The
        # sequence is 8 bits: a run of lost frames is counted modulo 256 (CI once lost 647, counted 391).
        skipped, tail = _subsequence(got, rec.sent)
        assert skipped >= link.sequence_gaps, (sysid, skipped, link.sequence_gaps)
        assert (skipped - link.sequence_gaps) % 256 == 0, (sysid, skipped, link.sequence_gaps)
        assert len(got) + skipped + tail == len(rec.sent) == rec.link.stats.sent
        assert skipped < len(got), (sysid, skipped, len(got))  # a loaded machine loses some, not most
        # MCAP sequence = MAVLink sequence, and the ground station's sequence numbers advance by one
        for topic in (r.frame_topic(sysid, "in"), r.frame_topic(sysid, "out")):
            assert all(seq == data[4] for seq, data in log.frames[topic])
        seqs = [seq for seq, _ in out]
        assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs)), seqs[:20]


def _subsequence(got: list[bytes], sent: list[bytes]) -> tuple[int, int]:
    """How many of ``sent`` are skipped between the frames of ``got`` and after the last of them;
    fails if ``got`` is not ``sent`` with some frames left out (order and bytes kept)."""
    k = skipped = 0
    for frame in got:
        start = k
        while k < len(sent) and sent[k] != frame:
            k += 1
        assert k < len(sent), f"logged frame {frame!r} was never sent (after mock frame {start})"
        skipped += k - start
        k += 1
    return skipped, len(sent) - k


def test_the_log_has_its_summary_decoded_messages_and_location_fixes(flown):
    _, log, recorders, path = flown
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        assert s.statistics.message_count == log.message_count
        schemas = {x.name for x in s.schemas.values()}
        assert {
            "foxglove.LocationFix",
            "foxglove.GeoJSON",
            "planner.Generation",
            "mavlink.HEARTBEAT",
        } <= schemas
        for _, _, message in reader.iter_messages(
            topics=[r.decoded_topic(4, "out", "SET_POSITION_TARGET_GLOBAL_INT")]
        ):
            decoded = json.loads(message.data)
            assert decoded["target_system"] == 4 and decoded["type_mask"] == 3576
            break
        else:
            pytest.fail("no decoded position target for vehicle 4")
    counts = {c.topic: c.messages for c in log.channels}
    for sysid in recorders:
        decoded = sum(n for t, n in counts.items() if t.startswith(f"/vehicle/{sysid}/in/"))
        assert decoded == counts[r.frame_topic(sysid, "in")]
        assert counts[r.fix_topic(sysid)] == counts[r.decoded_topic(sysid, "in", "GLOBAL_POSITION_INT")] > 0
    assert log.result is not None and log.result["stopped_by"] == "stalled: no new territory"
    assert len(log.generations) == log.result["generations"] + 1  # generation 0 is the deployment


def test_every_schema_of_the_flown_log_is_json_schema_and_its_messages_conform(flown):
    jsonschema = pytest.importorskip("jsonschema")
    from test_log_files import FOXGLOVE_LOCATION_FIX

    _, _, _, path = flown
    foxglove = jsonschema.Draft202012Validator(FOXGLOVE_LOCATION_FIX)
    validators, checked = {}, {}
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts = summary.statistics.channel_message_counts
        used = {c.schema_id for c in summary.channels.values() if counts.get(c.id, 0) and c.schema_id}
        for schema, channel, message in reader.iter_messages():
            if schema is None:
                continue
            if schema.id not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            if checked.get(channel.id, 0) < 20:  # the first few of every channel
                data = json.loads(message.data)
                validators[schema.id].validate(data)
                if schema.name == "foxglove.LocationFix":
                    foxglove.validate(data)
                checked[channel.id] = checked.get(channel.id, 0) + 1
    # every schema with messages was checked: one per MAVLink message type seen, and the planner's own
    assert set(validators) == used
    names = {summary.schemas[i].name for i in used}
    assert {
        "foxglove.LocationFix",
        "planner.Generation",
        "mavlink.HEARTBEAT",
        "mavlink.GLOBAL_POSITION_INT",
    } <= names


def test_verify_reproduces_the_flown_mission_and_catches_a_changed_reading(flown, tmp_path):
    from test_log_files import tamper_reading

    _, log, _, path = flown
    check = verify(log)
    assert check.ok, check.divergence
    assert check.generations == len(log.generations)
    tampered = tmp_path / "tampered.mcap"
    robot = tamper_reading(path, tampered, generation=10, index=2)
    assert robot > 0
    run = subprocess.run(
        [sys.executable, "-m", "planner.cli", "replay", str(tampered), "--verify"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert run.returncode == 1, run.stdout[-2000:]
    assert "diverged at generation 11, vehicle " in run.stderr, run.stderr
    assert "target: logged (" in run.stderr and "replayed (" in run.stderr
