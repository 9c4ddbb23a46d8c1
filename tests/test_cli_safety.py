"""Issue 9 through the CLI: run directories that never lose a user's files, one line for every
bad input, checked resume, and the printed summary (model.md §11, 12)."""

from __future__ import annotations

import errno
import functools
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from hstrain_cli import atomic
from hstrain_cli.app import tune_run
from hstrain_cli.app.tune_run import TuneSettings, run_tune
from hstrain_cli.cli import app
from hstrain_cli.output import tables
from hstrain_cli.output.run_dir import claimed, locked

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


def test_force_removes_hstrain_report_with_the_run(old_run, crh3_path):
    (old_run / "notes.txt").unlink()
    assert invoke("report", old_run).exit_code == 0
    assert {"report.md", "report.html", "figures"} <= entries(old_run)
    assert simulate(crh3_path, old_run, "--force").exit_code == 0
    assert entries(old_run) == RUN_FILES  # the old report went with the old run


def test_a_tune_killed_while_writing_resumes(finished_tune):
    """SIGKILL mid-write leaves a marked staging directory (a half part file) and a running
    manifest: still a tune, resumable; a file of the user's named like a part file is not
    taken for one."""
    manifest = json.loads((finished_tune / "manifest.json").read_text())
    manifest["status"] = "running"
    (finished_tune / "manifest.json").write_text(json.dumps(manifest))
    for name in ("checkpoint.npz", "history.csv"):
        staging = atomic.staging_dir(finished_tune, f".{name}.hstrain-")
        (staging / name).write_bytes(b"half")
    (finished_tune / ".history.csv.part").write_text("mine")
    assert_one_line(invoke("tune", "--resume", finished_tune, "-q"), ".history.csv.part")
    assert (finished_tune / ".history.csv.part").read_text() == "mine"
    (finished_tune / ".history.csv.part").unlink()
    result = invoke("tune", "--resume", finished_tune, "-q")
    assert result.exit_code == 0, result.output
    assert json.loads((finished_tune / "manifest.json").read_text())["status"] == "complete"
    assert not [p.name for p in finished_tune.iterdir() if p.name.startswith(".")]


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
    stale = atomic.staging_dir(tmp_path, ".run.hstrain-")  # what a killed run leaves
    (stale / "timeseries.csv").write_text("half")
    foreign = tmp_path / ".run.hstrain-mine"  # named alike, but not marked: not hstrain's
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

    monkeypatch.setattr("hstrain_cli.scenario.loading.tomllib.load", denied)
    result = invoke("simulate", "-s", crh3_path, "-o", tmp_path / "o")
    assert_one_line(result, "cannot read the scenario file (Permission denied)")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("simulate", "--set", "simulation.duration_s=1e9"), "1e+09 s horizon x 1 loop(s)"),
        (("compare", "--duration", "1e8"), "x 5 loop(s)"),
        (("tune", "--set", "tune.duration_s=1e7"), "1e+07 s horizon x 1 loop(s)"),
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
        (["reference.kind=sin"], "--set: reference.kind: unknown reference kind 'sin'"),
        (["network.jitter_ms=1", "network.jitter_ms=2"], "--set network.jitter_ms: given twice"),
        (["network.colour=1"], "--set: network.colour: unknown key"),
        (["line.gradients[0].permille=1"], "set a whole list"),
        (["network.jitter_ms=4 ms"], "--set network.jitter_ms: cannot read '4 ms'"),
    ],
    ids=[
        "mvb-period",
        "negative-gain",
        "no-value",
        "bare-word",
        "twice",
        "unknown",
        "index",
        "not-a-value",
    ],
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
    result = simulate(crh3_path, tmp_path / "o", "-m", "coast", "--no-compensation")
    assert_one_line(result, "--no-compensation: coast has no delay compensation")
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
    assert list(table.columns)[1:] == ["impso-nftsm", "nftsm", "rbfnn", "smar", "pid", "coast"]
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


# --- issue 25: runs that fail safely -----------------------------------------------------------
# The faults are real: a full tmpfs, SIGINT and SIGKILL to real processes, files cut short.

