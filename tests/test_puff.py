"""The puff plume: its time average against the steady GDM, determinism, query-pattern independence."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from planner.engine.geometry import Rect
from planner.experiments.montecarlo import build_trial, trial_streams
from planner.mission import load_mission
from planner.mission.load import MissionError, parse_mission
from planner.world.build import field_rng, gas_field, mean_plume
from planner.world.plume import Plume, PlumeModel, Source
from planner.world.puff import PuffField, PuffModel
from planner.world.wind import ModeWind

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
SOURCE = (Source(0.0, 0.0, 10.0),)
BOUNDS = Rect(-10.0, 60.0, -30.0, 30.0)
DISTANCES = np.array([5.0, 10.0, 20.0])
CROSSWIND = np.linspace(-12.0, 12.0, 25)
"""Downwind distances and crosswind offsets (metres) where the time average is compared."""


def time_average(model: PuffModel, seed: int, points: np.ndarray, duration_s: float) -> np.ndarray:
    """Mean of the field at ``points`` every 0.5 s over ``duration_s`` after a 100 s spin-up."""
    field = PuffField(SOURCE, model, np.random.default_rng(seed), BOUNDS)
    times = np.arange(100.0, 100.0 + duration_s, 0.5)
    return np.mean([field.concentration(points, t) for t in times], axis=0)


def compare_with_gdm(model: PuffModel, seed: int, duration_s: float) -> tuple[np.ndarray, ...]:
    """(level ratio / sqrt(K / D), worst normalised-profile difference, decay ratio) per distance."""
    points = np.stack(np.meshgrid(DISTANCES, CROSSWIND, indexing="ij"), axis=-1)
    mean = time_average(model, seed, points, duration_s)
    gdm = Plume(SOURCE, model.equivalent_gdm())(points)
    level = mean.max(axis=1) / gdm.max(axis=1) / np.sqrt(model.eddy_diffusion / model.diffusion)
    profile = np.abs(mean / mean.max(axis=1, keepdims=True) - gdm / gdm.max(axis=1, keepdims=True))
    decay = (mean.max(axis=1) / mean.max(axis=1)[0]) / (gdm.max(axis=1) / gdm.max(axis=1)[0])
    return level, profile.max(axis=1), decay


STEADY = PuffModel(diffusion=0.5, release_rate=2.0, turbulence_intensity=0.0)
TURBULENT = PuffModel(
    diffusion=0.25,
    release_rate=2.0,
    turbulence_intensity=0.6,
    correlation_time_s=2.0,
    correlation_length=20.0,
)
"""Meander is 42 % of the eddy diffusivity K = 0.25 + 0.3^2 * 2 = 0.43 m^2/s."""


def test_without_turbulence_the_time_average_is_equation_2_with_k_equal_to_d():
    # Steady wind: the average of ground-reflected 3-D puffs solves the same advection-diffusion
    # problem as equation (2), so level and shape agree; the level's spread is the Poisson count's
    # (1000 s x 2 puffs/s: 2.2 % standard deviation), hence the 8 % tolerance.
    assert STEADY.equivalent_gdm().diffusion == STEADY.diffusion
    level, profile, decay = compare_with_gdm(STEADY, seed=3, duration_s=1000.0)
    assert np.all(np.abs(level - 1.0) < 0.08), level
    assert np.all(profile < 0.02), profile
    assert np.all(np.abs(decay - 1.0) < 0.02), decay


def test_with_turbulence_the_time_average_has_the_shape_of_equation_2_with_the_eddy_diffusivity():
    # Meander adds sigma_v^2 T_L to the horizontal diffusivity (Taylor, travel time >> T_L): the
    # crosswind profiles and the downwind decay are the GDM's with k = K; the level is sqrt(K/D)
    # the GDM's. Tolerances: about 1.3 times the worst of 4 seeds over 2000 s, and tight enough
    # that half the perturbation's variance fails (docs/plumes.md).
    assert TURBULENT.eddy_diffusion == pytest.approx(0.25 + 0.3**2 * 2.0)
    level, profile, decay = compare_with_gdm(TURBULENT, seed=0, duration_s=2000.0)
    assert np.all(np.abs(level - 1.0) < 0.08), level
    assert np.all(profile < 0.08), profile
    assert np.all(np.abs(decay - 1.0) < 0.05), decay


def test_meander_conserves_mass_the_crosswind_integral_does_not_change_with_turbulence():
    # What crosses a crosswind line at ground level depends on the vertical spread (D) alone:
    # meander and thinning move mass about but neither creates nor loses it.
    line = np.column_stack([np.full(61, 10.0), np.linspace(-30.0, 30.0, 61)])
    calm = dataclasses.replace(TURBULENT, turbulence_intensity=0.0)
    steady = time_average(calm, 5, line, 1000.0).sum()
    turbulent = time_average(TURBULENT, 5, line, 1000.0).sum()
    exact = Plume(SOURCE, calm.equivalent_gdm())(line).sum()
    assert steady == pytest.approx(exact, rel=0.08)
    assert turbulent == pytest.approx(steady, rel=0.08)


def test_thinning_leaves_the_mean_unchanged_and_keeps_the_puffs_few():
    points = np.column_stack([np.full(9, 15.0), np.linspace(-8.0, 8.0, 9)])
    thinned = PuffField(SOURCE, TURBULENT, np.random.default_rng(2), BOUNDS)
    every = PuffField(
        SOURCE, dataclasses.replace(TURBULENT, thinning_ratio=0.0), np.random.default_rng(2), BOUNDS
    )
    times = np.arange(100.0, 700.0, 0.5)
    a = np.mean([thinned.concentration(points, t) for t in times], axis=0)
    b = np.mean([every.concentration(points, t) for t in times], axis=0)
    # same seed, same releases and wind: only the thinning differs
    assert np.allclose(a, b, rtol=0.03), (a, b)
    assert len(thinned.ages) * 4 < len(every.ages)


def queries(field: PuffField, times: list[float], points: np.ndarray) -> list[np.ndarray]:
    return [field.concentration(points, t) for t in times]


def test_same_seed_same_values_different_seed_different_values():
    model = dataclasses.replace(TURBULENT, release_rate=5.0)
    points = np.array([[3.0, 0.5], [8.0, -1.0], [15.0, 2.0]])
    times = [0.0, 1.0, 7.3, 20.0, 60.0]
    a = queries(PuffField(SOURCE, model, np.random.default_rng(11)), times, points)
    b = queries(PuffField(SOURCE, model, np.random.default_rng(11)), times, points)
    c = queries(PuffField(SOURCE, model, np.random.default_rng(12)), times, points)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a[1:], c[1:], strict=True))


def test_values_do_not_depend_on_what_else_was_asked_in_between():
    sources = (Source(0.0, 0.0, 10.0), Source(10.0, 8.0, 4.0))
    points = np.array([[4.0, 0.0], [12.0, 9.0], [20.0, 3.0]])
    times = [2.0, 9.75, 30.1, 30.1, 80.0]
    alone = PuffField(sources, TURBULENT, np.random.default_rng(4), BOUNDS)
    busy = PuffField(sources, TURBULENT, np.random.default_rng(4), BOUNDS)
    expected = queries(alone, times, points)
    rng = np.random.default_rng(99)
    got = []
    t = 0.0
    for target in times:
        while t < target:  # a different pattern: single points, grids, off-step times
            busy.concentration(rng.uniform(-5, 30, 2), t)
            busy.concentration(rng.uniform(-5, 30, (7, 3, 2)), t)
            t += float(rng.uniform(0.01, 0.6))
        got.append(busy.concentration(points, target))
        busy.concentration(points[0], target)
    assert all(np.array_equal(x, y) for x, y in zip(expected, got, strict=True))


def test_between_steps_the_field_holds_and_time_cannot_go_back():
    field = PuffField(SOURCE, TURBULENT, np.random.default_rng(0))
    at_step = field.concentration([[2.0, 0.0]], 10.0)
    assert np.array_equal(field.concentration([[2.0, 0.0]], 10.2), at_step)  # step is 0.25 s
    with pytest.raises(ValueError, match="non-decreasing"):
        field.concentration([[2.0, 0.0]], 9.0)


@pytest.mark.parametrize(
    "model",
    [
        TURBULENT,
        PuffModel(wind_speed=0.0, turbulence_intensity=0.0, puff_radius=0.01),
        PuffModel(wind_speed=3.0, turbulence_intensity=3.0, correlation_length=1.0, correlation_time_s=0.5),
    ],
    ids=["turbulent", "calm", "gusty"],
)
def test_values_are_finite_non_negative_and_shaped_like_the_points(model):
    sources = (Source(0.0, 0.0, 10.0), Source(5.0, 5.0, 1e-6), Source(1e3, 1e3, 500.0))
    field = PuffField(sources, model, np.random.default_rng(8), Rect(-50, 1100, -50, 1100))
    grid = np.stack(np.meshgrid(np.linspace(-20, 40, 13), np.linspace(-20, 40, 11)), axis=-1)
    for t in np.arange(0.0, 120.0, 1.0):
        values = field.concentration(grid, t)
        at_sources = field.concentration([[s.x, s.y] for s in sources], t)
        assert values.shape == (11, 13) and at_sources.shape == (3,)
        assert np.all(np.isfinite(values)) and np.all(values >= 0)
        assert np.all(np.isfinite(at_sources)) and np.all(at_sources >= 0)
    assert field.concentration([1e6, 1e6], 120.0) == 0.0  # beyond every cut-off
    assert field.concentration(np.empty((0, 2)), 120.0).shape == (0,)


def test_puffs_that_left_the_area_are_dropped():
    field = PuffField(SOURCE, STEADY, np.random.default_rng(1), Rect(-5.0, 20.0, -5.0, 5.0))
    field.concentration([0.0, 0.0], 400.0)
    reach = STEADY.cutoff_radii * field.sigmas
    assert np.all(field.positions[:, 0] - reach < 20.0)
    assert 0 < len(field.ages) < 100


def test_mode_wind_has_the_stated_variance_memory_and_no_divergence():
    sigma, memory, length = 0.3, 5.0, 10.0
    wind = ModeWind([0.0, 0.0], sigma, length, memory, 12, 0.25, np.random.default_rng(0))
    points = np.random.default_rng(1).uniform(-50, 50, (40, 2))
    series = []
    for _ in range(4000):
        series.append(wind.velocity(points) - wind.mean)
        wind.step()
    v = np.array(series)  # (time, point, component)
    assert np.var(v, axis=(0, 1)) == pytest.approx([sigma**2, sigma**2], rel=0.15)
    lag = int(memory / 0.25)
    corr = np.mean(v[lag:] * v[:-lag]) / np.mean(v * v)
    assert corr == pytest.approx(np.exp(-1.0), abs=0.07)
    dx, dy = np.array([1e-4, 0.0]), np.array([0.0, 1e-4])
    du_dx = (wind.velocity(points + dx)[:, 0] - wind.velocity(points - dx)[:, 0]) / 2e-4
    dv_dy = (wind.velocity(points + dy)[:, 1] - wind.velocity(points - dy)[:, 1]) / 2e-4
    scale = np.abs(du_dx).max()
    assert scale > 0.1 * sigma / length and np.abs(du_dx + dv_dy).max() < 1e-6 * scale


# --- the mission file and the factory ---------------------------------------------------------


def paper4() -> dict:
    return tomllib.loads((MISSIONS / "paper-4-sources.toml").read_text())


def with_plume(**plume) -> dict:
    data = paper4()
    data["simulation"]["plume"] = plume
    return data


def test_a_mission_without_kind_keeps_the_steady_gdm_and_its_field():
    mission = load_mission(MISSIONS / "paper-4-sources.toml")
    sim = mission.simulation
    assert sim.plume == PlumeModel(wind_speed=0.5, diffusion=1.0) and sim.plume.kind == "gdm"
    field = gas_field(sim, np.random.default_rng(0), mission.area)
    assert isinstance(field, Plume) and field.model is sim.plume
    grid = np.random.default_rng(0).uniform(0, 50, (30, 2))
    assert np.array_equal(field.concentration(grid, 12.0), Plume(sim.sources, sim.plume)(grid))
    assert parse_mission(with_plume(kind="gdm", diffusion=1.0)).simulation.plume == sim.plume


def test_the_puff_mission_loads_and_its_mean_is_the_paper_gdm():
    mission = load_mission(MISSIONS / "paper-4-sources-puff.toml")
    paper = load_mission(MISSIONS / "paper-4-sources.toml")
    model = mission.simulation.plume
    assert isinstance(model, PuffModel) and model.eddy_diffusion == pytest.approx(1.0)
    assert mission.simulation.sources == paper.simulation.sources
    assert mission.algorithm == paper.algorithm and mission.area == paper.area
    mean = mean_plume(mission.simulation)
    assert mean.model.diffusion == pytest.approx(paper.simulation.plume.diffusion)
    assert isinstance(gas_field(mission.simulation, field_rng(0, 0), mission.area), PuffField)


@pytest.mark.parametrize(
    ("plume", "message"),
    [
        (
            {"kind": "smoke"},
            r"simulation\.plume: kind must be 'gdm' \(equation \(2\), the default\), 'puff' or 'inter",
        ),
        ({"kind": 3}, r"simulation\.plume: kind must be"),
        ({"kind": "puff", "release_rate": -1.0}, r"simulation\.plume\.release_rate: .*greater than 0"),
        ({"kind": "puff", "min_range": 0.1}, r"simulation\.plume\.min_range: unknown key"),
        ({"kind": "puff", "modes": 1}, r"simulation\.plume\.modes: .*greater than or equal to 2"),
        ({"kind": "gdm", "release_rate": 2.0}, r"simulation\.plume\.release_rate: unknown key"),
        ({"kind": "puff", "turbulence_intensity": "high"}, r"turbulence_intensity: Input should be a valid"),
    ],
)
def test_bad_plume_tables_get_one_clear_message(plume, message):
    with pytest.raises(MissionError, match=message) as info:
        parse_mission(with_plume(**plume), "site.toml")
    assert str(info.value).startswith("site.toml: simulation.plume") and "\n" not in str(info.value)


def test_field_rng_is_a_child_of_the_trial_world_stream_and_build_trial_is_reproducible():
    _, world = trial_streams(7, 3)
    child = np.random.default_rng(world.bit_generator.seed_seq.spawn(1)[0])
    assert np.array_equal(field_rng(7, 3).random(5), child.random(5))
    assert not np.array_equal(field_rng(7, 3).random(5), field_rng(7, 4).random(5))
    mission = load_mission(MISSIONS / "paper-4-sources-puff.toml")
    fields = [build_trial(mission, 7, 3)[1].plume for _ in range(2)]
    assert all(isinstance(f, PuffField) for f in fields)
    points = np.array([[12.0, 10.0], [30.0, 12.0]])
    for t in (5.0, 30.0, 90.0):
        assert np.array_equal(fields[0].concentration(points, t), fields[1].concentration(points, t))
