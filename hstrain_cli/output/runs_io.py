"""Run directories for the report: finding, loading and checking their files, naming a run."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import pandas as pd

from hstrain_cli.errors import HstrainError
from hstrain_cli.experiment.result import MEASUREMENT_COLUMNS, TIMESERIES_COLUMNS
from hstrain_cli.output.run_dir import recorded_command

__all__ = [
    "PRINTED",
    "Run",
    "Skipped",
    "Sweep",
    "first_line",
    "load_run",
    "parameter_files",
    "reported_runs",
    "run_directories",
    "parameters_label",
    "parameters_name",
    "run_label",
]

DEFAULT_PERIOD_MS = 64.0
PRINTED = "printed"
SWEEP_COMMAND = "sweep"
SWEEP_KEYS = ("scenario", "scenario_file", "params_file")
FOLDERS = ("reproduce",)
"""Commands whose directory is a folder of runs (its own manifest describes no run)."""


@dataclass(frozen=True, eq=False)
class Run:
    """One run directory and the files of it the report uses (None where a file is absent).

    Attributes
    ----------
    directory : Path
        The run directory.
    manifest : dict
        ``manifest.json``.
    timeseries, table4, history, table3 : DataFrame or None
        ``timeseries.csv``, ``table4.csv`` (indexed by ``metric``), ``history.csv``,
        ``table3.csv``.
    tuned_toml : str or None
        The text of ``tuned.toml``.
    """

    directory: Path
    manifest: dict
    timeseries: pd.DataFrame | None
    table4: pd.DataFrame | None
    history: pd.DataFrame | None
    table3: pd.DataFrame | None
    tuned_toml: str | None

    @property
    def name(self) -> str:
        """The run directory's name."""
        return self.directory.name

    @property
    def command(self) -> str:
        """``simulate``, ``compare`` or ``tune`` (``?`` if the manifest does not say)."""
        return str(self.manifest.get("command", "?"))

    @property
    def scenario(self) -> dict:
        """The resolved scenario recorded in the manifest."""
        return self.manifest.get("scenario") or {}

    @property
    def scenario_name(self) -> str:
        """The scenario's ``name`` (``?`` if not recorded)."""
        return str(self.scenario.get("name", "?"))

    @property
    def params_file(self) -> str:
        """The parameter file overlaid on the scenario, as recorded (``""``: printed parameters)."""
        return str(self.manifest.get("params_file") or "")

    @property
    def reference_kind(self) -> str:
        """``multi-mode``, ``sine`` or ``?``."""
        return str((self.scenario.get("reference") or {}).get("kind", "?"))

    @property
    def period_ms(self) -> float:
        """The network's characteristic period, ms (model.md §11 default if not recorded)."""
        network = self.scenario.get("network") or {}
        return float(network.get("characteristic_period_ms", DEFAULT_PERIOD_MS))

    @property
    def compensation(self) -> bool:
        """Whether delay compensation was on (manifest, else scenario, else on)."""
        network = self.scenario.get("network") or {}
        return bool(self.manifest.get("compensation", network.get("compensation", True)))

    @property
    def optimizer(self) -> str:
        """The tuning optimiser, ``impso`` or ``pso`` (``?`` if not recorded)."""
        return str(self.manifest.get("optimizer", "?"))

    @cached_property
    def labels(self) -> tuple[str, ...]:
        """Closed-loop labels, from the time series if there is one, else the manifest."""
        if self.timeseries is not None:
            return tuple(str(label) for label in self.timeseries["method"].unique())
        return tuple(str(label) for label in self.manifest.get("labels", ()))

    def loop(self, label: str) -> pd.DataFrame:
        """The time-series rows of one closed loop."""
        return self.timeseries[self.timeseries["method"] == label]


