"""Bundled scenarios by name, the default --scenario and --out, ``hstrain scenarios`` and
``hstrain validate``, and the wheel carrying the scenario files (model.md §11, §12)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import json
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
import tomli_w
from typer.testing import CliRunner

from hstrain_cli import bundled
from hstrain_cli.bundled import DEFAULT_SCENARIO, bundled_file, bundled_files, resolve_file
from hstrain_cli.cli import app
from hstrain_cli.errors import ScenarioError
from hstrain_cli.output.default_out import out_or_default
from hstrain_cli.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILES = sorted(p for p in (ROOT / "scenarios").rglob("*.toml"))
RUN_FILES = {"manifest.json", "timeseries.csv", "table4.csv", "run.rrd", "speed.png"}

runner = CliRunner()


def invoke(*args):
    """Run ``hstrain ARGS`` in-process."""
    return runner.invoke(app, [str(a) for a in args])


def run_ok(*args):
    result = invoke(*args)
    assert result.exit_code == 0, (result.output, result.exception)
    return result


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def one_line_error(result) -> str:
    """Exit code 2, one line on stderr, nothing on stdout, no traceback."""
    assert result.exit_code == 2, (result.output, result.exception)
    assert result.stdout == "" and "Traceback" not in result.output
    assert result.stderr.startswith("hstrain: error: ") and result.stderr.count("\n") == 1
    return result.stderr


@pytest.fixture
def elsewhere(tmp_path, monkeypatch) -> Path:
    """A working directory outside the repository, holding nothing."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    return cwd


def fragment(directory: Path, name: str, data: dict) -> Path:
    path = directory / name
    path.write_text(tomli_w.dumps(data))
    return path


# --- the names -----------------------------------------------------------------------------------


def test_the_bundled_files_are_the_top_level_folder() -> None:
    """One set of files: what the package reads is scenarios/ itself, byte for byte."""
    names = [b.name for b in bundled_files()]
    assert names == [p.relative_to(ROOT / "scenarios").as_posix() for p in SCENARIO_FILES]
    assert {"crh3.toml", "crh3_sine.toml", "crh3_128ms.toml", "crh3.tuned.toml"} <= set(names)
    for b in bundled_files():
        assert b.path.read_bytes() == (ROOT / "scenarios" / b.name).read_bytes()
        assert b.description and not b.description.startswith("#")
    kinds = {b.name: b.kind for b in bundled_files()}
    assert kinds["crh3.toml"] == "scenario" and kinds["crh3.tuned.toml"] == "parameter"


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("crh3.toml", "crh3.toml"),
        ("crh3", "crh3.toml"),
        ("crh3_sine", "crh3_sine.toml"),
        ("crh3_128ms", "crh3_128ms.toml"),
        ("crh3.tuned", "crh3.tuned.toml"),
    ],
)
def test_a_name_with_or_without_toml(name, expected, elsewhere) -> None:
    assert resolve_file(name).resolve() == (ROOT / "scenarios" / expected).resolve()


def test_names_in_a_subfolder_and_never_outside(tmp_path, monkeypatch, elsewhere) -> None:
    root = tmp_path / "package" / "scenarios"
    (root / "tuned").mkdir(parents=True)
    (root / "tuned" / "impso-nftsm.toml").write_text("# tuned gains\n[controllers]\n")
    (root.parent / "outside.toml").write_text('name = "x"\n')  # beside the folder, not in it
    monkeypatch.setattr(bundled, "bundled_root", lambda: root)
    assert resolve_file("tuned/impso-nftsm", "parameter") == root / "tuned" / "impso-nftsm.toml"
    for name in ("../outside", "../outside.toml", "tuned/../../outside"):
        with pytest.raises(ScenarioError, match="bundled: tuned/impso-nftsm.toml"):
            resolve_file(name, "parameter")


def test_a_path_that_exists_beats_a_bundled_name(crh3_raw, elsewhere) -> None:
    crh3_raw["name"] = "mine"
    fragment(elsewhere, "crh3.toml", crh3_raw)
    mine = json.loads(run_ok("validate", "crh3.toml", "--json").stdout)
    assert mine["name"] == "mine"
    # "crh3" is no file here, so it names the bundled scenario
    assert json.loads(run_ok("validate", "crh3", "--json").stdout)["name"] == "crh3-multimode"
    assert load_scenario("crh3.toml").origin.record() == {
        "path": str((elsewhere / "crh3.toml").resolve()),
        "sha256": sha256(elsewhere / "crh3.toml"),
    }


@pytest.mark.parametrize(
    ("args", "listed"),
    [
        (("simulate", "--scenario", "crh4"), "crh3.toml, crh3_128ms.toml, crh3_cars.toml"),
        (("compare", "-s", "crh3", "--params", "tuned/nope"), "crh3.tuned.toml"),
        (("tune", "-s", "../crh3"), "crh3.toml, crh3_128ms.toml"),
        (("validate", "nope.toml"), "crh3.toml, crh3_128ms.toml, crh3_cars.toml"),
    ],
    ids=["simulate", "params", "tune-outside", "validate"],
)
def test_an_unknown_name_is_one_line_naming_the_choices(args, listed, elsewhere) -> None:
    err = one_line_error(invoke(*args))
    assert "file not found, and no bundled" in err and f"bundled: {listed}" in err
    assert list(elsewhere.iterdir()) == []  # no runs/ either


