"""Issue 9 through the CLI: run directories that never lose a user's files, one line for every
bad input, checked resume, and the printed summary (model.md §11, 12)."""

from __future__ import annotations

import errno
import functools
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from hstrain_cli.app import tune_run
from hstrain_cli.app.tune_run import TuneSettings, run_tune
from hstrain_cli.cli import app
from hstrain_cli.output import run_dir, tables
from hstrain_cli.output.run_dir import claimed

runner = CliRunner()
SHORT = ("--duration", "5")
"""A 5 s horizon (79 samples): these tests are about directories and messages, not tracking."""
RUN_FILES = {"manifest.json", "timeseries.csv", "table4.csv", "run.rrd", "speed.png"}
ROOT = Path(__file__).resolve().parents[1]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def assert_one_line(result, *needles: str, code: int = 2) -> str:
    """Exit ``code``, at most two lines on stderr (here: one), no traceback."""
    assert result.exit_code == code, (result.output, result.exception)
    err = result.stderr
    assert err.count("\n") == 1 and err.startswith("hstrain: error: "), err
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in err, (needle, err)
    return err


@pytest.fixture(autouse=True)
def quick_tune(monkeypatch):
    """Keep git out of tuned.toml and Table 3 small (as in test_cli)."""
    monkeypatch.setattr(tune_run, "git_commit", lambda: "test")
    monkeypatch.setattr(tune_run, "table3", functools.partial(tune_run.table3, updates=500))


def simulate(scenario: Path, out, *extra):
    return invoke("simulate", "-s", scenario, *SHORT, "-q", "-o", out, *extra)


def entries(directory: Path) -> set[str]:
    return {p.name for p in directory.iterdir()}


@pytest.fixture
def old_run(crh3_path, tmp_path) -> Path:
    """A finished simulate run with a note of the user's in it."""
    out = tmp_path / "run1"
    assert simulate(crh3_path, out).exit_code == 0
    (out / "notes.txt").write_text("mine")
    return out


# --- where a run may go --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "out"),
    [("simulate", "."), ("simulate", ""), ("compare", "."), ("simulate", "..")],
    ids=["dot", "empty", "compare-dot", "parent"],
)
def test_the_current_directory_or_a_parent_is_refused(
    command, out, old_run, crh3_path, monkeypatch
):
    monkeypatch.chdir(old_run)
    before = {p: p.read_bytes() for p in old_run.iterdir()}
    siblings = entries(old_run.parent)
    result = invoke(command, "-s", crh3_path, *SHORT, "-q", "-o", out)
    assert_one_line(result, "current directory")
    assert {p: p.read_bytes() for p in old_run.iterdir()} == before  # the note and the run
    assert entries(old_run.parent) == siblings  # no hidden staging directory


@pytest.mark.parametrize("kind", ["symlink", "dangling-symlink"])
def test_a_symlink_is_refused_before_the_run(kind, crh3_path, tmp_path):
    target = tmp_path / "real"
    if kind == "symlink":
        target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target)
    before = entries(tmp_path)
    assert_one_line(simulate(crh3_path, link), f"--out {link}: is a symlink")
    assert entries(tmp_path) == before
    assert not target.exists() or entries(target) == set()


@pytest.mark.parametrize("out", ["/proc/hstrain-run", "/sys/hstrain-run", "/proc/self/x/y"])
def test_a_path_that_cannot_be_created_fails_first(out, crh3_path, monkeypatch):
    def no_simulation(*args, **kwargs):
        raise AssertionError("the simulation ran before the --out check")

    monkeypatch.setattr("hstrain_cli.experiment.runs.run_batch", no_simulation)
    assert_one_line(simulate(crh3_path, out), f"--out {out}: cannot create it")
    assert not Path(out).exists()