def first_line(error: Exception) -> str:
    """The first line of an exception's message."""
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def read_manifest(file: Path) -> dict:
    """Read ``manifest.json``; a file that is not a JSON object is an HstrainError."""
    try:
        manifest = json.loads(file.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise HstrainError(f"{file}: not valid JSON ({error.msg} at line {error.lineno})") from None
    except (OSError, UnicodeDecodeError) as error:
        raise HstrainError(f"{file}: cannot read ({first_line(error)})") from None
    if not isinstance(manifest, dict):
        raise HstrainError(f"{file}: expected a JSON object")
    return manifest


def ends_a_row(file: Path) -> bool:
    """Whether ``file``'s last byte ends a line (every CSV hstrain writes does; a file cut
    while it was written or copied does not)."""
    with file.open("rb") as fh:
        if fh.seek(0, 2) == 0:
            return True
        fh.seek(-1, 2)
        return fh.read(1) == b"\n"


def read_csv(file: Path, required: Sequence[str]) -> pd.DataFrame | None:
    """Read a CSV with the ``required`` columns, or None if the file does not exist."""
    if not file.is_file():
        return None
    try:
        if not ends_a_row(file):
            raise HstrainError(f"{file}: ends in the middle of a row (cut short?)")
        frame = pd.read_csv(file)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError) as error:
        raise HstrainError(f"{file}: cannot read as CSV ({first_line(error)})") from None
    missing = [column for column in required if column not in frame.columns]
    if missing:
        raise HstrainError(f"{file}: missing column(s) {', '.join(missing)}")
    return frame


def check_loops(file: Path, labels: Sequence[str], found: Sequence[str]) -> None:
    """The loops a run's table holds must be the ones its manifest lists."""
    if labels and list(found) != list(labels):
        raise HstrainError(
            f"{file}: holds the loops {', '.join(found) or 'none'}, its manifest "
            f"{', '.join(labels)} (cut short or edited?)"
        )


def check_timeseries(file: Path, frame: pd.DataFrame, labels: Sequence[str]) -> None:
    """Every loop of the manifest, each with as many samples as the others."""
    check_loops(file, labels, [str(label) for label in frame["method"].unique()])
    if frame.groupby("method").size().nunique() > 1:
        raise HstrainError(f"{file}: its loops hold different numbers of samples (cut short?)")


def load_run(directory: Path) -> Run:
    """Load the report's files of one run directory, checked against its manifest."""
    manifest = read_manifest(directory / "manifest.json")
    labels = [str(label) for label in manifest.get("labels") or ()]
    table4 = read_csv(directory / "table4.csv", ["metric"])
    if table4 is not None:
        check_loops(directory / "table4.csv", labels, [str(c) for c in table4.columns[1:]])
    tuned = directory / "tuned.toml"
    required = [c for c in TIMESERIES_COLUMNS if c not in MEASUREMENT_COLUMNS]
    timeseries = read_csv(directory / "timeseries.csv", required)
    if timeseries is not None:
        timeseries = timeseries.astype({"method": str})
        check_timeseries(directory / "timeseries.csv", timeseries, labels)
    return Run(
        directory=directory,
        manifest=manifest,
        timeseries=timeseries,
        table4=None if table4 is None else table4.astype({"metric": str}).set_index("metric"),
        history=read_csv(directory / "history.csv", ["iteration", "best_fitness"]),
        table3=read_csv(
            directory / "table3.csv", ["neurons", "approximation_error", "train_time_s"]
        ),
        tuned_toml=tuned.read_text(encoding="utf-8") if tuned.is_file() else None,
    )


@dataclass(frozen=True, eq=False)
class Sweep:
    """One ``hstrain sweep`` directory: its manifest and tables (docs/sweeps.md).

    Attributes
    ----------
    directory : Path
        The sweep directory.
    manifest : dict
        The sweep's ``manifest.json``.
    results, summary, paired : DataFrame
        ``results.csv``, ``summary.csv`` and ``paired.csv``; ``params_file`` is ``""`` for the
        printed parameters.
    scenarios : dict
        The resolved scenario of each scenario name, from one cell's manifest.
    """

    directory: Path
    manifest: dict
    results: pd.DataFrame
    summary: pd.DataFrame
    paired: pd.DataFrame
    scenarios: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The sweep directory's name."""
        return self.directory.name

    @property
    def grid_keys(self) -> list[str]:
        """The grid's key paths, in the order given."""
        return list(self.manifest.get("grid") or {})

    @property
    def group_keys(self) -> list[str]:
        """The columns that name one group of cells: variant and grid point."""
        return [*SWEEP_KEYS, *self.grid_keys]


