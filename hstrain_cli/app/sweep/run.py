"""Running a sweep (docs/sweeps.md): each missing or failed cell of the plan on an executor,
written whole into ``cells/<id>/`` or not at all, then the tables collected.

A cell runs every method in one batch on one realisation (``compare``: common random numbers,
model.md §12) and is a pure function of its resolved inputs, so every executor (inline, process
pool, Dask) gives the same numbers. Running the same command again skips the finished cells,
recomputes the missing and failed ones, and Ctrl-C leaves only complete cells.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from hstrain_cli.app.sweep.collect import (
    COMMAND,
    OUTPUT_FILES,
    count_divergent,
    sweep_manifest,
    write_outputs,
)
from hstrain_cli.app.sweep.plan import VERSION, CellSpec, SweepPlan, prepare_sweep
from hstrain_cli.atomic import STAGING_MARK, is_staging, staging_dir
from hstrain_cli.errors import HstrainError, RunError
from hstrain_cli.experiment.executor import Executor, Failure, InlineExecutor, make_executor
from hstrain_cli.experiment.metrics import table4
from hstrain_cli.experiment.runs import compare
from hstrain_cli.interrupts import plain_interrupts, sigint_ignored
from hstrain_cli.output.console import COUNT, progress_bar, warn
from hstrain_cli.output.run_dir import claimed, recorded_command, reserved, write_error
from hstrain_cli.output.tables import manifest, package_versions, write_json
from hstrain_cli.scenario import unused_params

__all__ = ["CellOutput", "SweepOutcome", "run_cell", "run_sweep", "sweep"]

CELL_COMMAND = "sweep-cell"


@dataclass(frozen=True)
class CellOutput:
    """What a worker sends back: Table 4, the time series if asked, and the run's flags."""

    table4: pd.DataFrame
    timeseries: pd.DataFrame | None
    labels: list[str]
    diverged: list[str]
    notes: list[str]
    realised: dict
    packages: dict[str, str]


def run_cell(spec: CellSpec) -> CellOutput:
    """Run one cell: every method in one batch on the cell's seed (a pure function)."""
    if spec.version != VERSION:
        raise HstrainError(f"this worker runs hstrain {VERSION}, the sweep {spec.version}")
    result = compare(spec.scenario, spec.methods, seed=spec.seed)
    return CellOutput(
        table4=table4(result),
        timeseries=result.to_frame() if spec.timeseries else None,
        labels=list(result.labels),
        diverged=[lab for lab, d in zip(result.labels, result.diverged) if d],
        notes=list(result.notes),
        realised=result.realised,
        packages=package_versions(),
    )


def cell_manifest(spec: CellSpec, outcome: CellOutput | Failure) -> dict:
    """A cell's manifest.json (no argv: a cell belongs to every sweep that lists its id)."""
    common = {"cell_id": spec.cell_id, "grid": dict(spec.point), "methods": list(spec.methods)}
    if isinstance(outcome, Failure):
        return manifest(
            CELL_COMMAND,
            [],
            spec.scenario,
            spec.seed,
            **common,
            status="failed",
            reason=outcome.reason,
            details=outcome.details,
        )
    return manifest(
        CELL_COMMAND,
        [],
        spec.scenario,
        spec.seed,
        **common,
        status="ok",
        labels=outcome.labels,
        diverged=outcome.diverged,
        notes=outcome.notes,
        realised=outcome.realised,
        packages=outcome.packages,
    )


def write_cell(cells: Path, spec: CellSpec, outcome: CellOutput | Failure) -> None:
    """``cells/<id>/`` written in a staging directory, then renamed into place."""
    tmp = staging_dir(cells, f".{spec.cell_id}.hstrain-")
    try:
        if isinstance(outcome, CellOutput):
            outcome.table4.to_csv(tmp / "table4.csv", index=False)
            if outcome.timeseries is not None:
                outcome.timeseries.to_csv(tmp / "timeseries.csv", index=False)
        write_json(tmp / "manifest.json", cell_manifest(spec, outcome))
        os.unlink(tmp / STAGING_MARK)
        final = cells / spec.cell_id
        if final.exists():
            shutil.rmtree(final)  # a failed cell, or one without the time series asked for
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def cell_status(cells: Path, spec: CellSpec) -> str:
    """``ok`` if the cell is complete on disk (with its time series if asked), ``failed`` if it
    was recorded as failed, else ``missing``."""
    directory = cells / spec.cell_id
    try:
        data = json.loads((directory / "manifest.json").read_text())
    except (OSError, ValueError):
        return "missing"
    status = data.get("status") if isinstance(data, dict) else None
    if status == "failed":
        return "failed"
    needed = ["table4.csv"] + (["timeseries.csv"] if spec.timeseries else [])
    if status == "ok" and all((directory / name).is_file() for name in needed):
        return "ok"
    return "missing"