def test_a_run_is_not_replaced_without_force_nor_the_users_files_with_it(old_run, crh3_path):
    manifest = (old_run / "manifest.json").read_text()
    assert_one_line(simulate(crh3_path, old_run), "notes.txt")
    assert_one_line(simulate(crh3_path, old_run, "--force"), "notes.txt", "move them out")
    assert (old_run / "notes.txt").read_text() == "mine"
    assert (old_run / "manifest.json").read_text() == manifest
    (old_run / "notes.txt").unlink()
    assert_one_line(simulate(crh3_path, old_run), "earlier simulate run", "--force")
    result = simulate(crh3_path, old_run, "--force", "--seed", "7")
    assert result.exit_code == 0, result.output
    assert entries(old_run) == RUN_FILES
    assert json.loads((old_run / "manifest.json").read_text())["seed"] == 7
    assert entries(old_run.parent) == {"run1"}  # no staging directory left


def test_force_keeps_hstrain_report_files_own(old_run, crh3_path):
    (old_run / "notes.txt").unlink()
    (old_run / "figures").mkdir()
    (old_run / "figures" / "figure4.png").write_bytes(b"png")
    (old_run / "report.md").write_text("# report")
    assert simulate(crh3_path, old_run, "--force").exit_code == 0
    assert entries(old_run) == RUN_FILES  # the old report went with the old run


def test_a_tune_killed_while_writing_resumes(finished_tune):
    """SIGKILL mid-write leaves part files and a running manifest: still a tune, resumable."""
    manifest = json.loads((finished_tune / "manifest.json").read_text())
    manifest["status"] = "running"
    (finished_tune / "manifest.json").write_text(json.dumps(manifest))
    (finished_tune / "checkpoint.npz.part").write_bytes(b"half")
    (finished_tune / ".history.csv.part").write_text("half")
    result = invoke("tune", "--resume", finished_tune, "-q")
    assert result.exit_code == 0, result.output
    assert json.loads((finished_tune / "manifest.json").read_text())["status"] == "complete"
    assert not [p.name for p in finished_tune.iterdir() if p.name.endswith(".part")]


def test_compare_will_not_replace_a_simulate_run(old_run, crh3_path):
    (old_run / "notes.txt").unlink()
    result = invoke("compare", "-s", crh3_path, *SHORT, "-q", "--force", "-o", old_run)
    assert_one_line(result, "holds a simulate run; compare will not replace it")


def test_a_second_run_into_a_locked_directory_fails_at_once(crh3_path, tmp_path, monkeypatch):
    def no_simulation(*args, **kwargs):
        raise AssertionError("the second run simulated")

    out = tmp_path / "cmp"
    with claimed(out, "compare"):  # another run holds the lock (a second descriptor)
        monkeypatch.setattr("hstrain_cli.experiment.runs.run_batch", no_simulation)
        result = invoke("compare", "-s", crh3_path, *SHORT, "-q", "-o", out)
        assert_one_line(result, f"--out {out}: another hstrain run is writing there")
    assert entries(tmp_path) == {"cmp"} and entries(out) == set()


