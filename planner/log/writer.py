"""The flight log writer: every MAVLink frame, decoded copies, map layers and the planner's record.

Chunked and zstd-compressed by the ``mcap`` library, with its summary and indexes when the file is
finished. Crash safety: chunks are small and the writer flushes at least every ``flush_s`` wall
seconds, so a process killed with SIGKILL leaves every chunk but the last second or so readable;
``close()`` (also on Ctrl-C or an exception, through ``with``) writes the summary.

Memory: the library keeps every chunk's index (with one message-index offset per channel in the
chunk: hundreds with 200 vehicles) in memory until the summary is written, some 26 kB a chunk and
tens of thousands of chunks in a two-hour mission. ``ChunkIndexSpill`` keeps them in an anonymous
temporary file instead, so the writer's memory stays flat and the file is the same, indexes and all
(dropping the message indexes would also bound it, but Foxglove's indexed reader refuses chunk
indexes without them).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import struct
import tempfile
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from importlib import metadata
from pathlib import Path
from types import FrameType, TracebackType
from typing import IO, Any, Protocol

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer
from pymavlink.dialects.v20 import ardupilotmega as mav

from planner.engine import ClassicalCSA
from planner.engine.territory import Territory
from planner.log import records as r
from planner.loop import Generation
from planner.mission.geo import to_geodetic
from planner.mission.schema import Mission

CHUNK_BYTES = 64 * 1024
FLUSH_S = 0.5


class LogError(RuntimeError):
    """A log that cannot be written or read; the message names the file and the reason."""


class LiveSink(Protocol):
    """Where every message the log writes is also sent (``planner.log.live.FoxgloveSink``)."""

    def declare(self, topic: str, schema_name: str, schema_data: bytes, encoding: str) -> object: ...

    def publish(
        self, topic: str, schema_name: str, schema_data: bytes, encoding: str, data: bytes, log_ns: int
    ) -> None: ...

    def close(self) -> None: ...


class ChunkIndexSpill:
    """The ``append`` and iteration the ``mcap`` Writer uses on its list of chunk indexes, backed by an
    unlinked temporary file: each index is written out as its MCAP record when its chunk is done, and
    the records are copied back, one at a time, into the summary."""

    def __init__(self, directory: Path) -> None:
        self._file = tempfile.TemporaryFile(dir=directory, prefix=".chunk-indexes-")  # noqa: SIM115 (close())
        self.count = 0

    def append(self, index: ChunkIndex) -> None:
        record = RecordBuilder()
        index.write(record)
        self._file.write(record.end())
        self.count += 1

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[_Record]:
        self._file.flush()
        self._file.seek(0)
        for _ in range(self.count):
            head = self._file.read(9)  # opcode and length of a record this class wrote
            yield _Record(head + self._file.read(struct.unpack_from("<Q", head, 1)[0]))

    def close(self) -> None:
        self._file.close()


@dataclasses.dataclass(frozen=True)
class _Record:
    """One serialised record; ``write`` is all the Writer asks of the chunk indexes it holds."""

    data: bytes

    def write(self, stream: RecordBuilder) -> None:
        stream.write(self.data)


def mcap_writer(file: IO[bytes], chunk_bytes: int, spill: ChunkIndexSpill | None) -> Writer:
    """The library's Writer (zstd, CRCs on the data too) with its chunk indexes kept in ``spill``.

    The list lives in a name-mangled attribute; if a future ``mcap`` renames it this warns and
    keeps them in memory, as the library does (a mission still flies and logs; tests/test_log_memory.py
    fails, which is where the team hears of it).
    """
    writer = Writer(file, chunk_size=chunk_bytes, compression=CompressionType.ZSTD, enable_data_crcs=True)
    if spill is None:
        return writer
    if getattr(writer, _CHUNK_INDEXES, None) != []:
        warnings.warn(
            f"mcap {metadata.version('mcap')}: the Writer no longer keeps its chunk indexes in a list; "
            "they stay in memory (a long mission's log writer grows)",
            stacklevel=2,
        )
        return writer
    setattr(writer, _CHUNK_INDEXES, spill)
    return writer


_CHUNK_INDEXES = "_Writer__chunk_indices"


class MissionLog:
    """One mission's MCAP file. Not thread-safe by design need, but locked: taps, events and the
    observer all run in the ground station's thread, and the lock makes a stray caller harmless."""

    def __init__(
        self,
        path: Path,
        mission: Mission,
        mission_text: str,
        info: r.RunInfo,
        chunk_bytes: int = CHUNK_BYTES,
        flush_s: float = FLUSH_S,
        spill_chunk_indexes: bool = True,
        live: LiveSink | None = None,
    ) -> None:
        """``spill_chunk_indexes=False`` leaves them in the library's list, in memory (for
        benchmarks/log_memory.py, which measures what the spill saves); ``live`` is handed every
        message as it is written (its topic, schema and encoded data), and closed with the log."""
        self.path = path
        self.mission = mission
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = path.open("wb")
            self._spill = ChunkIndexSpill(path.parent)
        except OSError as exc:
            raise LogError(f"{path}: cannot write the log ({exc.strerror or exc})") from None
        self._writer = mcap_writer(self._file, chunk_bytes, self._spill if spill_chunk_indexes else None)
        self._writer.start(profile=r.PROFILE, library=f"planner {info.planner_version}")
        self._lock = threading.Lock()
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._live = live
        self._schema_data: dict[int, tuple[str, bytes]] = {0: ("", b"")}
        self._channel_info: dict[int, tuple[str, str, str, bytes]] = {}
        """channel -> (topic, encoding, schema name, schema data), for the live sink."""
        self._counters: dict[int, int] = {}
        self._decoded_channels: dict[tuple[int, str, str], int] = {}
        """(sysid, direction, message type) -> channel: the per-frame lookup without formatting a topic."""
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self.closed = False
        self._writing = False
        self._interrupted = False
        self._previous_sigint: object = None
        if threading.current_thread() is threading.main_thread() and (
            signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            self._previous_sigint = signal.signal(signal.SIGINT, self._on_sigint)
        now = time.time_ns()
        self._writer.add_attachment(now, now, r.MISSION_ATTACHMENT, "application/toml", mission_text.encode())
        self._writer.add_metadata(r.RUN_METADATA, info.to_metadata())
        self._writer.add_metadata(r.PARAMETERS_METADATA, _parameters(mission))
        self._map((), now)
        self._writer.flush()
        if live is not None:
            # every channel known in advance exists before the live view listens: foxglove-sdk 0.30.3
            # answers "Unknown channel ID" to a client that subscribes at once to a channel made
            # while it is connected (4 runs in 6 here under load: an event, generation or result
            # channel, a vehicle's fix), and that client never gets the channel (docs/live.md)
            known = [(r.EVENT_TOPIC, r.EVENT_SCHEMA), (r.GENERATION_TOPIC, r.GENERATION_SCHEMA)]
            known += [(r.RESULT_TOPIC, r.RESULT_SCHEMA)]
            known += [(r.fix_topic(sysid), r.LOCATION_FIX_SCHEMA) for sysid in info.vehicles]
            for topic, schema in known:
                live.declare(topic, schema["title"], json.dumps(schema).encode(), "json")

    # -- Ctrl-C never lands inside a write -------------------------------------------------------

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        """A Ctrl-C in the middle of a record would leave a chunk whose index points at nothing: it is
        raised as soon as the record is written instead."""
        if self._writing:
            self._interrupted = True
        else:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def _guard(self) -> Iterator[None]:
        with self._lock:
            self._writing = True
            try:
                yield
            finally:
                self._writing = False
        if self._interrupted:
            self._interrupted = False
            raise KeyboardInterrupt

    # -- channels ----------------------------------------------------------------------------------

    def _schema(self, schema: dict[str, Any]) -> int:
        name = schema["title"]
        if name not in self._schemas:
            data = json.dumps(schema).encode()
            self._schemas[name] = self._writer.register_schema(name, "jsonschema", data)
            self._schema_data[self._schemas[name]] = (name, data)
        return self._schemas[name]

    def _channel(
        self, topic: str, encoding: str, schema_id: int, metadata: dict[str, str] | None = None
    ) -> int:
        if topic not in self._channels:
            channel = self._writer.register_channel(topic, encoding, schema_id, metadata or {})
            self._channels[topic] = channel
            self._channel_info[channel] = (topic, encoding, *self._schema_data[schema_id])
        return self._channels[topic]

    def _json(self, topic: str, schema: dict[str, Any], data: Any, log_ns: int) -> None:
        channel = self._channel(topic, "json", self._schema(schema))
        self._add(channel, r.dumps(data), log_ns)

    def _add(self, channel: int, data: bytes, log_ns: int, sequence: int | None = None) -> None:
        if sequence is None:
            sequence = self._counters.get(channel, 0)
            self._counters[channel] = sequence + 1
        self._writer.add_message(channel, log_ns, data, log_ns, sequence)
        if self._live is not None:
            topic, encoding, schema_name, schema_data = self._channel_info[channel]
            self._live.publish(topic, schema_name, schema_data, encoding, data, log_ns)
        if time.monotonic() - self._last_flush >= self._flush_s:
            self.flush()

    @property
    def chunk_count(self) -> int:
        """Chunks finished so far: the length of the Writer's chunk-index store."""
        return len(getattr(self._writer, _CHUNK_INDEXES, ()))

    def flush(self) -> None:
        """End the current chunk and hand it to the OS: what a SIGKILL cannot take away."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    # -- what the ground station sees ----------------------------------------------------------------

    def tap(self, direction: str, sysid: int, frame: bytes, wall_s: float) -> None:
        """One MAVLink frame crossing a vehicle's link (``planner.mavlink.link.Tap``)."""
        with self._guard():
            if self.closed:
                return
            log_ns = int(wall_s * 1e9)
            topic = r.frame_topic(sysid, direction)
            channel = self._channel(topic, r.FRAME_ENCODING, 0, {"sysid": str(sysid), "direction": direction})
            seq = frame[4] if frame[:1] == b"\xfd" else frame[2]
            self._add(channel, frame, log_ns, seq)
            self._decoded(direction, sysid, frame, log_ns)

    def _decoded(self, direction: str, sysid: int, frame: bytes, log_ns: int) -> None:
        try:
            msg = self._parser.decode(bytearray(frame))
        except Exception:  # pymavlink raises its own MAVError and assorted others; the raw frame is logged
            return
        kind = msg.get_type()
        key = (sysid, direction, kind)
        channel = self._decoded_channels.get(key)
        if channel is None:
            try:
                schema = r.message_schema(kind)
            except (AttributeError, KeyError):
                return
            channel = self._channel(r.decoded_topic(sysid, direction, kind), "json", self._schema(schema))
            self._decoded_channels[key] = channel
        self._add(channel, r.dumps(r.decoded_json(msg)), log_ns)
        if kind == "GLOBAL_POSITION_INT" and direction == "in" and msg.get_srcSystem() == sysid:
            fix = {
                "timestamp": {"sec": log_ns // 1_000_000_000, "nsec": log_ns % 1_000_000_000},
                "frame_id": f"vehicle{sysid}",
                "latitude": msg.lat / 1e7,
                "longitude": msg.lon / 1e7,
                "altitude": msg.alt / 1000.0,
                "position_covariance": [0.0] * 9,
                "position_covariance_type": 0,
            }
            self._json(r.fix_topic(sysid), r.LOCATION_FIX_SCHEMA, fix, log_ns)

    def event(self, text: str, log_ns: int | None = None) -> None:
        with self._guard():
            if not self.closed:
                self._json(r.EVENT_TOPIC, r.EVENT_SCHEMA, {"text": text}, log_ns or time.time_ns())

    def generation(self, g: Generation, engine: ClassicalCSA) -> None:
        """The planner's record of one generation, and the map as it stands after it."""
        self.generation_json(generation_record(g, engine, self.mission).to_json(), time.time_ns())

    def generation_json(self, record: dict[str, Any], log_ns: int) -> None:
        """``generation`` with the record already built (how the writer process gets it); the map is
        drawn here from the record's territories, off the ground station's path to the next targets."""
        with self._guard():
            if self.closed:
                return
            self._json(r.GENERATION_TOPIC, r.GENERATION_SCHEMA, record, log_ns)
            territories = [Territory.from_dict(t) for t in record["territories"]]
            self._map(territories, log_ns)

    def result(self, data: dict[str, Any], log_ns: int | None = None) -> None:
        with self._guard():
            if not self.closed:
                self._json(r.RESULT_TOPIC, r.RESULT_SCHEMA, data, log_ns or time.time_ns())

    def _map(self, territories: Sequence[Territory], log_ns: int) -> None:
        geojson = site_geojson(self.mission, territories)
        self._json(r.MAP_TOPIC, r.GEOJSON_SCHEMA, {"geojson": json.dumps(geojson)}, log_ns)

    # -- the end -------------------------------------------------------------------------------------

    def close(self) -> None:
        """Write the summary and indexes; idempotent."""
        with self._guard():
            if self.closed:
                return
            self.closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()
                self._spill.close()
                if self._live is not None:
                    self._live.close()
                if self._previous_sigint is not None:
                    signal.signal(signal.SIGINT, self._previous_sigint)  # type: ignore[arg-type]
                    self._previous_sigint = None

    def __enter__(self) -> MissionLog:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def generation_record(g: Generation, engine: ClassicalCSA, mission: Mission) -> r.GenerationRecord:
    """What the log keeps of a generation. Built between one generation's readings and the next
    targets, while the vehicles wait: numpy's ``tolist`` gives the floats without a Python loop."""
    best = engine.best
    territories = tuple(t.to_dict() for t in getattr(engine, "territories", []))
    report, path = g.report, g.report.path
    return r.GenerationRecord(
        generation=g.targets.generation,
        robot_ids=tuple(_ints(g.targets.robot_ids)),
        targets=tuple(map(tuple, _floats(g.targets.positions, 2))),
        reported_ids=tuple(_ints(report.robot_ids)),
        positions=tuple(map(tuple, _floats(report.positions, 2))),
        readings=tuple(_floats(report.readings)),
        distances=tuple(_floats(report.distances)),
        elapsed_s=float(report.elapsed_s),
        rejoined=tuple(_ints(report.rejoined)),
        search_time_s=float(g.search_time_s),
        best=None
        if best is None
        else {"position": [float(best[0][0]), float(best[0][1])], "reading": float(best[1])},
        territories=territories,
        declared_sources=tuple(declared_sources(engine, mission)),
        path=None
        if path is None
        else {
            "robot_ids": _ints(path.robot_ids),
            "positions": _floats(path.positions, 2),
            "readings": _floats(path.readings),
        },
        dropped=None if report.dropped is None else tuple(_ints(report.dropped)),
    )


def _ints(values: Sequence[int] | np.ndarray) -> list[int]:
    return np.asarray(values, dtype=np.int64).reshape(-1).tolist()


def _floats(values: Sequence[float] | np.ndarray, columns: int | None = None) -> list[Any]:
    array = np.asarray(values, dtype=float)
    return (array.reshape(-1) if columns is None else array.reshape(-1, columns)).tolist()


def declared_sources(engine: ClassicalCSA, mission: Mission) -> list[dict[str, float]]:
    territories = list(getattr(engine, "territories", []))
    if not territories:
        return []
    xy = np.array([t.source for t in territories], dtype=float).reshape(-1, 2)
    lat, lon, _ = to_geodetic(mission.site.origin, xy[:, 0], xy[:, 1], 0.0)  # one call: pymap3d is slow
    return [
        {"x": x, "y": y, "lat": la, "lon": lo, "concentration": float(t.source_reading)}
        for (x, y), la, lo, t in zip(
            xy.tolist(), np.ravel(lat).tolist(), np.ravel(lon).tolist(), territories, strict=True
        )
    ]


def _lonlat(mission: Mission, x: float, y: float) -> list[float]:
    lat, lon, _ = to_geodetic(mission.site.origin, x, y, 0.0)
    return [round(float(lon), 8), round(float(lat), 8)]


def _square(mission: Mission, cx: float, cy: float, half: float) -> list[list[float]]:
    corners = [(cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half), (cx - half, cy + half)]
    ring = [_lonlat(mission, x, y) for x, y in corners]
    return [*ring, ring[0]]


def site_geojson(mission: Mission, territories: Sequence[Territory] = ()) -> dict[str, Any]:
    """The search area, the territories' squares and the declared sources, for Foxglove's map panel."""
    a = mission.area
    area = [
        _lonlat(mission, x, y)
        for x, y in ((a.x_min, a.y_min), (a.x_max, a.y_min), (a.x_max, a.y_max), (a.x_min, a.y_max))
    ]
    features: list[dict[str, Any]] = [
        {
            "type": "Feature",
            "properties": {"name": "search area", "style": {"color": "#3070ff", "fill": False}},
            "geometry": {"type": "Polygon", "coordinates": [[*area, area[0]]]},
        }
    ]
    half = mission.algorithm.territory_side / 2.0
    for k, t in enumerate(territories):
        features.append(
            {
                "type": "Feature",
                "properties": {"name": f"territory {k + 1}", "style": {"color": "#ff8000"}},
                "geometry": {
                    "type": "MultiPolygon",
                    "coordinates": [[_square(mission, x, y, half)] for x, y in t.squares],
                },
            }
        )
        features.append(
            {
                "type": "Feature",
                "properties": {"name": f"declared source {k + 1}", "concentration": t.source_reading},
                "geometry": {"type": "Point", "coordinates": _lonlat(mission, *t.source)},
            }
        )
    return {"type": "FeatureCollection", "features": features}


def _parameters(mission: Mission) -> dict[str, str]:
    """The mission as resolved (defaults filled in), one JSON value per section."""
    out = {}
    for f in dataclasses.fields(mission):
        value = getattr(mission, f.name)
        out[f.name] = json.dumps(
            dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value, default=str
        )
    return out
