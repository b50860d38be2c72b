"""`planner run` stopped by SIGINT or SIGTERM mid-mission: every vehicle is brought home and the log is
finished. The vehicles are sitl_mock in this process (so the test sees their true state), the
planner a real subprocess talking to them over UDP."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from planner.log.reader import read_log
from planner.mission import load_mission
from sitl_mock.autopilot import AutopilotConfig
from sitl_mock.fleet import FleetConfig, fleet_from_mission

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"
COUNT = 6


def mission_with_links(tmp_path, mock):
    """The test site for COUNT vehicles, with a [vehicles] section naming the mock's ports."""
    text = SITE.read_text().replace("robots = 16", f"robots = {COUNT}")
    links = ", ".join(
        f'{{ connection = "udpout:127.0.0.1:{mock.address(s)[1]}", sysid = {s} }}'
        for s in range(1, COUNT + 1)
    )
    path = tmp_path / "mission.toml"
    path.write_text(f"{text}\n[vehicles]\nlinks = [{links}]\n")
    return path


@pytest.mark.parametrize(
    ("sig", "expected_status", "stopped_by"),
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
)
def test_a_signal_mid_mission_brings_every_vehicle_home_and_finishes_the_log(
    tmp_path, signal_mid_run, sig, expected_status, stopped_by
):
    mission = load_mission(SITE)
    config = FleetConfig(speedup=100, seed=1, autopilot=AutopilotConfig(boot_s=1.0, position_estimate_s=2.0))
    mock = fleet_from_mission(mission, COUNT, config, connect="udpin:127.0.0.1:0").start()
    log_path, out = tmp_path / "run.mcap", tmp_path / "result.json"
    try:
        args = [mission_with_links(tmp_path, mock), "--log", log_path, "--result", out]

        def all_armed() -> None:
            assert mock.wait_until(lambda f: all(f.state(s).armed for s in range(1, COUNT + 1)), 5.0)

        status, rest = signal_mid_run(args, sig, all_armed)
        # the planner waited for the landings before it exited: the vehicles are down now
        states = [mock.state(s) for s in range(1, COUNT + 1)]
    finally:
        mock.stop()
    assert status == expected_status, rest[-2000:]
    assert f"returning {COUNT} vehicle(s) to launch" in rest
    for state in states:
        assert state.landed and not state.armed and state.mode == 6, state  # RTL, on the ground, disarmed
    log = read_log(log_path)
    assert not log.truncated and log.indexed, log.problem
    assert log.result is not None and log.result["stopped_by"] == stopped_by
    assert log.result["generations"] >= 10 and "ground_station" in log.result
    assert any("bringing the vehicles home" in e for e in log.events)
