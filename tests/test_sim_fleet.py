"""The time-stepped in-process fleet: pinned to the paper's fast path where they must agree, and
sampling, lag, GPS error and timing where they must not."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planner.engine import make_engine
from planner.engine.cuckoo import Targets
from planner.experiments.montecarlo import run_trial, with_dispatch
from planner.fleets.sim import SimFleet
from planner.loop import run_mission
from planner.mission import load_mission
from planner.mission.schema import Flight
from planner.world.navigation import NavigationModel
from planner.world.plume import Plume, Source
from planner.world.sensor import SensorModel

PLUME = Plume((Source(10.0, 10.0, 12.0), Source(40.0, 45.0, 7.0)))
MOX = SensorModel(kind="mox")
GPS = NavigationModel(gps_error_m=1.0, imperfect_arrival=True)


def targets(positions, generation: int = 0, wants_path_readings: bool = True) -> Targets:
    positions = np.asarray(positions, dtype=float)
    return Targets(generation, tuple(range(1, len(positions) + 1)), positions, wants_path_readings)


IDEAL = SensorModel()
DEFAULT_FLIGHT = Flight()


def fleet(
    sensor=IDEAL,
    navigation=None,
    time_stepped=None,
    flight=DEFAULT_FLIGHT,
    seed=0,
    field=PLUME,
    asynchronous=False,
):
    return SimFleet(
        field,
        sensor,
        1.0,
        np.random.default_rng(seed),
        flight=flight,
        navigation=navigation,
        time_stepped=time_stepped,
        asynchronous=asynchronous,
    )


ROUTE = [
    [[11.0, 10.0], [12.0, 11.0], [30.0, 30.0], [40.0, 46.0]],
    [[13.0, 10.5], [10.5, 10.5], [31.0, 28.0], [45.0, 45.0]],
    [[11.5, 9.0], [25.0, 10.0], [30.5, 29.0], [41.0, 45.5]],
]


@pytest.mark.parametrize("how", ["mean", "max", "p90"])
def test_an_ideal_world_time_stepped_reads_what_the_fast_path_reads(how: str) -> None:
    flight = Flight(dwell_s=1.0, samples_per_nest=3, nest_reading=how)
    fast, stepped = fleet(flight=flight), fleet(time_stepped=True, flight=flight)
    assert not fast.time_stepped and stepped.time_stepped
    for g, points in enumerate(ROUTE):
        a, b = fast.fly_to(targets(points, g)), stepped.fly_to(targets(points, g))
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.distances, b.distances)
        if how == "mean":
            np.testing.assert_allclose(a.readings, b.readings, rtol=1e-14)
        else:
            np.testing.assert_array_equal(a.readings, b.readings)
        # the slowest robot's flight, then its dwell, on the 4 Hz grid
        expected = math.ceil((a.elapsed_s + flight.dwell_s) / 0.25 - 1e-9) * 0.25
        assert b.elapsed_s == pytest.approx(max(expected, 0.75))
        assert a.path is not None  # the fast path reads along the way too (planner/fleets/path.py)
        assert len(b.path.readings) == round(b.elapsed_s / 0.25) * len(points)


def test_the_fast_path_reads_along_the_way_only_for_an_engine_that_uses_it() -> None:
    wanted, unwanted = fleet(), fleet()
    for g, points in enumerate(ROUTE):
        a = wanted.fly_to(targets(points, g))
        b = unwanted.fly_to(targets(points, g, wants_path_readings=False))
        assert b.path is None
        assert g == 0 or len(a.path.readings) > 0
        np.testing.assert_array_equal(a.readings, b.readings)
        np.testing.assert_array_equal(a.positions, b.positions)


def test_a_whole_ideal_mission_time_stepped_makes_the_same_search() -> None:
    mission = load_mission("missions/paper-4-sources.toml")
    flight = dataclasses.replace(mission.flight, nest_reading="max")
    outcomes = []
    for stepped in (False, True):
        engine = make_engine(
            mission.algorithm, mission.area, mission.start, range(1, 51), np.random.default_rng(3)
        )
        f = SimFleet(
            Plume(mission.simulation.sources, mission.simulation.plume),
            SensorModel(),
            1.0,
            np.random.default_rng(4),
            flight=flight,
            time_stepped=stepped,
        )
        stop = dataclasses.replace(mission.stop, max_generations=25)
        outcomes.append((run_mission(engine, f, stop), engine.declared_sources.copy()))
    (fast, fast_declared), (stepped, stepped_declared) = outcomes
    assert fast.generations == stepped.generations == 25
    assert fast.samples == stepped.samples
    np.testing.assert_array_equal(fast_declared, stepped_declared)
    assert len(fast_declared) > 0
    assert stepped.search_time_s > fast.search_time_s  # every generation also dwells


def test_the_world_chooses_the_time_stepped_simulation() -> None:
    assert not fleet().time_stepped
    assert not fleet(SensorModel(kind="noisy", additive_noise=0.1)).time_stepped
    assert fleet(MOX).time_stepped
    assert fleet(navigation=NavigationModel(gps_error_m=0.5)).time_stepped
    assert fleet(navigation=NavigationModel(imperfect_arrival=True)).time_stepped


def test_a_lagging_sensor_reads_low_on_arrival_and_settles_with_a_longer_dwell() -> None:
    c = PLUME.concentration(np.array([[11.0, 10.0]]), 0.0)[0]
    start = [[11.0, 30.0]]  # clean air 20 m crosswind
    readings = []
    for dwell in (1.0, 15.0):
        f = fleet(MOX, flight=Flight(dwell_s=dwell, nest_reading="mean"))
        f.fly_to(targets(start))
        readings.append(f.fly_to(targets([[11.0, 10.0]], 1)).readings[0])
    short, long = readings
    assert short < 0.6 * c  # 1 s on station of a 3 s rise, through a sub-linear response
    assert long == pytest.approx(c, rel=0.02)


def test_gps_error_moves_the_reported_positions_not_the_sampled_ones() -> None:
    points = np.array([[20.0, 20.0]] * 200)
    f = fleet(navigation=GPS, flight=Flight(arrival_tolerance=0.5))
    f.fly_to(targets(points))
    report = f.fly_to(targets(points + np.array([1.0, 0.0]), 1))
    true = np.array(list(f.positions.values()))
    assert np.linalg.norm(true - (points + np.array([1.0, 0.0])), axis=1).max() <= 0.5 + 1e-12
    error = report.positions - true
    assert 0.7 < error.std() < 1.3
    # the readings are the plume's at the true stopping points, not at the reported ones
    np.testing.assert_allclose(report.readings, PLUME.concentration(true, 0.0), rtol=1e-12)
    assert report.path is not None and set(report.path.robot_ids) == set(range(1, 201))


class Clocked:
    """A real time-varying GasField: a uniform concentration that grows with time; it records the
    times it is asked at (which must not decrease)."""

    def __init__(self) -> None:
        self.asked: list[float] = []

    def concentration(self, points, t: float) -> np.ndarray:
        assert not self.asked or t >= self.asked[-1]
        self.asked.append(t)
        return np.full(np.asarray(points).shape[:-1], 0.1 * t)


def test_a_time_varying_field_is_asked_at_every_tick_of_the_flight() -> None:
    field = Clocked()
    f = fleet(field=field, flight=Flight(dwell_s=2.0, samples_per_nest=2, nest_reading="max"))
    assert f.time_stepped
    first = f.fly_to(targets([[0.0, 0.0], [1.0, 0.0]]))
    second = f.fly_to(targets([[4.0, 0.0], [1.0, 0.0]], 1))
    assert first.elapsed_s == 2.0 and second.elapsed_s == 6.0
    ticks = np.array(field.asked[1:])  # the first call starts the sensors
    np.testing.assert_allclose(np.diff(ticks), 0.25)
    assert ticks[-1] == pytest.approx(8.0) and f.time_s == pytest.approx(8.0)
    # each robot's last samples on station: robot 2 stayed put and was done after its dwell
    np.testing.assert_allclose(second.readings, [0.8, 0.4])
    assert len(second.path.readings) == 2 * 24


def test_the_time_stepped_world_is_seeded() -> None:
    def run(seed: int):
        f = fleet(MOX, GPS, seed=seed, flight=Flight(dwell_s=3.0))
        return [f.fly_to(targets(p, g)) for g, p in enumerate(ROUTE)]

    a, b, c = run(5), run(5), run(6)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.positions, y.positions)
        np.testing.assert_array_equal(x.readings, y.readings)
        np.testing.assert_array_equal(x.path.positions, y.path.positions)
    assert not np.array_equal(a[-1].positions, c[-1].positions)


def asynchronous(sensor=IDEAL, navigation=None, flight=DEFAULT_FLIGHT, seed=0, field=PLUME) -> SimFleet:
    return fleet(sensor, navigation, True, flight, seed, field, asynchronous=True)


@pytest.mark.parametrize("how", ["mean", "settled"])
def test_one_robot_flies_the_same_legs_time_stepped_asynchronously_as_synchronously(how: str) -> None:
    flight = Flight(dwell_s=2.0, samples_per_nest=3, nest_reading=how)
    sync, free = fleet(MOX, GPS, flight=flight, seed=3), asynchronous(MOX, GPS, flight=flight, seed=3)
    for g, points in enumerate(ROUTE):
        a, b = sync.fly_to(targets(points[:1], g)), free.fly_to(targets(points[:1], g))
        assert b.robot_ids == (1,) and b.dropped == ()
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.readings, b.readings)
        np.testing.assert_array_equal(a.distances, b.distances)
        assert a.elapsed_s == b.elapsed_s == b.vehicle_s
        np.testing.assert_array_equal(a.path.readings, b.path.readings)
    assert sync.time_s == free.time_s


def test_time_stepped_asynchronously_each_robot_is_reported_when_its_own_leg_is_done() -> None:
    field = Clocked()  # reads 0.1 x the time: a reading tells when it was taken
    f = asynchronous(field=field, flight=Flight(dwell_s=2.0, samples_per_nest=2, nest_reading="max"))
    placed = f.fly_to(targets([[0.0, 0.0], [1.0, 0.0]]))
    assert placed.robot_ids == (1, 2) and placed.elapsed_s == 2.0
    short = f.fly_to(targets([[1.0, 0.0], [9.0, 0.0]], 1))  # 1 m and 8 m, then 2 s on station
    assert short.robot_ids == (1,) and short.elapsed_s == 3.0
    np.testing.assert_allclose(short.readings, [0.5])
    for back_and_forth, done_s in (([[0.0, 0.0]], 8.0), ([[1.0, 0.0]], 11.0)):
        report = f.fly_to(Targets(2, (1,), np.array(back_and_forth), True))
        assert report.robot_ids == (1,) and f.time_s == done_s
        np.testing.assert_allclose(report.readings, [0.1 * done_s])
    last = f.fly_to(Targets(3, (1,), np.array([[30.0, 0.0]]), True))  # robot 1 far off: robot 2 is next
    assert last.robot_ids == (2,) and last.elapsed_s == 1.0 and f.time_s == 12.0
    np.testing.assert_allclose(last.readings, [1.2])
    np.testing.assert_array_equal(last.positions, [[9.0, 0.0]])
    np.testing.assert_array_equal(last.distances, [8.0])
    assert len(last.path.readings) == 40  # its whole leg, 10 s at 4 Hz
    np.testing.assert_allclose(np.diff(field.asked[1:]), 0.25)  # one clock, every tick asked once


def test_a_lagging_sensor_mission_flies_asynchronously_and_repeats_with_its_seed() -> None:
    mission = load_mission("missions/paper-4-sources.toml")
    sim = dataclasses.replace(mission.simulation, sensor=MOX)
    mission = with_dispatch(
        dataclasses.replace(
            mission, simulation=sim, stop=dataclasses.replace(mission.stop, max_generations=12)
        ),
        "asynchronous",
    )
    a, b = (run_trial(mission, seed=5, trial=0, stop_mode="mission") for _ in range(2))
    assert a == b
    assert a.generations == 12 and a.vehicle_time_h == a.search_time_h > 0
    synchronous = run_trial(with_dispatch(mission, "synchronous"), seed=5, trial=0, stop_mode="mission")
    # as many readings in less of the vehicles' time: no one waits for the slowest
    assert synchronous.samples == a.samples and a.vehicle_time_h < 0.8 * synchronous.vehicle_time_h
