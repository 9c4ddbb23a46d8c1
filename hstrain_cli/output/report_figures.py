"""Which of the report's figures a set of runs has data for: file names, captions, how to draw."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from hstrain_cli.control.registry import proposed_method
from hstrain_cli.experiment.runs import NO_COMPENSATION
from hstrain_cli.output import figures
from hstrain_cli.output.report_document import plain
from hstrain_cli.output.report_tables import METRIC_NAMES, format_number
from hstrain_cli.output.runs_io import (
    PRINTED,
    Run,
    Sweep,
    parameter_files,
    parameters_label,
    parameters_name,
    run_label,
)

__all__ = ["SWEEP_METRICS", "FigureJob", "compensation_groups", "figure_jobs", "sweep_jobs"]

OURS = proposed_method().name
SWEEP_METRICS = (
    "mean_speed_error_kmh",
    "max_speed_error_kmh",
    "rms_speed_error_kmh",
    "mean_position_error_km",
    "control_total_variation_nkn",
    "traction_energy_kwh",
)
"""The metrics a sweep's figures draw (all of Table 4 is in its tables)."""
PARAMETERS_AXIS = "parameters"
OURS_UNCOMPENSATED = OURS + NO_COMPENSATION
SINGLE_OURS = ((OURS,), (OURS_UNCOMPENSATED,))


def safe_name(text: str) -> str:
    """``text`` reduced to a file-name-safe stem."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "run"


def loop_runs(runs: Sequence[Run]) -> list[Run]:
    """The runs with a non-empty time series (simulate and compare)."""
    return [run for run in runs if run.timeseries is not None and len(run.timeseries)]


def compensation_key(run: Run) -> tuple[str, float, str]:
    """Figure 3 pairs runs of one parameter set, characteristic period and reference kind."""
    return run.params_file, run.period_ms, run.reference_kind


def compensation_groups(runs: Sequence[Run]) -> dict[str, list[tuple[str, pd.DataFrame]]]:
    """Figure 3 columns per parameter set: params file -> [(title, rows of both loops)].

    A run holding both labels gives its own column; otherwise a simulate run of ``impso-nftsm``
    with compensation on is paired with one with it off at the same parameter set (manifest
    ``params_file``), period and reference kind -- runs of different parameter sets are never
    paired. The first (by directory name) of each kind of source is used. Parameter sets come
    printed (``""``) first, then by params file; columns in increasing period.
    """
    groups: dict[tuple[str, float, str], pd.DataFrame] = {}
    on: dict[tuple[str, float, str], pd.DataFrame] = {}
    off: dict[tuple[str, float, str], pd.DataFrame] = {}
    for run in loop_runs(runs):
        key = compensation_key(run)
        if {OURS, OURS_UNCOMPENSATED} <= set(run.labels):
            both = run.timeseries["method"].isin([OURS, OURS_UNCOMPENSATED])
            groups.setdefault(key, run.timeseries[both])
        elif run.command == "simulate" and run.compensation and OURS in run.labels:
            on.setdefault(key, run.loop(OURS))
        elif run.command == "simulate" and not run.compensation and run.labels in SINGLE_OURS:
            off.setdefault(key, run.timeseries.assign(method=OURS_UNCOMPENSATED))
    for key in on.keys() & off.keys():
        groups.setdefault(key, pd.concat([on[key], off[key]], ignore_index=True))
    by_parameters: dict[str, list[tuple[str, pd.DataFrame]]] = {}
    for params_file, period, kind in sorted(groups):
        by_parameters.setdefault(params_file, []).append(
            (f"T_c = {period:g} ms ({kind} reference)", groups[(params_file, period, kind)])
        )
    return by_parameters


def tracking_runs(runs: Sequence[Run], kind: str) -> list[Run]:
    """Runs to draw for a reference kind: its compare runs, else its simulate runs."""
    of_kind = [run for run in loop_runs(runs) if run.reference_kind == kind]
    return [run for run in of_kind if run.command == "compare"] or of_kind


def multimode_first(runs: Sequence[Run]) -> list[Run]:
    """``runs`` with the multi-mode ones first (they cover the whole speed range)."""
    return sorted(runs, key=lambda run: run.reference_kind != "multi-mode")


def loop_with(
    runs: Sequence[Run], columns: Sequence[str], labels: Sequence[str] | None = None
) -> tuple[Run, str] | None:
    """The first (run, label) whose loop has data in every one of ``columns``.

    ``labels`` restricts the loops considered; by default every loop, ``impso-nftsm`` first.
    """
    for run in multimode_first(loop_runs(runs)):
        candidates = labels or sorted(run.labels, key=lambda label: label != OURS)
        for label in candidates:
            rows = run.loop(label)
            if len(rows) and all(rows[column].notna().any() for column in columns):
                return run, label
    return None


def convergence_histories(runs: Sequence[Run]) -> dict[str, pd.DataFrame]:
    """``history.csv`` of each tune run, labelled by optimiser (and run, if ambiguous)."""
    tuned = [run for run in runs if run.history is not None and len(run.history)]
    optimizers = [run.optimizer.upper() for run in tuned]
    return {
        (name if optimizers.count(name) == 1 else f"{name} ({run.name})"): run.history
        for name, run in zip(optimizers, tuned, strict=True)
    }


@dataclass(frozen=True)
class FigureJob:
    """A figure to draw: where, how (a callable taking the output path), its caption and the
    sweep it shows (``""``: runs)."""

    heading: str
    file: str
    draw: Callable[[Path], Path]
    caption: str
    sweep: str = ""


def distinct_stems(stems: Sequence[str]) -> list[str]:
    """``stems`` with ``-2``, ``-3``, ... added to repeats, so no two figure files share a name."""
    used: set[str] = set()
    distinct = []
    for stem in stems:
        name, count = stem, 1
        while name in used:
            count += 1
            name = f"{stem}-{count}"
        used.add(name)
        distinct.append(name)
    return distinct


def parameters_stem(params_file: str) -> str:
    """A parameter set in a file name: ``printed``, or its files' stems joined."""
    stems = [Path(f).stem for f in parameter_files(params_file)]
    return safe_name("+".join(stems) or PRINTED)


