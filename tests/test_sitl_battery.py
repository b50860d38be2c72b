"""sitl_mock's battery: ArduCopter SITL's pack, a current model, and the fields as ArduPilot sends them."""

from __future__ import annotations

import dataclasses

import pytest
from pymavlink.dialects.v20 import ardupilotmega as R
from test_sitl_autopilot import Sim, local_target, make

from planner.mission.load import load_mission
from planner.world.battery import BatteryModel, VehicleBattery
from sitl_mock.fleet import FleetConfig, fleet_from_mission

SITE = "tests/data/gs-two-sources.toml"


def streaming(sim: Sim) -> None:
    sim.run(0.2)  # booted
    for msg_id in (R.MAVLINK_MSG_ID_SYS_STATUS, R.MAVLINK_MSG_ID_BATTERY_STATUS):
        assert sim.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6) == R.MAV_RESULT_ACCEPTED


def test_default_pack_hovers_as_arducopter_sitl_89_to_14_percent_in_about_5_minutes() -> None:
    sim = Sim(make())
    streaming(sim)
    sim.guided_armed_in_air(10.0)
    sim.run(sim.t + 30)  # settled in the hover
    status = sim.of("SYS_STATUS")[-1]
    assert status.current_battery == pytest.approx(2800, abs=5)  # 28 A, in cA
    # from 89 % down to 14 %, hovering: ArduCopter SITL took about 5.2 minutes
    sim.run(sim.t + 1, step=0.5)
    while sim.of("SYS_STATUS")[-1].battery_remaining > 89:
        sim.run(sim.t + 1, step=0.5)
    start = sim.t
    while sim.of("SYS_STATUS")[-1].battery_remaining > 14:
        sim.run(sim.t + 1, step=0.5)
    assert sim.t - start == pytest.approx(5.2 * 60, rel=0.05)
    assert sim.ap.armed and not sim.ap.copter.landed


def test_current_grows_with_speed_and_climb_and_the_voltage_sags_under_load() -> None:
    sim = Sim(make())
    streaming(sim)
    assert sim.ap.copter.current_a == BatteryModel().idle_current_a  # disarmed: a trickle, not 0
    rest_v = sim.ap.copter.voltage
    assert rest_v == pytest.approx(12.6 - 0.3 * 0.012, abs=1e-3)
    sim.guided_armed_in_air(10.0)
    hover = sim.ap.copter.current_a
    assert hover == 28.0 and sim.ap.copter.voltage < rest_v - 0.3  # 28 A through 12 mOhm
    sim.send(local_target(0, 0, -40))
    sim.run(sim.t + 5)
    assert sim.ap.copter.current_a == pytest.approx(hover + 3.0 * 2.5)  # climbing at 2.5 m/s
    assert sim.command(R.MAV_CMD_DO_CHANGE_SPEED, 1, 10.0, -1) == R.MAV_RESULT_ACCEPTED
    sim.send(local_target(0, 300, -40))
    sim.run(sim.t + 20)
    assert sim.ap.copter.current_a == pytest.approx(hover + 4.0)  # cruising at 10 m/s


def test_battery_status_and_sys_status_are_filled_as_arducopter_fills_them() -> None:
    sim = Sim(make())
    streaming(sim)
    sim.guided_armed_in_air(10.0)
    sim.run(sim.t + 60)
    status, battery = sim.of("SYS_STATUS")[-1], sim.of("BATTERY_STATUS")[-1]
    c = sim.ap.copter
    # the last messages went out up to a second before now
    assert battery.current_consumed == pytest.approx(c.consumed_mah, abs=28 / 3.6 + 1)
    assert battery.current_consumed > 28 * 60 / 3.6
    expected_pct = int(100 * (3300 - battery.current_consumed) / 3300)
    assert status.battery_remaining == battery.battery_remaining  # sent at the same time
    assert abs(battery.battery_remaining - expected_pct) <= 1  # truncated, as ArduPilot does
    assert battery.voltages[0] == status.voltage_battery and list(battery.voltages[1:]) == [65535] * 9
    assert battery.current_battery == status.current_battery == 2800
    unknown = (R.MAV_BATTERY_FUNCTION_UNKNOWN, R.MAV_BATTERY_TYPE_UNKNOWN)
    assert (battery.battery_function, battery.type) == unknown
    assert battery.temperature == 32767 and battery.time_remaining == 0  # an analog monitor has neither
    assert battery.energy_consumed == pytest.approx(c.consumed_mah / 1000 * 12.3 * 36, rel=0.05)
    assert battery.charge_state == R.MAV_BATTERY_CHARGE_STATE_OK


def test_a_pack_runs_out_on_its_own_and_the_motors_stop() -> None:
    sim = Sim(make(battery_fs_action=0))  # warn only (ArduCopter's default): it flies on to empty
    sim.guided_armed_in_air(10.0)
    sim.run(sim.t + 8 * 60, step=0.5)
    assert not sim.ap.armed and sim.ap.copter.landed
    texts = [text for _, text in sim.texts()]
    assert any(t.startswith("Battery 1 is low") for t in texts)
    assert "Battery 1 exhausted: motors stopped" in texts


def test_the_mission_sets_the_pack_and_one_vehicle_may_have_its_own() -> None:
    mission = load_mission(SITE)
    pack = BatteryModel(capacity_mah=5000, vehicles=(VehicleBattery(2, capacity_mah=800, start_percent=50),))
    sim = dataclasses.replace(mission.simulation, battery=pack)
    mission = dataclasses.replace(mission, simulation=sim)
    fleet = fleet_from_mission(mission, 3, FleetConfig(), connect="udpin:127.0.0.1:0")
    try:
        aps = {s: v.autopilot for s, v in fleet.vehicles.items()}
        assert [aps[s].param("BATT_CAPACITY") for s in (1, 2, 3)] == [5000, 800, 5000]
        assert [aps[s].battery_remaining for s in (1, 2, 3)] == [100, 50, 100]
    finally:
        fleet.stop()
    with pytest.raises(ValueError, match="twice"):
        BatteryModel(vehicles=(VehicleBattery(2), VehicleBattery(2)))
