"""``planner experiment paper|layouts`` and ``planner sweep`` from the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from planner.cli import main
from planner.experiments.sections import marked, sections

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


def _planner(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """One tiny paper run, then one tiny layouts run, into the same results file."""
    out = tmp_path_factory.mktemp("docs") / "results.md"
    out.write_text("# old paper part\n\n" + marked("random-layouts", "## Random layouts\n\nold table"))
    paper = [
        "experiment",
        "paper",
        "--trials",
        "1",
        "--jobs",
        "1",
        "--out",
        str(out),
        "--missions",
        str(MISSIONS),
    ]
    assert main(paper) == 0
    after_paper = out.read_text()
    assert (
        main(["experiment", "layouts", "--layouts", "2", "--trials", "1", "--jobs", "1", "--out", str(out)])
        == 0
    )
    return out, after_paper, out.read_text()


def test_experiment_paper_writes_every_table_and_figure_and_keeps_the_layouts_section(results):
    out, after_paper, _ = results
    assert after_paper.startswith("# Results: the paper's Section 4")
    assert "planner experiment paper --trials 1 --seed 1 --jobs 1" in after_paper
    for heading in ("## Figure 5", "## Figure 7", "## Table 1", "## Table 2", "## Table 3", "## Table 4"):
        assert heading in after_paper
    assert "old table" in sections(after_paper)["random-layouts"] and "# old paper part" not in after_paper
    figures = {p.name for p in (out.parent / "figures").glob("*.png")}
    assert {"fig5-uniform.png", "fig7-far-start.png", "tables-1-4.png", "fig4-search.png"} <= figures


def test_experiment_layouts_rewrites_only_its_section(results):
    _, after_paper, after_layouts = results
    before = after_paper.split("<!-- begin section")[0]
    assert after_layouts.startswith(before)  # the paper part untouched
    section = sections(after_layouts)["random-layouts"]
    assert "old table" not in section and "planner experiment layouts --layouts 2 --trials 1" in section
    assert "| 0 | " in section and "| 1 | " in section and "| classical |" in section


def test_experiment_paper_without_the_missions_is_one_clear_error(tmp_path):
    run = _planner(
        "experiment", "paper", "--trials", "1", "--missions", str(tmp_path), "--out", str(tmp_path / "r.md")
    )
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "no paper-*.toml" in run.stderr


@pytest.mark.parametrize(
    ("param", "message"),
    [
        ("nhat=3..8", "unknown parameter 'nhat'"),
        ("b=4..x", "'x' is not a number"),
        ("n_hat=0..3", "n_hat = 0 is refused: algorithm.n_hat"),
    ],
)
def test_bad_param_exits_2_with_one_line(param, message):
    run = _planner("sweep", "missions/paper-2-sources.toml", "--param", param, "--trials", "1")
    assert run.returncode == 2, run.stderr
    assert run.stderr.count("\n") == 1 and message in run.stderr and "Traceback" not in run.stderr
    assert run.stderr.startswith("planner sweep: error: ")


def test_unreachable_scheduler_exits_2_with_one_line():
    run = _planner(
        "sweep", "missions/paper-2-sources.toml", "--param", "n_hat=4", "--trials", "1",
        "--scheduler", "tcp://127.0.0.1:9",
    )  # fmt: skip
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "cannot connect" in run.stderr


def test_sweep_command_writes_its_files_and_prints_a_recommendation(tmp_path):
    run = _planner(
        "sweep", "missions/paper-2-sources.toml", "--param", "n_hat=4,5", "--param", "b=5,6",
        "--trials", "2", "--jobs", "1", "--out", str(tmp_path),
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "recommended for 50 robots" in run.stdout or "no setting reached 99%" in run.stdout
    assert {p.name for p in tmp_path.iterdir()} == {"sweep.json", "sweep.csv", "success.png", "time.png"}
    data = json.loads((tmp_path / "sweep.json").read_text())
    assert len(data["cells"]) == 4 and data["params"][1] == {
        "name": "b",
        "field": "territory_side",
        "values": [5.0, 6.0],
    }
