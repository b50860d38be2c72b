"""`planner replay --plot`: the site map of a logged flight, whole or up to one generation."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def logged(tmp_path_factory) -> Path:
    from test_log_files import write_simulated_log

    path = tmp_path_factory.mktemp("plot") / "sim.mcap"
    write_simulated_log(path, seed=3)
    return path


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


def test_plot_png_of_the_whole_flight_and_svg_at_one_generation(logged, tmp_path):
    png = tmp_path / "map.png"
    run = _planner("replay", str(logged), "--plot", str(png))
    assert run.returncode == 0, run.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "plot" in run.stdout
    svg = tmp_path / "gen3.svg"
    run = _planner("replay", str(logged), "--plot", str(svg), "--at", "3")
    assert run.returncode == 0, run.stderr
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "generation 3" in text


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--plot", "map.gif"], "must be one of .png, .svg, .pdf"),
        (["--plot", "map.png", "--at", "100000"], "the log holds generations 0 to"),
        (["--at", "3"], "--at needs --plot"),
        (["--plot", "map.png", "--at", "-1"], "must be at least 0"),
    ],
)
def test_bad_plot_arguments_are_one_line_and_exit_2(logged, tmp_path, extra, message):
    extra = [str(tmp_path / e) if e.startswith("map.") else e for e in extra]
    run = _planner("replay", str(logged), *extra)
    assert run.returncode == 2 and message in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
