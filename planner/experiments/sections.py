"""Sections of docs/results.md that separate commands regenerate, between marker comments.

``planner experiment paper`` rewrites the whole file but keeps every marked section it finds;
``planner experiment layouts`` replaces (or appends) its own section and leaves the rest alone.
"""

from __future__ import annotations

import re
from pathlib import Path

_SECTION = re.compile(r"<!-- begin section: (?P<key>[\w-]+) -->\n.*?<!-- end section: (?P=key) -->\n", re.S)


def marked(key: str, body: str) -> str:
    """``body`` between the markers of section ``key``."""
    return f"<!-- begin section: {key} -->\n{body.rstrip()}\n<!-- end section: {key} -->\n"


def sections(text: str) -> dict[str, str]:
    """Every marked section of ``text``, markers included, by key."""
    return {m["key"]: m[0] for m in _SECTION.finditer(text)}


def replace_section(text: str, key: str, body: str) -> str:
    """``text`` with section ``key`` set to ``body`` (appended at the end if it was absent)."""
    block = marked(key, body)
    if key in sections(text):
        return _SECTION.sub(lambda m: block if m["key"] == key else m[0], text)
    return text.rstrip("\n") + "\n\n" + block


def write_section(path: Path, key: str, body: str) -> None:
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    path.write_text(replace_section(old, key, body), encoding="utf-8")


def write_keeping_sections(path: Path, text: str) -> None:
    """Write ``text`` to ``path``, keeping the marked sections the old file had and ``text`` lacks."""
    old = sections(path.read_text(encoding="utf-8")) if path.exists() else {}
    for key, block in old.items():
        if key not in sections(text):
            text = text.rstrip("\n") + "\n\n" + block
    path.write_text(text, encoding="utf-8")
