"""Flight logs written by MissionLog and read back with the mcap library: schemas, truncation, recover,
and the deterministic re-run (here on an in-process simulated mission; test_log_ground_station.py
does the same against sitl_mock over UDP)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import McapReader, make_reader
from mcap.writer import Writer
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.experiments.montecarlo import build_trial
from planner.log import LogError, MissionLog
from planner.log import records as r
from planner.log.reader import read_log
from planner.log.recover import recover
from planner.log.replay import summary, verify
from planner.loop import run_mission
from planner.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"

# Foxglove's published foxglove.LocationFix JSON Schema (foxglove-sdk schemas/jsonschema), the fields
# and constraints a map panel relies on; the optional heading/velocity/color/metadata are not written.
FOXGLOVE_LOCATION_FIX = {
    "title": "foxglove.LocationFix",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "frame_id": {"type": "string"},
        "latitude": {"type": "number"},
        "longitude": {"type": "number"},
        "altitude": {"type": "number"},
        "position_covariance": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
        "position_covariance_type": {"oneOf": [{"const": 0}, {"const": 1}, {"const": 2}, {"const": 3}]},
    },
    "required": [
        "timestamp",
        "frame_id",
        "latitude",
        "longitude",
        "altitude",
        "position_covariance",
        "position_covariance_type",
    ],
}


def _frames(sysid: int, count: int) -> list[bytes]:
    """Real MAVLink 2 frames as a vehicle sends them (packed with an advancing sequence number)."""
    enc = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    out = []
    for k in range(count):
        msg = (
            mavlink2.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3)
            if k % 2
            else mavlink2.MAVLink_global_position_int_message(
                k * 100, 514545000 + k, -25879000 - k, 20000 + k, 8000, 0, 0, 0, 65535
            )
        )
        out.append(bytes(msg.pack(enc)))
        enc.seq = (enc.seq + 1) % 256
    return out


def write_simulated_log(
    path: Path, seed: int = 5, flush_s: float = 0.5, log_class: type = MissionLog
) -> None:
    """A simulated mission of the closed-loop test site, logged as planner run logs it, plus frames."""
    mission = load_mission(SITE)
    engine, fleet, _ = build_trial(mission, seed, 0)
    info = r.RunInfo(seed, tuple(range(1, 17)), "test", str(SITE), "2026-01-01T00:00:00Z")
    frames = {s: iter(_frames(s, 400)) for s in (1, 2)}
    wall = [1.7e9]
    extra = {"chunk_bytes": 4096} if log_class is MissionLog else {}
    with log_class(path, mission, SITE.read_text(), info, flush_s=flush_s, **extra) as log:

        def observe(g):  # type: ignore[no-untyped-def]
            log.generation(g, engine)
            for sysid, it in frames.items():
                for frame in [next(it, None) for _ in range(6)]:
                    if frame is not None:
                        wall[0] += 0.01
                        log.tap("in", sysid, frame, wall[0])
            log.event(f"generation {g.targets.generation} done")

        outcome = run_mission(engine, fleet, mission.stop, observer=observe)
        log.result({"stopped_by": outcome.stop_reason.value, "generations": outcome.generations})


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("log") / "sim.mcap"
    write_simulated_log(path)
    return path


def test_the_mcap_reader_opens_the_log_with_its_summary_and_every_schema_is_json_schema(simulated):
    jsonschema = pytest.importorskip("jsonschema")
    with simulated.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None and s.chunk_indexes
        assert s.statistics.chunk_count > 1  # small chunks: a crash loses little
        topics = {c.topic for c in s.channels.values()}
        assert {r.GENERATION_TOPIC, r.MAP_TOPIC, r.EVENT_TOPIC, r.RESULT_TOPIC, r.fix_topic(1)} <= topics
        assert r.frame_topic(1, "in") in topics and r.decoded_topic(2, "in", "HEARTBEAT") in topics
        validators = {}
        for schema in s.schemas.values():
            assert schema.encoding == "jsonschema"
            doc = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(doc)
            validators[schema.id] = jsonschema.Draft202012Validator(doc)
        checked = 0
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                validators[schema.id].validate(json.loads(message.data))
                checked += 1
            else:
                assert channel.message_encoding == r.FRAME_ENCODING and channel.schema_id == 0
                assert message.sequence == message.data[4]  # MCAP sequence = MAVLink sequence
        assert checked > 100
        attachments = list(reader.iter_attachments())
        assert [a.name for a in attachments] == [r.MISSION_ATTACHMENT]
        assert attachments[0].data == SITE.read_bytes()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata[r.RUN_METADATA]["seed"] == "5"
        assert json.loads(metadata[r.PARAMETERS_METADATA]["algorithm"])["name"] == "improved-paper"


def test_location_fixes_validate_against_foxglove_published_schema(simulated):
    jsonschema = pytest.importorskip("jsonschema")
    validator = jsonschema.Draft202012Validator(FOXGLOVE_LOCATION_FIX)
    fixes = 0
    with simulated.open("rb") as f:
        for schema, _, message in make_reader(f).iter_messages(topics=[r.fix_topic(1), r.fix_topic(2)]):
            assert schema.name == "foxglove.LocationFix"
            fix = json.loads(message.data)
            validator.validate(fix)
            assert 51.45 < fix["latitude"] < 51.46 and -2.59 < fix["longitude"] < -2.58
            fixes += 1
    assert fixes > 0
    log = read_log(simulated)
    counts = {c.topic: c.messages for c in log.channels}
    for sysid in (1, 2):  # one fix per GLOBAL_POSITION_INT received
        assert counts[r.fix_topic(sysid)] == counts[r.decoded_topic(sysid, "in", "GLOBAL_POSITION_INT")]


def test_map_layer_is_geojson_with_the_area_territories_and_declared_sources(simulated):
    with simulated.open("rb") as f:
        maps = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[r.MAP_TOPIC])]
    last = json.loads(maps[-1]["geojson"])
    assert last["type"] == "FeatureCollection"
    kinds = [feature["geometry"]["type"] for feature in last["features"]]
    assert kinds[0] == "Polygon" and "MultiPolygon" in kinds and "Point" in kinds
    log = read_log(simulated)
    assert kinds.count("Point") == len(log.generations[-1].declared_sources) > 0


def test_verify_reproduces_every_target_of_a_logged_mission(simulated):
    log = read_log(simulated)
    assert not log.truncated and log.indexed and log.generations
    check = verify(log)
    assert check.ok, check.divergence
    assert check.generations == len(log.generations)
    data = summary(log)
    assert data["generations"] == len(log.generations) and data["site"] == "Closed-loop test site"
    assert data["sources"] and data["message_counts"]["HEARTBEAT in"] > 0


def copy_all_but_messages(reader: McapReader, writer: Writer) -> dict[int, int]:
    """Schemas, channels, attachments and metadata of ``reader``'s log into a started ``writer``;
    the writer's channel id for each of the reader's."""
    s = reader.get_summary()
    assert s is not None
    schemas = {sid: writer.register_schema(x.name, x.encoding, x.data) for sid, x in s.schemas.items()}
    channels = {
        cid: writer.register_channel(c.topic, c.message_encoding, schemas.get(c.schema_id, 0), c.metadata)
        for cid, c in s.channels.items()
    }
    for a in reader.iter_attachments():
        writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
    for m in reader.iter_metadata():
        writer.add_metadata(m.name, m.metadata)
    return channels


def tamper_reading(source: Path, target: Path, generation: int, index: int, delta: float = 5.0) -> int:
    """Copy ``source`` with one reading of one generation raised by ``delta`` (far above any real one:
    the new best); returns the robot it belongs to."""
    robot = -1
    with source.open("rb") as f, target.open("wb") as out:
        reader = make_reader(f)
        writer = Writer(out)
        writer.start()
        channels = copy_all_but_messages(reader, writer)
        for _, channel, message in reader.iter_messages():
            data = message.data
            if channel.topic == r.GENERATION_TOPIC:
                record = json.loads(data)
                if record["generation"] == generation:
                    record["readings"][index] += delta
                    robot = record["reported_ids"][index]
                    data = json.dumps(record).encode()
            writer.add_message(
                channels[channel.id], message.log_time, data, message.publish_time, message.sequence
            )
        writer.finish()
    return robot


def test_a_changed_reading_makes_verify_fail_at_the_next_generation(simulated, tmp_path):
    tampered = tmp_path / "tampered.mcap"
    tamper_reading(simulated, tampered, generation=6, index=3)
    check = verify(read_log(tampered))
    assert not check.ok and check.divergence is not None
    assert check.divergence.generation == 7 and check.divergence.what == "target"
    assert check.divergence.vehicle in range(1, 17)
    assert check.generations == 7  # generations 0..6 reproduced, 7 diverged


def test_a_log_cut_at_random_offsets_replays_reports_the_truncation_and_recovers(tmp_path):
    path = tmp_path / "full.mcap"
    write_simulated_log(path, seed=6, flush_s=0.0)
    full = read_log(path)
    data = path.read_bytes()
    rng = np.random.default_rng(7)
    offsets = [3, 8, 200, *sorted(int(x) for x in rng.integers(300, len(data) - 1, size=6))]
    previous = -1
    for offset in offsets:
        cut = tmp_path / f"cut-{offset}.mcap"
        cut.write_bytes(data[:offset])
        if offset < 8:
            with pytest.raises(LogError, match="truncated within its first bytes"):
                read_log(cut)
            continue
        log = read_log(cut)
        assert log.truncated and not log.indexed and log.problem
        assert log.message_count <= full.message_count
        assert log.message_count >= previous  # a longer prefix never holds less
        previous = log.message_count
        assert log.generations == full.generations[: len(log.generations)]
        summary(log)
        if log.run is not None and log.mission_text is not None:
            assert verify(log).ok
        out = tmp_path / f"recovered-{offset}.mcap"
        done = recover(cut, out)
        assert done.truncated and done.messages == log.message_count
        with out.open("rb") as f:
            s = make_reader(f).get_summary()
            assert s is not None and s.statistics is not None
            assert s.statistics.message_count == log.message_count
        again = read_log(out)
        assert not again.truncated and again.indexed and again.generations == log.generations


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["replay", "no-such.mcap"], "no such log file"),
        (["replay", "pyproject.toml"], "not an MCAP file"),
        (["replay", "tests"], "is a directory"),
        (["replay", "x.mcap", "--bogus"], "unrecognized arguments"),
        (["log", "recover", "pyproject.toml", "out.mcap"], "not an MCAP file"),
        (["log", "recover", "only-one.mcap"], "required"),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(args, message):
    run = _planner(*args)
    assert run.returncode == 2, run.stderr
    assert message in run.stderr and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert "Traceback" not in run.stderr


def test_replay_cli_summary_json_and_verify(simulated, tmp_path):
    run = _planner("replay", str(simulated), "--json", "--verify")
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert data["complete"] and data["verify"]["ok"] and data["generations"] > 0
    text = _planner("replay", str(simulated))
    assert text.returncode == 0 and "complete" in text.stdout and "source 1" in text.stdout
    tampered = tmp_path / "t.mcap"
    tamper_reading(simulated, tampered, generation=4, index=0)
    bad = _planner("replay", str(tampered), "--verify")
    assert bad.returncode == 1
    assert "generation 5, vehicle" in bad.stderr and "logged (" in bad.stderr and "replayed (" in bad.stderr


def test_the_indexed_fast_path_reads_what_the_linear_reader_reads(simulated):
    fast, linear = read_log(simulated), read_log(simulated, keep_frames=True)
    assert fast.indexed and linear.indexed and not fast.truncated and not linear.truncated
    for name in (
        "generations",
        "events",
        "result",
        "message_count",
        "start_ns",
        "end_ns",
        "run",
        "mission_text",
    ):
        assert getattr(fast, name) == getattr(linear, name), name
    assert [(c.topic, c.messages) for c in fast.channels] == [(c.topic, c.messages) for c in linear.channels]
    assert summary(fast) == summary(linear)


def test_ctrl_c_during_a_write_is_raised_after_the_record_is_complete(tmp_path):
    import os
    import signal

    mission = load_mission(SITE)
    info = r.RunInfo(1, (1,), "test", str(SITE), "2026-01-01T00:00:00Z")
    path = tmp_path / "sigint.mcap"
    with MissionLog(path, mission, SITE.read_text(), info) as log:
        writer = log._writer
        add = writer.add_message

        def interrupted_add(*args, **kwargs):  # type: ignore[no-untyped-def]
            os.kill(os.getpid(), signal.SIGINT)  # delivered at once, in the middle of the record
            add(*args, **kwargs)

        writer.add_message = interrupted_add
        with pytest.raises(KeyboardInterrupt):
            log.event("written whole")
        writer.add_message = add
        log.event("after")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert read_log(path).events == ("written whole", "after")


def test_the_writer_process_logs_what_the_in_process_writer_logs(simulated, tmp_path):
    from planner.log.process import LogProcess

    path = tmp_path / "process.mcap"
    write_simulated_log(path, log_class=LogProcess)
    by_process, in_process = read_log(path, keep_frames=True), read_log(simulated, keep_frames=True)
    assert by_process.indexed and not by_process.truncated
    assert by_process.generations == in_process.generations and by_process.events == in_process.events
    assert by_process.frames == in_process.frames and by_process.result == in_process.result
    assert [(c.topic, c.messages) for c in by_process.channels] == [
        (c.topic, c.messages) for c in in_process.channels
    ]
    assert verify(by_process).ok
