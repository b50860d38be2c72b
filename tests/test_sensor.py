"""The MOX sensor model: step response against its time constants, power law, seeding, validation,
and the same implementation behind sitl_mock's GAS stream."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from planner.mission import MissionError, parse_mission
from planner.world.sensor import SensorModel, SensorState
from sitl_mock.sensor import GasSensor, first_order_lag

RAW = SensorModel(kind="mox", rise_s=3.0, decay_s=16.0, response_exponent=1.0, calibrated=False)


def run(model: SensorModel, state: SensorState, c: float, seconds: float, dt: float, rng=None):
    steps = round(seconds / dt)
    state, out = model.steps(state, np.full((steps, 1), c), dt, rng or np.random.default_rng(0))
    return state, out[:, 0]


def test_step_response_rises_with_the_rise_time_constant_and_decays_with_the_decay_one() -> None:
    clean = RAW.start(np.zeros(1), np.random.default_rng(0))
    _, out = run(RAW, clean, 1.0, 3.0, 0.25)
    assert out[-1] == pytest.approx(1 - math.exp(-1), rel=1e-12)  # 63% at tau rise
    _, longer = run(RAW, clean, 1.0, 9.0, 0.25)
    assert longer[-1] == pytest.approx(1 - math.exp(-3), rel=1e-12)
    assert np.all(np.diff(out) > 0)
    settled = RAW.start(np.ones(1), np.random.default_rng(0))
    _, down = run(RAW, settled, 0.0, 16.0, 0.25)
    assert down[-1] == pytest.approx(math.exp(-1), rel=1e-12)  # 37% at tau decay
    _, early = run(RAW, settled, 0.0, 3.0, 0.25)
    assert early[-1] == pytest.approx(math.exp(-3 / 16), rel=1e-12)  # not the rise constant


def test_constant_input_gives_the_same_output_however_time_is_cut_into_steps() -> None:
    clean = RAW.start(np.zeros(3), np.random.default_rng(0))
    c = np.array([0.5, 2.0, 7.0])
    one, a = RAW.step(clean, c, 5.0, np.random.default_rng(0))
    many, b = RAW.steps(clean, np.tile(c, (20, 1)), 0.25, np.random.default_rng(0))
    np.testing.assert_allclose(a, b[-1], rtol=1e-12)
    np.testing.assert_allclose(one.level, many.level, rtol=1e-12)


def test_the_static_response_is_a_power_law_and_calibration_inverts_it() -> None:
    model = SensorModel(kind="mox", response_exponent=0.6, response_gain=2.0)
    c = np.array([0.01, 0.1, 1.0, 10.0, 100.0])
    signal = model.response(c)
    slope = np.diff(np.log(signal)) / np.diff(np.log(c))
    np.testing.assert_allclose(slope, 0.6, rtol=1e-12)
    assert signal[2] == pytest.approx(2.0)
    np.testing.assert_allclose(model.read(c, np.random.default_rng(0)), c, rtol=1e-12)
    raw = SensorModel(kind="mox", response_exponent=0.6, response_gain=2.0, calibrated=False)
    np.testing.assert_allclose(raw.read(c, np.random.default_rng(0)), signal, rtol=1e-12)
    # a calibrated sensor half-way up its signal reports much less than half the concentration
    start = model.start(np.zeros(1), np.random.default_rng(0))
    _, out = model.step(start, np.array([1.0]), 3.0 * math.log(2.0), np.random.default_rng(0))
    assert out[0] == pytest.approx(0.5 ** (1 / 0.6), rel=1e-9)


def test_threshold_saturation_noise_and_drift_are_seeded() -> None:
    model = SensorModel(
        kind="mox",
        additive_noise=0.05,
        multiplicative_noise=0.1,
        threshold=0.2,
        saturation=5.0,
        drift_std=0.1,
    )
    c = np.tile(np.array([0.0, 0.1, 1.0, 50.0]), (40, 1))

    def trace(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        return model.steps(model.start(c[0], rng), c, 0.25, rng)[1]

    a, b, other = trace(4), trace(4), trace(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, other)
    assert (a >= 0).all() and (a <= 5.0).all()
    assert ((a == 0) | (a >= 0.2)).all()
    assert (a[:, 3] == 5.0).all()  # saturated
    assert a[:, 2].std() > 0  # noisy


def test_ideal_and_noisy_sensors_keep_their_memoryless_behaviour() -> None:
    c = np.array([0.0, 0.4, 3.0])
    state = SensorModel().start(c, np.random.default_rng(0))
    _, out = SensorModel().step(state, c, 0.25, np.random.default_rng(0))
    np.testing.assert_array_equal(out, c)
    noisy = SensorModel(kind="noisy", additive_noise=0.1)
    _, a = noisy.step(state, c, 0.25, np.random.default_rng(7))
    np.testing.assert_array_equal(a, noisy.read(c, np.random.default_rng(7)))
    assert not SensorModel().stateful and not noisy.stateful and RAW.stateful


PAPER4 = Path(__file__).resolve().parent.parent / "missions" / "paper-4-sources.toml"


def parse(extra: str):
    """The paper-4 mission with ``extra`` TOML tables replacing its own of the same name."""
    data = tomllib.loads(PAPER4.read_text())
    for table, values in tomllib.loads(extra).items():
        for key, sub in values.items():
            if isinstance(sub, dict):
                data[table][key] = sub
            else:
                data[table] = values
                break
    return parse_mission(data, "m.toml")


def test_the_mission_file_selects_the_mox_sensor_and_the_navigation_model() -> None:
    m = parse(
        '[simulation.sensor]\nkind = "mox"\nrise_s = 2.5\ndecay_s = 20\ndrift_std = 0.01\n'
        "[simulation.navigation]\ngps_error_m = 1.0\ngps_correlation_s = 30.0\nimperfect_arrival = true\n"
    )
    assert m.simulation.sensor.kind == "mox" and m.simulation.sensor.decay_s == 20.0
    assert m.simulation.navigation.gps_error_m == 1.0 and m.simulation.navigation.imperfect_arrival
    assert parse('[flight]\nnest_reading = "p90"\n').flight.nest_reading == "p90"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('[simulation.sensor]\nkind = "ideal"\ndecay_s = 4.0\n', "decay_s applies only to kind = 'mox'"),
        ('[simulation.sensor]\nkind = "mox"\nrise_s = -1.0\n', "simulation.sensor.rise_s"),
        ('[simulation.sensor]\nkind = "lagging"\n', "simulation.sensor.kind"),
        ("[simulation.navigation]\ngps_error_m = -0.5\n", "simulation.navigation.gps_error_m"),
        ("[simulation.navigation]\ngps_correlation_s = 0.0\n", "simulation.navigation.gps_correlation_s"),
        ("[simulation.navigation]\nwander = 1.0\n", "simulation.navigation.wander: unknown key"),
        ('[flight]\nnest_reading = "median"\n', "flight.nest_reading"),
    ],
)
def test_bad_sensor_and_navigation_settings_get_one_clear_message(extra: str, message: str) -> None:
    with pytest.raises(MissionError) as caught:
        parse(extra)
    assert message in str(caught.value) and str(caught.value).startswith("m.toml: ")


class SwitchedOn:
    """A real time-varying GasField: no gas before ``at`` seconds, ``level`` everywhere after."""

    def __init__(self, at: float, level: float) -> None:
        self.at, self.level = at, level
        self.asked: list[float] = []

    def concentration(self, points, t: float) -> np.ndarray:
        self.asked.append(t)
        return np.where(t >= self.at, self.level, 0.0) * np.ones(np.asarray(points).shape[:-1])


def test_sitl_mock_reads_the_field_at_the_simulated_time_through_the_same_model() -> None:
    field = SwitchedOn(at=10.0, level=1.0)
    sensor = GasSensor(field, RAW, np.random.default_rng(0))
    times = np.arange(0.0, 13.01, 0.25)
    values = [sensor.read(3.0, 4.0, t, 0.0) for t in times]
    assert field.asked == list(times)
    assert values[times.tolist().index(10.0) - 1] == 0.0
    assert values[-1] == pytest.approx(1 - math.exp(-3.25 / 3.0), rel=1e-12)  # the in-process model's rise
    # the legacy GAS_LAG_S lag is the same exact step
    assert first_order_lag(0.0, 1.0, 2.0, 2.0) == pytest.approx(1 - math.exp(-1), rel=1e-12)