PNG = b"\x89PNG\r\n\x1a\n" + b"\0" * 64
"""A file a user could have put into figures/."""


def hstrain(cwd: Path, *args, **popen) -> subprocess.Popen:
    """``python -m hstrain_cli ARGS`` in its own process group (its pid is the group's id)."""
    return subprocess.Popen(
        [sys.executable, "-m", "hstrain_cli", *map(str, args)],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        **popen,
    )


def finished(process: subprocess.Popen) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of a process, once it ends."""
    out, err = process.communicate(timeout=600)
    return process.returncode, out, err


def eventually(condition, limit_s: float = 120.0) -> bool:
    """Wait (at most ``limit_s``) until ``condition()`` holds; whether it does."""
    deadline = time.monotonic() + limit_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def processes() -> list[tuple[int, int, int]]:
    """(pid, parent pid, process group) of every live process (zombies left out)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid, pgrp = stat.read_text().rsplit(")", 1)[1].split()[:3]
        except (OSError, ValueError):
            continue
        if state != "Z":
            found.append((int(stat.parent.name), int(ppid), int(pgrp)))
    return found


def group(pgid: int) -> list[int]:
    """Live processes of process group ``pgid``."""
    return [pid for pid, _, pgrp in processes() if pgrp == pgid]


def children(pid: int) -> list[int]:
    """Live child processes of ``pid``."""
    return [child for child, ppid, _ in processes() if ppid == pid]


def one_stderr_line(err: str, start: str) -> None:
    """Exactly one line on stderr, starting with ``start``, and no traceback."""
    assert err.count("\n") == 1 and err.startswith(start), err
    assert "Traceback" not in err


@pytest.fixture
def disk(tmp_path):
    """``disk(size)``: a tmpfs of that size mounted for the test (root only)."""
    mounts = []

    def mount(size: str) -> Path:
        point = tmp_path / f"disk{len(mounts)}"
        point.mkdir()
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(point)],
            capture_output=True,
        )
        if done.returncode:
            pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip()})")
        mounts.append(point)
        return point

    yield mount
    for point in mounts:
        subprocess.run(["umount", "-l", str(point)], check=False)


def fill(disk: Path) -> Path:
    """Fill ``disk`` up to its last byte; the filler file, to free the space again."""
    filler = disk / "filler"
    with filler.open("ab", buffering=0) as fh, pytest.raises(OSError) as full:
        while True:
            fh.write(b"\0" * 4096)
    assert full.value.errno == errno.ENOSPC
    return filler


def reported_run(crh3_path, path: Path) -> Path:
    """A short compare run with its hstrain report."""
    assert invoke("compare", "-s", crh3_path, *SHORT, "-q", "-o", path).exit_code == 0
    assert invoke("report", path).exit_code == 0
    return path


# --- data loss: figures/ -------------------------------------------------------------------------


def test_force_refuses_a_users_file_in_figures(crh3_path, tmp_path):
    run = reported_run(crh3_path, tmp_path / "run")
    (run / "figures" / "mine.png").write_bytes(PNG)
    again = invoke("compare", "-s", crh3_path, *SHORT, "-q", "--force", "-o", run)
    assert_one_line(again, "figures/mine.png", "move them out")
    assert (run / "figures" / "mine.png").read_bytes() == PNG
    assert (run / "report.md").exists()


@pytest.mark.parametrize("mine", ["a-new-figure", "a-changed-figure"])
def test_a_second_report_keeps_a_users_figure(mine, crh3_path, tmp_path):
    run = reported_run(crh3_path, tmp_path / "run")
    figure = next((run / "figures").glob("*.png"))
    target = run / "figures" / "mine.png" if mine == "a-new-figure" else figure
    target.write_bytes(PNG)
    before = (run / "report.md").read_text()
    assert_one_line(invoke("report", run), f"{target}", "move it away")
    assert target.read_bytes() == PNG and (run / "report.md").read_text() == before


