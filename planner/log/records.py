"""What a flight log holds: topic names, JSON Schemas, and the planner's own records.

One module for the layout so the writer, the reader, replay and recover agree on it. Topics:

- ``/vehicle/{sysid}/mavlink/{in|out}``: raw MAVLink frames, message encoding ``mavlink2``, MCAP
  sequence = MAVLink sequence number ("in": received by the ground station, "out": sent by it);
- ``/vehicle/{sysid}/{in|out}/{MESSAGE}``: the same messages decoded, JSON, one schema per type;
- ``/vehicle/{sysid}/fix``: ``foxglove.LocationFix`` from each GLOBAL_POSITION_INT (Foxglove's map);
- ``/planner/map``: ``foxglove.GeoJSON`` of the area, the territories and the declared sources;
- ``/planner/generation``: one ``planner.Generation`` per generation (what the engine was told);
- ``/planner/event``, ``/planner/result``: the ground station's events and the mission's result.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

FRAME_ENCODING = "mavlink2"
GENERATION_TOPIC = "/planner/generation"
MAP_TOPIC = "/planner/map"
EVENT_TOPIC = "/planner/event"
RESULT_TOPIC = "/planner/result"
MISSION_ATTACHMENT = "mission.toml"
RUN_METADATA = "planner.run"
PARAMETERS_METADATA = "planner.parameters"
PROFILE = "planner-flight-log"
DIRECTIONS = ("in", "out")


def frame_topic(sysid: int, direction: str) -> str:
    return f"/vehicle/{sysid}/mavlink/{direction}"


def decoded_topic(sysid: int, direction: str, message_type: str) -> str:
    return f"/vehicle/{sysid}/{direction}/{message_type}"


def fix_topic(sysid: int) -> str:
    return f"/vehicle/{sysid}/fix"


def parse_frame_topic(topic: str) -> tuple[int, str] | None:
    """``(sysid, direction)`` of a raw-frame topic, None for any other topic."""
    parts = topic.split("/")
    if len(parts) == 5 and parts[1] == "vehicle" and parts[3] == "mavlink" and parts[4] in DIRECTIONS:
        try:
            return int(parts[2]), parts[4]
        except ValueError:
            return None
    return None


def parse_decoded_topic(topic: str) -> tuple[int, str, str] | None:
    """``(sysid, direction, message type)`` of a decoded-message topic, None otherwise."""
    parts = topic.split("/")
    if len(parts) == 5 and parts[1] == "vehicle" and parts[3] in DIRECTIONS:
        try:
            return int(parts[2]), parts[3], parts[4]
        except ValueError:
            return None
    return None


# -- JSON Schemas ---------------------------------------------------------------------------------

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "required": ["sec", "nsec"],
}

LOCATION_FIX_SCHEMA: dict[str, Any] = {
    "title": "foxglove.LocationFix",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "latitude": {"type": "number"},
        "longitude": {"type": "number"},
        "altitude": {"type": "number"},
        "position_covariance": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
        "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]},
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
"""Foxglove's published ``foxglove.LocationFix`` (its required fields; the optional ones left out)."""

GEOJSON_SCHEMA: dict[str, Any] = {
    "title": "foxglove.GeoJSON",
    "type": "object",
    "properties": {"geojson": {"type": "string", "description": "GeoJSON data encoded as a UTF-8 string"}},
    "required": ["geojson"],
}

_POINT = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
_POINTS = {"type": "array", "items": _POINT}
_NUMBERS = {"type": "array", "items": {"type": "number"}}
_IDS = {"type": "array", "items": {"type": "integer"}}

GENERATION_SCHEMA: dict[str, Any] = {
    "title": "planner.Generation",
    "description": "One generation of the mission loop: the engine's targets and what it was told.",
    "type": "object",
    "properties": {
        "generation": {"type": "integer", "minimum": 0},
        "robot_ids": _IDS,
        "targets": _POINTS,
        "reported_ids": _IDS,
        "positions": _POINTS,
        "readings": _NUMBERS,
        "distances": _NUMBERS,
        "elapsed_s": {"type": "number"},
        "rejoined": _IDS,
        "search_time_s": {"type": "number"},
        "best": {
            "type": ["object", "null"],
            "properties": {"position": _POINT, "reading": {"type": "number"}},
        },
        "territories": {"type": "array", "items": {"type": "object"}},
        "declared_sources": {"type": "array", "items": {"type": "object"}},
        "path": {
            "type": ["object", "null"],
            "description": "Readings along the flights (FlightReport.path), when the fleet took them.",
            "properties": {"robot_ids": _IDS, "positions": _POINTS, "readings": _NUMBERS},
        },
    },
    "required": [
        "generation",
        "robot_ids",
        "targets",
        "reported_ids",
        "positions",
        "readings",
        "distances",
        "elapsed_s",
        "rejoined",
        "search_time_s",
    ],
}

EVENT_SCHEMA: dict[str, Any] = {
    "title": "planner.Event",
    "type": "object",
    "properties": {"text": {"type": "string"}},
    "required": ["text"],
}

RESULT_SCHEMA: dict[str, Any] = {
    "title": "planner.Result",
    "description": "The mission's result, as `planner run --result` writes it.",
    "type": "object",
    "properties": {"stopped_by": {"type": "string"}, "generations": {"type": "integer"}},
    "required": ["stopped_by"],
}

_JSON_TYPES = {"float": "number", "double": "number", "char": "string"}


