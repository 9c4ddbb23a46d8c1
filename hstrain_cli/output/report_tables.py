"""The report's tables (runs, Table 4 and extra metrics, Table 3) and how numbers are printed."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd

from hstrain_cli.output.paper_values import (
    PAPER_METHOD_NAMES,
    PAPER_TABLE4_METRICS,
    paper_table3,
    paper_table4,
)
from hstrain_cli.output.report_document import Block, CodeBlock, Heading, Paragraph, Table
from hstrain_cli.output.runs_io import Run, Sweep, parameters_name, run_label

__all__ = [
    "METRIC_NAMES",
    "format_number",
    "group_label",
    "runs_table",
    "sweep_blocks",
    "sweep_groups",
    "table4_beside_paper",
    "table4_blocks",
    "tune_blocks",
]

NUMBER_FORMAT = "%.4g"
PAPER_FORMAT = "%g"
MISSING = "—"
METRIC_NAMES: dict[str, str] = {
    "max_speed_error_kmh": "Maximum speed tracking error (km/h)",
    "min_speed_error_kmh": "Minimum speed tracking error (km/h)",
    "mean_speed_error_kmh": "Mean speed tracking error (km/h)",
    "max_position_error_km": "Maximum position tracking error (km)",
    "min_position_error_km": "Minimum position tracking error (km)",
    "mean_position_error_km": "Mean position tracking error (km)",
    "rms_speed_error_kmh": "RMS speed tracking error (km/h)",
    "control_total_variation_nkn": "Control total variation Σ|Δu| (N/kN)",
    "traction_energy_kwh": "Traction energy at the wheel (kWh)",
    "diverged": "Diverged (1 = yes)",
    "commands_delivered": "Share of commands the actuator applied (0 = none arrived)",
    "max_position_error_m": "Maximum position tracking error (m)",
    "min_position_error_m": "Minimum position tracking error (m)",
    "mean_position_error_m": "Mean position tracking error (m)",
}
"""The quantity and unit of each metric (model.md §10), as tables and figure axes name it."""
M_PER_KM = 1000.0
IN_METRES = {f"{k}_position_error_km": f"{k}_position_error_m" for k in ("max", "min", "mean")}
"""The paper's position rows (km) and the rows in m printed beside them."""
SHARES = ("diverged", "commands_delivered")
"""Metrics that are shares, between 0 and 1 (every Table 4 metric is at least 0)."""


def format_number(value: float) -> str:
    """A number as printed in the report: ``%.4g`` (four significant digits)."""
    return NUMBER_FORMAT % float(value)


def cell(value: float | None) -> str:
    """A table cell: ``%.4g`` for a number, the missing mark for NaN/None."""
    return MISSING if value is None or pd.isna(value) else format_number(value)


def paper_cell(value: float) -> str:
    """A paper value as printed there (``%g``: up to six significant digits)."""
    return MISSING if pd.isna(value) else PAPER_FORMAT % float(value)


def horizon_cut(run: Run) -> float | None:
    """The ``simulation.duration_s`` that cut the run short of its reference, or None."""
    return run.scenario.get("simulation", {}).get("duration_s")


def paper_columns(run: Run) -> dict[str, str]:
    """Run label -> paper column name, for the labels the paper reports; only for runs
    comparable to the paper's (its multi-mode reference over the whole horizon)."""
    if run.reference_kind != "multi-mode" or horizon_cut(run) is not None:
        return {}
    return {
        label: PAPER_METHOD_NAMES[label]
        for label in run.table4.columns
        if label in PAPER_METHOD_NAMES
    }


def paper_note(run: Run, beside: dict[str, str]) -> str:
    """Which paper columns are shown, or why none are."""
    if beside:
        names = ", ".join(f"`{label}` = {name}" for label, name in beside.items())
        return f"Columns marked (paper) are the paper's Table 4 (multi-mode reference): {names}."
    if run.reference_kind == "multi-mode" and horizon_cut(run) is not None:
        return (
            f"This run stops at {horizon_cut(run):g} s, before its reference ends; the paper's "
            "values (whole multi-mode run) are not comparable and are not shown."
        )
    return "The paper's values apply to its multi-mode reference only and are not shown."


