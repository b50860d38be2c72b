"""Asynchronous dispatch (issue 16): the engine's subset ask/tell on hand-made states, the
event-driven simulation, and the deterministic re-run of an asynchronous mission's log."""

from __future__ import annotations

import dataclasses
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.engine import Rect, SearchConfig, make_engine
from planner.experiments.montecarlo import build_trial, run_trial
from planner.field import fly
from planner.log import MissionLog
from planner.log import records as r
from planner.log.process import LogProcess
from planner.log.reader import read_log
from planner.log.replay import verify
from planner.loop import run_mission
from planner.mission import load_mission
from planner.mission.load import parse_mission_text
from planner.mission.schema import VehicleLink
from sitl_mock.autopilot import AutopilotConfig
from sitl_mock.fleet import FleetConfig, fleet_from_mission

ROOT = Path(__file__).resolve().parent.parent
BUSY = ROOT / "tests" / "data" / "busy-two-sources.toml"
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"
AREA, START = Rect(0.0, 30.0, 0.0, 30.0), Rect(0.0, 6.0, 0.0, 6.0)


def engine(robots=4, n_hat=2):
    cfg = SearchConfig(gas_threshold=0.3, n_hat=n_hat, dispatch="asynchronous")
    return make_engine(cfg, AREA, START, list(range(1, robots + 1)), np.random.default_rng(3))


def async_mission_text() -> str:
    text = BUSY.read_text()
    assert '[algorithm]\nname = "improved"\n' in text
    return text.replace(
        '[algorithm]\nname = "improved"\n', '[algorithm]\nname = "improved"\ndispatch = "asynchronous"\n'
    )


def test_only_the_robots_told_are_asked_again_and_a_generation_is_n_readings():
    e = engine()
    deploy = e.ask()
    assert deploy.robot_ids == (1, 2, 3, 4) and deploy.generation == 0
    e.tell([2, 4], deploy.positions[[1, 3]], [0.0, 0.1])
    assert e.generation == -1 and e.told_in_generation == 2  # the deployment is not told in full yet
    again = e.ask()
    assert again.robot_ids == (2, 4)  # 1 and 3 are still flying
    assert e.ask().robot_ids == ()  # nobody idle: nothing to ask, and nothing drawn
    e.tell([1, 3], deploy.positions[[0, 2]], [0.0, 0.0])
    assert e.generation == 0 and e.told_in_generation == 0  # four readings: one generation
    assert e.ask().robot_ids == (1, 3)
    e.tell([2], again.positions[:1], [0.2])
    assert e.generation == 0 and e.told_in_generation == 1


def test_telling_a_robot_that_is_not_flying_is_refused():
    e = engine()
    t = e.ask()
    e.tell([1], t.positions[:1], [0.0])
    with pytest.raises(ValueError, match=r"robots \[1\] are not flying"):
        e.tell([1], t.positions[:1], [0.0])
    with pytest.raises(ValueError, match=r"robots \[9\] are not flying"):
        e.tell([9], t.positions[:1], [0.0])


def test_a_dropped_robot_is_no_longer_flying_and_a_readmitted_one_is_asked():
    e = engine()
    e.ask()
    e.drop([3])
    assert not e.pending[2] and e.ask().robot_ids == ()
    e.readmit([3])
    assert e.ask().robot_ids == (3,)  # never told where it is: deployed again


def test_a_robot_asked_alone_is_not_sent_to_the_cell_another_is_flying_to():
    """With no gas anywhere both robots sweep unsampled cells. Asked one after the other from the
    same place, the second must not be given the cell the first is already flying to (in a
    synchronous generation the assignment keeps them apart)."""
    e = engine(robots=2, n_hat=1)
    t = e.ask()
    here = np.array([[3.0, 3.0], [3.0, 3.0]])
    e.tell([1], here[:1], [0.0])
    first = e.ask()
    e.tell([2], here[1:], [0.0])
    second = e.ask()
    cells = e._cell_index(np.vstack([first.positions, second.positions]))
    assert first.robot_ids == (1,) and second.robot_ids == (2,) and t.robot_ids == (1, 2)
    assert cells[0] != cells[1]


def test_asynchronous_is_for_the_default_engine_only():
    for name in ("improved-paper", "classical", "gso"):
        with pytest.raises(ValueError, match='default "improved" engine only'):
            SearchConfig(gas_threshold=0.3, name=name, dispatch="asynchronous")


def test_the_same_seed_gives_the_same_asynchronous_simulation():
    mission = parse_mission_text(async_mission_text(), "async.toml")
    a, b = (run_trial(mission, 11, 2, "mission") for _ in range(2))
    assert a == b and a.success
    assert a.vehicle_time_h == a.search_time_h  # asynchronous: the search time is the vehicles'


