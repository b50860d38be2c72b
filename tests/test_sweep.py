"""Parameter sweeps: --param parsing, the grid, files, the recommendation, and a Dask cluster run."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import pytest

from planner.experiments.executor import ExecutorError, open_executor
from planner.experiments.montecarlo import run_trials, summarise, wilson_interval
from planner.experiments.sweep import (
    Cell,
    Sweep,
    SweepError,
    parse_param,
    recommend,
    run_sweep,
    sweep_missions,
    write_plots,
    write_tables,
)
from planner.mission import load_mission

PAPER2 = str(Path(__file__).resolve().parent.parent / "missions" / "paper-2-sources.toml")


@pytest.fixture(scope="module")
def paper2():
    return load_mission(PAPER2)


@pytest.mark.parametrize(
    ("text", "field", "values"),
    [
        ("n_hat=3..8", "n_hat", (3, 4, 5, 6, 7, 8)),
        ("b=4..10", "territory_side", (4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)),
        ("territory_side=4,6.5", "territory_side", (4.0, 6.5)),
        ("explore_step=1..2:0.25", "explore_step", (1.0, 1.25, 1.5, 1.75, 2.0)),
        ("n_hat=2..8:3", "n_hat", (2, 5, 8)),
        ("K=3", "declaration_period", (3,)),
        ("declare_requires_gas=true,false", "declare_requires_gas", (True, False)),
    ],
)
def test_param_syntax(text, field, values):
    p = parse_param(text)
    assert (p.field, p.values) == (field, values)
    assert all(type(v) is type(values[0]) for v in p.values)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("nhat=3..8", "unknown parameter 'nhat'; allowed: b (territory_side)"),
        ("n_hat", "expected NAME=VALUES"),
        ("n_hat=3.5", "not a whole number"),
        ("b=2.5..4", "give a step"),
        ("b=6..4", "a <= b"),
        ("b=1..3:0", "step above 0"),
        ("b=x", "'x' is not a number"),
        ("b=1..1000:1", "at most 100"),
        ("n_hat=3,3", "repeated"),
        ("gso=1", "unknown parameter"),
    ],
)
def test_bad_param_is_one_clear_error(text, message):
    with pytest.raises(SweepError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_param(text)


def test_values_the_mission_refuses_name_the_param_and_the_reason(paper2):
    with pytest.raises(SweepError, match=r"--param n_hat=0..2: n_hat = 0 is refused: algorithm.n_hat"):
        sweep_missions(paper2, [parse_param("n_hat=0..2")])
    with pytest.raises(SweepError, match=r"exceeds swarm\.robots"):
        sweep_missions(paper2, [parse_param("n_hat=49..51")])
    with pytest.raises(
        SweepError,
        match=r"b = 2.0, territory_margin = 1.0 is refused: territory_margin \(1.0\) must be below",
    ):
        sweep_missions(paper2, [parse_param("b=2,6"), parse_param("territory_margin=1,1.5")])
    with pytest.raises(SweepError, match="one or two --param"):
        sweep_missions(paper2, [parse_param("n_hat=3"), parse_param("b=6"), parse_param("K=1")])


def test_grid_replaces_only_the_swept_fields(paper2):
    cells = sweep_missions(paper2, [parse_param("n_hat=3,4"), parse_param("b=5,6")])
    assert [s for s, _ in cells] == [
        {"n_hat": 3, "territory_side": 5.0},
        {"n_hat": 3, "territory_side": 6.0},
        {"n_hat": 4, "territory_side": 5.0},
        {"n_hat": 4, "territory_side": 6.0},
    ]
    _, last = cells[-1]
    assert dataclasses.replace(last.algorithm, n_hat=paper2.algorithm.n_hat, territory_side=6.0) == (
        paper2.algorithm
    )
    assert dataclasses.replace(last, algorithm=paper2.algorithm) == paper2


@pytest.fixture(scope="module")
def small(paper2, tmp_path_factory):
    params = [parse_param("n_hat=4,5"), parse_param("b=5,6")]
    sweep = run_sweep(PAPER2, paper2, params, trials=3, seed=2, jobs=2)
    out = tmp_path_factory.mktemp("sweep")
    rec = recommend(sweep)
    return sweep, out, write_tables(sweep, rec, out) + write_plots(sweep, rec, out)


def test_small_sweep_writes_json_csv_and_heatmaps(small):
    _, out, written = small
    assert {p.name for p in written} == {"sweep.json", "sweep.csv", "success.png", "time.png"}
    assert all(p.stat().st_size > 0 for p in written)
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (out / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("n_hat,territory_side,trials,successes,success_rate") and len(rows) == 5
    data = json.loads((out / "sweep.json").read_text())
    assert data["recommendation"]["setting"] in [c["setting"] for c in data["cells"]]


def test_json_cell_is_what_run_trials_gives_for_that_setting(small, paper2):
    _, out, _ = small
    data = json.loads((out / "sweep.json").read_text())
    cell = next(c for c in data["cells"] if c["setting"] == {"n_hat": 5, "territory_side": 5.0})
    mission = dataclasses.replace(
        paper2, algorithm=dataclasses.replace(paper2.algorithm, n_hat=5, territory_side=5.0)
    )
    alone = summarise(mission.algorithm.name, run_trials(mission, 3, 2, jobs=1)).to_dict()
    assert {k: cell[k] for k in alone} == json.loads(json.dumps(alone))


def test_one_parameter_gives_a_line_plot(paper2, tmp_path):
    sweep = run_sweep(PAPER2, paper2, [parse_param("n_hat=4,5")], trials=2, seed=1)
    assert [p.name for p in write_plots(sweep, recommend(sweep), tmp_path)] == ["sweep.png"]


def _cell(setting: dict, successes: int, trials: int, time_h: float | None) -> Cell:
    from planner.experiments.montecarlo import Summary

    summary = Summary(
        "improved", trials, successes, successes / trials, wilson_interval(successes, trials), time_h,
        None, None, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    )  # fmt: skip
    return Cell(setting, summary, 0.01)


def _sweep(*cells: Cell) -> Sweep:
    return Sweep(
        "m.toml", "site", 50, "improved", cells[0].summary.trials, 1, (parse_param("n_hat=3..5"),), cells
    )


def test_recommendation_is_the_fastest_setting_that_meets_the_target():
    fast_but_unreliable = _cell({"n_hat": 3}, 95, 100, 0.1)
    reliable_slow = _cell({"n_hat": 4}, 100, 100, 0.4)
    reliable_fast = _cell({"n_hat": 5}, 99, 100, 0.3)
    rec = recommend(_sweep(fast_but_unreliable, reliable_slow, reliable_fast))
    assert rec.met and rec.cell is reliable_fast
    strict = recommend(_sweep(fast_but_unreliable, reliable_slow, reliable_fast), criterion="wilson")
    assert not strict.met and strict.cell is reliable_slow  # 100/100 has a Wilson lower bound of 96%
    many = _cell({"n_hat": 5}, 400, 400, 0.3)
    assert recommend(_sweep(many), criterion="wilson").met


def test_unreachable_scheduler_is_one_clear_error():
    refused = pytest.raises(ExecutorError, match=r"--scheduler tcp://127.0.0.1:9: cannot connect")
    with refused, open_executor(scheduler="tcp://127.0.0.1:9", timeout_s=2):
        pass
    with pytest.raises(ExecutorError, match="missing port"), open_executor(scheduler="tcp://127.0.0.1"):
        pass


def test_sweep_on_a_local_dask_cluster_gives_the_process_pools_numbers(paper2):
    distributed = pytest.importorskip("distributed")
    params = [parse_param("n_hat=4,5"), parse_param("b=5,6")]
    pooled = run_sweep(PAPER2, paper2, params, trials=3, seed=2, jobs=2)
    started = time.perf_counter()
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        startup = time.perf_counter() - started
        with (
            distributed.Client(cluster.scheduler_address) as client,
            distributed.get_task_stream(client) as ts,
        ):
            on_dask = run_sweep(PAPER2, paper2, params, trials=3, seed=2, scheduler=cluster.scheduler_address)
    print(f"LocalCluster start-up {startup:.1f} s")
    assert on_dask == pooled
    # 4 cells x 2 chunks (batches of 2 trials and 1: montecarlo.chunk_size), run on the cluster's workers
    assert len(ts.data) == 4 * 2
