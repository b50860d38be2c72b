"""Reading a mission file: TOML -> validated ``Mission``, or one clear ``MissionError``.

Mission files are written by hand, so every way one can be wrong ends in a single line that names
the file, the key, what is wrong and what is allowed (tests/test_bad_missions.py holds a corpus).
The checks here are the ones no single field can make: the file's encoding, TOML syntax, nesting,
and numbers no mission needs (NaN, infinities, magnitudes past ``NUMBER_LIMIT``, dates).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

import pydantic

from planner.mission.schema import Mission

_ADAPTER = pydantic.TypeAdapter(Mission)

NUMBER_LIMIT = 1e12
"""No mission value (metres, seconds, hours, counts, sensor units) comes near this; past it a number
is a typo or an attack, and floats lose the precision the engines need."""
_LIMIT_TEXT = "numbers must be finite and at most 1e12 in size"
MAX_BYTES = 1 << 20
"""The shipped missions are a few kilobytes; a larger file is not a hand-written mission."""
MAX_DEPTH = 16
"""The schema nests four levels deep; a document nested far deeper is not a mission."""
_UNWRAP_OPTIONAL = (typing.Union, types.UnionType)
_TOML_WORDING = {"Cannot overwrite a value": "a key is set twice"}
_PYDANTIC_WORDING = {
    "Input should be an object": "Input should be a table ([section] or { key = value, ... })",
    "Input should be a valid array": "Input should be an array ([ ... ])",
    " after validation": "",
}


class MissionError(ValueError):
    """A mission file that cannot be flown; the message names the file, the key and the reason."""


def _key(loc: tuple) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif not str(item).startswith(("function-", "tagged-union", "kind=")):
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def _unwrap(tp: Any) -> Any:
    """``Annotated[X, ...]`` and ``X | None`` -> X."""
    while typing.get_origin(tp) is typing.Annotated or typing.get_origin(tp) in _UNWRAP_OPTIONAL:
        tp = next((a for a in typing.get_args(tp) if a is not type(None)), None)
    return tp


def _table_keys(loc: tuple) -> list[str]:
    """The keys the table holding ``loc``'s last key accepts (for "unknown key" messages)."""
    tp: Any = Mission
    for part in [p for p in loc[:-1] if not str(p).startswith(("function-", "tagged-union"))]:
        tp = _unwrap(tp)
        if isinstance(part, int):
            tp = typing.get_args(tp)[0] if typing.get_origin(tp) is tuple else None
        elif dataclasses.is_dataclass(tp):
            tp = typing.get_type_hints(tp, include_extras=True).get(part)
        else:
            return []
    tp = _unwrap(tp)
    return [f.name for f in dataclasses.fields(tp)] if dataclasses.is_dataclass(tp) else []


def _describe(error: dict) -> str:
    loc = tuple(error["loc"])
    key = _key(loc)
    message = error["msg"].removeprefix("Value error, ")
    for old, new in _PYDANTIC_WORDING.items():
        message = message.replace(old, new)
    if error["type"] == "unexpected_keyword_argument":
        allowed = _table_keys(loc)
        return f"{key}: unknown key" + (f" (allowed: {', '.join(allowed)})" if allowed else "")
    if error["type"].startswith("missing"):
        return f"{key}: required key is missing"
    got = error.get("input")
    text = repr(got)
    shown = "" if isinstance(got, dict | list) or got is None else f" (got {_clip(text)})"
    return f"{key}: {message}{shown}" if key else f"{message}{shown}"


def _clip(text: str, width: int = 60) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


