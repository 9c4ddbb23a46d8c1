"""``hstrain report``: report.md and a self-contained report.html of run directories (model.md §12).

A report covers one run directory (one holding ``manifest.json``) or every run directory directly
inside a folder; a sweep directory (docs/sweeps.md) among them adds its summary and paired tables
and its figures (means with 95 % CI bars against each grid axis, the spread over seeds). It draws
the paper's Figures 3-5 equivalents, tuning convergence, the delay predictor and the RBF
resistance estimate -- each only when some run has the data -- and lists Table 4 (with the
paper's values beside a multi-mode run's), the extra metrics of model.md §10 and Table 3 (beside
the paper's). Numbers are printed with ``%.4g`` so they parse back.

This module assembles the document and writes it; runs are read by `runs_io`, tables built by
`report_tables`, figures chosen by `report_figures` and blocks rendered by `report_document`.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from hstrain_cli.atomic import atomic_write, staging_dir
from hstrain_cli.control.registry import proposed_method
from hstrain_cli.errors import HstrainError
from hstrain_cli.output.console import warn
from hstrain_cli.output.report_document import (
    Block,
    Heading,
    Image,
    Paragraph,
    contents,
    plain,
    to_html,
    to_markdown,
)
from hstrain_cli.output.report_figures import FigureJob, figure_jobs, sweep_jobs
from hstrain_cli.output.report_tables import (
    runs_table,
    sweep_blocks,
    table4_beside_paper,
    table4_blocks,
    tune_blocks,
)
from hstrain_cli.output.run_dir import (
    FIGURES_RECORD,
    REPORT_TITLE,
    foreign_report_files,
    locked,
    own_figures,
    sha256_of,
)
from hstrain_cli.output.runs_io import Run, Sweep, first_line, reported_runs, run_directories

__all__ = ["report_blocks", "report_in", "write_report"]


def report_title(path: Path) -> str:
    """The report's title, naming the reported directory."""
    return f"{REPORT_TITLE} — {path.name or path}"


def report_blocks(
    path: Path,
    runs: Sequence[Run],
    jobs: Sequence[FigureJob],
    sweeps: Sequence[Sweep] = (),
    sweep_figures: Sequence[FigureJob] = (),
) -> list[Block]:
    """The whole report as blocks: a table of contents, Table 4 beside the paper, the runs and
    their figures, the sweeps, each run's Table 4 and the tunes; ``jobs`` and ``sweep_figures``
    are the figures drawn under ``figures/`` (of the runs and of the sweeps)."""
    manifests = [item.manifest for item in (*runs, *sweeps)]
    versions = sorted({str(m.get("hstrain_version", "?")) for m in manifests})
    intro = Paragraph(
        f"{len(runs)} run(s) and {len(sweeps)} sweep(s) under `{path}`, hstrain "
        f"{', '.join(versions)}. Reproduces Kong & Zhang, Symmetry 2020, 12, 205, section "
        "6. Our numbers are printed with four significant digits (printf `%.4g`), the "
        "paper's with up to six (`%g`: as printed there, less trailing zeros); — marks a "
        "value not available. Time axes tick at whole minutes, as the Rerun viewer's +1m, +2m."
    )
    body = table4_beside_paper(runs, sweeps)
    if runs:
        body += [Heading(2, "Runs"), runs_table(runs), Heading(2, "Figures")]
        if not jobs:
            body.append(Paragraph("No run holds data for a figure."))
        body += figure_blocks(jobs)
    if sweeps:
        body += [Heading(2, "Sweeps: statistics over seeds")]
        for sweep in sweeps:
            body += sweep_blocks(sweep, proposed_method().name)
            body += figure_blocks([job for job in sweep_figures if job.sweep == sweep.name], 4)
    body += run_tables(runs)
    return [Heading(1, report_title(path)), intro, contents(body), *body]


def figure_blocks(jobs: Sequence[FigureJob], level: int = 3) -> list[Block]:
    """A heading (of ``level``) and the image of each figure job."""
    blocks: list[Block] = []
    for job in jobs:
        blocks += [
            Heading(level, job.heading),
            Image(f"figures/{job.file}", plain(job.heading), job.caption),
        ]
    return blocks