Progress = Callable[..., None]
"""``on_progress(done, failed=n)``, in cells (a console ``Update``)."""


@dataclass
class SweepOutcome:
    """What a sweep did: the files written and the cell counts."""

    files: dict[str, Path]
    total: int
    reused: int
    ran: int
    failed: dict[str, str] = field(default_factory=dict)
    with_divergence: int = 0
    added: int | None = None
    """Cells added to the sweep already in the directory (None: there was none)."""


def clear_leftovers(out: Path) -> Path:
    """``out/cells`` ready: staging directories of a killed run and the tables of an earlier
    sweep (which this one would not describe) removed."""
    cells = out / "cells"
    cells.mkdir(parents=True, exist_ok=True)
    for child in cells.iterdir():
        if is_staging(child):
            shutil.rmtree(child, ignore_errors=True)
    for name in OUTPUT_FILES:
        (out / name).unlink(missing_ok=True)
    return cells


def run_sweep(
    plan: SweepPlan,
    out: Path,
    executor: Executor,
    *,
    argv: Sequence[str] = (),
    on_progress: Progress | None = None,
) -> SweepOutcome:
    """Run the plan's missing and failed cells on ``executor`` and write the sweep's files.

    A cell that raises is recorded (``status = failed`` and the reason in its manifest) and the
    others go on. Ctrl-C stops the executor, marks the manifest ``interrupted`` and re-raises;
    the cells written so far are complete.
    """
    cells = clear_leftovers(out)
    statuses = {cell.cell_id: cell_status(cells, cell) for cell in plan.cells}
    reused = sum(s == "ok" for s in statuses.values())
    todo = [cell for cell in plan.cells if statuses[cell.cell_id] != "ok"]
    manifest_path = out / "manifest.json"

    def write_manifest(status: str) -> None:
        data = sweep_manifest(plan, argv, executor, status, statuses)
        write_json(manifest_path, data)

    write_manifest("running")
    failed: dict[str, str] = {}
    total = len(plan.cells)
    if on_progress is not None:
        on_progress(reused, failed=0)
    try:
        with plain_interrupts():
            run_cells(cells, todo, executor, statuses, failed, reused, on_progress)
            if on_progress is not None:
                on_progress(total, failed=len(failed), description="sweep: writing the tables")
            files = write_outputs(plan, out, statuses)
    except KeyboardInterrupt:
        with sigint_ignored():  # a second Ctrl-C does not cut the record short
            write_manifest("interrupted")
        raise
    except RunError:  # the executor lost its workers (a Dask scheduler gone)
        write_manifest("failed")
        raise
    write_manifest("complete" if not failed else "incomplete")
    files["manifest.json"] = manifest_path
    return SweepOutcome(
        files=files,
        total=total,
        reused=reused,
        ran=len(todo) - len(failed),
        failed=failed,
        with_divergence=count_divergent(plan, cells, statuses),
    )


def run_cells(
    cells: Path,
    todo: Sequence[CellSpec],
    executor: Executor,
    statuses: dict[str, str],
    failed: dict[str, str],
    reused: int,
    on_progress: Progress | None,
) -> None:
    """Run ``todo`` on ``executor``, writing each cell as it finishes; ``statuses`` and
    ``failed`` (cell id -> reason) are filled in as they come."""
    with contextlib.closing(executor.as_completed(run_cell, todo, capture=True)) as outcomes:
        for n, (index, outcome) in enumerate(outcomes, start=1):
            cell = todo[index]
            write_cell(cells, cell, outcome)
            statuses[cell.cell_id] = "failed" if isinstance(outcome, Failure) else "ok"
            if isinstance(outcome, Failure):
                failed[cell.cell_id] = outcome.reason
            if on_progress is not None:
                on_progress(reused + n, failed=len(failed))