def with_metres(metrics: Sequence[str]) -> list[tuple[str, str, float]]:
    """(row name, metric read, scale) per row: each position row in km followed by its value in
    m (model.md §10 reports km, as the paper does; errors of centimetres read better in m)."""
    rows = []
    for metric in metrics:
        rows.append((metric, metric, 1.0))
        if metric in IN_METRES:
            rows.append((IN_METRES[metric], metric, M_PER_KM))
    return rows


def table4_rows(run: Run, metrics: Sequence[str], with_paper: bool) -> Table:
    """Our metrics, one column per label, each followed by the paper's value where it has one;
    position errors in km and beneath them in m."""
    paper = paper_table4()
    beside = paper_columns(run) if with_paper else {}
    header = ["metric", "quantity"]
    for label in run.table4.columns:
        header += [label, f"{label} (paper)"] if label in beside else [label]
    rows = []
    for name, metric, scale in with_metres(metrics):
        row = [name, METRIC_NAMES.get(name, name)]
        for label in run.table4.columns:
            row.append(cell(scale * run.table4.at[metric, label]))
            if label in beside:
                row.append(paper_cell(scale * paper.at[metric, label]))
        rows.append(tuple(row))
    return Table(tuple(header), tuple(rows))


def comparable(scenario: dict, grid: dict) -> bool:
    """Whether a sweep group is run as the paper's Table 4: the multi-mode reference over the
    whole horizon (neither the scenario nor the grid cuts it)."""
    cut = scenario.get("simulation", {}).get("duration_s") is not None
    kind = (scenario.get("reference") or {}).get("kind")
    return kind == "multi-mode" and not cut and "simulation.duration_s" not in grid


def paper_groups(sweep: Sweep) -> list[tuple[tuple, pd.DataFrame]]:
    """The summary rows of each group of ``sweep`` comparable to the paper's Table 4."""
    groups = []
    for key, rows in sweep_groups(sweep, sweep.summary):
        values = dict(zip(sweep.group_keys, key, strict=True))
        grid = {k: values[k] for k in sweep.grid_keys}
        scenario = sweep.scenarios.get(str(values["scenario"]), {})
        if comparable(scenario, grid) and set(rows["method"]) & set(PAPER_METHOD_NAMES):
            groups.append((key, rows))
    return groups


def sweep_table4(rows: pd.DataFrame) -> Table:
    """Table 4 over seeds: per method the mean [95 % CI] and the paper's value, position errors
    in km and in m."""
    paper = paper_table4()
    methods = [m for m in dict.fromkeys(rows["method"]) if m in PAPER_METHOD_NAMES]
    by = rows.set_index(["metric", "method"])
    n = int(rows["n"].max())
    header = ["metric", "quantity"]
    for method in methods:
        header += [f"{method} (n = {n})", f"{method} (paper)"]
    body = []
    for name, metric, scale in with_metres(PAPER_TABLE4_METRICS):
        row = [name, METRIC_NAMES.get(name, name)]
        for method in methods:
            r = by.loc[(metric, method)]
            values = [scale * r[c] for c in ("mean", "ci_low", "ci_high")]
            row += [interval(*values, bounds(metric)), paper_cell(scale * paper.at[metric, method])]
        body.append(tuple(row))
    return Table(tuple(header), tuple(body))


def single_seed_table4(runs: Sequence[Run]) -> list[Block]:
    """Table 4 of each one-seed run comparable to the paper's, beside the paper's values."""
    blocks: list[Block] = []
    for run in runs:
        if run.table4 is not None and paper_columns(run):
            name = run_label(run, with_scenario=True)
            blocks += [
                Heading(3, f"Table 4, one seed — {name}"),
                table4_rows(run, list(PAPER_TABLE4_METRICS), with_paper=True),
            ]
    return blocks


def table4_beside_paper(runs: Sequence[Run], sweeps: Sequence[Sweep]) -> list[Block]:
    """The paper's Table 4 beside ours: over the seeds of every sweep group run as the paper's
    (mean and 95 % interval), else from the one-seed multi-mode runs; empty when neither is."""
    tables: list[Block] = []
    for sweep in sweeps:
        for key, rows in paper_groups(sweep):
            tables += [
                Heading(3, f"Table 4 over seeds — sweep `{sweep.name}`, {group_label(sweep, key)}"),
                sweep_table4(rows),
            ]
    source = "mean [95 % Student-t interval] over the n seeds of a sweep"
    if not tables:
        tables = single_seed_table4(runs)
        source = "one seed (run `hstrain reproduce` for sweeps over seeds with intervals)"
    if not tables:
        return []
    note = Paragraph(
        f"Ours: {source}; (paper): Kong & Zhang's Table 4, as printed (multi-mode reference). "
        "Position errors in km as the paper gives them, and beneath each in m. The minima carry "
        "little information (model.md §10)."
    )
    return [Heading(2, "Table 4 beside the paper"), note, *tables]


