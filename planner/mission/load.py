"""Reading a mission file: TOML -> validated ``Mission``, or one clear ``MissionError``."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pydantic

from planner.mission.schema import Mission

_ADAPTER = pydantic.TypeAdapter(Mission)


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


def _describe(error: dict) -> str:
    key = _key(tuple(error["loc"]))
    message = error["msg"].removeprefix("Value error, ")
    if error["type"] == "unexpected_keyword_argument":
        return f"{key}: unknown key"
    if error["type"].startswith("missing"):
        return f"{key}: required key is missing"
    got = error.get("input")
    shown = "" if isinstance(got, dict | list) or got is None else f" (got {got!r})"
    return f"{key}: {message}{shown}" if key else f"{message}{shown}"


def parse_mission(data: dict, source: str = "<mission>") -> Mission:
    """Validate an already-parsed TOML document (strict types: no strings for numbers)."""
    try:
        return _ADAPTER.validate_json(json.dumps(data, default=str), strict=True)
    except pydantic.ValidationError as exc:
        errors = exc.errors()
        first = _describe(errors[0])
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise MissionError(f"{source}: {first}{more}") from None


def load_mission(path: str | Path) -> Mission:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(f"{path}: no such mission file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError(f"{path}: cannot read mission file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{path}: not valid TOML ({exc})") from None
    return _relative_to(parse_mission(data, str(path)), path.parent)


def _relative_to(mission: Mission, folder: Path) -> Mission:
    """Paths in the mission (the signing key file) taken relative to the mission file's folder."""
    gs = mission.ground_station
    if gs.signing_key_file is None:
        return mission
    key_file = str(folder / Path(gs.signing_key_file).expanduser())
    return dataclasses.replace(mission, ground_station=dataclasses.replace(gs, signing_key_file=key_file))
