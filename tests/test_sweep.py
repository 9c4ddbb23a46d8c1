"""``hstrain sweep`` (docs/sweeps.md): statistics, executors, resumable cells, grid errors."""

from __future__ import annotations

import itertools
import json
import math
import multiprocessing
import os
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from spec_tables import TABLE4_ROWS, TIMESERIES_COLUMNS
from test_cli import assert_user_error, invoke

from hstrain_cli.app.sweep import cell_id, parse_grid, parse_seeds, sweep
from hstrain_cli.app.sweep import run as sweep_module
from hstrain_cli.control.registry import METHODS
from hstrain_cli.errors import HstrainError
from hstrain_cli.experiment.executor import (
    DaskExecutor,
    Failure,
    InlineExecutor,
    PoolExecutor,
    ThreadExecutor,
    make_executor,
)
from hstrain_cli.experiment.stats import describe, paired_difference, paired_table, summary_table
from hstrain_cli.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
CRH3 = ROOT / "scenarios" / "crh3.toml"
GRID = ("simulation.duration_s=5", "network.packet_loss=0,0.1")
SEEDS = "1-2"
N_CELLS = 4
TABLES = ("results.csv", "summary.csv", "paired.csv")
ALL = list(METHODS)
M = len(ALL)


def run(out: Path, **options):
    """The small sweep of these tests: 2 packet-loss values x 2 seeds, 5 s horizon."""
    options = {"seeds": SEEDS, "grid": GRID, "workers": 1, "quiet": True, **options}
    return sweep(out, [CRH3], **options)


def grid_args(grid) -> list[str]:
    """--grid G for each G."""
    return [arg for g in grid for arg in ("--grid", g)]


def files_of(out: Path) -> dict[str, bytes]:
    """Every file of a sweep directory (path relative to it -> bytes)."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The small sweep, run inline."""
    out = tmp_path_factory.mktemp("inline") / "sweep"
    outcome = run(out)
    assert (outcome.total, outcome.ran, outcome.reused, outcome.failed) == (N_CELLS, 4, 0, {})
    return out


# --- statistics ---------------------------------------------------------------------------------


def test_describe_agrees_with_scipy_and_drops_non_finite_values() -> None:
    x = np.array([3.1, 2.4, 5.0, 4.2, 3.3, 2.9, np.inf, np.nan])
    finite = x[:6]
    got = describe(x)
    lo, hi = stats.t.interval(0.95, 5, loc=finite.mean(), scale=stats.sem(finite))
    assert got["n"] == 6 and got["n_nonfinite"] == 2
    assert got["mean"] == pytest.approx(stats.describe(finite).mean, rel=1e-14)
    assert got["std"] == pytest.approx(math.sqrt(stats.describe(finite).variance), rel=1e-14)
    assert (got["ci_low"], got["ci_high"]) == pytest.approx((lo, hi), rel=1e-12)
    assert got["median"] == pytest.approx(3.2)
    assert (got["min"], got["max"]) == (2.4, 5.0)


def test_describe_one_value_has_no_spread_and_a_constant_a_zero_width_interval() -> None:
    one = describe([7.5])
    assert (one["n"], one["mean"], one["median"], one["min"], one["max"]) == (1, 7.5, 7.5, 7.5, 7.5)
    assert all(math.isnan(one[k]) for k in ("std", "ci_low", "ci_high"))
    flat = describe([2.0, 2.0, 2.0])
    assert (flat["std"], flat["ci_low"], flat["ci_high"]) == (0.0, 2.0, 2.0)
    assert describe([np.inf])["n"] == 0 and math.isnan(describe([np.inf])["mean"])


def test_paired_difference_agrees_with_scipy() -> None:
    a = np.array([1.0, 2.5, 3.0, 0.5, 4.0, 2.0, 1.5])
    b = np.array([1.4, 2.0, 3.9, 1.5, 4.0, 2.6, 2.8])
    got = paired_difference(a, b)
    ci = stats.ttest_rel(a, b).confidence_interval(0.95)
    assert got["n"] == 7
    assert got["mean_diff"] == pytest.approx(np.mean(a - b), rel=1e-14)
    assert (got["ci_low"], got["ci_high"]) == pytest.approx((ci.low, ci.high), rel=1e-12)
    assert got["win_rate"] == pytest.approx(5.5 / 7)  # a lower in 5 cells, one tie
    assert got["wilcoxon_p"] == pytest.approx(stats.wilcoxon(a - b).pvalue, rel=1e-14)