def table4_blocks(run: Run) -> list[Block]:
    """Table 4 and the extra metrics of one run."""
    paper_metrics = [metric for metric in run.table4.index if metric in PAPER_TABLE4_METRICS]
    extra_metrics = [metric for metric in run.table4.index if metric not in PAPER_TABLE4_METRICS]
    note = paper_note(run, paper_columns(run))
    name = run_label(run, with_scenario=True)
    blocks: list[Block] = [Heading(3, f"Table 4 — {name}"), Paragraph(note)]
    if paper_metrics:
        blocks.append(table4_rows(run, paper_metrics, with_paper=True))
    if extra_metrics:
        blocks += [
            Heading(4, f"Extra metrics — {name}"),
            table4_rows(run, extra_metrics, with_paper=False),
        ]
    return blocks


def table3_table(run: Run) -> Table:
    """Our Table 3 beside the paper's, joined on the number of neurons."""
    ours = run.table3[["neurons", "approximation_error", "train_time_s"]]
    joined = ours.merge(paper_table3(), on="neurons", how="outer", suffixes=("", "_paper"))
    header = (
        "neurons",
        "approximation error",
        "approximation error (paper)",
        "training time (s)",
        "training time (s) (paper)",
    )
    rows = tuple(
        (
            str(int(row.neurons)),
            cell(row.approximation_error),
            paper_cell(row.approximation_error_paper),
            cell(row.train_time_s),
            paper_cell(row.train_time_s_paper),
        )
        for row in joined.sort_values("neurons").itertuples(index=False)
    )
    return Table(header, rows)


def tuning_summary(run: Run) -> str:
    """One sentence: optimiser, iterations run and the final best fitness."""
    text = f"Optimiser `{run.optimizer}`."
    if run.history is not None and len(run.history):
        last = run.history.iloc[-1]
        text += (
            f" {len(run.history)} iterations recorded; final best fitness "
            f"{format_number(last['best_fitness'])} (Eq. 35, km/h summed over the run)."
        )
    return text


def tune_blocks(run: Run) -> list[Block]:
    """Table 3, the tuning summary and the tuned parameters of one tune run."""
    name = run_label(run)
    blocks: list[Block] = [Heading(3, f"Tuning — {name}"), Paragraph(tuning_summary(run))]
    if run.table3 is not None:
        blocks += [Heading(4, f"Table 3 — {name}"), table3_table(run)]
    if run.tuned_toml is not None:
        blocks += [Paragraph("Tuned parameters (`tuned.toml`):"), CodeBlock(run.tuned_toml, "toml")]
    return blocks


def runs_table(runs: Sequence[Run]) -> Table:
    """One row per run: what was run and with which scenario and network."""
    header = (
        "run",
        "command",
        "scenario",
        "parameters",
        "reference",
        "T_c (ms)",
        "compensation",
        "seed",
        "loops",
    )
    rows = tuple(
        (
            run.name,
            run.command if run.command != "tune" else f"tune ({run.optimizer})",
            run.scenario_name,
            parameters_name(run.params_file),
            run.reference_kind,
            f"{run.period_ms:g}",
            "on" if run.compensation else "off",
            str(run.manifest.get("seed", run.scenario.get("seed", "?"))),
            ", ".join(run.labels) or MISSING,
        )
        for run in runs
    )
    return Table(header, rows)


# --- sweeps -------------------------------------------------------------------------------------


def group_label(sweep: Sweep, key: Sequence) -> str:
    """A group of cells as headings name it: scenario, parameter set and grid point."""
    values = dict(zip(sweep.group_keys, key, strict=True))
    parts = [f"scenario {values['scenario']}", parameters_name(values["params_file"])]
    parts += [f"{k} = {values[k]}" for k in sweep.grid_keys]
    return ", ".join(parts)


def sweep_groups(sweep: Sweep, frame: pd.DataFrame):
    """(key, rows) per variant and grid point of ``frame``, in order of appearance."""
    yield from frame.groupby(sweep.group_keys, sort=False, dropna=False)


