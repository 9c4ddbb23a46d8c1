"""Collecting a sweep (docs/sweeps.md): the finished cells read back into ``results.csv``
(one row per cell x method, every Table 4 metric), ``summary.csv`` and ``paired.csv``
(experiment/stats.py), and the sweep's ``manifest.json``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from hstrain_cli.app.sweep.plan import VERSION, SweepPlan
from hstrain_cli.atomic import atomic_write
from hstrain_cli.experiment.executor import Executor
from hstrain_cli.experiment.metrics import TABLE4_ROWS
from hstrain_cli.experiment.stats import paired_table, summary_table
from hstrain_cli.output.tables import package_versions

__all__ = ["COMMAND", "OUTPUT_FILES", "count_divergent", "sweep_manifest", "write_outputs"]

COMMAND = "sweep"
OUTPUT_FILES = ("results.csv", "summary.csv", "paired.csv")


def sweep_manifest(
    plan: SweepPlan, argv: Sequence[str], executor: Executor, status: str, statuses: dict[str, str]
) -> dict:
    """The sweep's manifest.json: command, axes, cell ids and their status, versions."""
    return {
        "hstrain_version": VERSION,
        "command": COMMAND,
        "argv": list(argv),
        "status": status,
        "executor": executor.name,
        "scenario_files": list(dict.fromkeys(cell.scenario_file for cell in plan.cells)),
        "params_files": list(dict.fromkeys(c.params_file for c in plan.cells if c.params_file)),
        "methods": list(plan.methods),
        "seeds": list(plan.seeds),
        "grid": {axis.key: list(axis.values) for axis in plan.grid},
        "sets": list(plan.sets),
        "timeseries": plan.timeseries,
        "files": ["manifest.json", *OUTPUT_FILES, "cells"],
        "cells": [
            {
                "cell_id": cell.cell_id,
                "scenario_file": cell.scenario_file,
                "params_file": cell.params_file,
                "grid": dict(cell.point),
                "seed": cell.seed,
                "status": statuses[cell.cell_id],
            }
            for cell in plan.cells
        ],
        "packages": package_versions(),
    }


def results_frame(plan: SweepPlan, cells: Path, statuses: dict[str, str]) -> pd.DataFrame:
    """One row per finished cell x method, every Table 4 metric a column (read from disk)."""
    rows = []
    for cell in plan.cells:
        if statuses[cell.cell_id] != "ok":
            continue
        table = pd.read_csv(cells / cell.cell_id / "table4.csv").set_index("metric")
        for label in table.columns:
            values = table[label].reindex(list(TABLE4_ROWS))
            rows.append({**cell.keys(), "method": label, **values.to_dict()})
    columns = [*plan.cells[0].keys(), "method", *TABLE4_ROWS]
    return pd.DataFrame(rows, columns=columns)


def write_outputs(plan: SweepPlan, out: Path, statuses: dict[str, str]) -> dict[str, Path]:
    """results.csv, summary.csv and paired.csv of the finished cells."""
    results = results_frame(plan, out / "cells", statuses)
    keys = ["scenario", "scenario_file", "params_file", *plan.grid_keys]
    tables = {
        "results.csv": results,
        "summary.csv": summary_table(results, keys, TABLE4_ROWS),
        "paired.csv": paired_table(results, keys, TABLE4_ROWS, unit="cell_id"),
    }
    files = {}
    for name, frame in tables.items():
        files[name] = out / name
        atomic_write(files[name], lambda p, f=frame: f.to_csv(p, index=False))
    return files


def count_divergent(plan: SweepPlan, cells: Path, statuses: dict[str, str]) -> int:
    """Finished cells in which at least one loop diverged (their metrics are kept)."""
    count = 0
    for cell in plan.cells:
        if statuses[cell.cell_id] == "ok":
            data = json.loads((cells / cell.cell_id / "manifest.json").read_text())
            count += bool(data.get("diverged"))
    return count