def compensation_jobs(runs: Sequence[Run]) -> Iterator[FigureJob]:
    """Figure 3 equivalent per parameter set with compensated and uncompensated loops."""
    groups = compensation_groups(runs)
    stems = distinct_stems([parameters_stem(params_file) for params_file in groups])
    for (params_file, columns), stem in zip(groups.items(), stems, strict=True):
        label = parameters_label(params_file)
        title = f"Delay compensation of impso-nftsm — {label}"
        source = f" (manifest `params_file` = `{params_file}`)" if params_file else ""
        yield FigureJob(
            f"Figure 3 equivalent: delay compensation — {label}",
            f"figure3_compensation_{stem}.png",
            lambda path, columns=columns, title=title: figures.compensation_figure(
                columns, title, path
            ),
            f"{OURS} with and without delay compensation, {label}{source}: speed against the "
            "dashed reference (top) and speed error v_d − v (bottom), one column per "
            "characteristic period (paper Figure 3a: 64 ms, 3b: 128 ms). Only runs with the same "
            "parameter set are paired.",
        )


def sine_jobs(runs: Sequence[Run]) -> Iterator[FigureJob]:
    """Figure 4 equivalent for each sine run drawn."""
    for run in tracking_runs(runs, "sine"):
        title = plain(f"Sine tracking, all methods — {run_label(run)}")
        yield FigureJob(
            f"Figure 4 equivalent — {run_label(run)}",
            f"figure4_sine_{safe_name(run.name)}.png",
            lambda path, run=run, title=title: figures.sine_figure(run.timeseries, title, path),
            f"Speed tracking under a sine wave (paper Figure 4), "
            f"{run_label(run, with_scenario=True)}; reference dashed.",
        )


def multimode_jobs(runs: Sequence[Run]) -> Iterator[FigureJob]:
    """Figure 5 a-c equivalent for each multi-mode run drawn."""
    for run in tracking_runs(runs, "multi-mode"):
        title = plain(f"Multiple operating modes, all methods — {run_label(run)}")
        yield FigureJob(
            f"Figure 5 equivalent — {run_label(run)}",
            f"figure5_multimode_{safe_name(run.name)}.png",
            lambda path, run=run, title=title: figures.multimode_figure(
                run.timeseries, title, path
            ),
            f"(a) speed and speed error, (b) position error x_d − x, (c) per method the force at "
            f"the actuator u_a with the computed command u faint behind it, under multiple "
            f"operating modes (paper Figure 5a–c; 5b there shows position itself, 5c the four "
            f"commands in one panel), {run_label(run, with_scenario=True)}.",
        )


def convergence_jobs(runs: Sequence[Run]) -> Iterator[FigureJob]:
    """Tuning convergence, if some tune run has a history."""
    histories = convergence_histories(runs)
    if histories:
        yield FigureJob(
            "Tuning convergence",
            "tuning_convergence.png",
            lambda path: figures.convergence_figure(histories, path),
            "Best fitness (Eq. 35) per iteration of each tuning run, by optimiser "
            "(no figure in the paper).",
        )


def prediction_error_ms(rows: pd.DataFrame) -> float:
    """Mean |τ_ca − τ̂_ca| over the samples that have both, ms."""
    return float((rows["tau_ca_ms"] - rows["tau_ca_pred_ms"]).abs().mean())