def sweep(
    out: Path,
    scenarios: Sequence[Path],
    *,
    params: Sequence[Path] = (),
    methods: str = "all",
    seeds: str,
    grid: Sequence[str] = (),
    sets: Sequence[str] = (),
    timeseries: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    quiet: bool = False,
    argv: Sequence[str] = (),
) -> SweepOutcome:
    """``hstrain sweep``: check, then run every cell on the executor asked for.

    Into a directory holding a sweep, the same sweep resumes and one with more cells extends it
    (``SweepOutcome.added``); one that leaves some of its cells out (other seeds, grid, methods
    or scenarios) would rewrite its tables, and is refused without ``force``.
    """
    plan = prepare_sweep(
        out, scenarios, params, methods, seeds=seeds, grid=grid, timeseries=timeseries, sets=sets
    )
    for variant in {cell.scenario.params_origins: cell.scenario for cell in plan.cells}.values():
        lines = unused_params(variant, plan.methods)
        if len(lines) == len(variant.params_origins):  # one file of a set is enough to use it
            for line in lines:
                warn(line)
    again = Path(out).is_dir() and recorded_command(Path(out)) == COMMAND
    added = check_extends(Path(out), plan, force) if again else None
    bar = progress_bar(
        quiet, "sweep", len(plan.cells), counts=COUNT, detail="cells, {task.fields[failed]} failed"
    )
    with (
        claimed(out, COMMAND, force=force, resume=again) as target,
        reserved(target) as release,
        sweep_executor(workers, scheduler, len(plan.cells)) as executor,
        bar as on_progress,
    ):
        try:
            outcome = run_sweep(plan, out, executor, argv=argv, on_progress=on_progress)
        except OSError as exc:
            release()  # room to record the failure on a full disk
            raise write_error(out, exc, mark_failed(plan, out, argv, executor), RunError) from None
    return dataclasses.replace(outcome, added=added)


POOL_MIN_CELLS = 32
"""Fewest cells for which the default (no ``--workers``) starts a pool: each spawned worker
imports hstrain and loads the kernels (seconds), which a small sweep never wins back; measured
on a 2-core box, 16 cells ran faster inline and 32 faster on two processes (docs/performance.md)."""


def sweep_executor(workers: int | None, scheduler: str | None, cells: int) -> Executor:
    """The executor of a sweep of ``cells`` cells: what ``--workers``/``--scheduler`` ask for;
    without either, a pool of one process per core from POOL_MIN_CELLS cells, else inline."""
    if workers is None and scheduler is None and cells < POOL_MIN_CELLS:
        return InlineExecutor()
    return make_executor(workers, scheduler)


def check_extends(out: Path, plan: SweepPlan, force: bool) -> int:
    """How many cells this sweep adds to the one in ``out``; refused without ``force`` if it
    leaves some of that sweep's cells out (its tables would no longer describe them)."""
    data = json.loads((out / "manifest.json").read_text())
    before = {cell.get("cell_id") for cell in data.get("cells", []) if isinstance(cell, dict)}
    now = {cell.cell_id for cell in plan.cells}
    dropped = before - now
    if dropped and not force:
        raise HstrainError(
            f"--out {out}: holds another sweep ({len(dropped)} of its {len(before)} cells are "
            "not in this one: other seeds, grid, scenarios or methods); add --force to replace "
            "its tables (its finished cells are reused), or choose another --out"
        )
    return len(now - before)


def mark_failed(plan: SweepPlan, out: Path, argv: Sequence[str], executor: Executor) -> str:
    """Mark the sweep's manifest failed after a failed write; what the one-line error adds."""
    cells = out / "cells"
    statuses = {cell.cell_id: cell_status(cells, cell) for cell in plan.cells}
    done = sum(status == "ok" for status in statuses.values())
    with contextlib.suppress(OSError):
        write_json(out / "manifest.json", sweep_manifest(plan, argv, executor, "failed", statuses))
    return f"{done} finished cells are kept; free space and run the same command again"
