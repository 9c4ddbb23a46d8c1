"""Issue 11: every method's search space, the robust (multi-seed) fitness, held-out validation,
tuned.toml for any method and several --params files (model.md §7, 11)."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import tomllib

import numpy as np
import pandas as pd
import pytest
from closed_loop_helpers import CRH3, scenario
from typer.testing import CliRunner

from hstrain_cli.app import tune_run
from hstrain_cli.cli import app
from hstrain_cli.control.registry import TUNABLE, get_method
from hstrain_cli.control.space import Dimension, SearchSpace
from hstrain_cli.errors import ScenarioError
from hstrain_cli.experiment import build
from hstrain_cli.experiment.executor import InlineExecutor, ThreadExecutor
from hstrain_cli.experiment.tuning import batch_parts, part_limit, tuning_problem, validate
from hstrain_cli.scenario import load_scenario

runner = CliRunner()
SHORT = {"duration_s": 4.0}


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(autouse=True)
def quick_tune(monkeypatch):
    monkeypatch.setattr(tune_run, "git_commit", lambda: "test")
    monkeypatch.setattr(tune_run, "table3", functools.partial(tune_run.table3, updates=500))


def random_particles(problem, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = np.array(problem.bounds).T
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, problem.dim))


@pytest.mark.parametrize("method", TUNABLE)
def test_every_tunable_method_declares_a_space_holding_its_printed_parameters(method):
    m = get_method(method)
    space = m.search_space
    flat = m.params_to_flat(m.default_params)
    assert space.dims and space.contains(flat), method
    assert all(d.scale in ("linear", "log") and d.kind in ("real", "int") for d in space.dims)
    assert {"impso-nftsm", "nftsm", "rbfnn", "smar"} <= set(TUNABLE)


def test_a_dimension_maps_log_and_integer_coordinates():
    d = Dimension("K", 1e-3, 1e2, "log")
    assert d.bounds() == (-3.0, 2.0)
    assert d.decode(0.0) == pytest.approx(1.0) and d.decode(5.0) == 1e2  # clipped into the box
    assert d.decode(d.encode(0.37)) == pytest.approx(0.37, rel=1e-12)
    n = Dimension("n", 1, 4, kind="int")
    assert n.decode(2.6) == 3 and isinstance(n.decode(2.6), int)
    with pytest.raises(ValueError, match="log scale needs low > 0"):
        Dimension("bad", 0.0, 1.0, "log")
    space = SearchSpace((d,), bits_key="mask", bits_count_key="count", bits=3)
    assert space.decode(np.array([0.0, 0.0, 0.0, 0.0])) == {
        "K": pytest.approx(1.0),
        "mask": [True, False, False],  # an empty mask keeps bit 0
        "count": 3,
    }


def test_robust_fitness_is_the_mean_of_the_single_seed_fitnesses():
    sc = scenario(None, tune=SHORT)
    problem = tuning_problem(sc, seed=5, method="smar", seeds=3)
    assert problem.seeds == (5, 6, 7)
    X = random_particles(problem, 6)
    singles = [tuning_problem(sc, seed=s, method="smar", seeds=1).fun(X) for s in (5, 6, 7)]
    assert not np.allclose(singles[0], singles[1])  # the seeds are different realisations
    np.testing.assert_array_equal(problem.fun(X), np.mean(singles, axis=0))


class RecordingExecutor(InlineExecutor):
    """Inline, but claiming ``slots`` parallel slots, and keeping the batch sizes it ran."""

    def __init__(self, slots: int):
        self.claimed, self.sizes = slots, []

    @property
    def slots(self) -> int:
        return self.claimed

    def run(self, fn, items, capture):
        self.sizes += [len(X) for _, X in items]
        return super().run(fn, items, capture)


@pytest.mark.parametrize(
    ("slots", "seeds", "sizes"),
    [
        (1, 1, [48]),
        (2, 1, [24, 24]),
        (3, 1, [16, 16, 16]),
        (8, 1, [16, 16, 16]),
        (2, 2, [48, 48]),
        (3, 2, [48, 48]),  # 4 parts on 3 slots would take two rounds
        (4, 2, [24, 24, 24, 24]),
    ],
)
def test_a_batch_is_split_over_idle_slots_without_changing_a_number(slots, seeds, sizes):
    # a loop's run does not depend on the rest of its batch, so the parts give the same bytes;
    # no part is smaller than MIN_PART = 16 candidates (48 // 16 = 3 parts at most)
    sc = scenario(None, tune=SHORT)
    executor = RecordingExecutor(slots)
    split = tuning_problem(sc, seed=5, seeds=seeds, executor=executor)
    whole = tuning_problem(sc, seed=5, seeds=seeds)
    X = random_particles(split, 48)
    assert split.per_seed(X).tobytes() == whole.per_seed(X).tobytes()
    assert executor.sizes == sizes
    assert batch_parts(48, seeds, slots) == len(sizes) // seeds


def test_an_uneven_batch_is_cut_into_nearly_equal_parts():
    assert batch_parts(50, 1, 3) == 3 and batch_parts(15, 1, 8) == 1
    executor = RecordingExecutor(3)
    problem = tuning_problem(scenario(None, tune=SHORT), seed=5, executor=executor)
    assert problem.per_seed(random_particles(problem, 50)).shape == (1, 50)
    assert executor.sizes == [17, 17, 16]


def test_a_batch_too_large_for_memory_runs_in_parts_that_fit(monkeypatch):
    sc = scenario(None, tune=SHORT)
    whole = tuning_problem(sc, seed=5, method="smar")
    X = random_particles(whole, 32)
    expected = whole.per_seed(X)
    n = SHORT["duration_s"] * 1000.0 / 64 + 1  # samples of the 4 s horizon at T = 64 ms
    room = 4000.0 * build.BYTES_PER_MS + 10.5 * n * build.ENGINE_BYTES_PER_SAMPLE_LOOP
    monkeypatch.setenv("HSTRAIN_MEMORY_GIB", repr(room / 2**30))  # ten loops at a time
    executor = RecordingExecutor(1)
    parts = dataclasses.replace(whole, executor=executor)
    assert part_limit(whole.experiment, 1) == 10 and part_limit(whole.experiment, 2) == 5
    assert parts.per_seed(X).tobytes() == expected.tobytes()
    assert executor.sizes == [8, 8, 8, 8]


def test_threads_give_the_numbers_of_inline():
    # the kernels release the GIL; each thread runs its own part of the batch on its own arrays
    sc = scenario(None, tune=SHORT)
    threaded = tuning_problem(sc, seed=5, seeds=2, executor=ThreadExecutor(2))
    inline = tuning_problem(sc, seed=5, seeds=2)
    X = random_particles(inline, 32)
    assert threaded.per_seed(X).tobytes() == inline.per_seed(X).tobytes()


def test_validation_draws_each_held_out_seed_as_a_tune_seed_would_be_drawn():
    # validate runs each seed in its own item (built where it runs): the same numbers as a
    # one-seed problem on that seed
    sc = scenario(None, tune=SHORT)
    problem = tuning_problem(sc, seed=5, method="smar")
    x = random_particles(problem, 1)[0]
    held_out = validate(problem, sc, x, (8, 9))
    alone = [tuning_problem(sc, seed=s, method="smar").fun(x[None])[0] for s in (8, 9)]
    assert held_out == alone and held_out[0] != held_out[1]


@pytest.mark.parametrize(
    ("swarm", "seeds", "workers", "pool"),
    [(80, 1, 2, True), (80, 1, 1, False), (20, 1, 2, False), (20, 2, 2, True), (80, 1, 3, True)],
)
def test_a_tune_starts_threads_only_when_its_batches_can_use_them(swarm, seeds, workers, pool):
    # one seed and a swarm too small to cut (< 2 x MIN_PART): threads would run one item at a time
    settings = tune_run.TuneSettings(CRH3, None, "impso", swarm, 1, 42, seeds=seeds)
    executor = tune_run.tune_executor(settings, settings.scenario(), workers)
    assert isinstance(executor, ThreadExecutor) == pool
    assert executor.slots == (workers if pool else 1)
    executor.close()


def test_scenario_bounds_override_one_method_and_the_flat_form_is_an_error():
    sc = scenario(None, tune={**SHORT, "bounds": {"smar": {"c": [1.0, 2.0]}}})
    space = tuning_problem(sc, method="smar").space
    assert space.dimension("c").low == 1.0 and space.dimension("c").high == 2.0
    assert space.dimension("k_s") == get_method("smar").search_space.dimension("k_s")
    nftsm = tuning_problem(sc, method="nftsm").space
    assert nftsm == get_method("nftsm").search_space  # other methods keep their defaults
    with pytest.raises(ScenarioError, match=r"tune\.bounds\.K1: the flat \[tune\.bounds\] form"):
        scenario(None, tune={"bounds": {"K1": [1.0, 2.0]}})
    with pytest.raises(ScenarioError, match=r"tune\.bounds\.smar\.c: must be low > 0"):
        scenario(None, tune={"bounds": {"smar": {"c": [0.0, 2.0]}}})
    with pytest.raises(ScenarioError, match=r"tune\.bounds\.smar\.K1: unknown key"):
        scenario(None, tune={"bounds": {"smar": {"K1": [1.0, 2.0]}}})


def test_every_search_space_round_trips_through_tuned_toml_and_compare_params(tmp_path):
    """A particle of each method -> tuned.toml -> load_scenario with all four files at once."""
    sc = scenario(None, tune=SHORT)
    files, expected = [], {}
    for method in TUNABLE:
        problem = tuning_problem(sc, method=method)
        x = random_particles(problem, 1, seed=len(files))[0]
        path = tmp_path / f"{method}.toml"
        tune_run.write_tuned_toml(path, problem, x, 1.0, "test")
        assert f"[controllers.{method}]" in path.read_text()
        files.append(path)
        expected[method] = problem.params_for(x)
    merged = load_scenario(CRH3, files)
    for method, params in expected.items():
        assert merged.controller_params(method) == params, method
    assert [o.path for o in merged.params_origins] == [str(p) for p in files]
    out = tmp_path / "cmp"
    args = ["compare", "-s", CRH3, "--duration", "3", "-q", "-o", out]
    result = invoke(*args, *[a for f in files for a in ("--params", f)])
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["params_origins"]) == len(files)


def test_a_bad_key_names_the_params_file_that_set_it(tmp_path):
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text("[controllers.smar]\nc = 2.0\n")
    bad.write_text("[controllers.nftsm]\nK1 = -1.0\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: controllers\.nftsm\.K1"):
        load_scenario(CRH3, [good, bad])
    assert load_scenario(CRH3, [good]).controller_params("smar").c == 2.0


def test_tune_any_method_with_any_optimiser_writes_validation_and_bound_warnings(tmp_path):
    out = tmp_path / "tune"
    args = ["tune", "-s", CRH3, "--duration", "4", "-q", "-o", out, "--method", "nftsm"]
    args += ["--optimizer", "de", "--option", "strategy=best1bin", "--seeds", "2"]
    args += ["--swarm", "6", "--iterations", "2", "--set", "tune.validation_seeds=3"]
    args += ["--workers", "2"]  # two seeds: a pool of two runs them (and the validation)
    result = invoke(*args)
    assert result.exit_code == 0, result.output
    tuned = tomllib.loads((out / "tuned.toml").read_text())
    assert set(tuned["controllers"]) == {"nftsm"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["method"] == "nftsm" and manifest["seeds"] == [42, 43]
    assert manifest["options"] == ["strategy=best1bin"]
    validation = pd.read_csv(out / "validation.csv")
    assert list(validation["seed"][:3]) == ["44", "45", "46"]
    per_seed = validation["fitness"][:3].astype(float)
    assert float(validation["fitness"][3]) == pytest.approx(per_seed.mean())
    assert manifest["validation"]["seeds"] == [44, 45, 46]
    assert math.isfinite(manifest["validation"]["mean"])
    text = (out / "tuned.toml").read_text()
    for hit in manifest["near_bounds"]:  # every bound hit is a comment and a warning
        assert f"# warning: {hit['name']} = " in text
        assert f"warning: {hit['name']} = " in result.stderr


def test_a_bad_option_or_method_is_one_line(tmp_path):
    base = ["tune", "-s", CRH3, "--duration", "4", "-q", "-o", tmp_path / "t"]
    for extra, needle in (
        (["--option", "nonsense=1"], "unknown option nonsense"),
        (["--optimizer", "nope"], "unknown optimizer 'nope'"),
        (["--method", "coast"], "--method: cannot tune 'coast'"),
        (["--optimizer", "de", "--swarm", "4"], "--optimizer de: de needs swarm >= 5"),
    ):
        result = invoke(*base, *extra)
        assert result.exit_code == 2 and needle in result.stderr, result.output
        assert "Traceback" not in result.output


@pytest.mark.parametrize("optimizer", ["impso", "pso", "de", "cmaes"])
def test_resume_continues_every_optimiser_to_the_uninterrupted_result(tmp_path, optimizer):
    sets = ("tune.duration_s=3", "tune.validation_seeds=0")
    settings = tune_run.TuneSettings(
        str(CRH3), None, optimizer, 6, 3, 7, sets, method="smar", seeds=2, options=()
    )
    whole = tmp_path / "whole"
    tune_run.run_tune(settings, whole)
    part = tmp_path / "part"

    def stop(state, nit):
        if nit == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        tune_run.run_tune(settings, part, on_iteration=stop)
    tune_run.run_tune(tune_run.resume_settings(part), part, resume=True)
    a = json.loads((whole / "manifest.json").read_text())
    b = json.loads((part / "manifest.json").read_text())
    assert a["best_x"] == b["best_x"] and a["best_fitness"] == b["best_fitness"]
    assert "validation.csv" not in {p.name for p in part.iterdir()}
