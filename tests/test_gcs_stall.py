"""A ground station held up in the middle of reading its links loses no vehicle.

When the flight log's pipe is full (its writer starved of CPU), the ground station blocks inside a
link's read; meanwhile every vehicle keeps sending. On waking it reads the links after the one it
stopped at first, far ahead of those before it, whose frames wait unread on their sockets. Seen
beside a loaded machine: 10 of 16 vehicles "lost" in one pump. Here the stall is injected in the
log tap (real mock vehicles over UDP on 127.0.0.1, the real log writer process).
"""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

from planner.field import fly
from planner.log import records as r
from planner.log.process import LogProcess
from planner.loop import StopReason
from planner.mission import load_mission
from planner.mission.schema import VehicleLink
from sitl_mock.autopilot import AutopilotConfig
from sitl_mock.fleet import FleetConfig, fleet_from_mission

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"
VEHICLES = 8
STALL_WALL_S = 2.0
"""How long the ground station is held up: at the mock's speed-up, tens of the vehicles' seconds,
several heartbeat timeouts."""


class StallingLog(LogProcess):
    """The real log writer, whose tap blocks once, mid-read, on a frame from vehicle 3."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.armed = threading.Event()
        self.stalled = False

    def tap(self, direction: str, sysid: int, frame: bytes, wall_s: float) -> None:
        super().tap(direction, sysid, frame, wall_s)
        if direction == "in" and sysid == 3 and self.armed.is_set() and not self.stalled:
            self.stalled = True
            threading.Event().wait(STALL_WALL_S)  # the injected fault: a full pipe, held this long


def test_a_ground_station_held_up_mid_read_loses_no_vehicle(tmp_path):
    mission = load_mission(SITE)
    mission = dataclasses.replace(
        mission,
        stop=dataclasses.replace(mission.stop, rule="stall", max_generations=4, stall_generations=None),
    )
    config = FleetConfig(
        speedup=100.0, seed=1, autopilot=AutopilotConfig(boot_s=1.0, position_estimate_s=2.0)
    )
    mock = fleet_from_mission(mission, VEHICLES, config, connect="udpin:127.0.0.1:0").start()
    links = [VehicleLink(f"udpout:127.0.0.1:{mock.address(s)[1]}", s) for s in range(1, VEHICLES + 1)]
    events: list[str] = []
    info = r.RunInfo(1, tuple(range(1, VEHICLES + 1)), "test", str(SITE), "2026-01-01T00:00:00Z")
    try:
        with StallingLog(tmp_path / "stall.mcap", mission, SITE.read_text(), info) as log:

            def observer(generation):
                if generation.targets.generation == 1:
                    log.armed.set()

            result = fly(mission, links, 1, events=events.append, observer=observer, log=log)
    finally:
        mock.stop()
    assert log.stalled
    data = result.to_dict(mission)
    assert data["stopped_by"] == StopReason.MAX_GENERATIONS.value, events[-10:]
    assert data["vehicles_lost"] == [], [e for e in events if "lost" in e]
    assert not [e for e in events if ": lost" in e]
