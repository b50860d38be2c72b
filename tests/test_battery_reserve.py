"""Planning inside each vehicle's battery: the reserve estimate, and a vehicle sent home mid-search."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from planner.field import fly
from planner.fleets.battery import ReturnProfile, ground_distance_m, percent_per_s, reserve, time_home_s
from planner.loop import StopReason
from planner.mission import load_mission
from planner.mission.schema import VehicleLink
from planner.world.battery import BatteryModel, VehicleBattery
from sitl_mock.autopilot import AutopilotConfig
from sitl_mock.fleet import FleetConfig, fleet_from_mission

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"


# ------------------------------------------------------------------------------ the estimate
def test_time_home_is_climb_cruise_loiter_descent_and_disarm() -> None:
    # from 10 m up, 100 m out at 2 m/s: climb 5 m at 2.5, 50 s + 2 s of acceleration, loiter 5,
    # 5 m at 1.5 m/s then 10 m at 0.5 m/s, disarm 2
    assert time_home_s(100.0, 10.0, 2.0) == pytest.approx(2.0 + 52.0 + 5.0 + 5 / 1.5 + 20.0 + 2.0)
    # above RTL_ALT_M it comes home at its height; at home it only descends
    assert time_home_s(0.0, 30.0, 1.0) == pytest.approx(5.0 + 20 / 1.5 + 20.0 + 2.0)
    no_loiter = ReturnProfile(loiter_s=0.0, disarm_s=0.0)
    assert time_home_s(0.0, 15.0, 1.0, no_loiter) == pytest.approx(5 / 1.5 + 20.0)


def test_percent_per_s_of_arducopter_sitls_pack_is_7_minutes_of_hover() -> None:
    assert 100.0 / percent_per_s(28.0, 3300.0) == pytest.approx(3300 / 28 * 3.6)  # 424 s


def test_reserve_grows_with_distance_and_height_and_sends_home_at_the_floor() -> None:
    draw = percent_per_s(28.0, 3300.0)
    near = reserve(60, draw, 10.0, 10.0, 1.0, 20.0)
    far = reserve(60, draw, 200.0, 10.0, 1.0, 20.0)
    high = reserve(60, draw, 10.0, 50.0, 1.0, 20.0)
    assert near.need_percent < high.need_percent < far.need_percent
    assert not near.go_home and far.go_home  # 200 m at 1 m/s is over 200 s: 60 % is not enough
    expected = 1.25 * near.time_home_s * draw + 5.0 * draw + 1.0
    assert near.need_percent == pytest.approx(expected)
    # the boundary: exactly the reserve left after the need goes home, a hair more does not
    edge = 20.0 + near.need_percent
    assert reserve(edge, draw, 10.0, 10.0, 1.0, 20.0).go_home
    assert not reserve(edge + 0.01, draw, 10.0, 10.0, 1.0, 20.0).go_home
    # a larger factor asks for more
    assert reserve(60, draw, 10.0, 10.0, 1.0, 20.0, factor=2.0).need_percent > near.need_percent
    with pytest.raises(ValueError, match="speed"):
        reserve(60, draw, 10.0, 10.0, 0.0, 20.0)


def test_ground_distance_agrees_with_the_mission_frame() -> None:
    from planner.mission.geo import CMAC, to_geodetic

    lat, lon, _ = (float(v) for v in to_geodetic(CMAC, 30.0, 40.0, 0.0))
    assert ground_distance_m(lat, lon, CMAC.latitude, CMAC.longitude) == pytest.approx(50.0, abs=0.05)


# ------------------------------------------------------------------------------ closed loop
def test_a_vehicle_whose_battery_runs_low_mid_search_goes_home_and_the_search_finishes_with_the_rest():
    mission = load_mission(SITE)
    # everyone has a big pack except vehicle 3: SITL's 3300 mAh at 55 %, about 75 s of search (it
    # flies generations 0-4, then the rest fly generations 5-9 without it; at 60 % and 12
    # generations the same took 0-5 and 6-12, 25 s of wall time against 16 s)
    pack = dataclasses.replace(
        mission.simulation.battery, vehicles=(VehicleBattery(3, capacity_mah=3300.0, start_percent=55.0),)
    )
    mission = dataclasses.replace(
        mission,
        simulation=dataclasses.replace(mission.simulation, battery=pack),
        stop=dataclasses.replace(mission.stop, max_generations=9, stall_generations=None),
    )
    config = FleetConfig(speedup=100, seed=1, autopilot=AutopilotConfig(boot_s=1.0, position_estimate_s=2.0))
    mock = fleet_from_mission(mission, 8, config, connect="udpin:127.0.0.1:0").start()
    generations: dict[int, list[int]] = {}
    try:
        links = [VehicleLink(f"udpout:127.0.0.1:{mock.address(s)[1]}", s) for s in range(1, 9)]

        def observer(g):
            generations[g.targets.generation] = list(g.report.robot_ids)

        events: list[str] = []
        result = fly(mission, links, seed=1, events=events.append, observer=observer)
        assert mock.wait_until(
            lambda f: all(f.state(s).landed and not f.state(s).armed for s in range(1, 9)), 10.0
        )
        home = mock.state(3)
        assert abs(home.east - home.home_east) < 0.5 and abs(home.north - home.home_north) < 0.5
        true_left = home.battery * 100
    finally:
        mock.stop()
    data = result.to_dict(mission)
    assert data["stopped_by"] == StopReason.MAX_GENERATIONS.value, events[-10:]
    assert data["vehicles_sent_home"] == [3]
    gone = [e for e in events if e.startswith("vehicle 3: battery at") and "needs" in e]
    assert len(gone) == 1 and "land with 20%" in gone[0], events
    # mid-search: it flew some generations, then the rest flew on without it to the last
    flown = [g for g, ids in generations.items() if 3 in ids]
    assert 2 <= max(flown) < 8, flown
    rest = range(max(flown) + 1, mission.stop.max_generations + 1)
    assert all(3 not in generations[g] and len(generations[g]) == 7 for g in rest)
    assert 3 not in result.engine.active_ids and len(result.engine.active_ids) == 7
    v3 = data["per_vehicle"]["3"]
    assert v3["landed_reason"] == "battery reserve"
    assert v3["battery_start_percent"] in (54, 55) and v3["battery_capacity_mah"] == 3300
    assert 20 <= v3["battery_at_landing_percent"] <= 30 and true_left >= 20  # landed with its reserve
    assert v3["battery_used_percent"] == v3["battery_start_percent"] - v3["battery_at_landing_percent"]
    assert v3["battery_used_mah"] == pytest.approx(3300 * v3["battery_used_percent"] / 100, abs=40)
    others = [data["per_vehicle"][str(s)] for s in range(1, 9) if s != 3]
    assert {v["landed_reason"] for v in others} == {"mission complete"}
    assert all(v["battery_at_landing_percent"] >= 95 for v in others)  # the big packs
    # flight time: first takeoff to last landing; the mock's vehicles boot together, so their own
    # clocks agree with the fleet clock's span to within their reports' spacing
    takeoff = min(v["takeoff_s"] for v in data["per_vehicle"].values())
    landed = max(v["landed_s"] for v in data["per_vehicle"].values())
    assert data["flight_time_s"] == pytest.approx(landed - takeoff, abs=2.0)
    assert v3["flight_s"] < data["flight_time_s"] - 30


def test_the_mission_file_sets_the_packs_and_the_landing_reserve(tmp_path: Path) -> None:
    text = SITE.read_text().replace(
        "[simulation.battery]",
        "[ground_station]\nland_reserve_percent = 25\nreserve_factor = 1.5\n\n[simulation.battery]",
    )
    text += "\n[[simulation.battery.vehicles]]\nsysid = 2\ncapacity_mah = 800\n"
    path = tmp_path / "m.toml"
    path.write_text(text)
    mission = load_mission(path)
    assert (mission.ground_station.land_reserve_percent, mission.ground_station.reserve_factor) == (25, 1.5)
    assert mission.simulation.battery.for_vehicle(2).capacity_mah == 800
    assert mission.simulation.battery.for_vehicle(1).capacity_mah == 200000
    assert BatteryModel().capacity_mah == 3300 and BatteryModel().hover_current_a == 28