def bounds(metric: str, difference: bool = False) -> tuple[float, float]:
    """What a metric (or the difference of two loops' values) can take: a share 0 to 1, any
    other Table 4 metric at least 0 (model.md §10)."""
    if metric in SHARES:
        return (-1.0, 1.0) if difference else (0.0, 1.0)
    return (-math.inf, math.inf) if difference else (0.0, math.inf)


def interval(
    mean: float, low: float, high: float, limits: tuple[float, float] = (-math.inf, math.inf)
) -> str:
    """``mean [low, high]``, each ``%.4g``, the interval clipped to ``limits`` (a t interval of
    a share can pass 1); the missing mark where there is none."""
    if pd.isna(low) or pd.isna(high):
        return cell(mean)
    low, high = max(low, limits[0]), min(high, limits[1])
    return f"{cell(mean)} [{cell(low)}, {cell(high)}]"


def summary_rows(rows: pd.DataFrame) -> Table:
    """One row per metric, one column per method: mean [95 % CI] over the seeds."""
    methods = list(dict.fromkeys(rows["method"]))
    by = rows.set_index(["metric", "method"])
    body = []
    for metric in dict.fromkeys(rows["metric"]):
        row = [metric]
        for method in methods:
            r = by.loc[(metric, method)]
            row.append(interval(r["mean"], r["ci_low"], r["ci_high"], bounds(metric)))
        body.append(tuple(row))
    n = int(rows["n"].max()) if len(rows) else 0
    return Table(("metric", *(f"{m} (n = {n})" for m in methods)), tuple(body))


def uninformative(rows: pd.DataFrame) -> pd.Series:
    """Paired rows whose every difference is 0 (no pair, or a = b on every cell: e.g. diverged
    when no loop diverged, or the network's commands_delivered, the same for every loop)."""
    zero = (rows["mean_diff"].fillna(0.0) == 0) & (rows["ci_low"].fillna(0.0) == 0)
    return (rows["n"] == 0) | (zero & (rows["ci_high"].fillna(0.0) == 0))


def paired_rows(rows: pd.DataFrame, proposed: str) -> list[Block]:
    """The paired tests against ``proposed`` (every pair if it did not run), rows without
    information left out and named."""
    mine = rows[(rows["method_a"] == proposed) | (rows["method_b"] == proposed)]
    rows = mine if len(mine) else rows
    empty = uninformative(rows)
    header = ("metric", "a", "b", "n", "mean a − b [95 % CI]", "win rate of a", "Wilcoxon p")
    body = tuple(
        (
            r.metric,
            r.method_a,
            r.method_b,
            str(int(r.n)),
            interval(r.mean_diff, r.ci_low, r.ci_high, bounds(r.metric, difference=True)),
            cell(r.win_rate),
            cell(r.wilcoxon_p),
        )
        for r in rows[~empty].itertuples(index=False)
    )
    blocks: list[Block] = [Table(header, body)] if body else []
    if empty.any():
        names = ", ".join(f"`{m}`" for m in dict.fromkeys(rows.loc[empty, "metric"]))
        blocks.append(Paragraph(f"Left out, without a pair or every difference 0: {names}."))
    return blocks


def sweep_blocks(sweep: Sweep, proposed: str) -> list[Block]:
    """The summary and paired tables of one sweep, one pair of tables per group of cells."""
    seeds = sweep.manifest.get("seeds") or []
    blocks: list[Block] = [
        Heading(3, f"Sweep `{sweep.name}`"),
        Paragraph(
            f"{len(sweep.manifest.get('cells') or [])} cell(s) ({len(seeds)} seed(s) per group), "
            f"status `{sweep.manifest.get('status', '?')}`. Means over seeds with their 95 % "
            "Student-t interval (`summary.csv`), clipped to what the metric can take (0 to 1 "
            "for a share, at least 0 for the others); paired differences on common random "
            "numbers with their interval, the share of cells where a is better (lower) and the "
            "two-sided Wilcoxon signed-rank p (`paired.csv`)."
        ),
    ]
    paired = dict(sweep_groups(sweep, sweep.paired))
    for key, rows in sweep_groups(sweep, sweep.summary):
        label = group_label(sweep, key)
        blocks += [Heading(4, f"Summary — {label}"), summary_rows(rows)]
        if key in paired:
            blocks += [Heading(4, f"Paired tests — {label}"), *paired_rows(paired[key], proposed)]
    return blocks