def _check_values(value: Any, key: str, depth: int = 0) -> None:
    """Reject what TOML allows but no mission means: NaN, inf, huge numbers, dates, deep nesting."""
    where = key if len(key) <= 80 else key[:77] + "..."
    if depth > MAX_DEPTH:
        raise ValueError(f"{where}: nested more than {MAX_DEPTH} levels deep (a mission nests at most 4)")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_values(v, f"{key}.{k}" if key else str(k), depth + 1)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_values(v, f"{key}[{i}]", depth + 1)
    elif isinstance(value, bool):
        return
    elif isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: {value} is not allowed ({_LIMIT_TEXT})")
    elif isinstance(value, int | float) and abs(value) > NUMBER_LIMIT:
        shown = f"{value:.6g}" if isinstance(value, float) else f"an integer of {value.bit_length()} bits"
        raise ValueError(f"{where}: {shown} is too large ({_LIMIT_TEXT})")
    elif isinstance(value, datetime.date | datetime.time):
        raise ValueError(f"{where}: a date or time ({value}) is not allowed here (no mission key takes one)")


def parse_mission(data: dict, source: str = "<mission>") -> Mission:
    """Validate an already-parsed TOML document (strict types: no strings for numbers)."""
    if not data:
        raise MissionError(
            f"{source}: the mission is empty: it needs [site], [area], [swarm] and [algorithm]"
        )
    try:
        _check_values(data, "")
    except ValueError as exc:
        raise MissionError(f"{source}: {exc}") from None
    try:
        return _ADAPTER.validate_json(json.dumps(data, default=str), strict=True)
    except pydantic.ValidationError as exc:
        errors = exc.errors()
        first = _describe(errors[0])
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise MissionError(f"{source}: {first}{more}") from None


def parse_mission_text(text: str, source: str = "<mission>") -> Mission:
    """A mission file's text -> ``Mission`` (also how ``planner replay`` reads the logged copy)."""
    if text.startswith("\ufeff"):
        raise MissionError(
            f"{source}: starts with a byte-order mark (U+FEFF): save the file as UTF-8 without a BOM"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        reason = str(exc)
        for old, new in _TOML_WORDING.items():
            reason = reason.replace(old, new)
        raise MissionError(f"{source}: not valid TOML ({reason})") from None
    except ValueError as exc:  # int() past Python's digit limit, raised through tomllib
        reason = "an integer of more than 4300 digits" if "digits" in str(exc) else str(exc)
        raise MissionError(f"{source}: not valid TOML for a mission: {reason} ({_LIMIT_TEXT})") from None
    except RecursionError:
        raise MissionError(
            f"{source}: not valid TOML for a mission: arrays or tables nested too deeply to read"
        ) from None
    return parse_mission(data, source)


def _decode(raw: bytes, path: Path) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        hint = " (it looks like UTF-16)" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise MissionError(
            f"{path}: not UTF-8 text{hint}: byte 0x{raw[exc.start]:02x} at line {line}, column {column} "
            "(a mission file must be UTF-8 TOML)"
        ) from None


def load_mission(path: str | Path) -> Mission:
    path = Path(path)
    try:
        if path.is_dir():
            raise MissionError(f"{path}: is a directory, not a mission file")
        if path.exists() and not path.is_file():  # a device or a pipe could be read forever
            raise MissionError(f"{path}: not a regular file (a mission file is a TOML text file)")
        if path.exists() and path.stat().st_size > MAX_BYTES:
            size = path.stat().st_size
            raise MissionError(f"{path}: {size} bytes is too large for a mission file (at most {MAX_BYTES})")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MissionError(f"{path}: no such mission file") from None
    except OSError as exc:
        raise MissionError(f"{path}: cannot read mission file ({exc.strerror or exc})") from None
    return _relative_to(parse_mission_text(_decode(raw, path), str(path)), path.parent)


def _relative_to(mission: Mission, folder: Path) -> Mission:
    """Paths in the mission (the signing key file) taken relative to the mission file's folder."""
    gs = mission.ground_station
    if gs.signing_key_file is None:
        return mission
    key_file = str(folder / Path(gs.signing_key_file).expanduser())
    return dataclasses.replace(mission, ground_station=dataclasses.replace(gs, signing_key_file=key_file))
