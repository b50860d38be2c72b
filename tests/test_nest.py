"""The lag-compensating nest reading ("settled"): it undoes the real MOX sensor model's first-order
lag from the datasheet constants, in the in-process fleet as in the function, and a mission file
asks for it with one clear message when it cannot."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from planner.engine.cuckoo import Targets
from planner.fleets.nest import nest_reading, settled_reading
from planner.fleets.sim import SimFleet
from planner.mission.load import MissionError, parse_mission_text
from planner.mission.schema import Flight
from planner.world.plume import Plume, Source
from planner.world.sensor import SensorModel

MOX = SensorModel(kind="mox", rise_s=3.0, decay_s=16.0, response_exponent=0.6, response_gain=2.0)
DATASHEET = {"sensor_rise_s": 3.0, "sensor_decay_s": 16.0, "sensor_response_exponent": 0.6}


def sensed(start: np.ndarray, exposure: np.ndarray, dts: np.ndarray, seed: int = 0) -> np.ndarray:
    """What MOX reports, sample by sample, for ``exposure`` (K, N) held over steps of ``dts`` s."""
    rng = np.random.default_rng(seed)
    state = MOX.start(start, rng)
    out = []
    for c, dt in zip(exposure, dts, strict=True):
        state, y = MOX.step(state, c, float(dt), rng)
        out.append(y)
    return np.array(out)


def test_a_settled_reading_recovers_a_steady_exposure_the_lagging_sensor_has_not_reached() -> None:
    start = np.array([6.0, 0.0, 2.0, 0.0])  # leaving a plume, entering one, staying, clean air
    truth = np.array([0.2, 3.0, 2.0, 0.0])
    dts = np.full(8, 0.25)  # a 2 s dwell at 4 Hz: far shorter than the 16 s decay
    y = sensed(start, np.broadcast_to(truth, (8, 4)), dts)
    times = np.cumsum(dts)
    settled = settled_reading(y.T, times, 3.0, 16.0, 0.6)
    np.testing.assert_allclose(settled, truth, rtol=1e-9, atol=1e-12)
    last3 = nest_reading(y[-3:].T, "mean")
    assert last3[0] > 20 * truth[0] and last3[1] < 0.6 * truth[1]  # what the lag does to the mean


def test_a_fluctuating_exposure_gives_its_mean_over_the_dwell_at_irregular_sample_times() -> None:
    rng = np.random.default_rng(3)
    exposure = rng.exponential(1.0, (40, 3)) * (rng.random((40, 3)) < 0.4)  # patchy puffs
    dts = rng.uniform(0.15, 0.4, 40)  # MAVLink readings do not arrive on a grid
    y = sensed(np.zeros(3), exposure, dts)
    settled = settled_reading(y.T, np.cumsum(dts), 3.0, 16.0, 0.6)
    # every step after the first sample is recovered, so the result is their exposures' mean
    np.testing.assert_allclose(settled, exposure[1:].mean(axis=0), rtol=1e-8)
    assert np.all(np.abs(nest_reading(y.T, "mean") - settled) > 0.1)


def test_masked_samples_are_left_out_and_a_row_without_two_is_refused() -> None:
    y = sensed(np.array([4.0, 4.0]), np.zeros((6, 2)), np.full(6, 0.25))
    valid = np.ones((2, 6), dtype=bool)
    valid[0, :3] = False  # robot 0 arrived later
    np.testing.assert_allclose(
        settled_reading(y.T, 0.25 * np.arange(6), 3.0, 16.0, 0.6, valid), 0.0, atol=1e-9
    )
    valid[1, 1:] = False
    with pytest.raises(ValueError, match="two valid samples"):
        settled_reading(y.T, 0.25 * np.arange(6), 3.0, 16.0, 0.6, valid)


def test_an_instant_sensor_settles_to_the_mean_of_its_samples() -> None:
    y = np.array([[1.0, 2.0, 4.0, 1.0]])
    np.testing.assert_allclose(settled_reading(y, [0.0, 0.25, 0.5, 0.75], 0.0, 0.0), [7.0 / 3.0])


PLUME = Plume((Source(10.0, 10.0, 12.0),))


def test_the_time_stepped_fleet_reports_the_concentration_where_each_vehicle_stopped() -> None:
    """Vehicles warmed up next to the source fly to points in and out of the plume and dwell 2 s."""
    flight = Flight(dwell_s=2.0, nest_reading="settled", **DATASHEET)
    fleet = SimFleet(PLUME, MOX, 1.0, np.random.default_rng(0), flight=flight, time_stepped=True)
    near = np.array([[10.5, 10.0], [11.0, 10.5], [10.5, 9.5]])
    fleet.fly_to(Targets(0, (1, 2, 3), near))
    away = np.array([[4.0, 10.0], [14.0, 10.0], [11.0, 18.0]])  # upwind, downwind, crosswind
    report = fleet.fly_to(Targets(1, (1, 2, 3), away))
    truth = PLUME.concentration(away, 0.0)
    np.testing.assert_allclose(report.readings, truth, rtol=1e-6, atol=1e-9)
    lagging = dataclasses.replace(flight, nest_reading="mean")
    fleet = SimFleet(PLUME, MOX, 1.0, np.random.default_rng(0), flight=lagging, time_stepped=True)
    fleet.fly_to(Targets(0, (1, 2, 3), near))
    assert (fleet.fly_to(Targets(1, (1, 2, 3), away)).readings > truth + 0.3).all()


BASE = (Path(__file__).resolve().parent.parent / "missions" / "paper-4-sources.toml").read_text()
"""A mission file without a [flight] table, to which the tests add one."""


def test_a_mission_file_asks_for_the_settled_reading_with_its_sensor_datasheet() -> None:
    text = BASE + '[flight]\nnest_reading = "settled"\nsensor_rise_s = 3.0\nsensor_decay_s = 16.0\n'
    flight = parse_mission_text(text, "m.toml").flight
    assert (flight.nest_reading, flight.sensor_rise_s, flight.sensor_decay_s) == ("settled", 3.0, 16.0)
    with pytest.raises(MissionError, match="samples_per_nest >= 2"):
        parse_mission_text(BASE + '[flight]\nnest_reading = "settled"\nsamples_per_nest = 1\n', "m.toml")
    with pytest.raises(MissionError, match="sensor_decay_s"):
        parse_mission_text(BASE + "[flight]\nsensor_decay_s = -1.0\n", "m.toml")