def delay_jobs(runs: Sequence[Run]) -> Iterator[FigureJob]:
    """Delay predictor, from the first loop with predictions."""
    found = loop_with(runs, ["tau_ca_ms", "tau_ca_pred_ms"])
    if found:
        run, label = found
        title = plain(f"Forward-delay prediction — {run_label(run)}, {label}")
        yield FigureJob(
            "Forward-delay predictor",
            f"delay_predictor_{safe_name(run.name)}.png",
            lambda path: figures.delay_figure(run.loop(label), title, path),
            f"Realised forward delay τ_ca and the AR-LMS prediction τ̂_ca (model.md §5), "
            f"{run_label(run, with_scenario=True)}, loop `{label}`; mean absolute prediction error "
            f"{format_number(prediction_error_ms(run.loop(label)))} ms (no figure in the paper).",
        )


def resistance_jobs(runs: Sequence[Run]) -> Iterator[FigureJob]:
    """RBF estimate against the true resistance, from the first impso-nftsm loop with both."""
    found = loop_with(runs, ["f_true_nkn", "f_hat_nkn"], labels=[OURS])
    if found:
        run, label = found
        title = plain(f"RBF resistance estimate — {run_label(run)}, {label}")
        yield FigureJob(
            "RBF network resistance estimate",
            f"rbf_resistance_{safe_name(run.name)}.png",
            lambda path: figures.resistance_figure(run.loop(label), title, path),
            f"Resistance estimated online by the RBF network and the true total running "
            f"resistance f + f_l (model.md §6), {run_label(run, with_scenario=True)}, "
            f"loop `{label}` "
            "(no figure in the paper).",
        )


FIGURE_SOURCES = (
    compensation_jobs,
    sine_jobs,
    multimode_jobs,
    convergence_jobs,
    delay_jobs,
    resistance_jobs,
)


def figure_jobs(runs: Sequence[Run]) -> list[FigureJob]:
    """Every figure the runs have data for, in report order."""
    return [job for source in FIGURE_SOURCES for job in source(runs)]


# --- sweeps ---------------------------------------------------------------------------------------


def with_axes(sweep: Sweep, frame: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """``frame`` with a ``parameters`` column (scenario and parameter set) and the axes that
    vary: grid keys with more than one value, and ``parameters`` if it varies (or nothing
    else does)."""
    parameters = frame["scenario"].astype(str) + " / " + frame["params_file"].map(parameters_name)
    frame = frame.assign(**{PARAMETERS_AXIS: parameters})
    axes = [key for key in sweep.grid_keys if frame[key].nunique() > 1]
    if frame[PARAMETERS_AXIS].nunique() > 1 or not axes:
        axes.insert(0, PARAMETERS_AXIS)
    return frame, axes


def joined(frame: pd.DataFrame, columns: Sequence[str], named: bool = True) -> pd.Series:
    """The values of ``columns`` joined with ``, `` per row; ``named``: a grid key's value as
    ``last_key_part=value``."""
    parts = [
        frame[c].astype(str)
        if c in ("method", PARAMETERS_AXIS) or not named
        else f"{c.rsplit('.', 1)[-1]}=" + frame[c].astype(str)
        for c in columns
    ]
    text = parts[0]
    for part in parts[1:]:
        text = text + ", " + part
    return text


def sweep_jobs(sweeps: Sequence[Sweep]) -> Iterator[FigureJob]:
    """Per sweep: the metrics' means with 95 % CI bars against each varying axis, and the
    spread over seeds (box and strip plots) in every group of cells."""
    for sweep in sweeps:
        summary, axes = with_axes(sweep, sweep.summary)
        metrics = [m for m in SWEEP_METRICS if m in set(summary["metric"])]
        stem = safe_name(sweep.name)
        for axis in axes:
            others = [a for a in axes if a != axis]
            frame = summary.assign(series=joined(summary, ["method", *others]))
            title = f"Mean and 95 % CI over seeds against {axis} — sweep {sweep.name}"
            yield FigureJob(
                f"Sweep `{sweep.name}`: metrics against `{axis}`",
                f"sweep_{stem}_ci_{safe_name(axis)}.png",
                lambda path, f=frame, a=axis, t=title, m=metrics: figures.ci_figure(
                    f, a, "series", m, t, path, METRIC_NAMES
                ),
                f"Mean of each metric over the seeds with its 95 % Student-t interval "
                f"(`summary.csv` of `{sweep.name}`), per method"
                + (f" and {', '.join(others)}" if others else "")
                + f", against `{axis}`.",
                sweep.name,
            )
        results, axes = with_axes(sweep, sweep.results)
        group = " / ".join(axes)
        results = results.assign(**{group: joined(results, axes, named=False)})
        yield FigureJob(
            f"Sweep `{sweep.name}`: spread over seeds",
            f"sweep_{stem}_spread.png",
            lambda path, r=results, g=group, m=metrics, t=f"Spread over seeds — {sweep.name}": (
                figures.spread_figure(r, g, m, t, path, METRIC_NAMES)
            ),
            f"Every seed's value (dots) and its box plot (quartiles, whiskers 1.5 IQR) per method "
            f"in each group of cells ({', '.join(axes)}) of `{sweep.name}` (`results.csv`).",
            sweep.name,
        )