# --- the short forms -----------------------------------------------------------------------------


def test_compare_methods_all_from_another_directory(elsewhere, tmp_path) -> None:
    short = fragment(tmp_path, "short.toml", {"simulation": {"duration_s": 20.0}})
    result = run_ok("compare", "--methods", "all", "--params", short, "--quiet")
    (out,) = (elsewhere / "runs").iterdir()
    assert out.name.startswith("compare-crh3-multimode-20") and out.name.endswith("Z")
    assert {p.name for p in out.iterdir()} == RUN_FILES
    assert f"runs/{out.name}/table4.csv" in result.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scenario_origin"] == {
        "bundled": DEFAULT_SCENARIO,
        "sha256": sha256(ROOT / "scenarios" / DEFAULT_SCENARIO),
    }
    assert manifest["params_origin"] == {"path": str(short.resolve()), "sha256": sha256(short)}
    assert manifest["methods"] == ["impso-nftsm", "nftsm", "rbfnn", "smar", "pid"]
    assert manifest["scenario"]["simulation"]["duration_s"] == 20.0
    # a second run gets a directory of its own; the default stays the bundled crh3.toml even
    # beside a file of that name
    fragment(elsewhere, "crh3.toml", {"name": "mine"})
    run_ok("compare", "--methods", "nftsm", "--params", short, "--quiet")
    runs = sorted(p.name for p in (elsewhere / "runs").iterdir())
    assert len(runs) == 2 and all(r.startswith("compare-crh3-multimode-") for r in runs)


@pytest.mark.usefixtures("quick_tune")
def test_tune_scenario_crh3_toml_from_another_directory(elsewhere, tmp_path) -> None:
    short = fragment(tmp_path, "tune10.toml", {"tune": {"duration_s": 10.0}})
    args = ("tune", "--scenario", "crh3.toml", "--swarm", 4, "--iterations", 1)
    result = run_ok(*args, "--params", short, "--quiet")
    (out,) = (elsewhere / "runs").iterdir()
    assert out.name.startswith("tune-crh3-multimode-")
    assert {"tuned.toml", "history.csv", "manifest.json"} <= {p.name for p in out.iterdir()}
    assert f"runs/{out.name}/tuned.toml" in result.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete"
    assert manifest["tune"]["swarm"] == 4 and manifest["tune"]["iterations"] == 1
    assert manifest["scenario_origin"]["bundled"] == "crh3.toml"
    assert manifest["scenario"]["tune"]["duration_s"] == 10.0
    tuned = tomllib.loads((out / "tuned.toml").read_text())
    assert "K1" in tuned["controllers"]["impso-nftsm"]


def test_default_out_is_new(elsewhere) -> None:
    now = dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=dt.UTC)
    first = out_or_default(None, "simulate", "crh3-sine", now)
    assert first == Path("runs/simulate-crh3-sine-20260102T030405Z")
    first.mkdir(parents=True)
    second = out_or_default(None, "simulate", "crh3-sine", now)
    assert second == Path("runs/simulate-crh3-sine-20260102T030405Z-2")
    second.symlink_to(elsewhere / "nowhere")  # a dangling link counts as taken
    assert out_or_default(None, "simulate", "crh3-sine", now).name.endswith("Z-3")
    assert out_or_default(Path("given"), "simulate", "crh3-sine", now) == Path("given")


# --- hstrain scenarios, hstrain validate ---------------------------------------------------------


def test_scenarios_lists_every_bundled_file_with_its_first_comment(elsewhere) -> None:
    out = run_ok("scenarios").stdout
    for path in SCENARIO_FILES:
        first = next(line for line in path.read_text().splitlines() if line.startswith("#"))
        name = path.relative_to(ROOT / "scenarios").as_posix()
        assert f"  {name}" in out and first.lstrip("# ") in out
    scenarios, parameters = out.split("parameter files")
    assert "crh3_sine.toml" in scenarios and "crh3.tuned.toml" in parameters


@pytest.mark.parametrize("name", ["crh3", "crh3_sine", "crh3_128ms"])
def test_validate_prints_a_scenario_that_loads_back_the_same(name, elsewhere) -> None:
    text = run_ok("validate", name, "--params", "crh3.tuned").stdout
    assert text.startswith(f"# {name}.toml + crh3.tuned.toml: valid")
    (elsewhere / "resolved.toml").write_text(text)
    again = load_scenario(elsewhere / "resolved.toml")
    original = load_scenario(name, "crh3.tuned")
    unsourced = {
        "source": "",
        "params_source": "",
        "origin": None,
        "params_origin": None,
        "params_origins": (),
    }
    assert dataclasses.replace(again, **unsourced) == dataclasses.replace(original, **unsourced)
    as_json = json.loads(run_ok("validate", name, "--params", "crh3.tuned", "--json").stdout)
    assert as_json == json.loads(json.dumps(tomllib.loads(text)))
    tuned = tomllib.loads((ROOT / "scenarios" / "crh3.tuned.toml").read_text())
    assert as_json["controllers"]["impso-nftsm"]["K1"] == tuned["controllers"]["impso-nftsm"]["K1"]
    assert as_json["controllers"]["nftsm"]["K1"] == 1.0  # a printed default, filled in


