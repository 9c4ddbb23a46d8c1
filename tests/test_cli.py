"""The ``hstrain`` command line (model.md §11, 12): bad input, run dirs, determinism, tune."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from spec_tables import TABLE4_ROWS, TIMESERIES_COLUMNS
from typer.testing import CliRunner

from hstrain_cli import __version__
from hstrain_cli.app.tune_run import TuneSettings, run_tune
from hstrain_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
BUNDLED_FILES = sorted((ROOT / "scenarios").glob("*.toml"))
BUNDLED = [p for p in BUNDLED_FILES if "name" in tomllib.loads(p.read_text())]
FRAGMENTS = [p for p in BUNDLED_FILES if p not in BUNDLED]  # --params files, e.g. tuned gains
SHORT_S = 20.0  # conftest's short_params fragment
N_SHORT = math.floor(SHORT_S * 1000 / 64) + 1
COLUMNS = TIMESERIES_COLUMNS
ALL = ["impso-nftsm", "nftsm", "rbfnn", "smar", "pid"]
RUN_FILES = {"manifest.json", "timeseries.csv", "table4.csv", "run.rrd", "speed.png"}

runner = CliRunner()


def invoke(*args):
    """Run ``hstrain ARGS`` in-process."""
    return runner.invoke(app, [str(a) for a in args])


def run_ok(*args):
    result = invoke(*args, "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    return result


pytestmark = pytest.mark.usefixtures("quick_tune")


# --- bad input ----------------------------------------------------------------------------------


def assert_user_error(result, *needles: str) -> str:
    """Exit code 2, one line on stderr naming everything in ``needles``, no traceback."""
    assert result.exit_code == 2, (result.output, result.exception)
    assert result.stdout == ""
    err = result.stderr
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith("hstrain: error: ")
    for needle in needles:
        assert needle in err, (needle, err)
    assert "Traceback" not in result.output
    return err


def set_key(raw: dict, path: str, value) -> None:
    """raw[a][b][0][c] = value for path 'a.b[0].c'; a None value deletes the key."""
    parts = path.replace("]", "").replace("[", ".").split(".")
    node = raw
    for part in parts[:-1]:
        node = node[int(part)] if part.isdigit() else node.setdefault(part, {})
    node[parts[-1]] = value


INFEASIBLE_LINE = {
    "length_m": 50_000.0,
    "gradients": [{"start_m": 0.0, "end_m": 50_000.0, "permille": 3.0}],
    "curves": [],
    "tunnels": [],
}
INFEASIBLE_REFERENCE = {
    "kind": "multi-mode",
    "envelope_margin": 1.0,
    "jerk": 0.5,
    "phases": [
        {"mode": "traction", "to_kmh": 340.0, "accel": 2.0},
        {"mode": "cruise", "duration_s": 10.0},
    ],
}
BAD_SCENARIOS = {
    "unknown-top-level-key": (
        [("colour", "red")],
        ["colour: unknown key; allowed: name, seed, train"],
    ),
    "unknown-train-key": (
        [("train.colour", "red")],
        ["train.colour: unknown key; allowed: cars, car_mass_t"],
    ),
    "unknown-segment-key": (
        [("line.gradients[1].slope", 1.0)],
        ["line.gradients[1].slope: unknown key; allowed: start_m, end_m, permille"],
    ),
    "unknown-controller-key": (
        [("controllers.impso-nftsm.K3", 1.0)],
        ["controllers.impso-nftsm.K3: unknown key; allowed: K1, K2"],
    ),
    "string-for-float": (
        [("train.car_mass_t", "50")],
        ["train.car_mass_t: expected float, got str '50'"],
    ),
    "float-for-int": ([("train.cars", 8.0)], ["train.cars: expected int, got float 8.0"]),
    "bool-for-float": (
        [("line.length_m", True)],
        ["line.length_m: expected float, got bool True"],
    ),
    "negative-length": ([("line.length_m", -5.0)], ["line.length_m: must be > 0, got -5.0"]),
    "negative-nftsm-gain": (
        [("controllers.impso-nftsm.K1", -30.0)],
        ["controllers.impso-nftsm.K1: must be > 0, got -30.0"],
    ),
    "brake-top-at-knee": (
        [("actuator.brake_top_kmh", 160.0)],
        ["actuator.brake_top_kmh: must be above brake_knee_kmh (160), got 160.0"],
    ),
    "non-mvb-period": (
        [("network.characteristic_period_ms", 3)],
        ["network.characteristic_period_ms: must be one of: 1, 2, 4, 8, 16, 32, 64, 128"],
    ),
    "old-speed-key": (
        [("controllers.smar.phi_ms", 0.1)],
        ["controllers.smar.phi_ms: renamed to phi_mps"],
    ),
    "negative-mass": (
        [("train.car_mass_t", -50.0)],
        ["train.car_mass_t: must be > 0, got -50.0"],
    ),
    "packet-loss-above-one": (
        [("network.packet_loss", 1.5)],
        ["network.packet_loss: must be in [0, 1], got 1.5"],
    ),
    "packet-loss-negative": (
        [("network.packet_loss", -0.1)],
        ["network.packet_loss: must be in [0, 1], got -0.1"],
    ),
    "zero-radius": (
        [("line.curves[0].radius_m", 0.0)],
        ["line.curves[0].radius_m: must be > 0, got 0.0"],
    ),
    "segment-outside-line": (
        [("line.tunnels[1].end_m", 60_000.0)],
        ["line.tunnels[1].end_m: must be <= line.length_m (50000), inside the line"],
    ),
    "overlapping-segments": (
        [("line.gradients[1].start_m", 5000.0)],
        ["line.gradients[1]: overlaps line.gradients[0]; segments of one kind must not overlap"],
    ),
    "unknown-predictor": (
        [("network.predictor", "ar")],
        ["network.predictor: must be one of: nlms, last, mean, schedule, oracle, got 'ar'"],
    ),
    "unknown-reference-kind": (
        [("reference.kind", "ramp")],
        ["reference.kind: unknown reference kind 'ramp'; allowed: multi-mode, sine"],
    ),
    "infeasible-reference": (
        [("line", INFEASIBLE_LINE), ("reference", INFEASIBLE_REFERENCE)],
        ["reference.phases[0]: infeasible traction phase", "reference.allow_infeasible = true"],
    ),
}


@pytest.mark.parametrize("case", list(BAD_SCENARIOS), ids=list(BAD_SCENARIOS))
def test_bad_scenario_is_one_line_exit_2_and_no_output(case, crh3_raw, write_toml, tmp_path):
    edits, needles = BAD_SCENARIOS[case]
    for path, value in edits:
        set_key(crh3_raw, path, value)
    scenario = write_toml("bad.toml", crh3_raw)
    before = set(tmp_path.iterdir())
    result = invoke("simulate", "--scenario", scenario, "--out", tmp_path / "out")
    err = assert_user_error(result, *needles)
    assert err.startswith(f"hstrain: error: {scenario}: ")
    assert set(tmp_path.iterdir()) == before  # no run directory, no temporary directory


def test_the_infeasible_case_really_asks_too_much() -> None:
    """At 300 km/h the level-track envelope share (margin 1.0) plus 3 per mille is too much."""
    eta, weight_kn = 9.81 / 1060.0, 400.0 * 9.81
    v = 300.0 / 3.6
    f0 = 0.53 + 0.0039 * 300.0 + 0.000114 * 300.0**2
    u_max = min(300.0, 8800.0 / v) * 1000.0 / weight_kn
    accel = min(2.0, 1.0 * eta * (u_max - f0))
    assert accel < 2.0  # the envelope, not the 2.0 asked for, sets the acceleration
    demand = accel / eta + f0 + 3.0
    assert demand > u_max
    assert demand - u_max == pytest.approx(3.0)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("simulate", "--method", "foo"), "--method: unknown method 'foo'; allowed: impso-nftsm"),
        (("compare", "--methods", "nftsm,foo"), "--methods: unknown method 'foo'; allowed: all"),
    ],
    ids=["simulate-method", "compare-methods"],
)
def test_unknown_method(args, needle, crh3_path, short_params, tmp_path) -> None:
    before = set(tmp_path.iterdir())
    result = invoke(
        *args, "--scenario", crh3_path, "--params", short_params, "--out", tmp_path / "o"
    )
    assert_user_error(result, needle, "coast")
    assert set(tmp_path.iterdir()) == before


def test_missing_scenario_file(tmp_path) -> None:
    missing = tmp_path / "missing.toml"
    result = invoke("simulate", "--scenario", missing, "--out", tmp_path / "out")
    assert_user_error(result, f"{missing}: scenario file not found")
    assert list(tmp_path.iterdir()) == []


def test_malformed_toml(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nseed = \n')
    result = invoke("compare", "--scenario", bad, "--out", tmp_path / "out")
    assert_user_error(result, f"{bad}: not valid TOML", "line 2")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["under-a-file", "a-file", "non-empty-directory"])
def test_unwritable_output_path(kind, crh3_path, short_params, tmp_path) -> None:
    blocker = tmp_path / "blocker"
    if kind == "non-empty-directory":
        blocker.mkdir()
        (blocker / "notes.txt").write_text("mine")
        out, needle = blocker, "holds files hstrain did not write (notes.txt)"
    else:
        blocker.write_text("a file")
        out = blocker / "run" if kind == "under-a-file" else blocker
        needle = "cannot create it" if kind == "under-a-file" else "is not a directory"
    before = set(tmp_path.iterdir())
    result = invoke("simulate", "--scenario", crh3_path, "--params", short_params, "--out", out)
    assert_user_error(result, f"--out {out}", needle)
    assert set(tmp_path.iterdir()) == before
    if kind == "non-empty-directory":
        assert [p.name for p in blocker.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize(
    ("fragment", "needle"),
    [
        ({"controllers": {"impso-nftsm": {"K9": 1.0}}}, "controllers.impso-nftsm.K9: unknown key"),
        ({"train": {"cars": "eight"}}, "train.cars: expected int"),
        (
            {"line": {"gradients": [{"start_m": 0.0, "end_m": 90_000.0, "permille": 1.0}]}},
            "line.gradients[0].end_m: must be <= line.length_m",
        ),
    ],
    ids=["unknown-key", "wrong-type", "segment-in-a-replaced-list"],
)
def test_bad_params_fragment_is_named(fragment, needle, crh3_path, write_toml, tmp_path) -> None:
    params = write_toml("params.toml", fragment)
    before = set(tmp_path.iterdir())
    result = invoke(
        "simulate", "--scenario", crh3_path, "--params", params, "--out", tmp_path / "out"
    )
    err = assert_user_error(result, needle)
    assert err.startswith(f"hstrain: error: {params}: ")  # the params file, not the scenario
    assert set(tmp_path.iterdir()) == before


# --- run directories ---------------------------------------------------------------------------


def read_run(out: Path):
    manifest = json.loads((out / "manifest.json").read_text())
    cars = {"cars.csv"} if manifest["scenario"]["train"]["model"] == "cars" else set()
    assert {p.name for p in out.iterdir()} == RUN_FILES | cars
    return manifest, pd.read_csv(out / "timeseries.csv"), pd.read_csv(out / "table4.csv")


def test_params_fragment_is_merged_over_the_scenario(crh3_path, write_toml, tmp_path) -> None:
    params = write_toml(
        "k1.toml",
        {"simulation": {"duration_s": SHORT_S}, "controllers": {"impso-nftsm": {"K1": 12.5}}},
    )
    run_ok("simulate", "--scenario", crh3_path, "--params", params, "--out", tmp_path / "a")
    manifest, frame, _ = read_run(tmp_path / "a")
    resolved = manifest["scenario"]
    assert resolved["controllers"]["impso-nftsm"]["gains"]["K1"] == 12.5
    assert resolved["controllers"]["impso-nftsm"]["gains"]["K2"] == 31.56  # untouched default
    assert resolved["simulation"]["duration_s"] == SHORT_S
    assert resolved["line"]["length_m"] == 50_000.0  # the scenario's own value survives
    assert manifest["params_file"] == str(params)
    assert len(frame) == N_SHORT


@pytest.mark.parametrize("scenario", BUNDLED, ids=[p.stem for p in BUNDLED])
def test_every_bundled_scenario_runs(scenario, short_params, tmp_path) -> None:
    out = tmp_path / "run"
    result = run_ok("simulate", "--scenario", scenario, "--params", short_params, "--out", out)
    assert str(out / "run.rrd") in result.stdout
    manifest, frame, table = read_run(out)
    assert list(frame.columns) == COLUMNS
    assert len(frame) == N_SHORT
    np.testing.assert_allclose(frame["t_s"], np.arange(N_SHORT) * 0.064)
    assert (frame["method"] == "impso-nftsm").all()
    assert list(table.columns) == ["metric", "impso-nftsm"]
    assert list(table["metric"]) == TABLE4_ROWS
    assert manifest["command"] == "simulate"
    assert manifest["scenario"]["name"] == tomllib.loads(scenario.read_text())["name"]
    assert manifest["seed"] == tomllib.loads(scenario.read_text())["seed"]
    assert {"numpy", "rerun-sdk", "hstrain"} <= set(manifest["packages"])
    assert (out / "run.rrd").stat().st_size > 1000
    assert frame["x_m"].iloc[0] == 200.0 and np.isfinite(frame["v_kmh"]).all()


@pytest.mark.parametrize("fragment", FRAGMENTS, ids=[p.stem for p in FRAGMENTS])
def test_every_bundled_fragment_merges_over_crh3(fragment, crh3_path, write_toml, tmp_path):
    data = tomllib.loads(fragment.read_text())
    combined = write_toml("combined.toml", {**data, "simulation": {"duration_s": SHORT_S}})
    run_ok("simulate", "--scenario", crh3_path, "--params", combined, "--out", tmp_path / "run")
    manifest, frame, _ = read_run(tmp_path / "run")
    assert len(frame) == N_SHORT
    for method, values in data.get("controllers", {}).items():
        resolved = manifest["scenario"]["controllers"][method]
        flat = {**resolved.get("gains", {}), **resolved.get("rbf", {}), **resolved}
        for key, value in values.items():
            if key != "neurons":  # impso-nftsm derives it from neuron_mask
                assert flat[key] == pytest.approx(value), key


@pytest.mark.parametrize("method", ["impso-nftsm", "nftsm", "rbfnn", "smar", "pid", "coast"])
def test_simulate_each_method(method, crh3_path, short_params, tmp_path) -> None:
    out = tmp_path / method
    run_ok(
        "simulate", "--scenario", crh3_path, "--params", short_params, "-m", method, "--out", out
    )
    manifest, frame, table = read_run(out)
    assert list(frame["method"].unique()) == [method]
    assert list(table.columns) == ["metric", method]
    assert manifest["methods"] == [method]
    predicted = frame["tau_ca_pred_ms"].notna()
    if method != "coast":  # every tracking method's ATO compensates (model.md §5)
        assert predicted.sum() > N_SHORT / 2
    else:
        assert not predicted.any()
    if method == "coast":
        assert (frame["u_nkn"].dropna() == 0.0).all() and frame["f_hat_nkn"].isna().all()
        assert (frame["v_kmh"] == 0.0).all()  # coasting from rest goes nowhere
    else:
        assert frame["f_hat_nkn"].notna().sum() > N_SHORT / 2
        assert frame["v_kmh"].iloc[-1] > 10.0  # a controlled train starts moving in 20 s


def test_no_compensation_label_and_empty_prediction(crh3_path, short_params, tmp_path) -> None:
    out = tmp_path / "nc"
    run_ok(
        "simulate",
        "--scenario",
        crh3_path,
        "--params",
        short_params,
        "--no-compensation",
        "--out",
        out,
    )
    manifest, frame, table = read_run(out)
    label = "impso-nftsm (no compensation)"
    assert list(frame["method"].unique()) == [label]
    assert list(table.columns) == ["metric", label]
    assert frame["tau_ca_pred_ms"].isna().all()
    assert frame["tau_ca_ms"].notna().any()  # the delays themselves are still recorded
    assert manifest["compensation"] is False


def test_compare_all_writes_a_column_per_method(crh3_path, short_params, tmp_path) -> None:
    out = tmp_path / "cmp"
    run_ok("compare", "--scenario", crh3_path, "--params", short_params, "--out", out)
    _, frame, table = read_run(out)
    assert list(table.columns) == ["metric", *ALL]
    assert list(table["metric"]) == TABLE4_ROWS
    assert len(frame) == len(ALL) * N_SHORT
    assert list(frame["method"].unique()) == ALL
    assert (frame.groupby("method").size() == N_SHORT).all()
    # One network and reference for the batch: the shared columns agree across methods.
    by = {m: g.reset_index(drop=True) for m, g in frame.groupby("method")}
    for m in ALL[1:]:
        pd.testing.assert_series_equal(by[m]["x_ref_m"], by[ALL[0]]["x_ref_m"])
        pd.testing.assert_series_equal(by[m]["tau_ca_ms"], by[ALL[0]]["tau_ca_ms"])


def test_same_seed_same_bytes_other_seed_differs(crh3_path, short_params, tmp_path) -> None:
    common = ("simulate", "--scenario", crh3_path, "--params", short_params)
    run_ok(*common, "--out", tmp_path / "a")
    run_ok(*common, "--out", tmp_path / "b")
    run_ok(*common, "--seed", 43, "--out", tmp_path / "c")
    for name in ("timeseries.csv", "table4.csv"):
        a, b, c = ((tmp_path / d / name).read_bytes() for d in "abc")
        assert a == b, name
        assert a != c, name
    assert json.loads((tmp_path / "c" / "manifest.json").read_text())["seed"] == 43


def test_version() -> None:
    result = invoke("--version")
    assert result.exit_code == 0
    assert result.stdout.strip() == f"hstrain {__version__}"
    module = subprocess.run(
        [sys.executable, "-m", "hstrain_cli", "--version"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert module.returncode == 0, module.stderr
    assert module.stdout.strip() == f"hstrain {__version__}"


# --- tune ----------------------------------------------------------------------------------------


@pytest.fixture
def tune_params(write_toml) -> Path:
    return write_toml("tune10.toml", {"simulation": {"duration_s": 10.0}})


def without_comments(path: Path) -> str:
    return "".join(line for line in path.read_text().splitlines(True) if not line.startswith("#"))


def test_tiny_tune_end_to_end(crh3_path, tune_params, write_toml, tmp_path) -> None:
    out = tmp_path / "tune"
    run_ok(
        "tune",
        "--scenario",
        crh3_path,
        "--params",
        tune_params,
        "--iterations",
        2,
        "--swarm",
        5,
        "--out",
        out,
    )
    names = {p.name for p in out.iterdir()}
    assert {"tuned.toml", "history.csv", "table3.csv", "tune.rrd", "manifest.json"} <= names
    history = pd.read_csv(out / "history.csv")
    assert list(history["iteration"]) == [1, 2]
    assert {"best_fitness", "mean_fitness"} <= set(history.columns)
    assert history["best_fitness"].is_monotonic_decreasing
    assert (history["best_fitness"] <= history["mean_fitness"]).all()
    table3 = pd.read_csv(out / "table3.csv")
    assert {"neurons", "approximation_error"} <= set(table3.columns) and len(table3) > 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete"
    assert manifest["tune"]["swarm"] == 5 and manifest["tune"]["iterations"] == 2
    assert manifest["best_fitness"] == pytest.approx(history["best_fitness"].iloc[-1])
    tuned = tomllib.loads((out / "tuned.toml").read_text())
    gains = tuned["controllers"]["impso-nftsm"]
    assert set(tuned) == {"controllers"} and "K1" in gains and "neuron_mask" in gains
    # One --params only: write the tuned table and the short horizon into one fragment.
    combined = write_toml("combined.toml", {**tuned, "simulation": {"duration_s": 10.0}})
    run_ok("simulate", "--scenario", crh3_path, "--params", combined, "--out", tmp_path / "sim")
    sim_manifest, frame, _ = read_run(tmp_path / "sim")
    resolved = sim_manifest["scenario"]["controllers"]["impso-nftsm"]
    assert resolved["gains"]["K1"] == pytest.approx(gains["K1"])
    assert resolved["neuron_mask"] == gains["neuron_mask"]
    assert len(frame) == math.floor(10_000 / 64) + 1


def test_resume_continues_to_the_uninterrupted_result(crh3_path, tune_params, tmp_path) -> None:
    settings = TuneSettings(
        scenario_file=str(crh3_path),
        params_file=str(tune_params),
        optimizer="impso",
        swarm=5,
        iterations=4,
        seed=42,
    )
    run_tune(settings, tmp_path / "A")

    def interrupt(state, nit: int) -> None:
        if nit == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tune(settings, tmp_path / "B", on_iteration=interrupt)
    partial = pd.read_csv(tmp_path / "B" / "history.csv")
    assert len(partial) == 2
    status = json.loads((tmp_path / "B" / "manifest.json").read_text())["status"]
    assert status == "interrupted"
    assert (tmp_path / "B" / "tuned.toml").exists()  # best so far
    run_tune(settings, tmp_path / "B", resume=True)
    a, b = (tmp_path / "A" / "history.csv"), (tmp_path / "B" / "history.csv")
    assert len(pd.read_csv(a)) == 4
    assert a.read_text() == b.read_text()
    tuned_a, tuned_b = (without_comments(tmp_path / d / "tuned.toml") for d in "AB")
    assert tuned_a == tuned_b and "K1 = " in tuned_a
    assert json.loads((tmp_path / "B" / "manifest.json").read_text())["status"] == "complete"
    swarm_a, swarm_b = (np.load(tmp_path / d / "swarm.npz") for d in "AB")  # the recording's
    for name in ("iteration", "fitness", "best_unit"):
        np.testing.assert_array_equal(swarm_a[name], swarm_b[name])


def test_resume_via_the_cli_and_without_a_checkpoint(crh3_path, tune_params, tmp_path) -> None:
    result = invoke("tune", "--resume", tmp_path / "nothing")
    assert_user_error(result, "--resume", "no readable tune manifest.json")
    settings = TuneSettings(str(crh3_path), str(tune_params), "impso", 5, 2, 42)

    def interrupt(state, nit: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tune(settings, tmp_path / "C", on_iteration=interrupt)
    assert (tmp_path / "C" / "tuned.toml").exists()  # the best of the initial swarm, kept
    run_ok("tune", "--resume", tmp_path / "C")
    assert list(pd.read_csv(tmp_path / "C" / "history.csv")["iteration"]) == [1, 2]
    assert json.loads((tmp_path / "C" / "manifest.json").read_text())["status"] == "complete"
    again = invoke("tune", "--resume", tmp_path / "C", "--swarm", 9)
    assert_user_error(again, "--resume", "--swarm")


def test_simulate_will_not_replace_a_tune_directory(crh3_path, short_params, tmp_path) -> None:
    tune_dir = tmp_path / "T"
    tune_dir.mkdir()
    (tune_dir / "manifest.json").write_text('{"command": "tune"}')
    (tune_dir / "checkpoint.npz").write_text("precious")
    result = invoke(
        "simulate", "--scenario", crh3_path, "--params", short_params, "--out", tune_dir
    )
    assert_user_error(result, str(tune_dir), "tune")
    assert (tune_dir / "checkpoint.npz").read_text() == "precious"


@pytest.mark.parametrize(
    ("fragment", "needle"),
    [
        ("[tune]\nduration_s = -5.0\n", "tune.duration_s"),
        (
            "[simulation]\ndivergence_speed_error_kmh = 0.0\n",
            "simulation.divergence_speed_error_kmh",
        ),
    ],
)
def test_more_out_of_range_values(fragment, needle, crh3_path, tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(fragment)
    out = tmp_path / "out"
    assert_user_error(
        invoke("simulate", "--scenario", crh3_path, "--params", bad, "--out", out), needle
    )
    assert not out.exists()


def test_negative_seed_is_one_line(crh3_path, short_params, tmp_path) -> None:
    out = tmp_path / "out"
    args = (
        "simulate",
        "--scenario",
        crh3_path,
        "--params",
        short_params,
        "--seed",
        -1,
        "--out",
        out,
    )
    assert_user_error(invoke(*args), "--seed")
    assert not out.exists()


@pytest.mark.parametrize("kind", ["missing", "file", "empty"])
def test_report_bad_input_is_one_line_exit_2(kind, tmp_path) -> None:
    target = tmp_path / "target"
    if kind == "file":
        target.write_text("not a run")
    elif kind == "empty":
        target.mkdir()
    assert_user_error(invoke("report", target), str(target))
    assert not (tmp_path / "target" / "report.md").exists()


def test_report_on_a_compare_run(crh3_path, short_params, tmp_path) -> None:
    out = tmp_path / "cmp"
    run_ok("compare", "--scenario", crh3_path, "--params", short_params, "--out", out)
    result = invoke("report", out)
    assert result.exit_code == 0, result.output
    html = (out / "report.html").read_text()
    assert "<img" in html and "data:image/png;base64," in html
    assert "impso-nftsm" in (out / "report.md").read_text()


def test_a_params_reference_of_another_kind_replaces_the_table(crh3_path, write_toml, tmp_path):
    sine = {"kind": "sine", "mean_kmh": 200.0, "amplitude_kmh": 0.0, "period_s": 50.0}
    fragment = write_toml(
        "sine.toml",
        {"train": {"initial_speed_kmh": 200.0}, "reference": {**sine, "duration_s": 20.0}},
    )
    out = tmp_path / "coast"
    run_ok("simulate", "--scenario", crh3_path, "--params", fragment, "-m", "coast", "--out", out)
    manifest, frame, _ = read_run(out)
    assert manifest["scenario"]["reference"]["kind"] == "sine"
    assert "phases" not in manifest["scenario"]["reference"]
    v = frame["v_kmh"].to_numpy()
    assert v[0] == 200.0 and np.all(np.diff(v) < 0)  # coasting only slows down
    assert manifest["diverged"] == []


def test_coast_from_rest_is_not_flagged_as_diverged(crh3_path, tmp_path) -> None:
    out = tmp_path / "coast"
    run_ok("simulate", "--scenario", crh3_path, "-m", "coast", "--out", out)
    manifest, frame, _ = read_run(out)
    assert manifest["diverged"] == [] and manifest["notes"] == []
    # no traction, no brake: the train stays (practically) at rest; the coupler oscillation
    # can overcome the 0.53 N/kN basic resistance for an instant and nudge it by a millimetre
    assert frame["v_kmh"].max() < 0.01 and frame["x_m"].max() - frame["x_m"].min() < 0.01
    assert frame["t_s"].iloc[-1] > 700.0  # the whole reference duration