def test_wilcoxon_exact_value_and_the_degenerate_cases() -> None:
    """Five differences of one sign: the exact two-sided p is 2 / 2^5."""
    assert paired_difference([1, 2, 3, 4, 5], [2, 4, 6, 8, 10])["wilcoxon_p"] == pytest.approx(
        2 / 32
    )
    same = paired_difference([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert (same["mean_diff"], same["ci_low"], same["ci_high"]) == (0.0, 0.0, 0.0)
    assert (same["win_rate"], same["wilcoxon_p"]) == (0.5, 1.0)
    single = paired_difference([1.0], [3.0])
    assert (single["n"], single["mean_diff"], single["win_rate"]) == (1, -2.0, 1.0)
    assert math.isnan(single["ci_low"]) and single["wilcoxon_p"] == 1.0
    lost = paired_difference([np.inf, 1.0], [1.0, np.nan])
    assert (lost["n"], lost["n_nonfinite"]) == (0, 2)
    assert math.isnan(lost["mean_diff"]) and math.isnan(lost["wilcoxon_p"])


def test_tables_group_by_keys_and_pair_methods_on_the_same_cell() -> None:
    rows = [
        ("p0", "c1", "A", 1.0),
        ("p0", "c2", "B", 5.0),  # rows shuffled: pairing must follow the cell, not the row
        ("p0", "c1", "B", 2.0),
        ("p0", "c2", "A", 3.0),
        ("p1", "c3", "A", 9.0),
        ("p1", "c3", "B", 7.0),
    ]
    frame = pd.DataFrame(rows, columns=["point", "cell_id", "method", "m"])
    summary = summary_table(frame, ["point"], ["m"])
    assert summary[["point", "method", "n", "mean"]].values.tolist() == [
        ["p0", "A", 2, 2.0],
        ["p0", "B", 2, 3.5],
        ["p1", "A", 1, 9.0],
        ["p1", "B", 1, 7.0],
    ]
    paired = paired_table(frame, ["point"], ["m"], unit="cell_id")
    assert paired[
        ["point", "method_a", "method_b", "n", "mean_diff", "win_rate"]
    ].values.tolist() == [
        ["p0", "A", "B", 2, -1.5, 1.0],
        ["p1", "A", "B", 1, 2.0, 0.0],
    ]


# --- inputs -------------------------------------------------------------------------------------


def test_parse_seeds() -> None:
    assert parse_seeds("1-3,7, 9-10") == (1, 2, 3, 7, 9, 10)
    assert parse_seeds("0") == (0,)
    for bad, needle in [("3-1", "backwards"), ("1,x", "'x'"), ("", "''"), ("1-3,2", "seed 2")]:
        with pytest.raises(HstrainError, match=needle):
            parse_seeds(bad)


def test_parse_grid_reads_toml_values() -> None:
    axes = parse_grid(["network.characteristic_period_ms=32,64,128", 'name="a", "b,c"'])
    assert [(a.key, a.values) for a in axes] == [
        ("network.characteristic_period_ms", (32, 64, 128)),
        ("name", ("a", "b,c")),
    ]
    assert parse_grid(["train.davis_a=[0.5, 0.6],[0.6, 0.7]"])[0].values == (
        [0.5, 0.6],
        [0.6, 0.7],
    )


def test_cell_id_is_the_resolved_inputs_and_version(tmp_path) -> None:
    sc = load_scenario(CRH3)
    copy = tmp_path / "elsewhere.toml"
    shutil.copy(CRH3, copy)
    methods = tuple(ALL)
    same = cell_id(sc, 1, methods, "0.1.0")
    assert cell_id(load_scenario(copy), 1, methods, "0.1.0") == same  # file names left out
    assert cell_id(sc, 2, methods, "0.1.0") != same
    assert cell_id(sc, 1, methods[:2], "0.1.0") != same
    assert cell_id(sc, 1, methods, "0.2.0") != same
    lossy = load_scenario(CRH3, None, {"network": {"packet_loss": 0.1}})
    assert cell_id(lossy, 1, methods, "0.1.0") != same


# --- executors ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("workers", "threads", "kind"),
    [(1, False, InlineExecutor), (2, False, PoolExecutor), (2, True, ThreadExecutor)],
    ids=["inline", "pool", "threads"],
)
def test_executor_map_keeps_order_reports_each_item_and_captures_failures(
    workers, threads, kind
) -> None:
    seen = []
    with make_executor(workers, threads=threads) as executor:
        assert type(executor) is kind
        out = executor.map(
            math.sqrt, [4.0, -1.0, 9.0], on_done=lambda i, r: seen.append(i), capture=True
        )
        assert executor.map(math.sqrt, [16.0, 25.0]) == [4.0, 5.0]  # the pool is reused
        with pytest.raises(ValueError, match="math domain error"):
            executor.map(math.sqrt, [1.0, -1.0])
    assert out[0] == 2.0 and out[2] == 3.0
    assert isinstance(out[1], Failure) and out[1].reason == "ValueError: math domain error"
    assert sorted(seen) == [0, 1, 2]


def test_a_dead_pool_worker_fails_its_items_and_the_next_map_starts_afresh() -> None:
    with PoolExecutor(2) as executor:
        (died,) = executor.map(os._exit, [3], capture=True)
        assert isinstance(died, Failure) and died.reason.startswith("BrokenProcessPool")
        assert executor.map(abs, [-1, -2]) == [1, 2]


def test_interrupting_a_pool_ends_its_workers() -> None:
    def interrupt(index, result):
        raise KeyboardInterrupt

    executor = PoolExecutor(2)
    with pytest.raises(KeyboardInterrupt), executor:
        executor.map(time.sleep, [0.0, 60.0, 60.0], on_done=interrupt)
    for child in multiprocessing.active_children():
        child.join(timeout=10)
    assert not [c for c in multiprocessing.active_children() if c.is_alive()]


def test_interrupting_threads_cancels_what_is_queued() -> None:
    def interrupt(index, result):
        raise KeyboardInterrupt

    release, started = threading.Event(), []

    def hold(item: int) -> int:
        started.append(item)
        if item > 0:
            release.wait(timeout=60)
        return item

    with pytest.raises(KeyboardInterrupt), ThreadExecutor(2) as executor:
        executor.map(hold, [0, 1, 2, 3], on_done=interrupt)
    release.set()  # let the running items end
    assert 3 not in started  # items 1 and 2 hold both threads: 3 was still queued, and is dropped


def test_without_dask_one_line_says_how_to_install(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(HstrainError) as info:
        DaskExecutor("tcp://127.0.0.1:8786")
    assert str(info.value) == "--scheduler needs Dask: pip install 'hstrain[dask]'"


# --- sweeps -------------------------------------------------------------------------------------


def test_sweep_files(reference) -> None:
    results = pd.read_csv(reference / "results.csv")
    assert len(results) == N_CELLS * M
    assert list(results.columns) == [
        "cell_id",
        "scenario",
        "scenario_file",
        "params_file",
        "simulation.duration_s",
        "network.packet_loss",
        "seed",
        "method",
        *TABLE4_ROWS,
    ]
    assert results["method"].tolist() == ALL * N_CELLS
    assert results["network.packet_loss"].tolist() == [0.0] * 2 * M + [0.1] * 2 * M
    assert results["seed"].tolist() == ([1] * M + [2] * M) * 2
    assert results["diverged"].eq(0).all() and results["mean_speed_error_kmh"].gt(0).all()
    for cid, table in results.groupby("cell_id"):
        table4 = pd.read_csv(reference / "cells" / cid / "table4.csv").set_index("metric")
        for row in table.itertuples():
            expected = [getattr(row, m) for m in TABLE4_ROWS]
            np.testing.assert_array_equal(table4[row.method].to_numpy(), expected)  # NaN == NaN
    by_point = results.groupby(["network.packet_loss", "method"])["max_speed_error_kmh"]
    assert by_point.nunique().eq(2).all()  # each seed its own realisation

    summary = pd.read_csv(reference / "summary.csv")
    assert len(summary) == 2 * M * len(TABLE4_ROWS)
    stops = summary["metric"] == "stop_position_error_m"
    assert (summary.loc[~stops, "n"] == 2).all()
    assert (summary.loc[stops, "n"] == 0).all()  # no train stops in 5 s: the metric is NaN
    picked = summary.query("`network.packet_loss` == 0.1 and method == 'smar'")
    mean_error = picked.set_index("metric").loc["mean_speed_error_kmh"]
    values = results.query("`network.packet_loss` == 0.1 and method == 'smar'")
    assert mean_error["mean"] == pytest.approx(values["mean_speed_error_kmh"].mean(), rel=1e-12)

    paired = pd.read_csv(reference / "paired.csv")
    pairs = [list(p) for p in itertools.combinations(ALL, 2)]
    assert len(paired) == 2 * len(TABLE4_ROWS) * len(pairs)
    assert paired[["method_a", "method_b"]].drop_duplicates().values.tolist() == pairs

    manifest = json.loads((reference / "manifest.json").read_text())
    assert (manifest["command"], manifest["status"], manifest["seeds"]) == (
        "sweep",
        "complete",
        [1, 2],
    )
    assert manifest["grid"] == {"simulation.duration_s": [5], "network.packet_loss": [0, 0.1]}
    assert [c["cell_id"] for c in manifest["cells"]] == list(dict.fromkeys(results["cell_id"]))
    assert {c["status"] for c in manifest["cells"]} == {"ok"}
    assert manifest["packages"]["hstrain"] == manifest["hstrain_version"]
    cell = json.loads((reference / "cells" / results["cell_id"][0] / "manifest.json").read_text())
    assert (cell["status"], cell["seed"], cell["labels"]) == ("ok", 1, ALL)
    assert cell["scenario"]["simulation"]["duration_s"] == 5.0
    assert cell["scenario"]["network"]["packet_loss"] == 0.0


def test_process_pool_and_dask_give_identical_files(reference, tmp_path) -> None:
    from distributed import LocalCluster

    run(tmp_path / "pool", workers=2)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        outcome = run(tmp_path / "dask", workers=None, scheduler=cluster.scheduler_address)
    assert outcome.ran == N_CELLS
    expected = files_of(reference)
    for name in ("pool", "dask"):
        got = files_of(tmp_path / name)
        assert got.keys() == expected.keys()
        for path in got:
            if path != "manifest.json":  # the sweep's manifest names its executor
                assert got[path] == expected[path], (name, path)


def test_a_second_run_recomputes_nothing(reference, tmp_path, monkeypatch) -> None:
    out = tmp_path / "again"
    shutil.copytree(reference, out)

    def no_simulation(*args, **kwargs):
        raise AssertionError("a finished cell was simulated again")

    monkeypatch.setattr(sweep_module, "compare", no_simulation)
    result = invoke(
        "sweep", "-s", CRH3, "--seeds", SEEDS, *grid_args(GRID), "-o", out, "-q", "--workers", 1
    )
    assert result.exit_code == 0, (result.output, result.exception)
    assert "cells: 4 (0 run, 4 reused, 0 failed)" in result.stdout
    got, expected = files_of(out), files_of(reference)
    assert got.keys() == expected.keys()
    assert all(got[p] == expected[p] for p in got if p != "manifest.json")


def test_asking_for_the_time_series_recomputes_the_cells_without_it(reference, tmp_path) -> None:
    out = tmp_path / "ts"
    shutil.copytree(reference, out)
    outcome = run(out, seeds="1", grid=GRID[:1], timeseries=True, force=True)  # fewer cells
    assert (outcome.total, outcome.ran, outcome.reused) == (1, 1, 0)
    (cid,) = pd.read_csv(out / "results.csv")["cell_id"].unique()
    frame = pd.read_csv(out / "cells" / cid / "timeseries.csv")
    assert list(frame.columns) == TIMESERIES_COLUMNS
    assert frame["method"].unique().tolist() == ALL
    assert frame["t_s"].max() == pytest.approx(4.992)  # 5 s horizon, T = 64 ms


def test_an_interrupted_sweep_keeps_complete_cells_and_resumes_to_the_same_files(
    reference, tmp_path, monkeypatch
) -> None:
    out = tmp_path / "interrupted"
    write_json = sweep_module.write_json
    written = []

    def ctrl_c_in_the_third_cell(path, data):
        if path.parent.name.startswith("."):  # a cell's temporary directory
            written.append(path)
            if len(written) == 3:  # its table4.csv is written; its manifest not yet
                raise KeyboardInterrupt
        write_json(path, data)

    monkeypatch.setattr(sweep_module, "write_json", ctrl_c_in_the_third_cell)
    with pytest.raises(KeyboardInterrupt):
        run(out)
    cells = sorted((out / "cells").iterdir())
    assert len(cells) == 2 and not [c for c in cells if c.name.startswith(".")]
    for cell in cells:
        assert {p.name for p in cell.iterdir()} == {"manifest.json", "table4.csv"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "interrupted"
    assert [c["status"] for c in manifest["cells"]].count("ok") == 2
    assert not any((out / name).exists() for name in TABLES)

    monkeypatch.setattr(sweep_module, "write_json", write_json)
    outcome = run(out)
    assert (outcome.ran, outcome.reused) == (2, 2)
    assert files_of(out) == files_of(reference)


def test_a_failing_cell_is_recorded_the_rest_complete_and_a_rerun_retries_it(
    reference, tmp_path, monkeypatch
) -> None:
    out = tmp_path / "failing"
    compare = sweep_module.compare

    def fails_for_seed_2(scenario, methods, *, seed):
        if seed == 2 and scenario.network.packet_loss > 0:
            raise RuntimeError("engine exploded\nsecond line")
        return compare(scenario, methods, seed=seed)

    monkeypatch.setattr(sweep_module, "compare", fails_for_seed_2)
    result = invoke(
        "sweep", "-s", CRH3, "--seeds", SEEDS, *grid_args(GRID), "-o", out, "-q", "--workers", 1
    )
    assert result.exit_code == 1, (result.output, result.exception)
    assert "cells: 4 (3 run, 0 reused, 1 failed)" in result.stdout
    assert "1 of 4 cells failed (first: " in result.stderr
    assert "RuntimeError: engine exploded); run the same command again" in result.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "incomplete"
    (bad,) = [c for c in manifest["cells"] if c["status"] == "failed"]
    assert (bad["seed"], bad["grid"]["network.packet_loss"]) == (2, 0.1)
    cell = json.loads((out / "cells" / bad["cell_id"] / "manifest.json").read_text())
    assert cell["status"] == "failed" and cell["reason"] == "RuntimeError: engine exploded"
    assert "fails_for_seed_2" in cell["details"]
    results = pd.read_csv(out / "results.csv")
    assert len(results) == 3 * M and bad["cell_id"] not in set(results["cell_id"])
    summary = pd.read_csv(out / "summary.csv").query("metric != 'stop_position_error_m'")
    summary = summary.set_index(["network.packet_loss", "method"])
    assert (
        summary.loc[(0.1, "smar"), "n"].eq(1).all() and summary.loc[(0.0, "smar"), "n"].eq(2).all()
    )

    monkeypatch.setattr(sweep_module, "compare", compare)
    outcome = run(out)
    assert (outcome.ran, outcome.reused, outcome.failed) == (1, 3, {})
    assert files_of(out) == files_of(reference)


# --- bad input through the CLI ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("grid", "needles"),
    [
        (["network.nope=1"], ["--grid network.nope=1:", "network.nope: unknown key"]),
        (
            ["network.packet_loss=0,1.5"],
            ["--grid network.packet_loss=1.5:", "network.packet_loss: must be in [0, 1]"],
        ),
        (
            ["simulation.duration_s=5", "network.characteristic_period_ms=64,-1"],
            ["--grid network.characteristic_period_ms=-1:", "must be one of: 1, 2, 4"],
        ),
        (["network.packet_loss"], ["--grid 'network.packet_loss': expected KEY.PATH=V1,V2"]),
        (["network.packet_loss=0.1.2"], ["--grid network.packet_loss:", "TOML values"]),
        (["network.packet_loss="], ["--grid network.packet_loss: give at least one value"]),
        (["network.packet_loss=0.1,0.1"], ["the value 0.1 is given twice"]),
        (["seed=1,2"], ["--grid seed:", "use --seeds"]),
        (["line.gradients[0].permille=1"], ["list items cannot be addressed"]),
        (["network.jitter_ms=1", "network.jitter_ms=2"], ["--grid network.jitter_ms: given twice"]),
        (["network=1", "network.jitter_ms=2"], ["--grid network and --grid network.jitter_ms"]),
        (["simulation.duration_s=5,5.0"], ["resolve to the same inputs"]),
    ],
    ids=[
        "unknown-key",
        "bad-value",
        "bad-value-second-grid",
        "no-equals",
        "not-toml",
        "no-values",
        "value-twice",
        "seed",
        "list-item",
        "key-twice",
        "overlap",
        "same-cell-twice",
    ],
)
def test_bad_grid_is_one_line_exit_2_before_any_cell(grid, needles, tmp_path) -> None:
    result = invoke("sweep", "-s", CRH3, "--seeds", "1", *grid_args(grid), "-o", tmp_path / "o")
    assert_user_error(result, *needles)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--seeds", "5-1"], "--seeds: the range 5-1 runs backwards"),
        (["--seeds", "1", "--methods", "nftsm,foo"], "--methods: unknown method 'foo'"),
        (
            ["--seeds", "1", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
            "give --workers or --scheduler, not both",
        ),
        (
            ["--seeds", "1", "--scheduler", "nonsense"],
            "--scheduler nonsense: not a scheduler address like tcp://host:8786",
        ),
    ],
    ids=["seeds", "methods", "workers-and-scheduler", "bad-address"],
)
def test_bad_options_are_one_line_errors(args, needle, tmp_path) -> None:
    result = invoke("sweep", "-s", CRH3, "--grid", GRID[0], *args, "-o", tmp_path / "o", "-q")
    assert_user_error(result, needle)


def test_scheduler_without_dask_installed_through_the_cli(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    result = invoke(
        "sweep", "-s", CRH3, "--seeds", "1", "--grid", GRID[0],
        "--scheduler", "tcp://127.0.0.1:8786", "-o", tmp_path / "o", "-q",
    )  # fmt: skip
    assert_user_error(result, "pip install 'hstrain[dask]'")


def test_one_parameter_set_of_several_files_merges_them_in_order(tmp_path) -> None:
    """``--params a.toml,b.toml`` is one variant: b over a, the grid point over both."""
    second = tmp_path / "second.toml"
    second.write_text("[controllers.impso-nftsm]\nK1 = 0.5\n[controllers.nftsm]\nK1 = 0.25\n")
    plan = sweep_module.prepare_sweep(
        tmp_path / "o",
        [CRH3],
        [f"crh3.tuned.toml,{second}"],
        seeds="1",
        grid=["controllers.nftsm.K1=0.75"],
    )
    (cell,) = plan.cells
    tuned = load_scenario(CRH3, "crh3.tuned.toml").controller_params("impso-nftsm").gains
    printed = load_scenario(CRH3).controller_params("impso-nftsm").gains
    ours = cell.scenario.controller_params("impso-nftsm").gains
    assert ours.K1 == 0.5
    assert ours.K2 == tuned.K2 != printed.K2
    assert cell.scenario.controller_params("nftsm").K1 == 0.75
    assert cell.params_file == f"crh3.tuned.toml,{second}"


def test_an_error_in_a_later_parameter_file_names_it(tmp_path) -> None:
    second = tmp_path / "second.toml"
    second.write_text("[controllers.nftsm]\nK1 = -1.0\n")
    result = invoke("sweep", "-s", CRH3, "--seeds", "1", "--params", f"crh3.tuned.toml,{second}")
    assert_user_error(result, str(second), "controllers.nftsm.K1")
    result = invoke("sweep", "-s", CRH3, "--seeds", "1", "--params", "crh3.tuned.toml,")
    assert_user_error(result, "--params crh3.tuned.toml,: an empty file name")