def run_tables(runs: Sequence[Run]) -> list[Block]:
    """Table 4 of each run with one, then each tune's Table 3 and parameters."""
    blocks: list[Block] = []
    tables = [block for run in runs if run.table4 is not None for block in table4_blocks(run)]
    if tables:
        blocks += [Heading(2, "Table 4 and extra metrics of each run"), *tables]
    tuning = [block for run in runs if run.command == "tune" for block in tune_blocks(run)]
    if tuning:
        blocks += [Heading(2, "Table 3 and tuning"), *tuning]
    return blocks


def check_replaceable(path: Path) -> None:
    """Refuse to replace a report.md, report.html or figures/ in ``path`` that an earlier
    ``hstrain report`` did not write (hstrain never deletes a file it did not write)."""
    foreign = foreign_report_files(path)
    if foreign:
        raise HstrainError(
            f"report: {path / foreign[0]} was not written by hstrain report (or was changed "
            "since); move it away"
        )


def install(staging: Path, path: Path) -> tuple[Path, Path]:
    """Move the staged figures, report.md and report.html into ``path``, each file in one
    step; the earlier report's figures that this one does not draw go, and nothing else."""
    figures_dir = path / "figures"
    new = {p.name: sha256_of(p) for p in (staging / "figures").glob("*.png")}
    figures_dir.mkdir(exist_ok=True)
    for old in own_figures(path):
        if old.name not in new:
            old.unlink()
    for name in new:
        os.replace(staging / "figures" / name, figures_dir / name)
    record = json.dumps({"files": new}, indent=2) + "\n"
    atomic_write(figures_dir / FIGURES_RECORD, lambda part: part.write_text(record))
    outputs = (path / "report.md", path / "report.html")
    for output in outputs:
        os.replace(staging / output.name, output)
    return outputs


def write_report(path: Path) -> tuple[Path, Path]:
    """``hstrain report``: lock ``path`` (as the other commands lock theirs) and write the
    report there (:func:`report_in`)."""
    path = Path(path)
    run_directories(path)  # a missing path or one without runs: that error first
    with locked(path, "report"):
        return report_in(path)


def report_in(path: Path) -> tuple[Path, Path]:
    """Write ``report.md``, a self-contained ``report.html`` and ``figures/*.png`` into ``path``.

    Parameters
    ----------
    path : Path
        A run directory (one holding ``manifest.json``) or a directory whose direct
        subdirectories include run directories.

    Returns
    -------
    tuple of Path
        ``path / "report.md"`` and ``path / "report.html"``.

    Raises
    ------
    HstrainError
        If ``path`` does not exist, is not a directory, holds no run, a run file cannot be read
        or the report cannot be written. Everything is staged in a temporary directory inside
        ``path`` first, so a failure leaves any previous report as it was.

    Notes
    -----
    Figures are drawn only when some run has their data (model.md §12; paper Figures 3-5).
    """
    path = Path(path)
    runs, sweeps, skipped = reported_runs(path)
    for item in skipped:
        warn(f"report: skipped {item.directory}: {item.reason}")
    check_replaceable(path)
    jobs, sweep_figures = figure_jobs(runs), list(sweep_jobs(sweeps))
    try:
        staging = staging_dir(path, ".report-hstrain-")
    except OSError as error:
        raise HstrainError(f"report: cannot write in {path} ({first_line(error)})") from None
    try:
        (staging / "figures").mkdir()
        for job in (*jobs, *sweep_figures):
            job.draw(staging / "figures" / job.file)
        blocks = report_blocks(path, runs, jobs, sweeps, sweep_figures)
        (staging / "report.md").write_text(to_markdown(blocks), encoding="utf-8")
        page = to_html(blocks, staging, report_title(path))
        (staging / "report.html").write_text(page, encoding="utf-8")
        return install(staging, path)
    except OSError as error:
        raise HstrainError(f"report: cannot write in {path} ({first_line(error)})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