def test_a_report_refuses_a_figures_directory_it_never_wrote(crh3_path, tmp_path):
    run = tmp_path / "run"
    assert invoke("compare", "-s", crh3_path, *SHORT, "-q", "-o", run).exit_code == 0
    (run / "figures").mkdir()
    (run / "figures" / "plot.png").write_bytes(PNG)
    assert_one_line(invoke("report", run), "figures/plot.png", "not written by hstrain report")
    assert (run / "figures" / "plot.png").read_bytes() == PNG
    assert not (run / "report.md").exists()


def test_a_second_report_replaces_only_its_own_figures(crh3_path, tmp_path):
    run = reported_run(crh3_path, tmp_path / "run")
    record = json.loads((run / "figures" / ".hstrain-figures.json").read_text())
    assert set(record["files"]) == {p.name for p in (run / "figures").glob("*.png")}
    assert invoke("report", run).exit_code == 0
    again = json.loads((run / "figures" / ".hstrain-figures.json").read_text())
    assert again == record  # the same figures, byte for byte


def test_a_second_reproduce_keeps_the_users_figures(crh3_path, tmp_path):
    """A reproduce directory of an earlier hstrain (no manifest of its own) with a file of the
    user's in figures/: refused before any step runs."""
    out = tmp_path / "repro"
    out.mkdir()
    reported_run(crh3_path, out / "compare-multimode-printed")
    assert invoke("report", out).exit_code == 0
    (out / "figures" / "mine.png").write_bytes(PNG)
    before = entries(out)
    assert_one_line(invoke("reproduce", out, "--quick", "-q"), "figures/mine.png")
    assert entries(out) == before and (out / "figures" / "mine.png").read_bytes() == PNG


def test_reproduce_refuses_a_directory_of_the_users(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert_one_line(invoke("reproduce", out, "--quick", "-q"), "hstrain did not write")
    assert entries(out) == {"notes.txt"}


@pytest.mark.parametrize("command", ["report", "reproduce"])
def test_report_and_reproduce_take_the_lock(command, crh3_path, tmp_path):
    out = tmp_path / "runs"
    out.mkdir()
    reported_run(crh3_path, out / "compare-multimode-printed")
    with locked(out, "report"):  # another hstrain holds the folder
        args = ("report", out) if command == "report" else ("reproduce", out, "--quick", "-q")
        assert_one_line(invoke(*args), "another hstrain run is writing there")
    assert not (out / "report.md").exists()


# --- corrupt runs in a report --------------------------------------------------------------------


def cut(file: Path, keep: float) -> None:
    """Keep the first ``keep`` share of a file's bytes (a copy or a write cut short)."""
    data = file.read_bytes()
    file.write_bytes(data[: int(len(data) * keep)])


@pytest.mark.parametrize(
    ("damage", "needle"),
    [
        ("timeseries-mid-row", "ends in the middle of a row"),
        ("timeseries-at-a-row", "different numbers of samples"),
        ("table4-mid-row", "ends in the middle of a row"),
        ("manifest", "not valid JSON"),
    ],
)
def test_a_corrupted_run_is_skipped_with_a_warning(damage, needle, crh3_path, tmp_path):
    folder = tmp_path / "runs"
    good = folder / "a-good"
    bad = folder / "b-bad"
    for run in (good, bad):
        assert invoke("compare", "-s", crh3_path, *SHORT, "-q", "-o", run).exit_code == 0
    if damage == "timeseries-at-a-row":
        lines = (bad / "timeseries.csv").read_text().splitlines(keepends=True)
        (bad / "timeseries.csv").write_text("".join(lines[:-10]))
    elif damage == "manifest":
        cut(bad / "manifest.json", 0.5)
    else:
        cut(bad / ("timeseries.csv" if damage.startswith("timeseries") else "table4.csv"), 0.7)
    result = invoke("report", folder)
    assert result.exit_code == 0, result.output
    assert result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith(f"hstrain: warning: report: skipped {bad}: ")
    assert needle in result.stderr
    text = (folder / "report.md").read_text()
    assert "a-good" in text and "b-bad" not in text
    assert_one_line(invoke("report", bad), needle)  # alone, it is an error


# --- names and plans checked before any work -----------------------------------------------------


@pytest.mark.parametrize(
    ("name", "needle"),
    [("x" * 300, "at most"), ("two\nlines", "control character"), ("a/b", "slash")],
    ids=["300-characters", "newline", "slash"],
)
def test_a_name_that_cannot_name_a_directory_is_refused(
    name, needle, crh3_raw, write_toml, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    crh3_raw["name"] = name
    scenario = write_toml("named.toml", crh3_raw)
    for args in (("validate", scenario), ("simulate", "-s", scenario, *SHORT, "-q")):
        assert_one_line(invoke(*args), f"{scenario}: name:", needle)
    assert entries(tmp_path) == {"named.toml"}


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--seeds", "1-100000000"), "100000000 seeds; this sweep holds at most"),
        (("--seeds", "1-20", "--grid", "network.jitter_ms=" + ",".join(map(str, range(6000)))),
         "20 seeds; this sweep holds at most 16 (100000 cells)"),
        (("--seeds", "1", "--grid", "network.jitter_ms=" + ",".join(map(str, range(400))),
          "--grid", "network.packet_loss=" + ",".join(str(i / 1000) for i in range(300))),
         "x 120000 grid point(s) x 1 seed(s) = 120000 cells, more than a sweep holds"),
        (("--seeds", "1", "--duration", "1e9"), "GiB limit"),
        (("--seeds", "1", "--grid", "simulation.duration_s=5,1e9"),
         "--grid simulation.duration_s=1000000000.0: "),
    ],
    ids=["seeds", "seeds-and-grid", "grid", "memory", "memory-of-a-grid-point"],
)  # fmt: skip
def test_an_impossible_sweep_is_refused_before_any_cell(args, needle, tmp_path):
    result = invoke("sweep", *args, "-q", "-o", tmp_path / "sw")
    assert_one_line(result, needle)
    assert entries(tmp_path) == set()