def test_two_concurrent_compares_one_fails_at_once(crh3_path, tmp_path):
    """A real second process: the first holds the lock for the whole run."""
    out = tmp_path / "cmp"
    first = subprocess.Popen(
        [sys.executable, "-m", "hstrain_cli", "compare", "-s", str(crh3_path)]
        + ["--duration", "60", "-q", "-o", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not out.exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        second = invoke("compare", "-s", crh3_path, *SHORT, "-q", "-o", out)
        stdout, stderr = first.communicate(timeout=120)
    finally:
        first.kill()
    assert first.returncode == 0, stderr
    assert_one_line(second, "another hstrain run is writing there")
    assert entries(out) == RUN_FILES
    assert (
        json.loads((out / "manifest.json").read_text())["scenario"]["simulation"]["duration_s"]
        == 60.0
    )  # the first run's result, not lost to the second


def test_stale_staging_directories_are_removed_and_others_kept(crh3_path, tmp_path):
    stale = tmp_path / ".run.hstrain-abc123"
    stale.mkdir()
    (stale / run_dir.STAGING_MARK).write_text("12345\n")
    (stale / "timeseries.csv").write_text("half")
    foreign = tmp_path / ".run.hstrain-mine"
    foreign.mkdir()
    assert simulate(crh3_path, tmp_path / "run").exit_code == 0
    assert entries(tmp_path) == {"run", ".run.hstrain-mine"}


def test_run_directories_get_normal_permissions(crh3_path, tmp_path):
    assert simulate(crh3_path, tmp_path / "run").exit_code == 0
    mask = os.umask(0o022)
    os.umask(mask)
    assert (tmp_path / "run").stat().st_mode & 0o777 == 0o777 & ~mask


@pytest.mark.parametrize("failure", ["disk-full", "ctrl-c"])
def test_a_failed_write_leaves_nothing_behind(failure, old_run, crh3_path, monkeypatch):
    def half_written(directory, *args):
        (directory / "timeseries.csv").write_text("half a table")
        if failure == "ctrl-c":
            raise KeyboardInterrupt
        raise OSError(errno.ENOSPC, "No space left on device")

    (old_run / "notes.txt").unlink()
    before = {p.name: p.read_bytes() for p in old_run.iterdir()}
    monkeypatch.setattr(tables, "write_run", half_written)
    fresh = old_run.parent / "fresh"
    for out in (fresh, old_run):
        result = simulate(crh3_path, out, "--force")
        if failure == "ctrl-c":
            assert result.exit_code == 130 and "nothing was written" in result.stderr
        else:
            assert_one_line(result, "No space left on device", "nothing was written")
    assert entries(old_run.parent) == {"run1"}  # no staging directory, no half run
    assert {p.name: p.read_bytes() for p in old_run.iterdir()} == before  # the old run intact


def test_ctrl_c_during_a_simulation_leaves_nothing(crh3_path, tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("hstrain_cli.experiment.runs.run_batch", interrupted)
    result = simulate(crh3_path, tmp_path / "run")
    assert result.exit_code == 130 and "nothing was written" in result.stderr
    assert entries(tmp_path) == set()


# --- bad input, one line -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("simulate", "--seed", "abc"), "Invalid value for '--seed'"),
        (("tune", "--swarm", "3"), "Invalid value for '--swarm'"),
        (("tune", "--iterations", "0"), "Invalid value for '--iterations'"),
        (("simulate", "--bogus"), "No such option: --bogus"),
        (("report",), "Missing argument"),
        (("frobnicate",), "No such command 'frobnicate'"),
    ],
    ids=["seed-abc", "swarm-3", "iterations-0", "unknown-option", "missing-argument", "command"],
)
def test_usage_errors_are_one_line(args, needle, crh3_path, tmp_path):
    extra = ("-s", crh3_path, "-o", tmp_path / "o") if args[0] == "simulate" else ()
    extra = () if args[0] in ("report", "frobnicate") else extra
    assert_one_line(invoke(*args, *extra), needle)
    assert entries(tmp_path) == set()


@pytest.mark.parametrize("which", ["scenario", "params"])
@pytest.mark.parametrize("content", [b'name = "\xff\xfe"\n', Path("/bin/ls")], ids=["latin", "ls"])
def test_non_utf8_and_binary_files_are_one_line(which, content, crh3_path, tmp_path):
    bad = content if isinstance(content, Path) else tmp_path / "bad.toml"
    if not isinstance(content, Path):
        bad.write_bytes(content)
    files = ("-s", bad) if which == "scenario" else ("-s", crh3_path, "--params", bad)
    result = invoke("simulate", *files, "-o", tmp_path / "o")
    assert_one_line(result, f"{bad}: not a UTF-8 text file")
    assert not (tmp_path / "o").exists()


def test_reproduce_checks_its_tuned_file_first(tmp_path):
    result = invoke("reproduce", tmp_path / "r", "--tuned", "/bin/ls", "--quick")
    assert_one_line(result, "/bin/ls: not a UTF-8 text file")
    assert entries(tmp_path) == set()


def test_an_unreadable_file_is_one_line(crh3_path, tmp_path, monkeypatch):
    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr("hstrain_cli.scenario.tomllib.load", denied)
    result = invoke("simulate", "-s", crh3_path, "-o", tmp_path / "o")
    assert_one_line(result, "cannot read the scenario file (Permission denied)")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("simulate", "--set", "simulation.duration_s=1e9"), "1e+09 s horizon x 1 loop(s)"),
        (("compare", "--duration", "1e8"), "x 4 loop(s)"),
        (("tune", "--set", "tune.duration_s=1e7"), "x 80 loop(s)"),
    ],
    ids=["simulate", "compare", "tune"],
)
def test_a_run_too_big_for_memory_is_refused_before_allocating(args, needle, crh3_path, tmp_path):
    result = invoke(*args, "-s", crh3_path, "-q", "-o", tmp_path / "o")
    assert_one_line(result, needle, "GiB limit (HSTRAIN_MEMORY_GIB)", "shorten the horizon")
    assert entries(tmp_path) == set()


