"""The broken-mission corpus (tests/data/broken/): each file gives one clear line and exit status 2.

tests/data/broken/expected.tsv says, per file, what the message after "FILE: " must contain (the key
path and what is wrong), so a regression to a vaguer message fails. Every file goes through the loader
and through ``planner.cli.main`` in-process for check, simulate and run; a sample also through the
real command line, where ``run`` must fail before any vehicle starts (no log file is written).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from planner.cli import main
from planner.mission import MissionError, load_mission

ROOT = Path(__file__).resolve().parent.parent
BROKEN = ROOT / "tests" / "data" / "broken"
MISSING = "missing-file.toml"
"""Listed in the expectations, deliberately absent from the corpus."""


def _expectations() -> dict[str, str]:
    rows = {}
    for line in (BROKEN / "expected.tsv").read_text(encoding="utf-8").splitlines():
        if line and not line.startswith("#"):
            name, phrase = line.split("\t")
            rows[name] = phrase
    return rows


EXPECTED = _expectations()
SAMPLE = [
    "binary-garbage.toml",
    "a-directory.toml",
    "deeply-nested-array.toml",
    "speed-1e309.toml",
    "unknown-key-unicode.toml",
    "vehicles-sysid-beyond-255.toml",
    "simulation-no-sources.toml",
    MISSING,
]


def _path(name: str) -> str:
    return str((BROKEN / name).relative_to(ROOT))


def test_the_corpus_is_large_and_every_file_has_its_expected_message():
    files = {p.name for p in BROKEN.iterdir() if p.name != "expected.tsv"}
    assert len(files) >= 50
    assert files == set(EXPECTED) - {MISSING}
    assert not (BROKEN / MISSING).exists() and (BROKEN / "a-directory.toml").is_dir()


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_the_loader_gives_one_line_naming_the_file_and_the_problem(name):
    path = BROKEN / name
    with pytest.raises(MissionError) as caught:
        load_mission(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message
    assert EXPECTED[name] in message, message
    assert "\n" not in message and len(message) < 400, message


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_check_simulate_and_run_exit_2_with_that_line(name, capsys, tmp_path):
    path = _path(name)
    log = tmp_path / "never.mcap"
    for argv in (
        ["check", path],
        ["simulate", path, "--trials", "1", "--jobs", "1"],
        ["run", path, "--log", str(log)],
    ):
        assert main(argv) == 2, argv
        out, err = capsys.readouterr()
        assert out == "" and err.startswith(f"planner {argv[0]}: error: {path}: "), (argv, err)
        assert EXPECTED[name] in err and err.count("\n") == 1, err
    assert not log.exists()


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


@pytest.mark.parametrize("name", SAMPLE)
def test_the_command_line_fails_before_any_vehicle_starts(name, tmp_path):
    path = _path(name)
    log = tmp_path / "never.mcap"
    commands = [["run", path, "--log", str(log)]]
    if SAMPLE.index(name) % 2 == 0:
        commands += [["check", path], ["simulate", path, "--trials", "1", "--jobs", "1"]]
    for argv in commands:
        run = _planner(*argv)
        assert run.returncode == 2, (argv, run.stderr)
        assert run.stdout == "" and "Traceback" not in run.stderr, run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"planner {argv[0]}: error: {path}: "), run.stderr
        assert EXPECTED[name] in lines[0], run.stderr
        assert "starting" not in run.stderr and "mock vehicles" not in run.stderr
    assert not log.exists()


def test_run_refuses_more_mock_vehicles_than_mavlink_system_ids(tmp_path, capsys):
    text = (ROOT / "tests" / "data" / "mock-site.toml").read_text(encoding="utf-8")
    mission = tmp_path / "many.toml"
    mission.write_text(text.replace("robots = 4", "robots = 300"), encoding="utf-8")
    assert main(["check", str(mission)]) == 0  # a valid mission: 300 simulated robots are fine
    capsys.readouterr()
    log = tmp_path / "never.mcap"
    assert main(["run", str(mission), "--log", str(log)]) == 2
    err = capsys.readouterr().err
    assert "swarm.robots 300: mock vehicles take system ids 1 to 300" in err and err.count("\n") == 1
    assert not log.exists()


def test_the_logged_mission_is_read_with_the_same_checks():
    from planner.mission.load import parse_mission_text

    with pytest.raises(MissionError, match=r"^log.mcap:mission.toml: swarm.speed: nan is not allowed"):
        parse_mission_text((BROKEN / "speed-nan.toml").read_text(encoding="utf-8"), "log.mcap:mission.toml")


def test_devices_and_huge_files_are_refused_before_reading(tmp_path):
    with pytest.raises(MissionError, match=r"^/dev/zero: not a regular file"):
        load_mission("/dev/zero")  # read_bytes() would never end
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (2 << 20) + b"\n")
    with pytest.raises(MissionError, match=r"big\.toml: \d+ bytes is too large for a mission file"):
        load_mission(big)