def test_out_tilde_is_refused(crh3_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_one_line(simulate(crh3_path, "~"), "'~' was not expanded")
    assert_one_line(simulate(crh3_path, "~/runs/x"), "'~' was not expanded")
    assert entries(tmp_path) == set()


# --- sweeps into a sweep directory ---------------------------------------------------------------


def test_another_sweep_is_refused_a_larger_one_extends(tmp_path):
    out = tmp_path / "sw"
    base = ("sweep", "--seeds", "1-2", "--duration", "5", "--methods", "nftsm", "-q", "-o", out)
    assert invoke(*base).exit_code == 0
    tables = {name: (out / name).read_bytes() for name in ("results.csv", "summary.csv")}
    other = list(base)
    other[2] = "3"
    assert_one_line(invoke(*other), "holds another sweep", "--force")
    assert {name: (out / name).read_bytes() for name in tables} == tables
    more = list(base)
    more[2] = "1-3"
    extended = invoke(*more)
    assert extended.exit_code == 0, extended.output
    assert "extended the sweep" in extended.stdout and "by 1 cells" in extended.stdout
    assert "(1 run, 2 reused, 0 failed)" in extended.stdout
    forced = invoke(*other, "--force")
    assert forced.exit_code == 0, forced.output
    assert "(0 run, 1 reused, 0 failed)" in forced.stdout
    assert list(pd.read_csv(out / "results.csv")["seed"]) == [3]


def test_sweep_takes_duration_set_and_records_bundled_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ("sweep", "--seeds", "1", "--methods", "nftsm", "--params", "crh3.tuned")
    result = invoke(*args, "--duration", "5", "--set", "network.jitter_ms=3", "-q", "-o", "sw")
    assert result.exit_code == 0, result.output
    results = pd.read_csv(tmp_path / "sw" / "results.csv")
    assert list(results["scenario_file"]) == ["crh3.toml"]
    assert list(results["params_file"]) == ["crh3.tuned.toml"]
    cell = next((tmp_path / "sw" / "cells").iterdir())
    scenario = json.loads((cell / "manifest.json").read_text())["scenario"]
    assert scenario["simulation"]["duration_s"] == 5.0
    assert scenario["network"]["jitter_ms"] == 3.0
    installed = str(Path(tables.__file__).parents[1])
    for manifest in (tmp_path / "sw" / "manifest.json", cell / "manifest.json"):
        assert installed not in manifest.read_text()  # names, not the package's paths
    assert "sets only [controllers.impso-nftsm]" in result.stderr  # crh3.tuned: for nftsm?
    both = ("--params", "crh3.tuned,tuned/crh3/nftsm", "--duration", "5", "-q", "-o", "sw2")
    merged = invoke(*args[:-2], *both)  # a set of files that sets nftsm: no warning
    assert merged.exit_code == 0 and merged.stderr == "", merged.output


# --- full disks ----------------------------------------------------------------------------------


def test_a_full_disk_under_the_recording_is_one_line(crh3_path, disk, tmp_path):
    small = disk("200k")  # room for timeseries.csv and table4.csv, not for run.rrd
    code, _, err = finished(
        hstrain(tmp_path, "compare", "-s", crh3_path, *SHORT, "-q", "-o", small / "run")
    )
    assert code == 2
    one_stderr_line(err, "hstrain: error: --out ")
    assert "No space left on device" in err and "nothing was written" in err
    assert entries(small) == set()


def tune_process(cwd: Path, scenario: Path, out: Path, *, iterations: int, swarm: int):
    """A tune of 30 s candidates, inline, into ``out``."""
    return hstrain(
        cwd, "tune", "-s", scenario, "--iterations", iterations, "--swarm", swarm,
        "--duration", "30", "--workers", "1", "-q", "-o", out,
    )  # fmt: skip


def iterations_done(out: Path) -> int:
    """Rows of a running tune's history.csv."""
    history = out / "history.csv"
    return len(history.read_text().splitlines()) - 1 if history.exists() else 0


def test_a_tune_on_a_full_disk_marks_itself_failed_and_resumes(crh3_path, disk, tmp_path):
    space = disk("32m")
    out = space / "tune"
    tune = tune_process(tmp_path, crh3_path, out, iterations=60, swarm=4)
    history = out / "history.csv"
    assert eventually(lambda: iterations_done(out) >= 2)
    filler = fill(space)
    code, _, err = finished(tune)
    assert code == 1, err
    one_stderr_line(err, f"hstrain: error: --out {out}: cannot write (No space left on device)")
    assert f"marked failed; free space and continue with --resume {out}" in err
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging, no reserve
    filler.unlink()
    code, _, err = finished(hstrain(tmp_path, "tune", "--resume", out, "-q"))
    assert code == 0, err
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    assert list(pd.read_csv(history)["iteration"]) == list(range(1, 61))


def test_a_sweep_on_a_full_disk_keeps_its_cells_and_resumes(disk, tmp_path):
    space = disk("32m")
    out = space / "sw"
    args = ("sweep", "--seeds", "1-40", "--duration", "20", "--methods", "nftsm", "--workers", 1)
    sweep = hstrain(tmp_path, *args, "-q", "-o", out)
    assert eventually(lambda: (out / "cells").is_dir() and len(list((out / "cells").iterdir())) > 1)
    filler = fill(space)
    code, _, err = finished(sweep)
    assert code == 1, err
    one_stderr_line(err, f"hstrain: error: --out {out}: cannot write (No space left on device)")
    assert "finished cells are kept; free space and run the same command again" in err
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"
    done = {p.name for p in (out / "cells").iterdir()}
    assert not [name for name in done if name.startswith(".")]
    assert eventually(lambda: group(sweep.pid) == [], 30), group(sweep.pid)
    filler.unlink()
    code, out_text, err = finished(hstrain(tmp_path, *args, "-q", "-o", out))
    assert code == 0, err
    assert f"({40 - len(done)} run, {len(done)} reused, 0 failed)" in out_text


# --- workers and interrupts ----------------------------------------------------------------------


SWEEP_2 = ("sweep", "--seeds", "1-12", "--duration", "30", "--methods", "nftsm", "--workers", 2)


def test_no_worker_outlives_a_sweep_that_ends(tmp_path):
    process = hstrain(tmp_path, "sweep", "--seeds", "1-4", "--duration", "5", "--methods",
                      "nftsm", "--workers", 2, "-q", "-o", tmp_path / "sw")  # fmt: skip
    code, _, err = finished(process)
    assert code == 0, err
    assert eventually(lambda: group(process.pid) == [], 30), group(process.pid)


def test_no_worker_outlives_a_killed_sweep(tmp_path):
    process = hstrain(tmp_path, *SWEEP_2, "-q", "-o", tmp_path / "sw")
    assert eventually(lambda: len(group(process.pid)) >= 3)  # hstrain and its two workers
    process.kill()
    process.wait()
    assert eventually(lambda: group(process.pid) == [], 30), group(process.pid)


def test_a_killed_worker_fails_its_cells_in_one_line_and_they_rerun(tmp_path):
    out = tmp_path / "sw"
    process = hstrain(tmp_path, *SWEEP_2, "-q", "-o", out)
    assert eventually(lambda: len([p for p in children(process.pid)]) >= 2)
    assert eventually(lambda: (out / "cells").is_dir() and any((out / "cells").iterdir()))
    workers = [p for p in children(process.pid) if "resource_tracker" not in cmdline(p)]
    os.kill(workers[0], 9)
    code, _, err = finished(process)
    assert code == 1, err
    one_stderr_line(err, "hstrain: error: ")
    assert "cells failed" in err and "run the same command again to retry them" in err
    assert eventually(lambda: group(process.pid) == [], 30), group(process.pid)
    code, text, err = finished(hstrain(tmp_path, *SWEEP_2, "-q", "-o", out))
    assert code == 0, err
    assert "0 failed" in text


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def interrupt(process: subprocess.Popen) -> tuple[int, str, str]:
    """Ctrl-C at a terminal: SIGINT to the whole process group."""
    os.killpg(process.pid, 2)
    return finished(process)


def test_ctrl_c_ends_a_pooled_sweep_in_one_line(tmp_path):
    out = tmp_path / "sw"
    process = hstrain(tmp_path, *SWEEP_2, "-q", "-o", out)
    assert eventually(lambda: (out / "cells").is_dir() and any((out / "cells").iterdir()))
    code, _, err = interrupt(process)
    assert code == 130
    one_stderr_line(err, "hstrain: interrupted: the finished cells are kept in ")
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    assert eventually(lambda: group(process.pid) == [], 30), group(process.pid)


@pytest.mark.parametrize("after_iterations", [0, 1, 2, 3, 5, 8])
def test_ctrl_c_at_any_moment_of_a_tune_is_one_line_and_it_resumes(
    after_iterations, crh3_path, tmp_path
):
    """SIGINT lands wherever the tune is, a compiled kernel included (it used to end in a
    SystemError traceback and leave the status running)."""
    out = tmp_path / "tune"
    # 200 iterations of 8 candidates: still running when interrupted, even on a loaded machine
    tune = tune_process(tmp_path, crh3_path, out, iterations=200, swarm=8)
    started = (out / "manifest.json").exists
    assert eventually(lambda: started() and iterations_done(out) >= after_iterations)
    code, _, err = interrupt(tune)
    assert code == 130
    one_stderr_line(err, "hstrain: interrupted: ")
    status = json.loads((out / "manifest.json").read_text())["status"]
    assert status == "interrupted"
    if (out / "checkpoint.npz").exists():
        assert f"continue with --resume {out}" in err
        resumed = invoke("tune", "--resume", out, "-q")
        assert resumed.exit_code == 0, (resumed.output, err)
        assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    else:
        assert "cannot be resumed; start again with --force" in err


@pytest.mark.parametrize("command", ["compare", "reproduce"])
def test_ctrl_c_in_compare_or_reproduce_is_one_line(command, crh3_path, tmp_path):
    out = tmp_path / "out"
    args = (
        ("compare", "-s", crh3_path, "--duration", "3000", "-q", "-o", out)  # seconds of work
        if command == "compare"
        else ("reproduce", out, "--quick", "-q")
    )
    process = hstrain(tmp_path, *args)
    started = (
        (lambda: any(tmp_path.glob(".out.hstrain-*")))
        if command == "compare"
        else (lambda: (out / "tune-impso" / "history.csv").exists())
    )
    assert eventually(started)
    code, _, err = interrupt(process)
    assert code == 130
    one_stderr_line(err, "hstrain: interrupted: ")
    if command == "compare":
        assert "nothing was written" in err and entries(tmp_path) == set()
    else:
        assert "the finished steps are kept" in err
    assert eventually(lambda: group(process.pid) == [], 30), group(process.pid)


def test_a_lost_dask_scheduler_is_one_line(tmp_path):
    pytest.importorskip("distributed")
    dask = Path(sys.executable).with_name("dask")
    port = 20000 + os.getpid() % 20000
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--port", str(port), "--no-dashboard"], **quiet
    )
    worker = subprocess.Popen(
        [dask, "worker", address, "--nthreads", "1", "--no-dashboard"], **quiet
    )
    out = tmp_path / "sw"
    try:
        args = ("sweep", "--seeds", "1-60", "--duration", "30", "--methods", "nftsm")
        sweep = hstrain(tmp_path, *args, "--scheduler", address, "-q", "-o", out)
        assert eventually(lambda: (out / "cells").is_dir() and any((out / "cells").iterdir()))
        scheduler.kill()
        code, _, err = finished(sweep)
    finally:
        for process in (scheduler, worker):
            process.kill()
            process.wait()
    assert code == 1, err
    one_stderr_line(err, f"hstrain: error: --scheduler {address}: lost the connection")
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"


