import numpy as np
import pytest

from planner.engine.levy import cap_length, levy_steps, mantegna_sigma


def test_mantegna_sigma_for_beta_1_5():
    assert mantegna_sigma(1.5) == pytest.approx(0.6966, abs=5e-5)


def test_sigma_rejects_beta_outside_0_2():
    with pytest.raises(ValueError):
        mantegna_sigma(2.0)


def test_steps_are_symmetric_and_heavy_tailed_with_exponent_beta():
    steps = levy_steps(np.random.default_rng(12345), (400_000,), 1.5)
    assert abs(np.median(steps)) < 0.01
    magnitude = np.sort(np.abs(steps))[::-1]
    # Hill estimator of the tail index on the largest 0.5%: Mantegna's steps fall as |s|^-(1+beta).
    top = magnitude[:2000]
    hill = 1.0 / np.mean(np.log(top[:-1] / top[-1]))
    assert hill == pytest.approx(1.5, abs=0.15)
    # far heavier than a Gaussian of the same median absolute deviation
    gaussian = np.abs(np.random.default_rng(1).normal(0, np.median(magnitude) / 0.6745, 400_000))
    assert np.quantile(magnitude, 0.9999) > 10 * np.quantile(gaussian, 0.9999)


def test_same_generator_state_gives_the_same_steps():
    a = levy_steps(np.random.default_rng(7), (5, 2))
    b = levy_steps(np.random.default_rng(7), (5, 2))
    np.testing.assert_array_equal(a, b)


def test_cap_length_scales_long_steps_only():
    steps = np.array([[3.0, 4.0], [0.3, 0.4]])
    capped = cap_length(steps, 1.0)
    np.testing.assert_allclose(capped, [[0.6, 0.8], [0.3, 0.4]])
    assert cap_length(steps, None) is steps