def load_sweep(directory: Path) -> Sweep:
    """Load a finished sweep's tables; a sweep without them (still running) is an error."""
    manifest = read_manifest(directory / "manifest.json")
    grid = list(manifest.get("grid") or {})
    tables = {}
    for name, required in (
        ("results", [*SWEEP_KEYS, *grid, "seed", "method"]),
        ("summary", [*SWEEP_KEYS, *grid, "method", "metric", "n", "mean", "ci_low", "ci_high"]),
        ("paired", [*SWEEP_KEYS, *grid, "metric", "method_a", "method_b", "wilcoxon_p"]),
    ):
        frame = read_csv(directory / f"{name}.csv", required)
        if frame is None:
            raise HstrainError(
                f"report: {directory} is a sweep without {name}.csv (status "
                f"{manifest.get('status', '?')}); run the sweep again to finish it"
            )
        tables[name] = frame.astype({"params_file": object}).fillna({"params_file": ""})
    names = set(tables["summary"]["scenario"].astype(str))
    return Sweep(directory, manifest, **tables, scenarios=cell_scenarios(directory, names))


def cell_scenarios(directory: Path, names: set[str]) -> dict[str, dict]:
    """The resolved scenario of each of ``names``, read from the first cell manifests that hold
    them (docs/sweeps.md: every cell records its scenario)."""
    found: dict[str, dict] = {}
    for manifest in sorted((directory / "cells").glob("*/manifest.json")):
        if found.keys() >= names:
            break
        scenario = read_manifest(manifest).get("scenario") or {}
        found.setdefault(str(scenario.get("name", "?")), scenario)
    return found


def is_sweep(directory: Path) -> bool:
    """Whether ``directory``'s manifest is a sweep's."""
    return read_manifest(directory / "manifest.json").get("command") == SWEEP_COMMAND


def holds_run(directory: Path) -> bool:
    """Whether ``directory`` holds a manifest.json of a run (not of a folder of runs)."""
    return (directory / "manifest.json").is_file() and recorded_command(directory) not in FOLDERS


def run_directories(path: Path) -> list[Path]:
    """``path`` if it holds a run's manifest.json, else its children that do, by name.

    Raises
    ------
    HstrainError
        If ``path`` does not exist, is not a directory or holds no run directory.
    """
    if not path.exists():
        raise HstrainError(f"report: {path} does not exist")
    if not path.is_dir():
        raise HstrainError(f"report: {path} is not a directory")
    if holds_run(path):
        return [path]
    children = sorted(child for child in path.iterdir() if holds_run(child))
    if not children:
        raise HstrainError(f"report: no run directory (one holding manifest.json) in {path}")
    return children


@dataclass(frozen=True)
class Skipped:
    """A run directory of a folder that the report leaves out, and why (one line)."""

    directory: Path
    reason: str


def reported_runs(path: Path) -> tuple[list[Run], list[Sweep], list[Skipped]]:
    """The runs and sweeps at ``path`` (one run directory, or those directly inside it, sorted
    by name); in a folder, a run that cannot be read is skipped, not fatal.

    Raises
    ------
    HstrainError
        As :func:`run_directories`; for a lone run that cannot be read; when every run of a
        folder is skipped.
    """
    directories = run_directories(path)
    runs: list[Run] = []
    sweeps: list[Sweep] = []
    skipped: list[Skipped] = []
    for directory in directories:
        try:
            if is_sweep(directory):
                sweeps.append(load_sweep(directory))
            else:
                runs.append(load_run(directory))
        except HstrainError as error:
            if directories == [path]:
                raise
            skipped.append(Skipped(directory, str(error).removeprefix("report: ")))
    if not (runs or sweeps):
        first = skipped[0]
        raise HstrainError(
            f"report: no readable run in {path}; {len(skipped)} skipped, the first "
            f"{first.directory.name}: {first.reason}"
        )
    return runs, sweeps, skipped


def parameter_files(params_file: str) -> list[str]:
    """The files of a parameter set: a run records several ``--params`` files comma-separated
    (``a.toml, b.toml``), a sweep merges those of one value (``a.toml,b.toml``)."""
    return [part.strip() for part in params_file.split(",") if part.strip()]


def parameters_name(params_file: str) -> str:
    """A parameter set in tables: ``printed``, or the names of its files joined by ``+``."""
    return " + ".join(Path(f).name for f in parameter_files(params_file)) or PRINTED


def parameters_label(params_file: str) -> str:
    """A parameter set in headings and captions: ``printed parameters`` or ``parameters from …``."""
    return (
        f"parameters from {parameters_name(params_file)}" if params_file else "printed parameters"
    )


def run_label(run: Run, with_scenario: bool = False) -> str:
    """A run as headings and captions name it: directory, (scenario and) parameter set."""
    details = [f"scenario {run.scenario_name}"] if with_scenario else []
    details.append(parameters_label(run.params_file))
    return f"run `{run.name}` ({', '.join(details)})"