# --- the command line as a newcomer meets it -----------------------------------------------------


COMMANDS = ("simulate", "compare", "tune", "sweep", "report", "scenarios", "validate", "reproduce")


def test_help_reads_well():
    top = invoke("--help").stdout
    tune_line = next(line for line in top.splitlines() if line.strip().startswith("tune "))
    assert tune_line.rstrip().endswith("writes tuned.toml.")
    for command in COMMANDS:
        text = invoke(command, "--help").stdout
        types = re.findall(r"<[^>]*>", text)  # a Python type as a placeholder: <list[Path]>
        assert set(types) <= {"<path>"}, (command, types)  # typer names an argument's kind
    sweep_help = invoke("sweep", "--help").stdout
    for option in ("--duration", "--set", "--force", "Short form:", "Long form:"):
        assert option in sweep_help


def test_scenarios_give_whole_sentences():
    text = invoke("scenarios").stdout
    line = next(line for line in text.splitlines() if "crh3_realistic.toml" in line)
    assert line.endswith("a little packet loss.")


def test_a_parameter_file_for_other_methods_is_a_warning(tmp_path):
    result = invoke(
        "compare", "--params", "crh3.tuned", "--methods", "nftsm,smar", *SHORT, "-q",
        "-o", tmp_path / "c",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.stderr == (
        "hstrain: warning: --params crh3.tuned.toml sets only [controllers.impso-nftsm], "
        "which this run (nftsm, smar) does not use: it changes nothing\n"
    )
    used = invoke("compare", "--params", "crh3.tuned", *SHORT, "-q", "-o", tmp_path / "d")
    assert used.exit_code == 0 and used.stderr == ""


def test_a_huge_jitter_is_not_blamed_on_packet_loss(crh3_path, tmp_path):
    result = simulate(crh3_path, tmp_path / "j", "--set", "network.jitter_ms=1e6")
    assert result.exit_code == 0, result.output
    assert result.stderr.startswith("hstrain: warning: no command reached the actuator")
    assert "jitter_ms" in result.stderr and "packet_loss" not in result.stderr


def test_tune_prints_names_and_relative_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("tune", *TUNE, "-o", "runs/t")
    assert result.exit_code == 0, result.output
    hint = result.stdout.splitlines()[-1]
    assert hint == (
        "use the tuned gains with: hstrain compare --scenario crh3.toml --params runs/t/tuned.toml"
    )


def test_a_path_to_a_bundled_file_outside_the_repository_suggests_its_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("compare", "--scenario", "scenarios/crh3_sine.toml", "-o", "x")
    assert_one_line(result, "the bundled crh3_sine.toml has its name", "e.g. crh3_sine")