def test_the_event_driven_simulation_reports_robots_as_they_finish():
    mission = parse_mission_text(async_mission_text(), "async.toml")
    eng, fleet, _ = build_trial(mission, 4, 0)
    reports = []
    run_mission(eng, fleet, dataclasses.replace(mission.stop, max_generations=3), observer=reports.append)
    deploy = reports[0]
    assert deploy.report.robot_ids == tuple(range(1, 11))  # placed in zero time, as the paper deploys
    later = reports[1:]
    assert later and all(len(g.report.robot_ids) < 10 for g in later)
    assert all(g.report.elapsed_s >= 0 for g in later)
    # each report's robots are asked again at once, and only they
    for before, after in itertools.pairwise(reports):
        assert set(after.targets.robot_ids) == set(before.report.robot_ids)


def test_replay_verify_reproduces_an_asynchronous_mission(tmp_path):
    text = async_mission_text()
    source = tmp_path / "async.toml"
    source.write_text(text)
    mission = load_mission(source)
    eng, fleet, _ = build_trial(mission, 5, 0)
    info = r.RunInfo(5, tuple(range(1, 11)), "test", str(source), "2026-01-01T00:00:00Z")
    path = tmp_path / "async.mcap"
    with MissionLog(path, mission, text, info) as log:
        outcome = run_mission(eng, fleet, mission.stop, observer=lambda g: log.generation(g, eng))
        log.result({"stopped_by": outcome.stop_reason.value, "generations": outcome.generations})
    contents = read_log(path)
    assert len(contents.generations) > 30
    check = verify(contents)
    assert check.ok, check.divergence
    assert check.generations == len(contents.generations)


def test_against_the_mock_an_asynchronous_mission_declares_the_simulated_sources_and_replays(tmp_path):
    """The determinism test's site (tests/test_ground_station.py) with the default engine and
    asynchronous dispatch, flown against sitl_mock over UDP and logged: the search the simulation
    flies with the same seed (its generations, its sources within the arrival tolerance), little
    hovering, and ``replay --verify`` re-runs the logged mission exactly."""
    text = SITE.read_text().replace(
        'name = "improved-paper"', 'name = "improved"\ndispatch = "asynchronous"', 1
    )
    source = tmp_path / "async-site.toml"
    source.write_text(text)
    mission = load_mission(source)
    mission = dataclasses.replace(mission, flight=dataclasses.replace(mission.flight, min_separation=0.0))
    assert mission.algorithm.dispatch == "asynchronous"
    config = FleetConfig(speedup=50, seed=1, autopilot=AutopilotConfig(boot_s=1.0, position_estimate_s=2.0))
    mock = fleet_from_mission(mission, mission.swarm.robots, config, connect="udpin:127.0.0.1:0").start()
    links = [VehicleLink(f"udpout:127.0.0.1:{mock.address(s)[1]}", s) for s in range(1, 17)]
    events: list[str] = []
    info = r.RunInfo(1, tuple(range(1, 17)), "test", str(source), "2026-01-01T00:00:00Z")
    path = tmp_path / "async.mcap"
    try:
        with LogProcess(path, mission, text, info) as log:
            result = fly(mission, links, 1, events=events.append, log=log)
    finally:
        mock.stop()
    data = result.to_dict(mission)
    assert data["success"] and data["dispatch"] == "asynchronous", (data, events[-10:])
    # synchronous, this site's vehicles wait about 40% of their leg time (the slowest holds every
    # generation); what is left asynchronously is the link and the ground station, in vehicle
    # seconds at speed-up 50 (about 10%), and the 2 Hz confirmation stream's delay
    assert data["hover_share"] is not None and data["hover_share"] < 0.25
    assert 0.0 < data["hover_share_until_sent"] < data["hover_share"]  # the bounds bracket it
    # of the lower bound, the wait for other vehicles' legs due earlier: part of it, and not all
    # (the ground station's pace and the telemetry at speed-up 50 are the rest)
    assert 0.0 <= data["hover_share_waiting_for_others"] < data["hover_share_until_sent"]
    simulated = run_trial(mission, seed=1, trial=0, stop_mode="mission")
    assert simulated.success
    flown = np.array([[s["x"], s["y"]] for s in data["sources"]])
    expected = np.array(simulated.declared)
    assert flown.shape == expected.shape
    gap = np.linalg.norm(flown[:, None] - expected[None], axis=-1).min(axis=1)
    # the engine is told in the schedule's order (planner/fleets/schedule.py), the simulation's:
    # the same search, generation for generation, not only the same sources
    assert (gap <= mission.flight.arrival_tolerance).all(), (flown, expected)
    assert data["generations"] == simulated.generations
    assert data["ground_station"]["order_slack_fired"] == 0
    check = verify(read_log(path))
    assert check.ok, check.divergence


def test_simulate_dispatch_option_and_its_refusal_for_the_paper_engine():
    cmd = [sys.executable, "-m", "planner.cli", "simulate"]
    ok = subprocess.run(
        [*cmd, str(BUSY), "--trials", "2", "--jobs", "1", "--dispatch", "asynchronous", "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert ok.returncode == 0, ok.stderr
    data = json.loads(ok.stdout)
    assert data["success_rate"] == 1.0 and data["median_vehicle_time_h"] == data["median_search_time_h"]
    refused = subprocess.run(
        [*cmd, str(SITE), "--trials", "1", "--dispatch", "asynchronous"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert 'default "improved" engine only' in refused.stderr and "improved-paper" in refused.stderr
