"""Quicker variants of the closed-loop test site (tests/data/gs-two-sources.toml), for tests/ only.

The closed-loop tests fly sitl_mock vehicles over UDP; the mock's speed-up governor holds them
near 9x real time on a 2-core machine, so their wall time is the mission's time on the vehicles'
clock. ``quick_site_text`` keeps the site, the vehicles, the sources and the engine of
gs-two-sources.toml and changes only how long the mission takes on that clock:

- the copters fly at 3 m/s instead of 1 m/s: the engine's search is the same generation by
  generation (the in-process simulation flies the same 29/26/46 generations for seeds 1/2/3 at
  either speed), each flight a third as long;
- the stall backstop is 15 quiet generations instead of 40 (seeds 1-3 of the in-process
  simulation still end with both sources declared; with 10, seed 3 stops short of the second).

A test that needs the original file (its mission time, its stall count) keeps using it.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GS_SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"

QUICK_SPEED = 3.0
QUICK_STALL = 15


def quick_site_text(speed: float = QUICK_SPEED, stall_generations: int = QUICK_STALL) -> str:
    """gs-two-sources.toml with the swarm's speed and the stall backstop replaced."""
    text = GS_SITE.read_text(encoding="utf-8")
    edits = {
        "speed = 1.0\n": f"speed = {speed!r}\n",
        "stall_generations = 40\n": f"stall_generations = {stall_generations}\n",
    }
    for old, new in edits.items():
        assert text.count(old) == 1, f"{GS_SITE.name} no longer has exactly one {old.strip()!r}"
        text = text.replace(old, new)
    return text


def write_quick_site(directory: Path, name: str = "gs-quick.toml", **kwargs: float) -> Path:
    """Write ``quick_site_text(**kwargs)`` into ``directory`` and return its path."""
    path = directory / name
    path.write_text(quick_site_text(**kwargs), encoding="utf-8")  # type: ignore[arg-type]
    return path