@pytest.mark.parametrize(
    ("sets", "needle"),
    [
        (["network.characteristic_period_ms=2048"], "--set: network.characteristic_period_ms"),
        (["controllers.impso-nftsm.K1=-30"], "--set: controllers.impso-nftsm.K1: must be > 0"),
        (["network.jitter_ms"], "--set 'network.jitter_ms': expected key.path=value"),
        (["reference.kind=sine"], "strings need quotes"),
        (["network.jitter_ms=1", "network.jitter_ms=2"], "network.jitter_ms is set twice"),
        (["network.colour=1"], "--set: network.colour: unknown key"),
        (["line.gradients[0].permille=1"], "set a whole list"),
    ],
    ids=["mvb-period", "negative-gain", "no-value", "bare-string", "twice", "unknown", "index"],
)
def test_bad_set_names_the_set(sets, needle, crh3_path, tmp_path):
    args = [a for s in sets for a in ("--set", s)]
    assert_one_line(simulate(crh3_path, tmp_path / "o", *args), needle)
    assert entries(tmp_path) == set()


@pytest.mark.parametrize("value", ["0", "-5", "inf", "nan"])
def test_bad_duration(value, crh3_path, tmp_path):
    result = invoke("simulate", "-s", crh3_path, "--duration", value, "-o", tmp_path / "o")
    assert_one_line(result, "--duration: must be a number of seconds > 0")


def test_no_compensation_with_a_method_without_compensation(crh3_path, tmp_path):
    result = simulate(crh3_path, tmp_path / "o", "-m", "smar", "--no-compensation")
    assert_one_line(result, "--no-compensation: smar has no delay compensation")
    assert entries(tmp_path) == set()


def test_loss_so_high_no_command_arrives_is_flagged(crh3_path, tmp_path):
    out = tmp_path / "lossy"
    result = simulate(crh3_path, out, "--set", "network.packet_loss=1.0")
    assert result.exit_code == 0, result.output
    assert result.stderr.count("\n") == 1
    assert result.stderr.startswith("hstrain: warning: no command reached the actuator")
    table = pd.read_csv(out / "table4.csv").set_index("metric")
    assert table.loc["commands_delivered", "impso-nftsm"] == 0.0
    ok = simulate(crh3_path, tmp_path / "fine")
    assert ok.stderr == ""
    fine = pd.read_csv(tmp_path / "fine" / "table4.csv").set_index("metric")
    assert 0.5 < fine.loc["commands_delivered", "impso-nftsm"] <= 1.0


# --- help and --methods --------------------------------------------------------------------------


def test_h_is_help_and_tune_help_shows_its_defaults():
    short, long = invoke("tune", "-h"), invoke("tune", "--help")
    assert short.exit_code == 0 and short.stdout == long.stdout
    text = " ".join(short.stdout.split())
    assert "(default: )" not in text
    assert "[tune] (80)" in text and "[tune] (impso)" in text
    assert invoke("simulate", "-h").exit_code == 0


