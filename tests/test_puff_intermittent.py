"""The intermittent field: Poisson hits whose mean is the steady GDM, a pure function of place and time."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import poisson

from planner.mission.load import parse_mission
from planner.world.build import gas_field, mean_plume
from planner.world.intermittent import IntermittentField, IntermittentModel, _poisson_quantile
from planner.world.plume import Plume, PlumeModel, Source

SOURCES = (Source(0.0, 0.0, 10.0), Source(30.0, 20.0, 5.0))
MODEL = IntermittentModel(hit_concentration=0.5, hit_duration_s=0.5, patch_size=1.0)
POINTS = np.array([[1.0, 0.0], [5.0, 0.3], [10.0, -0.5], [20.0, 2.0], [-5.0, 0.0], [33.0, 21.0]])


def test_the_time_average_is_the_gdm_and_far_away_most_windows_read_nothing():
    field = IntermittentField(SOURCES, MODEL, np.random.default_rng(0))
    values = np.array([field.concentration(POINTS, t) for t in np.arange(0.0, 4000.0, 0.5)])
    mean = Plume(SOURCES, PlumeModel())(POINTS)
    # 8000 independent windows: the relative standard error is 1 / sqrt(8000 c / c_hit), at most
    # 4.9 % at the faintest point (c = 0.026); 15 % is 3 of them (measured: within 4.3 %).
    assert values.mean(axis=0) == pytest.approx(mean, rel=0.15)
    assert np.all(np.mod(values, MODEL.hit_concentration) == 0)  # whole hits only
    silent = (values == 0).mean(axis=0)
    assert silent[3] > 0.8 and silent[0] < 0.1  # 20 m downwind mostly nothing; 1 m: almost always gas


def test_a_value_depends_only_on_the_place_and_the_window():
    a = IntermittentField(SOURCES, MODEL, np.random.default_rng(5))
    b = IntermittentField(SOURCES, MODEL, np.random.default_rng(5))
    c = IntermittentField(SOURCES, MODEL, np.random.default_rng(6))
    times = [0.0, 0.7, 3.0, 3.2, 100.0]
    forward = [a.concentration(POINTS, t) for t in times]
    backward = [b.concentration(POINTS[::-1], t)[::-1] for t in reversed(times)][::-1]
    assert all(np.array_equal(x, y) for x, y in zip(forward, backward, strict=True))
    assert np.array_equal(forward[2], forward[3])  # one window of 0.5 s
    single = np.array([b.concentration(p, 100.0) for p in POINTS])
    assert np.array_equal(single, forward[-1])
    many = np.array([c.concentration(POINTS, t) for t in np.arange(0.0, 50.0, 0.5)])
    same = np.array([a.concentration(POINTS, t) for t in np.arange(0.0, 50.0, 0.5)])
    assert not np.array_equal(many, same)


def test_points_in_one_patch_share_their_hits_and_the_values_are_finite():
    field = IntermittentField(SOURCES, MODEL, np.random.default_rng(1))
    grid = np.stack(np.meshgrid(np.linspace(-10, 40, 51), np.linspace(-10, 30, 41)), axis=-1)
    for t in np.arange(0.0, 30.0, 0.5):
        values = field.concentration(grid, t)
        assert values.shape == (41, 51) and np.all(np.isfinite(values)) and np.all(values >= 0)
        twins = field.concentration(np.array([[5.1, 0.2], [5.9, 0.8]]), t)
        expected = field.mean(np.array([[5.1, 0.2], [5.9, 0.8]]))
        # one uniform draw for the patch: the point with more expected hits never has fewer
        assert twins[np.argmax(expected)] >= twins[np.argmin(expected)]
    assert field.concentration(SOURCES[0].x + np.zeros(2), 1.0) >= 0


def test_the_quantile_is_scipys_poisson_ppf():
    rng = np.random.default_rng(3)
    u, mean = rng.random(2000), np.exp(rng.uniform(-8, 6, 2000))
    assert np.array_equal(_poisson_quantile(u, mean), poisson.ppf(u, mean))
    assert np.array_equal(_poisson_quantile(u, np.zeros(2000)), np.zeros(2000))


def test_the_mission_file_selects_it_and_its_mean_is_its_gdm():
    data = tomllib.loads(
        (Path(__file__).resolve().parent.parent / "missions" / "paper-4-sources.toml").read_text()
    )
    data["simulation"]["plume"] = {"kind": "intermittent", "wind_speed": 0.5, "hit_concentration": 0.4}
    sim = parse_mission(data).simulation
    assert isinstance(sim.plume, IntermittentModel) and sim.plume.hit_concentration == 0.4
    field = gas_field(sim, np.random.default_rng(0))
    assert isinstance(field, IntermittentField)
    assert np.array_equal(mean_plume(sim)(POINTS), Plume(sim.sources, PlumeModel())(POINTS))
