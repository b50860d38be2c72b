"""Shared fixtures: the repository's own mission files and small scenarios built from them."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


@pytest.fixture
def paper4_path() -> Path:
    return MISSIONS / "paper-4-sources.toml"


@pytest.fixture
def fly_with_mocks():  # type: ignore[no-untyped-def]
    """Fly a mission over real UDP (127.0.0.1) against in-process sitl_mock vehicles at speed-up 100.

    Returns a function: mission -> (result, reports per generation, events, the stopped mock fleet).
    """
    from planner.field import fly
    from planner.mission.schema import VehicleLink
    from sitl_mock.autopilot import AutopilotConfig
    from sitl_mock.fleet import FleetConfig, fleet_from_mission

    def run(mission):  # type: ignore[no-untyped-def]
        config = FleetConfig(
            speedup=100, seed=2, autopilot=AutopilotConfig(boot_s=1.0, position_estimate_s=2.0)
        )
        mock = fleet_from_mission(mission, mission.swarm.robots, config, connect="udpin:127.0.0.1:0")
        mock.start()
        reports: list = []
        events: list[str] = []
        try:
            sysids = range(1, mission.swarm.robots + 1)
            links = [VehicleLink(f"udpout:127.0.0.1:{mock.address(s)[1]}", s) for s in sysids]
            result = fly(
                mission, links, seed=1, events=events.append, observer=lambda g: reports.append(g.report)
            )
        finally:
            mock.stop()
        return result, reports, events, mock

    return run


@pytest.fixture
def signal_mid_run():  # type: ignore[no-untyped-def]
    """Run ``planner run ARGS`` in a child process and send it a signal at generation 10.

    Returns a function: (args, signal, before_signal) -> (exit status, the child's stderr after
    generation 10). ``before_signal`` runs once the child has printed generation 10.
    """
    import subprocess
    import sys

    def run(args, sig, before_signal=None):  # type: ignore[no-untyped-def]
        child = subprocess.Popen(
            [sys.executable, "-m", "planner.cli", "run", *map(str, args)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        try:
            assert child.stderr is not None
            for line in child.stderr:  # the live view prints every tenth generation when not on a terminal
                if line.startswith("generation 10,"):
                    break
            else:
                pytest.fail("the mission never reached generation 10")
            if before_signal is not None:
                before_signal()
            child.send_signal(sig)
            _, rest = child.communicate(timeout=120)
        finally:
            child.kill()
            child.wait(timeout=30)
        return child.returncode, rest

    return run
