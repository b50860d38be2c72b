"""GPS error (a bounded, correlated random walk) and imperfect arrival: one model in the simulation
and in sitl_mock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.world.navigation import NavigationModel, arrival_points, gps_start, gps_step
from sitl_mock.dynamics import Copter, CopterConfig

GPS = NavigationModel(gps_error_m=1.0, gps_correlation_s=30.0)


def walk(model: NavigationModel, count: int, steps: int, dt: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    error = gps_start(model, count, rng)
    out = np.empty((steps, count, 2))
    for k in range(steps):
        error = gps_step(model, error, dt, rng)
        out[k] = error
    return out


def test_gps_error_is_bounded_with_the_stated_deviation_and_correlation() -> None:
    errors = walk(GPS, 400, 240, 0.25, seed=1)  # 60 s of 400 vehicles at 4 Hz
    assert errors.std() == pytest.approx(1.0, rel=0.05)
    assert np.abs(errors).max() < 6.0  # bounded: no drift away
    lag = round(30.0 / 0.25)
    corr = np.mean(errors[lag:] * errors[:-lag]) / np.mean(errors**2)
    assert corr == pytest.approx(math.exp(-1), abs=0.06)
    step = np.diff(errors, axis=0)
    assert step.std() < 0.2  # a walk, not white noise
    np.testing.assert_array_equal(errors, walk(GPS, 400, 240, 0.25, seed=1))


def test_the_step_is_exact_so_the_statistics_do_not_depend_on_the_rate() -> None:
    rng = np.random.default_rng(0)
    start = np.ones((20000, 2))
    one = gps_step(GPS, start, 10.0, rng)
    two = gps_step(GPS, gps_step(GPS, start, 5.0, rng), 5.0, rng)
    a = math.exp(-10.0 / 30.0)
    for x in (one, two):
        assert x.mean() == pytest.approx(a, abs=0.02)
        assert x.std() == pytest.approx(math.sqrt(1 - a * a), rel=0.03)


def test_perfect_navigation_draws_nothing_and_imperfect_arrival_stops_within_the_tolerance() -> None:
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    perfect = NavigationModel()
    assert perfect.ideal and not GPS.ideal
    assert (gps_start(perfect, 5, rng) == 0).all()
    targets = np.array([[10.0, 20.0]] * 4000)
    np.testing.assert_array_equal(arrival_points(perfect, targets, 0.5, rng), targets)
    assert rng.bit_generator.state == before
    stops = arrival_points(NavigationModel(imperfect_arrival=True), targets, 0.5, rng)
    r = np.linalg.norm(stops - targets, axis=1)
    assert (r <= 0.5).all() and (r > 0).all()
    assert np.mean(r < 0.5 / math.sqrt(2)) == pytest.approx(0.5, abs=0.03)  # uniform over the disc


def test_sitl_mock_reports_positions_with_the_same_correlated_error() -> None:
    assert Copter(CopterConfig()).gps_offset(np.random.default_rng(0), 5.0) == (0.0, 0.0, 0.0)
    copter = Copter(CopterConfig(gps_noise_m=1.0, gps_correlation_s=30.0))
    rng = np.random.default_rng(2)
    first = copter.gps_offset(rng, 1.0)
    assert copter.gps_offset(rng, 1.0) == first  # messages of one instant agree
    nearby = copter.gps_offset(rng, 1.25)
    assert math.dist(first[:2], nearby[:2]) < 0.6  # step std 0.13 m per axis, white noise would be 1 m
    far = [copter.gps_offset(rng, 1.25 + 60.0 * k)[0] for k in range(1, 600)]
    assert np.std(far) == pytest.approx(1.0, rel=0.12)
