"""The ground station flying sitl_mock vehicles over real UDP on 127.0.0.1, closed loop."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from closed_loop_sites import write_quick_site

from planner.experiments.montecarlo import run_trial
from planner.field import fly
from planner.mission import load_mission
from planner.mission.schema import VehicleLink
from sitl_mock.autopilot import AutopilotConfig
from sitl_mock.fleet import FleetConfig, fleet_from_mission

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def quick_site(tmp_path):
    """The closed-loop site, flown at 3 m/s with a stall backstop of 15 (tests/closed_loop_sites.py)."""
    return write_quick_site(tmp_path)


@pytest.fixture
def mission(quick_site):
    return load_mission(quick_site)


@pytest.fixture
def mock(mission):
    # a position estimate 20 simulated seconds after boot: the first arming attempts are refused
    config = FleetConfig(speedup=100, seed=1, autopilot=AutopilotConfig(boot_s=1.0, position_estimate_s=20.0))
    fleet = fleet_from_mission(mission, mission.swarm.robots, config, connect="udpin:127.0.0.1:0")
    fleet.start()
    yield fleet
    fleet.stop()


def links_to(mock, count):
    return [VehicleLink(f"udpout:127.0.0.1:{mock.address(s)[1]}", s) for s in range(1, count + 1)]


def test_closed_loop_declares_what_the_in_process_simulation_declares(mission, mock):
    import dataclasses

    # the in-process simulation's robots are points: no separation, so none here for the comparison
    mission = dataclasses.replace(mission, flight=dataclasses.replace(mission.flight, min_separation=0.0))
    events: list[str] = []
    result = fly(mission, links_to(mock, mission.swarm.robots), seed=1, events=events.append)
    data = result.to_dict(mission)
    assert data["success"], (data, events[-10:])
    assert data["vehicles_lost"] == [] and data["vehicles"] == list(range(1, 17))
    simulated = run_trial(mission, seed=1, trial=0, stop_mode="mission")
    assert simulated.success
    flown = np.array([[s["x"], s["y"]] for s in data["sources"]])
    expected = np.array(simulated.declared)
    assert flown.shape == expected.shape
    gap = np.linalg.norm(flown[:, None] - expected[None], axis=-1).min(axis=1)
    assert (gap <= mission.flight.arrival_tolerance).all(), (flown, expected)
    assert data["mission_time_s"] > 0 and data["generations"] == simulated.generations
    # synchronous: every generation waits for its slowest vehicle, and that wait is part of the hover
    assert 0.0 < data["hover_share_waiting_for_others"] <= data["hover_share_until_sent"]
    refusals = [e for e in events if "refused MAV_CMD_COMPONENT_ARM_DISARM (MAV_RESULT_FAILED)" in e]
    assert refusals and any("Need Position Estimate" in r for r in refusals)
    # every vehicle came home: RTL, landed, disarmed
    for sysid in range(1, 17):
        state = mock.state(sysid)
        assert state.landed and not state.armed, state


def test_vehicles_killed_mid_mission_are_reported_lost_and_the_rest_finish(mission, mock):
    killed = [3, 7, 12]

    def observer(generation):
        if generation.targets.generation == 3:
            for sysid in killed:
                mock.kill(sysid)
            mock.cut_link(5, 60.0)  # simulated seconds, 12 heartbeat timeouts: lost, then heard again

    events: list[str] = []
    result = fly(
        mission, links_to(mock, mission.swarm.robots), seed=2, events=events.append, observer=observer
    )
    data = result.to_dict(mission)
    assert data["vehicles_lost"] == killed
    assert data["stopped_by"] == "stalled: no new territory"
    assert data["success"], data
    assert data["vehicles_lost_and_back"] == [5]
    assert set(result.engine.active_ids) == set(range(1, 17)) - set(killed)  # 5 is back in the search
    assert any("vehicle 7: lost" in e for e in events)
    assert any("vehicle 5: heard again" in e for e in events)


def test_planner_run_with_embedded_mock_vehicles_writes_its_result(tmp_path, quick_site):
    out = tmp_path / "result.json"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "planner.cli",
            "run",
            str(quick_site),
            "--seed",
            "3",
            "--result",
            str(out),
            "--log",
            str(tmp_path / "run.mcap"),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    data = json.loads(out.read_text())
    for key in ("sources", "vehicles", "vehicles_lost", "generations", "mission_time_s", "success"):
        assert key in data
    assert data["success"] and len(data["sources"]) == 2
    for s in data["sources"]:
        assert {"x", "y", "lat", "lon"} <= set(s)
        assert 51.45 < s["lat"] < 51.46 and -2.59 < s["lon"] < -2.58
    assert "sources declared" in run.stdout
    # the ground station's own delays: one report-to-targets span per search generation after the
    # first, one reading-to-target span per vehicle and leg but the last, a confirmation per target
    latency = data["ground_station_latency"]
    assert set(latency) == {"report_to_targets", "reading_to_target", "target_to_confirmation"}
    assert latency["report_to_targets"]["count"] == data["generations"]
    counts = data["ground_station"]
    assert latency["target_to_confirmation"]["count"] == counts["targets_confirmed"]
    assert 0 < latency["reading_to_target"]["count"] < counts["targets_sent"]
    for span in latency.values():
        assert 0 <= span["p50_ms"] <= span["p99_ms"] <= span["max_ms"]


def test_a_vehicle_that_never_answers_is_named(mission, tmp_path):
    import dataclasses

    from planner.mission.schema import GroundStation

    quick = dataclasses.replace(mission, ground_station=GroundStation(connect_timeout_s=1.0))
    result = fly(quick, [VehicleLink("udpin:127.0.0.1:0", 1)], seed=1, events=lambda s: None)
    assert result.stopped_by.startswith("error: vehicle(s) 1 (udpin:127.0.0.1:0) sent no heartbeat")


def test_the_main_job_with_fifty_mock_vehicles():
    """The README's main job, closed loop in CI: 50 vehicles on the paper's four-source site,
    asynchronous dispatch, ended by the evidence stop rule."""
    import dataclasses

    mission = load_mission(ROOT / "missions" / "survey-4-sources.toml")
    assert mission.algorithm.dispatch == "asynchronous"
    # In this process the mock's 50 Hz cap thins its telemetry on the vehicles' clock, so each
    # generation takes twice the vehicle time it takes against `planner run`'s mock: a big pack, so
    # that the search, not the battery, ends it (the battery is flown by benchmarks/closed_loop.py).
    sim = mission.simulation
    big_pack = dataclasses.replace(sim.battery, capacity_mah=200_000.0)
    mission = dataclasses.replace(mission, simulation=dataclasses.replace(sim, battery=big_pack))
    # The mock shares this process (and its GIL) with the ground station: the old 50 Hz wall-clock
    # cap and no governor keep the test near its half minute. The mock's own rates, governed, are
    # flown by the determinism test above and by tests/test_busy_machine.py.
    quick = FleetConfig(speedup=100, seed=4, max_wall_rate_hz=50.0, govern=False)
    fleet = fleet_from_mission(mission, 50, quick, connect="udpin:127.0.0.1:0")
    fleet.start()
    try:
        result = fly(mission, links_to(fleet, 50), seed=4, events=lambda text: None)
    finally:
        fleet.stop()
    data = result.to_dict(mission)
    assert data["success"] and len(data["sources"]) == 4 and data["vehicles_lost"] == [], data


def test_ctrl_c_stops_the_search_and_brings_the_vehicles_home(tmp_path, quick_site, signal_mid_run):
    import signal

    out = tmp_path / "result.json"
    args = [quick_site, "--result", out, "--log", tmp_path / "run.mcap"]
    status, rest = signal_mid_run(args, signal.SIGINT)
    assert status == 130, rest
    assert "interrupted: bringing the vehicles home" in rest and "returning 16 vehicle(s) to launch" in rest
    data = json.loads(out.read_text())
    assert data["stopped_by"] == "interrupted" and data["generations"] >= 10
