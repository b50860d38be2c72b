import math

import numpy as np
import pytest

from planner.world.plume import Plume, PlumeModel, Source, concentration_2d, concentration_3d
from planner.world.sensor import SensorModel


def test_equation_2_against_hand_computed_values():
    # q = 2, k = 0.5, u = 1, source at the origin, point (3, 4): r = 5, r - dx = 2.
    expected = 2 / (2 * math.pi * 0.5 * 5) * math.exp(-1 * 2 / (2 * 0.5))
    got = concentration_2d([[3.0, 4.0]], [[0.0, 0.0]], [2.0], 1.0, 0.0, 0.5, 0.1)
    assert got[0] == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(0.0172314, rel=1e-5)


def test_straight_downwind_decays_as_one_over_r_and_upwind_exponentially():
    down = concentration_2d([[10.0, 0.0]], [[0.0, 0.0]], [1.0], 2.0, 0.0, 1.0, 0.1)[0]
    up = concentration_2d([[-10.0, 0.0]], [[0.0, 0.0]], [1.0], 2.0, 0.0, 1.0, 0.1)[0]
    assert down == pytest.approx(1 / (2 * math.pi * 10))
    assert up == pytest.approx(1 / (2 * math.pi * 10) * math.exp(-2 * 20 / 2))


def test_wind_direction_rotates_the_plume():
    east = concentration_2d([[5.0, 1.0]], [[0.0, 0.0]], [1.0], 1.0, 0.0, 1.0, 0.1)
    north = concentration_2d([[-1.0, 5.0]], [[0.0, 0.0]], [1.0], 1.0, 90.0, 1.0, 0.1)
    assert north[0] == pytest.approx(east[0], rel=1e-12)


def test_sum_over_sources_is_equation_3():
    pts = np.array([[1.0, 2.0], [7.0, -3.0]])
    both = concentration_2d(pts, [[0, 0], [5, 5]], [1.0, 3.0], 0.5, 30.0, 0.7, 0.1)
    one = concentration_2d(pts, [[0, 0]], [1.0], 0.5, 30.0, 0.7, 0.1)
    two = concentration_2d(pts, [[5, 5]], [3.0], 0.5, 30.0, 0.7, 0.1)
    np.testing.assert_allclose(both, one + two)


def test_singularity_is_capped_at_min_range():
    value = concentration_2d([[0.0, 0.0]], [[0.0, 0.0]], [1.0], 1.0, 0.0, 1.0, 0.1)[0]
    assert np.isfinite(value)
    # r is taken as 0.1 in both the 1/r factor and the exponent of (2)
    assert value == pytest.approx(1 / (2 * math.pi * 1.0 * 0.1) * math.exp(-1.0 * 0.1 / 2))


def test_batches_of_trials_broadcast():
    points = np.random.default_rng(0).uniform(0, 10, (3, 8, 2))  # 3 trials, 8 points
    sources = np.array([[[1.0, 1.0]], [[2.0, 2.0]], [[3.0, 3.0]]])  # one source per trial
    rates = np.array([[1.0], [2.0], [3.0]])
    batch = concentration_2d(points, sources, rates, 0.5, 0.0, 1.0, 0.1)
    assert batch.shape == (3, 8)
    for t in range(3):
        np.testing.assert_allclose(
            batch[t], concentration_2d(points[t], sources[t], rates[t], 0.5, 0.0, 1.0, 0.1)
        )


def test_three_dimensional_model():
    args = dict(sample_height=0.0, wind_speed=2.0, wind_direction_deg=0.0, diffusion=0.5, min_range=0.1)
    values = concentration_3d(
        [[10.0, 0.0], [10.0, 1.0], [10.0, -1.0], [-5.0, 0.0]], [[0, 0]], [1.0], [0.0], **args
    )
    sigma_sq = 2 * 0.5 * 10 / 2.0
    assert values[0] == pytest.approx(1 / (2 * math.pi * 2.0 * sigma_sq) * 2)
    assert values[1] == pytest.approx(values[2])
    assert values[3] == 0.0
    with pytest.raises(ValueError):
        concentration_3d([[1.0, 0.0]], [[0, 0]], [1.0], [0.0], 0.0, 0.0, 0.0, 1.0, 0.1)


def test_plume_object_never_returns_inf_or_nan_on_a_grid_through_the_sources():
    plume = Plume((Source(10, 10, 12.0), Source(23, 45, 7.0)), PlumeModel())
    grid = np.stack(np.meshgrid(np.linspace(0, 50, 51), np.linspace(0, 50, 51)), axis=-1)
    values = plume(grid)
    assert values.shape == (51, 51)
    assert np.isfinite(values).all() and (values > 0).all()
    assert plume.peak() == pytest.approx(values.max())


def test_ideal_sensor_passes_through_and_draws_nothing():
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    c = np.array([0.0, 0.5, 3.0])
    np.testing.assert_array_equal(SensorModel().read(c, rng), c)
    assert rng.bit_generator.state == state


def test_noisy_sensor_threshold_saturation_and_noise():
    sensor = SensorModel(
        kind="noisy", additive_noise=0.01, multiplicative_noise=0.1, threshold=0.2, saturation=2.0
    )
    c = np.full(20000, 1.0)
    readings = sensor.read(c, np.random.default_rng(3))
    assert readings.std() == pytest.approx(math.hypot(0.1, 0.01), rel=0.05)
    assert readings.mean() == pytest.approx(1.0, abs=0.01)
    assert (sensor.read(np.array([0.1, 10.0]), np.random.default_rng(3)) == [0.0, 2.0]).all()
    again = sensor.read(c, np.random.default_rng(3))
    np.testing.assert_array_equal(readings, again)