def test_methods_all_combines_with_coast(crh3_path, tmp_path):
    out = tmp_path / "cmp"
    result = invoke("compare", "-s", crh3_path, *SHORT, "--methods", "all,coast", "-q", "-o", out)
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out / "table4.csv")
    assert list(table.columns)[1:] == ["impso-nftsm", "nftsm", "rbfnn", "smar", "coast"]
    twice = invoke("compare", "-s", crh3_path, "--methods", "all,nftsm", "-o", tmp_path / "x")
    assert_one_line(twice, "--methods: nftsm is given twice")


# --- outputs -------------------------------------------------------------------------------------


def test_summary_table_before_the_paths_and_as_json(crh3_path, tmp_path):
    result = invoke(
        "compare", "-s", crh3_path, *SHORT, "--methods", "nftsm,smar", "-q", "-o", tmp_path / "a"
    )
    lines = result.stdout.splitlines()
    assert lines[0].split()[:2] == ["method", "mean"] and "diverged" in lines[0]
    assert [line.split()[0] for line in lines[1:3]] == ["nftsm", "smar"]
    assert lines[3].strip().startswith("manifest:")
    table = pd.read_csv(tmp_path / "a" / "table4.csv").set_index("metric")
    shown = float(lines[1].split()[1])
    assert shown == pytest.approx(table.loc["mean_speed_error_kmh", "nftsm"], rel=1e-3)
    as_json = invoke(
        "compare",
        "-s",
        crh3_path,
        *SHORT,
        "--methods",
        "nftsm,smar",
        "--json",
        "-o",
        tmp_path / "b",
    )
    data = json.loads(as_json.stdout)
    assert [row["method"] for row in data["summary"]] == ["nftsm", "smar"]
    row = data["summary"][0]
    assert row["max_position_error_m"] == pytest.approx(
        1000 * table.loc["max_position_error_km", "nftsm"]
    )
    assert row["diverged"] is False
    assert data["files"]["table4"] == str(tmp_path / "b" / "table4.csv")


def test_report_shows_the_paper_only_beside_full_horizon_runs(crh3_path, tmp_path):
    out = tmp_path / "short"
    assert invoke("compare", "-s", crh3_path, *SHORT, "-q", "-o", out).exit_code == 0
    assert invoke("report", out).exit_code == 0
    text = (out / "report.md").read_text()
    assert "This run stops at 5 s" in text and "(paper)" not in text
    assert "commands_delivered" in text


def test_duration_and_set_reach_the_run(crh3_path, tmp_path):
    out = tmp_path / "run"
    result = simulate(crh3_path, out, "--set", "network.jitter_ms=4", "--set", "seed=3")
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scenario"]["network"]["jitter_ms"] == 4.0
    assert manifest["scenario"]["simulation"]["duration_s"] == 5.0
    assert manifest["seed"] == 3
    assert len(pd.read_csv(out / "timeseries.csv")) == 5000 // 64 + 1


# --- tune directories ----------------------------------------------------------------------------


TUNE = ("--iterations", "2", "--swarm", "4", "--duration", "5", "-q")


@pytest.fixture
def finished_tune(crh3_path, tmp_path) -> Path:
    out = tmp_path / "tune"
    result = invoke("tune", "-s", crh3_path, *TUNE, "-o", out)
    assert result.exit_code == 0, result.output
    return out


def test_tune_over_a_finished_tune_needs_force(finished_tune, crh3_path):
    before = (finished_tune / "tuned.toml").read_text()
    result = invoke("tune", "-s", crh3_path, *TUNE, "--seed", "5", "-o", finished_tune)
    assert_one_line(result, "holds an earlier tune run; add --force")
    assert (finished_tune / "tuned.toml").read_text() == before
    assert_one_line(invoke("tune", "--resume", finished_tune), "that tune is complete")


