"""A closed-loop mission against sitl_mock vehicles (real MAVLink over UDP on 127.0.0.1) with the
MOX sensor and GPS error on, in the steady plume and in the puff plume: it completes, and the ground
station hands the engine the gas samples of every flight with the positions the vehicles reported."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from planner.mission import load_mission
from planner.world.navigation import NavigationModel
from planner.world.puff import PuffField, PuffModel
from planner.world.sensor import SensorModel

SITE = Path(__file__).resolve().parent / "data" / "gs-two-sources.toml"


@pytest.mark.parametrize("plume", ["gdm", "puff"])
def test_a_mission_with_the_mox_sensor_and_gps_error_completes_and_reports_path_samples(
    fly_with_mocks, plume: str
) -> None:
    base = load_mission(SITE)
    assert base.simulation is not None
    field = base.simulation.plume
    if plume == "puff":  # the site's wind and diffusion, in puffs meandering in a turbulent wind
        field = PuffModel(wind_speed=field.wind_speed, diffusion=field.diffusion, turbulence_intensity=0.5)
    sim = dataclasses.replace(
        base.simulation,
        plume=field,
        sensor=SensorModel(kind="mox"),
        navigation=NavigationModel(gps_error_m=0.3, gps_correlation_s=60.0),
    )
    flight = dataclasses.replace(base.flight, dwell_s=8.0, nest_reading="max", arrival_tolerance=1.0)
    stop = dataclasses.replace(base.stop, stall_generations=6, max_generations=8)
    # 8 vehicles at 3 m/s (the site's 16 at 1 m/s, 12 generations: 50-80 s of wall time): the mock
    # shares this process with the ground station, and each generation waits for its slowest vehicle
    swarm = dataclasses.replace(base.swarm, robots=8, speed=3.0)
    mission = dataclasses.replace(base, swarm=swarm, simulation=sim, flight=flight, stop=stop)
    result, reports, events, mock = fly_with_mocks(mission)
    assert mock.vehicles[1].autopilot.copter.config.gps_noise_m == 0.3  # the mission's navigation
    assert isinstance(mock.plume, PuffField) == (plume == "puff")  # and its plume
    data = result.to_dict(mission)
    assert data["stopped_by"] != "error", events[-10:]
    assert data["vehicles_lost"] == [] and data["generations"] >= 2, (data["stopped_by"], events[-10:])
    searched = [r for r in reports[1:] if r.path is not None]
    per_nest = mission.swarm.robots * mission.flight.samples_per_nest
    assert searched and all(len(r.path.readings) >= per_nest for r in searched)
    for r in searched:
        assert set(r.path.robot_ids) == set(r.robot_ids)
        assert (r.path.readings >= 0).all()
        p = r.path.positions
        assert ((p > -10) & (p < 40)).all()  # local metres of the 30 m site, not degrees
    # some flight crossed gas, and the nest reading is the peak of the last on-station samples
    assert max(float(r.path.readings.max()) for r in searched) > 0.3
    assert all(np.isfinite(r.readings).all() for r in searched)


def test_with_a_metre_of_gps_error_every_vehicle_arrives_within_half_a_metre(fly_with_mocks) -> None:
    # the mock steers its estimate, as ArduCopter does: the reported position reaches the default
    # 0.5 m arrival tolerance whatever the error (steering the truth, a leg often ran to the
    # 180 s arrival timeout: 8 generations took 1,086 s of the vehicles' time instead of 58 s)
    base = load_mission(SITE)
    assert base.simulation is not None
    sim = dataclasses.replace(
        base.simulation, navigation=NavigationModel(gps_error_m=1.0, gps_correlation_s=60.0)
    )
    flight = dataclasses.replace(base.flight, arrival_tolerance=0.5)
    stop = dataclasses.replace(base.stop, max_generations=3)
    swarm = dataclasses.replace(base.swarm, robots=6, speed=3.0)
    mission = dataclasses.replace(base, swarm=swarm, simulation=sim, flight=flight, stop=stop)
    result, _reports, events, mock = fly_with_mocks(mission)
    assert mock.vehicles[1].autopilot.copter.config.gps_noise_m == 1.0
    data = result.to_dict(mission)
    assert data["vehicles_lost"] == [] and data["generations"] == 3, (data["stopped_by"], events[-10:])
    assert not [e for e in events if "no arrival" in e]
    offsets = [math.hypot(*v.autopilot.copter.offset[:2]) for v in mock.vehicles.values()]
    assert max(offsets) > 0.5  # some vehicle really stood off by more than the tolerance
