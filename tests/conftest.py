"""Shared fixtures: the repository's own mission files and small scenarios built from them."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


@pytest.fixture
def paper4_path() -> Path:
    return MISSIONS / "paper-4-sources.toml"