def test_a_forced_tune_interrupted_keeps_no_old_result(finished_tune, crh3_path, monkeypatch):
    settings = tune_run.resume_settings(finished_tune)
    fresh = TuneSettings(**{**settings.__dict__, "seed": 5})
    seen = {}

    def interrupt(state, nit):
        seen["old tuned.toml"] = (finished_tune / "tuned.toml").exists()
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tune(fresh, finished_tune, force=True, on_iteration=interrupt)
    assert seen == {"old tuned.toml": False}
    manifest = json.loads((finished_tune / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["seed"] == 5
    assert len(pd.read_csv(finished_tune / "history.csv")) == 1


def test_resume_refuses_an_edited_scenario(crh3_raw, write_toml, tmp_path):
    scenario = write_toml("mine.toml", crh3_raw)
    out = tmp_path / "tune"
    settings = TuneSettings(str(scenario), None, "impso", 4, 3, 42, ("tune.duration_s=5.0",))

    def interrupt(state, nit):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tune(settings, out, on_iteration=interrupt)
    crh3_raw["network"]["jitter_ms"] = 3.0
    write_toml("mine.toml", crh3_raw)
    result = invoke("tune", "--resume", out)
    assert_one_line(result, f"--resume {out}: the resolved scenario", "changed since the tune")
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    crh3_raw["network"]["jitter_ms"] = 2.0  # restored: the tune continues to the end
    write_toml("mine.toml", crh3_raw)
    assert invoke("tune", "--resume", out, "-q").exit_code == 0
    assert list(pd.read_csv(out / "history.csv")["iteration"]) == [1, 2, 3]


def test_resume_refuses_another_hstrain_version(finished_tune, monkeypatch):
    manifest = json.loads((finished_tune / "manifest.json").read_text())
    manifest["status"] = "interrupted"
    manifest["fingerprint"]["hstrain"] = "0.0.1"
    (finished_tune / "manifest.json").write_text(json.dumps(manifest))
    assert_one_line(invoke("tune", "--resume", finished_tune), "the hstrain version changed")


@pytest.mark.parametrize("at_call", [1, 2], ids=["initial-swarm", "first-move"])
def test_a_tune_interrupted_before_its_first_iteration_says_so(
    at_call, crh3_path, tmp_path, monkeypatch
):
    from hstrain_cli.experiment import tuning

    calls = {"n": 0}
    real = tuning.run_batch

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == at_call:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tuning, "run_batch", interrupted)
    out = tmp_path / "tune"
    result = invoke("tune", "-s", crh3_path, *TUNE, "-o", out)
    assert result.exit_code == 130 and "Traceback" not in result.output
    # The first step evaluates the initial swarm and its first move (optim/common.py), so
    # either call interrupts the first iteration: the directory exists and says so.
    assert "cannot be resumed; start again with --force" in result.stderr
    assert_one_line(invoke("tune", "--resume", out), "never finished an iteration", "--force")
    monkeypatch.setattr(tuning, "run_batch", real)
    assert invoke("tune", "-s", crh3_path, *TUNE, "--force", "-o", out).exit_code == 0


def test_a_full_disk_marks_the_tune_failed_without_part_files(crh3_path, tmp_path, monkeypatch):
    import numpy as np

    from hstrain_cli.optim import common

    calls = {"n": 0}
    real = np.savez

    def full_on_second(fh, **arrays):
        calls["n"] += "checkpoint" in str(getattr(fh, "name", fh))  # not swarm.npz's writes
        if calls["n"] == 2:
            fh.write(b"half a checkpoint")
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fh, **arrays)

    monkeypatch.setattr(common.np, "savez", full_on_second)
    out = tmp_path / "tune"
    result = invoke("tune", "-s", crh3_path, *TUNE, "-o", out)
    assert_one_line(result, "No space left on device", "marked failed", f"--resume {out}")
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"
    assert not [p for p in out.iterdir() if "part" in p.name]
    monkeypatch.setattr(common.np, "savez", real)
    assert invoke("tune", "--resume", out, "-q").exit_code == 0  # space freed: it resumes
    assert tomllib.loads((out / "tuned.toml").read_text())["controllers"]