@functools.cache
def message_schema(message_type: str) -> dict[str, Any]:
    """A JSON Schema for one MAVLink message type, from pymavlink's definition (units as descriptions).

    Cached: the writer asks for it with every frame. Do not modify the returned dict."""
    cls = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{message_type}")]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    units = getattr(cls, "fieldunits_by_name", {}) or {}
    properties: dict[str, Any] = {"mavpackettype": {"type": "string", "const": message_type}}
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        scalar = _JSON_TYPES.get(ctype, "integer")
        if scalar == "number":
            scalar_schema: dict[str, Any] = {"type": ["number", "null"]}  # NaN is written as null
        else:
            scalar_schema = {"type": scalar}
        if lengths.get(name, 0) and ctype != "char":
            schema: dict[str, Any] = {"type": "array", "items": scalar_schema, "maxItems": lengths[name]}
        else:
            schema = scalar_schema
        if name in units:
            schema = {**schema, "description": units[name]}
        properties[name] = schema
    return {
        "title": f"mavlink.{message_type}",
        "type": "object",
        "properties": properties,
        "required": ["mavpackettype", *cls.fieldnames],
    }


def decoded_json(msg: mav.MAVLink_message) -> dict[str, Any]:
    """The message's fields as JSON-safe values (NaN and infinities as null, bytes as lists)."""
    out: dict[str, Any] = {}
    for key, value in msg.to_dict().items():
        out[key] = _json_safe(value)
    return out


def _json_safe(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bytes | bytearray):
        return list(value)
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def dumps(data: Any) -> bytes:
    return json.dumps(data, separators=(",", ":"), allow_nan=False).encode()


# -- the planner's records ------------------------------------------------------------------------


@dataclass(frozen=True)
class GenerationRecord:
    """One logged generation: the engine's targets and what the vehicles reported, exactly.

    Floats go through JSON with ``repr`` precision, so a replayed engine is told bit for bit what the
    flying one was told.
    """

    generation: int
    robot_ids: tuple[int, ...]
    targets: tuple[tuple[float, float], ...]
    reported_ids: tuple[int, ...]
    positions: tuple[tuple[float, float], ...]
    readings: tuple[float, ...]
    distances: tuple[float, ...]
    elapsed_s: float
    rejoined: tuple[int, ...]
    search_time_s: float
    best: dict[str, Any] | None = None
    territories: tuple[dict[str, Any], ...] = ()
    declared_sources: tuple[dict[str, Any], ...] = ()
    path: dict[str, Any] | None = None
    """The readings along the flights ({robot_ids, positions, readings}), so a replay is told them too."""
    dropped: tuple[int, ...] | None = None
    """Asynchronous dispatch: the robots the report took out of the search (FlightReport.dropped)."""

    @property
    def lost(self) -> tuple[int, ...]:
        """Robots given a target that did not report back."""
        if self.dropped is not None:
            return self.dropped
        reported = set(self.reported_ids)
        return tuple(r for r in self.robot_ids if r not in reported)

    def to_json(self) -> dict[str, Any]:
        return {
            "generation": self.generation,
            "robot_ids": list(self.robot_ids),
            "targets": [list(p) for p in self.targets],
            "reported_ids": list(self.reported_ids),
            "positions": [list(p) for p in self.positions],
            "readings": list(self.readings),
            "distances": list(self.distances),
            "elapsed_s": self.elapsed_s,
            "rejoined": list(self.rejoined),
            "search_time_s": self.search_time_s,
            "best": self.best,
            "territories": list(self.territories),
            "declared_sources": list(self.declared_sources),
            "path": self.path,
            **({} if self.dropped is None else {"dropped": list(self.dropped)}),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> GenerationRecord:
        def points(key: str) -> tuple[tuple[float, float], ...]:
            return tuple((float(x), float(y)) for x, y in data[key])

        return cls(
            generation=int(data["generation"]),
            robot_ids=tuple(int(r) for r in data["robot_ids"]),
            targets=points("targets"),
            reported_ids=tuple(int(r) for r in data["reported_ids"]),
            positions=points("positions"),
            readings=tuple(float(r) for r in data["readings"]),
            distances=tuple(float(d) for d in data["distances"]),
            elapsed_s=float(data["elapsed_s"]),
            rejoined=tuple(int(r) for r in data["rejoined"]),
            search_time_s=float(data["search_time_s"]),
            best=data.get("best"),
            territories=tuple(data.get("territories", ())),
            declared_sources=tuple(data.get("declared_sources", ())),
            path=data.get("path"),
            dropped=None if data.get("dropped") is None else tuple(int(r) for r in data["dropped"]),
        )


@dataclass(frozen=True)
class RunInfo:
    """The run's metadata record: enough to rebuild the engine exactly as ``planner run`` built it."""

    seed: int
    vehicles: tuple[int, ...]
    """System ids in link order: the engine's robot ids, in the order it was built with."""
    planner_version: str
    mission_path: str
    started_utc: str

    def to_metadata(self) -> dict[str, str]:
        return {
            "seed": str(self.seed),
            "vehicles": json.dumps(list(self.vehicles)),
            "planner_version": self.planner_version,
            "mission_path": self.mission_path,
            "started_utc": self.started_utc,
        }

    @classmethod
    def from_metadata(cls, data: dict[str, str]) -> RunInfo:
        return cls(
            seed=int(data["seed"]),
            vehicles=tuple(int(v) for v in json.loads(data["vehicles"])),
            planner_version=data.get("planner_version", "?"),
            mission_path=data.get("mission_path", ""),
            started_utc=data.get("started_utc", ""),
        )
