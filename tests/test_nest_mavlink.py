"""The settled nest reading over real MAVLink: sitl_mock vehicles with the MOX sensor (UDP on
127.0.0.1), a ground station that knows only the sensor's datasheet constants, and nest readings
that match the plume where the vehicles stopped although a 3 s dwell is far shorter than the decay."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from planner.mission import load_mission
from planner.world.build import mean_plume
from planner.world.sensor import SensorModel

SITE = Path(__file__).resolve().parent / "data" / "gs-two-sources.toml"


def test_settled_readings_over_mavlink_match_the_plume_where_the_vehicles_stopped(fly_with_mocks) -> None:
    base = load_mission(SITE)
    sim = dataclasses.replace(base.simulation, sensor=SensorModel(kind="mox"))
    flight = dataclasses.replace(
        base.flight,
        dwell_s=3.0,
        nest_reading="settled",
        sensor_rise_s=3.0,
        sensor_decay_s=16.0,
        sensor_response_exponent=0.6,
    )
    stop = dataclasses.replace(base.stop, stall_generations=4, max_generations=6)
    mission = dataclasses.replace(base, simulation=sim, flight=flight, stop=stop)
    result, reports, events, _ = fly_with_mocks(mission)
    assert result.to_dict(mission)["stopped_by"] != "error", events[-10:]
    searched = [r for r in reports[1:] if len(r.robot_ids)]
    assert len(searched) >= 2
    plume = mean_plume(mission.simulation)
    settled = np.concatenate([r.readings for r in searched])
    truth = np.concatenate([plume.concentration(r.positions, 0.0) for r in searched])
    # the last sample before leaving: what a lag-blind reading would be near
    last = np.concatenate(
        [
            [r.path.readings[np.flatnonzero(np.array(r.path.robot_ids) == rid)[-1]] for rid in r.robot_ids]
            for r in searched
        ]
    )
    assert np.isfinite(settled).all() and (settled >= 0).all()
    # agreement with the plume at the reported position (the vehicle still creeps within its 0.3 m
    # arrival tolerance on station, so not exact)
    assert np.median(np.abs(settled - truth)) < 0.02
    np.testing.assert_allclose(settled, truth, rtol=0.35, atol=0.05)
    # and where the raw sensor's last sample is still off by the lag, the settled reading is not
    lagged = np.abs(last - truth) > 0.1
    assert lagged.sum() >= 2, (last, truth)
    assert (np.abs(settled - truth)[lagged] < 0.05).all()