def test_validate_round_trips_the_rarer_keys(elsewhere) -> None:
    """Tune bounds, an optional duration, a sine reference over a multi-mode file."""
    extra = {
        "tune": {
            "duration_s": 30.0,
            "bounds": {"impso-nftsm": {"K1": [0.5, 40.0], "alpha2": [1.0, 3.0]}},
        },
        "simulation": {"duration_s": 20.0},
        "reference": {
            "kind": "sine",
            "mean_kmh": 100,
            "amplitude_kmh": 20,
            "period_s": 90,
            "duration_s": 200,
        },
    }
    fragment(elsewhere, "extra.toml", extra)
    text = run_ok("validate", "crh3", "--params", "extra.toml").stdout
    (elsewhere / "resolved.toml").write_text(text)
    document = tomllib.loads(text)
    assert document["tune"]["bounds"] == extra["tune"]["bounds"]
    assert document["reference"]["kind"] == "sine" and "phases" not in document["reference"]
    again = load_scenario(elsewhere / "resolved.toml")
    original = load_scenario("crh3", "extra.toml")
    assert again.tune == original.tune and again.reference == original.reference
    assert again.simulation == original.simulation and again.line == original.line


def test_validate_a_bad_file_is_one_line(crh3_raw, elsewhere) -> None:
    crh3_raw["train"]["cars"] = 1
    bad = fragment(elsewhere, "bad.toml", crh3_raw)
    assert one_line_error(invoke("validate", bad)).startswith(f"hstrain: error: {bad}: train.cars")


def test_reproduce_reads_only_bundled_files(crh3_raw, elsewhere) -> None:
    """A user's crh3.toml in the working directory does not change what reproduce runs."""
    crh3_raw["name"] = "mine"
    fragment(elsewhere, "crh3.toml", crh3_raw)
    assert load_scenario(bundled_file("crh3.toml")).name == "crh3-multimode"
    with pytest.raises(ScenarioError, match="no such bundled file"):
        bundled_file("mine")


# --- the wheel -----------------------------------------------------------------------------------

IGNORED = (".venv", ".git", "runs", "build", "*.egg-info", "__pycache__", ".*_cache")
CHECK_INSTALLED = """
import sys
from pathlib import Path
import hstrain_cli
from hstrain_cli.app.reproduce import COMPARE_SCENARIOS
from hstrain_cli.bundled import bundled_file, bundled_root
from hstrain_cli.scenario import load_scenario
site = Path(sys.argv[1]).resolve()
assert Path(hstrain_cli.__file__).resolve().is_relative_to(site), hstrain_cli.__file__
assert bundled_root().resolve().is_relative_to(site) and not bundled_root().is_symlink()
for name in COMPARE_SCENARIOS.values():
    load_scenario(bundled_file(name), bundled_file("crh3.tuned.toml"))
print(load_scenario("crh3_sine").name)
"""


@pytest.mark.slow
def test_a_wheel_carries_every_bundled_file_and_finds_them_installed(tmp_path) -> None:
    """``pip wheel`` of a copy of the repository (the tree stays clean), then the wheel
    unpacked into a plain site directory, used from outside the repository."""
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, symlinks=True, ignore=shutil.ignore_patterns(*IGNORED))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    built = subprocess.run(
        [*pip, "wheel", "--no-deps", "-w", tmp_path / "dist", source],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert built.returncode == 0, built.stderr
    (wheel,) = (tmp_path / "dist").glob("hstrain-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        inside = {
            name.removeprefix("hstrain_cli/scenarios/"): archive.read(name)
            for name in archive.namelist()
            if name.startswith("hstrain_cli/scenarios/")
        }
        modules = {n for n in archive.namelist() if n.endswith(".py")}
    assert inside == {
        p.relative_to(ROOT / "scenarios").as_posix(): p.read_bytes() for p in SCENARIO_FILES
    }
    package = ROOT / "hstrain_cli"
    assert modules == {p.relative_to(ROOT).as_posix() for p in package.rglob("*.py")}
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as archive:
        archive.extractall(site)
    check = subprocess.run(
        [sys.executable, "-c", CHECK_INSTALLED, site],
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stderr
    assert check.stdout.strip() == "crh3-sine"


def test_crh3_tuned_is_an_alias_of_the_ideal_train_s_impso_nftsm_file() -> None:
    alias, target = resolve_file("crh3.tuned", "parameter"), bundled_file("tuned/crh3/impso-nftsm")
    assert alias.read_bytes() == target.read_bytes()
    [listed] = [b for b in bundled.bundled_files() if b.name == "crh3.tuned.toml"]
    assert listed.description.startswith("alias of tuned/crh3/impso-nftsm.toml: impso-nftsm")
