"""The ``planner`` command as a user runs it: a real subprocess, real mission files."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def planner(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "planner.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_simulate_json_has_the_names_scripts_rely_on():
    run = planner(
        "simulate", "missions/paper-4-sources.toml", "--trials", "8", "--seed", "2", "--json", "--jobs", "2"
    )
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    for key in (
        "algorithm",
        "trials",
        "successes",
        "success_rate",
        "median_search_time_h",
        "mean_localisation_error_m",
    ):
        assert key in result
    assert result["trials"] == 8 and result["algorithm"] == "improved"
    again = planner(
        "simulate", "missions/paper-4-sources.toml", "--trials", "8", "--seed", "2", "--json", "--jobs", "1"
    )
    assert json.loads(again.stdout) == result


def test_simulate_table_and_algorithm_override():
    run = planner("simulate", "missions/paper-far-start.toml", "--trials", "3", "--algorithm", "classical")
    assert run.returncode == 0, run.stderr
    assert "classical CSA, 3 trials" in run.stdout and "success" in run.stdout


def test_simulate_says_the_battery_is_not_simulated_and_how_long_the_pack_lasts(tmp_path, monkeypatch):
    """SITL's default pack (3300 mAh at 28 A in hover: 7.1 min) unless the mission names another."""
    monkeypatch.setenv("COLUMNS", "400")  # the table's cells on one line each
    run = planner("simulate", "missions/small-swarm.toml", "--trials", "2")
    assert run.returncode == 0, run.stderr
    assert "not simulated: a 3300 mAh pack lasts 7.1 min in hover at 28 A" in run.stdout
    text = (ROOT / "missions" / "small-swarm.toml").read_text()
    assert "[simulation.battery]" not in text
    site = tmp_path / "small-pack.toml"
    site.write_text(text + "\n[simulation.battery]\ncapacity_mah = 1400.0\nhover_current_a = 14.0\n")
    run = planner("simulate", str(site), "--trials", "2")
    assert run.returncode == 0, run.stderr
    assert "a 1400 mAh pack lasts 6.0 min in hover at 14 A" in run.stdout


def test_check_accepts_a_good_mission():
    run = planner("check", "missions/paper-7-sources.toml")
    assert run.returncode == 0 and "ok" in run.stdout


@pytest.mark.parametrize(
    "args, fragment",
    [
        (
            ["simulate", "missions/paper-4-sources.toml", "--trials", "zero"],
            "--trials: expected a whole number",
        ),
        (["simulate", "missions/paper-4-sources.toml", "--trials", "0"], "--trials: must be at least 1"),
        (["simulate", "missions/paper-4-sources.toml", "--algorithm", "pso"], "--algorithm: invalid choice"),
        (["simulate", "missions/nowhere.toml"], "no such mission file"),
        (["simulate"], "required: mission"),
        (["fly"], "invalid choice"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(args, fragment):
    run = planner(*args)
    assert run.returncode == 2
    assert fragment in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
    assert "Traceback" not in run.stderr


def test_bad_mission_file_gives_one_line_and_exit_2(tmp_path):
    text = (ROOT / "missions" / "paper-4-sources.toml").read_text().replace("n_hat = 5", "n_hat = -1")
    bad = tmp_path / "site.toml"
    bad.write_text(text)
    run = planner("check", str(bad))
    assert run.returncode == 2
    reason = "algorithm.n_hat: Input should be greater than or equal to 1 (got -1)"
    assert run.stderr.strip() == f"planner check: error: {bad}: {reason}"


def test_help_on_every_subcommand():
    for command in ("simulate", "check"):
        run = planner(command, "--help")
        assert run.returncode == 0 and "usage: planner " + command in run.stdout


MISSION_FILES = sorted((ROOT / "missions").glob("*.toml"))


@pytest.mark.parametrize("path", MISSION_FILES, ids=lambda p: p.name)
def test_planner_check_passes_every_shipped_mission(path):
    run = planner("check", str(path.relative_to(ROOT)))
    assert run.returncode == 0 and ": ok: " in run.stdout, run.stderr


BROKEN = {
    "bad-origin.toml": "site.origin.latitude: Input should be less than or equal to 90 (got 95.0)",
    "duplicate-port.toml": "vehicles: duplicate vehicle port 14550",
    "duplicate-sysid.toml": "vehicles: duplicate vehicle system id 1",
    "empty-area.toml": "area: empty rectangle",
    "launch-outside.toml": "swarm.launch (80.0, 10.0) lies outside the search area",
    "n-hat-zero.toml": "algorithm.n_hat: Input should be greater than or equal to 1 (got 0)",
    "not-toml.toml": "not valid TOML",
    "robots-string.toml": "swarm.robots: Input should be a valid integer (got 'fifty')",
    "unknown-key.toml": "site.colour: unknown key",
}


def test_every_broken_mission_file_is_covered():
    assert set(BROKEN) <= {p.name for p in (ROOT / "tests" / "data" / "broken").glob("*.toml")}


@pytest.mark.parametrize("name, reason", sorted(BROKEN.items()))
def test_broken_mission_files_each_give_their_clear_error(name, reason):
    path = f"tests/data/broken/{name}"
    for command in ("check", "run", "simulate"):
        run = planner(command, path)
        assert run.returncode == 2, (command, run.stderr)
        assert run.stderr.startswith(f"planner {command}: error: {path}: ") and reason in run.stderr
        assert len(run.stderr.strip().splitlines()) == 1 and "Traceback" not in run.stderr


def test_a_mission_that_never_started_prints_its_one_error_and_no_sources_table(tmp_path):
    """No vehicle answers: one error line that says so, the result and the log kept, and not the
    empty sources table and "-1 generations, mission time -" a finished mission would print."""
    site = (ROOT / "tests" / "data" / "busy-two-sources.toml").read_text()
    site = site.split("[simulation]")[0]  # real vehicles only: nothing listens on these ports
    mission = tmp_path / "silent.toml"
    links = '[vehicles]\nconnection = "udpout:127.0.0.1:{47900+i}"\n'
    mission.write_text(site + "\n[ground_station]\nconnect_timeout_s = 1.0\n\n" + links)
    result, log = tmp_path / "result.json", tmp_path / "flight.mcap"
    done = planner("run", str(mission), "--result", str(result), "--log", str(log))
    assert done.returncode == 1
    errors = [line for line in (done.stdout + done.stderr).splitlines() if "error" in line]
    assert len(errors) == 1, done.stderr
    assert errors[0].startswith("planner run: error: all 10 vehicles (1 (udpout:127.0.0.1:47900)")
    assert "sent no heartbeat within 1 s" in errors[0] and "the mission never started" in errors[0]
    assert "generations" not in done.stdout and "concentration" not in done.stdout, done.stdout
    assert "Traceback" not in done.stdout + done.stderr
    data = json.loads(result.read_text())
    assert data["stopped_by"].startswith("error: all 10 vehicles") and data["sources"] == []
    assert log.exists()
