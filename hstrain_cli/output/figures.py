"""PNG figures of the report: one overlay renderer and the paper's Figures 3-5 equivalents.

Every figure is a grid of panels (a single column unless stated), each overlaying series (one per
method, or realised against predicted) against time or iteration, with a dashed black reference
where there is one and a single legend for the whole figure. Frames passed in have the
``timeseries.csv`` columns of model.md §12.
matplotlib is imported on first use and drawn with its Agg
canvas directly (no pyplot), so nothing here touches global backend state or keeps figures alive.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import pandas as pd

from hstrain_cli.control.registry import REGISTRY, proposed_method
from hstrain_cli.experiment.runs import NO_COMPENSATION

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "Panel",
    "Trace",
    "build_figure",
    "ci_figure",
    "compensation_figure",
    "convergence_figure",
    "delay_figure",
    "multimode_figure",
    "render_figure",
    "resistance_figure",
    "run_figure",
    "sine_figure",
    "spread_figure",
]

TIME_LABEL = "Time (s), ticks at whole minutes"
"""Time axes tick at multiples of 60 s, where the Rerun viewer writes +1m, +2m (recordings.md)."""
MINUTE_STEPS_S = (60.0, 120.0, 300.0, 600.0, 1200.0)
MAX_TIME_TICKS = 9
MARKERS = ("o", "s", "^", "D", "v", "P", "X")
"""Markers of the series of one method in a statistics figure (one per grid value)."""
SHADE_RANGE = 0.8
"""How far the darkest and lightest shades of a method's colour move towards black and white."""
SPEED_LABEL = "Speed (km/h)"
SPEED_ERROR_LABEL = "Speed error v_d − v (km/h)"
SERIES_COLOURS: dict[str, str] = {
    **{name: method.colour for name, method in REGISTRY.items()},
    proposed_method().name + NO_COMPENSATION: "#9467bd",
    "IMPSO": "tab:red",
    "PSO": "tab:blue",
}
"""One colour per method, as the method registry gives it (the recordings use the same)."""
OTHER_COLOURS: tuple[str, ...] = ("tab:brown", "tab:cyan", "tab:olive", "tab:pink", "tab:gray")
DPI = 120
DELAY_WINDOW_S = 20.0
"""Seconds shown in the delay figure's close-up panel (313 samples at T = 64 ms)."""
FAINT_ALPHA = 0.3
HISTOGRAM_BINS = 60


@dataclass(frozen=True, eq=False)
class Trace:
    """One series of a panel.

    Attributes
    ----------
    label : str
        Legend entry; a method label gets that method's colour in every figure.
    x, y : ndarray (n,)
        Abscissa and ordinate in the panel's units; NaN leaves a gap.
    style : {"line", "points", "reference", "faint"}
        A solid line, unjoined dots (for scattered samples such as delays), the dashed black
        reference, drawn over the other traces, or a faint line drawn behind the others (it
        shares its label's legend entry with the solid line of the same label).
    """

    label: str
    x: np.ndarray
    y: np.ndarray
    style: Literal["line", "points", "reference", "faint"] = "line"


@dataclass(frozen=True, eq=False)
class Panel:
    """One axes: a title, axis labels with units and the traces it overlays."""

    title: str
    ylabel: str
    traces: tuple[Trace, ...]
    xlabel: str = TIME_LABEL
    log_y: bool = False
    integer_x: bool = False
    histogram: bool = False
    """Draw each trace's finite ``y`` values as a histogram (``xlabel`` names their unit)."""
    wide: bool = False
    """Span the whole row of a grid of several columns."""


def trace_colour(label: str, position: int) -> str:
    """Colour of a trace: fixed per known series, else the ``position``-th spare colour."""
    return SERIES_COLOURS.get(label, OTHER_COLOURS[position % len(OTHER_COLOURS)])


def draw_trace(ax, trace: Trace, colour: str, histogram: bool) -> None:
    """One trace on ``ax`` in its style."""
    if histogram:
        values = trace.y[np.isfinite(trace.y)]
        ax.hist(values, bins=HISTOGRAM_BINS, color=colour, alpha=0.75, label=trace.label)
    elif trace.style == "reference":
        ax.plot(trace.x, trace.y, "--", color="black", linewidth=1.2, label=trace.label, zorder=3)
    elif trace.style == "points":
        ax.plot(trace.x, trace.y, ".", color=colour, markersize=2.5, label=trace.label)
    elif trace.style == "faint":
        ax.plot(trace.x, trace.y, color=colour, linewidth=0.8, alpha=FAINT_ALPHA, zorder=1)
    else:
        ax.plot(trace.x, trace.y, color=colour, linewidth=1.0, label=trace.label, zorder=2)


def readable_log_axis(ax) -> None:
    """Labelled log ticks for the y range drawn: 1-2-5 per decade over a wide range, every
    integer mantissa (or half of one) over a narrow one, always plain numbers."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    low, high = ax.get_ylim()
    decades = np.log10(high / low) if low > 0 and high > low else 1.0
    if decades >= 3:
        subs = (1.0,)
    elif decades >= 1:
        subs = (1.0, 2.0, 5.0)
    else:
        subs = tuple(np.arange(1.0, 10.0, 1.0 if decades >= 0.5 else 0.5))
    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=subs))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def fit_to_solid(ax, traces: Sequence[Trace]) -> None:
    """y limits from the solid traces only: a faint trace behind them may run off the axes."""
    values = np.concatenate([t.y[np.isfinite(t.y)] for t in traces if t.style != "faint"])
    if values.size:
        low, high = float(values.min()), float(values.max())
        pad = 0.05 * (high - low) or 1.0
        ax.set_ylim(low - pad, high + pad)


def minute_ticks(ax) -> None:
    """Ticks at whole minutes on a time axis longer than three minutes (as few as fit)."""
    from matplotlib.ticker import MultipleLocator

    low, high = ax.get_xlim()
    steps = [s for s in MINUTE_STEPS_S if (high - low) / s <= MAX_TIME_TICKS]
    if high - low > 3 * MINUTE_STEPS_S[0] and steps:
        ax.xaxis.set_major_locator(MultipleLocator(steps[0]))


def draw_panel(ax, panel: Panel) -> None:
    """Overlay the traces of ``panel`` on the matplotlib axes ``ax``."""
    from matplotlib.ticker import MaxNLocator

    for position, trace in enumerate(panel.traces):
        draw_trace(ax, trace, trace_colour(trace.label, position), panel.histogram)
    if any(trace.style == "faint" for trace in panel.traces):
        fit_to_solid(ax, panel.traces)
    ax.set_title(panel.title, fontsize="medium")
    ax.set_xlabel(panel.xlabel)
    ax.set_ylabel(panel.ylabel)
    if panel.log_y:
        ax.set_yscale("log")
        readable_log_axis(ax)
    if panel.integer_x:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    if panel.xlabel == TIME_LABEL:
        minute_ticks(ax)
    ax.grid(True, alpha=0.3)


def panel_rows(panels: Sequence[Panel], columns: int) -> list[list[Panel]]:
    """``panels`` in rows: a wide panel alone, the others ``columns`` to a row."""
    rows: list[list[Panel]] = []
    for panel in panels:
        if panel.wide or not rows or rows[-1][0].wide or len(rows[-1]) == columns:
            rows.append([panel])
        else:
            rows[-1].append(panel)
    return rows


def build_figure(
    panels: Sequence[Panel], title: str, columns: int = 1, share_y: bool = False
) -> Figure:
    """Lay ``panels`` out in a grid with one legend and a title, ready to save.

    Parameters
    ----------
    panels : sequence of Panel
        At least one panel, row by row; they share the figure's single legend.
    title : str
        Figure title.
    columns : int, default 1
        Panels per row; a ``wide`` panel fills a row of its own, and the others must fill
        whole rows.
    share_y : bool, default False
        Give the panels of each row one y axis, so their values compare at a glance.

    Returns
    -------
    matplotlib.figure.Figure
        The figure, attached to an Agg canvas; its axes are in the order of ``panels``.

    Raises
    ------
    ValueError
        If there is no panel or the panels do not fill whole rows.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = panel_rows(panels, columns)
    if not panels or columns < 1 or any(len(r) != columns for r in rows if not r[0].wide):
        raise ValueError(f"{len(panels)} panel(s) do not fill rows of {columns}")
    width = 9.0 if columns == 1 else 5.5 * columns
    fig = Figure(figsize=(width, 1.2 + 3.0 * len(rows)), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(len(rows), columns)
    axes = []
    for r, row in enumerate(rows):
        first = None
        for c, panel in enumerate(row):
            cell = grid[r, :] if panel.wide else grid[r, c]
            ax = fig.add_subplot(cell, sharey=first if share_y else None)
            first = first or ax
            draw_panel(ax, panel)
            axes.append(ax)
    legend = {}
    for ax in axes:
        handles, labels = ax.get_legend_handles_labels()
        legend.update({label: handle for handle, label in zip(handles, labels, strict=True)})
    fig.legend(
        list(legend.values()), list(legend), loc="outside lower center", ncols=min(len(legend), 4)
    )
    fig.suptitle(title)
    return fig


def render_figure(
    panels: Sequence[Panel], title: str, path: Path, columns: int = 1, share_y: bool = False
) -> Path:
    """Draw ``panels`` with :func:`build_figure` and save them as a PNG.

    Parameters
    ----------
    panels, title, columns, share_y
        As for :func:`build_figure`.
    path : Path
        Output ``.png`` file; its directory must exist.

    Returns
    -------
    Path
        ``path``.
    """
    build_figure(panels, title, columns, share_y).savefig(path, format="png", dpi=DPI)
    return path


def method_traces(frame: pd.DataFrame, column: str) -> tuple[Trace, ...]:
    """One trace of ``column`` against ``t_s`` per method label, in order of appearance.

    Methods whose ``column`` is entirely empty are left out.
    """
    traces = []
    for label, rows in frame.groupby("method", sort=False):
        if rows[column].notna().any():
            traces.append(Trace(str(label), rows["t_s"].to_numpy(), rows[column].to_numpy()))
    return tuple(traces)


def reference_trace(frame: pd.DataFrame, column: str) -> Trace:
    """The reference ``column`` against ``t_s``, taken from the first method's rows."""
    rows = frame[frame["method"] == frame["method"].iloc[0]]
    return Trace("reference", rows["t_s"].to_numpy(), rows[column].to_numpy(), style="reference")


def speed_panel(frame: pd.DataFrame, title: str) -> Panel:
    """Speed of every method against the dashed reference speed."""
    traces = (reference_trace(frame, "v_ref_kmh"), *method_traces(frame, "v_kmh"))
    return Panel(title, SPEED_LABEL, traces)


def error_traces(frame: pd.DataFrame, reference: str, actual: str) -> tuple[Trace, ...]:
    """The tracking error ``reference − actual`` of every method, against ``t_s``."""
    errors = frame.assign(tracking_error=frame[reference] - frame[actual])
    return method_traces(errors, "tracking_error")


def largest_first(traces: Sequence[Trace]) -> tuple[Trace, ...]:
    """``traces`` by decreasing mean absolute value, so smaller ones are drawn over larger ones."""
    return tuple(sorted(traces, key=lambda trace: -float(np.nanmean(np.abs(trace.y)))))


def compensation_figure(groups: Sequence[tuple[str, pd.DataFrame]], title: str, path: Path) -> Path:
    """Figure 3 equivalent: delay compensation on and off, one column per characteristic period.

    Each column shows the speed of both loops against the dashed reference and, beneath it, their
    speed error v_d − v: at the paper's scale the speed traces lie on each other, the error is
    where compensation shows. The panels of a row share their y axis; in an error panel the
    loop with the smaller error is drawn on top, so neither hides the other.

    Parameters
    ----------
    groups : sequence of (str, DataFrame)
        Column title and the rows of the labels ``impso-nftsm`` and
        ``impso-nftsm (no compensation)`` at that period.
    title : str
        Figure title (names the parameter set).
    path : Path
        Output PNG.

    Returns
    -------
    Path
        ``path``; the figure has ``2 * len(groups)`` axes, speed above speed error.
    """
    speed = [speed_panel(frame, f"{column}: speed") for column, frame in groups]
    error = [
        Panel(
            f"{column}: speed error",
            SPEED_ERROR_LABEL,
            largest_first(error_traces(frame, "v_ref_kmh", "v_kmh")),
        )
        for column, frame in groups
    ]
    return render_figure([*speed, *error], title, path, columns=len(groups), share_y=True)


def speed_error_panel(frame: pd.DataFrame, title: str) -> Panel:
    """Speed error v_d − v of every method; the smallest drawn on top."""
    return Panel(title, SPEED_ERROR_LABEL, largest_first(error_traces(frame, "v_ref_kmh", "v_kmh")))


def sine_figure(frame: pd.DataFrame, title: str, path: Path) -> Path:
    """Figure 4 equivalent: speed tracking of a sine reference by every method, and beneath it
    the speed error (at the paper's scale the speed traces lie on the reference)."""
    panels = [
        speed_panel(frame, "(a) Speed tracking under a sine wave"),
        speed_error_panel(frame, "(b) Speed error under a sine wave"),
    ]
    return render_figure(panels, title, path)


FORCE_COLUMNS = 2
"""Columns of Figure 5(c)'s panels, one per method."""


def wide(panel: Panel) -> Panel:
    """``panel`` spanning its row."""
    return dataclasses.replace(panel, wide=True)


def force_panels(frame: pd.DataFrame) -> list[Panel]:
    """Figure 5(c), one panel per method: the applied force u_a (solid) over the computed command
    u (faint, behind it; the y range is the applied force's). A method with no command is left
    out; an odd count gets a last panel spanning the row."""
    commands = {t.label: t for t in method_traces(frame, "u_nkn")}
    panels = [
        Panel(
            f"(c) {applied.label}: applied force u_a (command u faint)",
            "Force (N/kN)",
            (Trace(applied.label, commands[applied.label].x, commands[applied.label].y, "faint"),
             applied),
        )
        for applied in method_traces(frame, "u_applied_nkn")
        if applied.label in commands
    ]  # fmt: skip
    if len(panels) % FORCE_COLUMNS:
        panels[-1] = wide(panels[-1])
    return panels


def multimode_figure(frame: pd.DataFrame, title: str, path: Path) -> Path:
    """Figure 5 a-c equivalent: speed and speed error, position error, and per method the
    applied force with the computed command faint behind it."""
    panels = [
        wide(speed_panel(frame, "(a) Speed tracking under multiple operating modes")),
        wide(speed_error_panel(frame, "(a) Speed error under multiple operating modes")),
        wide(
            Panel(
                "(b) Position tracking error under multiple operating modes",
                "Position error x_d − x (m)",
                error_traces(frame, "x_ref_m", "x_m"),
            )
        ),
        *force_panels(frame),
    ]
    return render_figure(panels, title, path, columns=FORCE_COLUMNS)


def run_figure(frame: pd.DataFrame, title: str, path: Path) -> Path:
    """``speed.png`` of a run directory: speed of every loop against the reference and the
    speed error v_d − v (model.md §12)."""
    panels = [speed_panel(frame, "Speed"), speed_error_panel(frame, "Speed error")]
    return render_figure(panels, title, path)


def convergence_figure(histories: Mapping[str, pd.DataFrame], path: Path) -> Path:
    """Best fitness against iteration for each tuning run (``history.csv`` frames by label)."""
    traces = tuple(
        Trace(label, history["iteration"].to_numpy(), history["best_fitness"].to_numpy())
        for label, history in histories.items()
    )
    positive = all(bool((history["best_fitness"] > 0).all()) for history in histories.values())
    panel = Panel(
        "Best fitness per iteration (Eq. 35)",
        "Best fitness Σ|v_d − v| (km/h)",
        traces,
        xlabel="Iteration",
        log_y=positive,
        integer_x=True,
    )
    return render_figure([panel], "Tuning convergence", path)


def delay_traces(rows: pd.DataFrame) -> tuple[Trace, Trace]:
    """Realised forward delay (dots) and its prediction (line) against time."""
    t_s = rows["t_s"].to_numpy()
    return (
        Trace("realised τ_ca", t_s, rows["tau_ca_ms"].to_numpy(), style="points"),
        Trace("predicted τ̂_ca", t_s, rows["tau_ca_pred_ms"].to_numpy()),
    )


def delay_figure(rows: pd.DataFrame, title: str, path: Path) -> Path:
    """Realised forward delay against the AR-LMS prediction: the whole run, its first
    DELAY_WINDOW_S seconds, and the histogram of the prediction error τ̂_ca − τ_ca."""
    start = rows[rows["t_s"] <= rows["t_s"].iloc[0] + DELAY_WINDOW_S]
    error = (rows["tau_ca_pred_ms"] - rows["tau_ca_ms"]).to_numpy()
    panels = [
        Panel("(a) Forward-channel delay, whole run", "Delay (ms)", delay_traces(rows)),
        Panel(f"(b) The first {DELAY_WINDOW_S:g} s", "Delay (ms)", delay_traces(start)),
        Panel(
            "(c) Prediction error over the run",
            "Samples",
            (Trace("τ̂_ca − τ_ca", error, error),),
            xlabel="Prediction error τ̂_ca − τ_ca (ms)",
            histogram=True,
        ),
    ]
    return render_figure(panels, title, path)


def resistance_figure(rows: pd.DataFrame, title: str, path: Path) -> Path:
    """RBF network resistance estimate against the true running resistance, for one loop."""
    t_s = rows["t_s"].to_numpy()
    traces = (
        Trace("true resistance f + f_l", t_s, rows["f_true_nkn"].to_numpy()),
        Trace("RBF estimate f̂", t_s, rows["f_hat_nkn"].to_numpy()),
    )
    panel = Panel("Running resistance", "Resistance (N/kN)", traces)
    return render_figure([panel], title, path)


# --- sweeps: statistics over seeds ---------------------------------------------------------------

SWEEP_PANEL_COLUMNS = 2
SERIES_SPREAD = 0.6
"""Share of one x slot the series of a category are spread over."""


def statistics_figure(metrics: Sequence[str], title: str):
    """An empty grid of one panel per metric, two per row, on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = -(-len(metrics) // SWEEP_PANEL_COLUMNS)
    fig = Figure(figsize=(11.0, 1.4 + 3.0 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, SWEEP_PANEL_COLUMNS, squeeze=False).ravel()
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    fig.suptitle(title)
    return fig, axes


def slot_offsets(count: int) -> np.ndarray:
    """x offsets of ``count`` series within one category slot."""
    if count == 1:
        return np.zeros(1)
    return np.linspace(-SERIES_SPREAD / 2, SERIES_SPREAD / 2, count)


def finish_statistics_figure(fig, axes, categories: Sequence[str], xlabel: str, path: Path) -> Path:
    """Category ticks, grid, one legend; saved as a PNG."""
    many = len(categories) > 3 or max(map(len, categories)) > 12
    for ax in axes:
        if ax.get_visible():
            ax.set_xticks(range(len(categories)), categories, rotation=15 if many else 0)
            ax.set_xlabel(xlabel)
            ax.grid(True, axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    columns = 4 if max(map(len, labels), default=0) < 24 else 2
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), columns))
    fig.savefig(path, format="png", dpi=DPI)
    return path


def shade(colour: str, k: int, count: int) -> tuple[float, float, float]:
    """The ``k``-th of ``count`` shades of ``colour``: from darker (k = 0) to lighter."""
    from matplotlib.colors import to_rgb

    if count == 1:
        return to_rgb(colour)
    share = k / (count - 1) - 0.5  # -0.5 (darker) .. 0.5 (lighter)
    target = 1.0 if share > 0 else 0.0
    return tuple(c + abs(share) * SHADE_RANGE * (target - c) for c in to_rgb(colour))


def series_styles(names: Sequence[str]) -> dict[str, tuple[tuple[float, float, float], str]]:
    """Colour and marker of each series ``<method>, <grid values>``: the method's colour in a
    distinct shade and a distinct marker for each of its grid values."""
    methods = [str(name).split(", ")[0] for name in names]
    styles = {}
    for position, (name, method) in enumerate(zip(names, methods, strict=True)):
        siblings = [n for n, m in zip(names, methods, strict=True) if m == method]
        k = siblings.index(name)
        colour = shade(trace_colour(method, position), k, len(siblings))
        styles[name] = (colour, MARKERS[k % len(MARKERS)])
    return styles


def ci_figure(
    summary: pd.DataFrame,
    axis: str,
    series: str,
    metrics: Sequence[str],
    title: str,
    path: Path,
    ylabels: Mapping[str, str] | None = None,
) -> Path:
    """Mean and 95 % CI bars of each metric against the categories of ``axis``, one series per
    value of ``series`` (a method, or a method with other grid values), from summary.csv rows.

    Parameters
    ----------
    summary : DataFrame
        Columns ``axis``, ``series``, ``metric``, ``mean``, ``ci_low``, ``ci_high``.
    axis, series : str
        The column along x (its values drawn as categories, in order of appearance) and the
        column naming each series, ``<method>`` or ``<method>, <grid values>``: the series of
        one method share its colour in distinct shades, each with its own marker.
    metrics : sequence of str
        One panel per metric.
    title : str
        Figure title.
    path : Path
        Output ``.png``.
    ylabels : mapping, optional
        The y-axis label (quantity and unit) of each metric; the metric's name by default.
    """
    categories = list(dict.fromkeys(summary[axis].astype(str)))
    names = list(dict.fromkeys(summary[series]))
    offsets = slot_offsets(len(names))
    styles = series_styles(names)
    fig, axes = statistics_figure(metrics, title)
    for ax, metric in zip(axes, metrics, strict=False):
        rows = summary[summary["metric"] == metric]
        for name, offset in zip(names, offsets, strict=True):
            line = rows[rows[series] == name]
            x = np.array([categories.index(str(v)) for v in line[axis]]) + offset
            mean = line["mean"].to_numpy(float)
            low = np.nan_to_num(mean - line["ci_low"].to_numpy(float))
            high = np.nan_to_num(line["ci_high"].to_numpy(float) - mean)
            colour, marker = styles[name]
            ax.errorbar(
                x, mean, yerr=[low, high], fmt=f"{marker}-", capsize=4, color=colour, label=name
            )
        ax.set_title(metric, fontsize="medium")
        ax.set_ylabel((ylabels or {}).get(metric, metric))
    return finish_statistics_figure(fig, axes, categories, axis, path)


def spread_figure(
    results: pd.DataFrame,
    group: str,
    metrics: Sequence[str],
    title: str,
    path: Path,
    ylabels: Mapping[str, str] | None = None,
) -> Path:
    """Box plots (whiskers 1.5 IQR) with every seed's value on top, per method within each
    category of ``group``, one panel per metric (y label from ``ylabels``, as in
    :func:`ci_figure`), from results.csv rows."""
    categories = list(dict.fromkeys(results[group].astype(str)))
    names = list(dict.fromkeys(results["method"]))
    offsets = slot_offsets(len(names))
    width = SERIES_SPREAD / max(len(names), 2)
    jitter = np.random.default_rng(0)  # positions only: the values drawn are the data's
    fig, axes = statistics_figure(metrics, title)
    for ax, metric in zip(axes, metrics, strict=False):
        for position, (name, offset) in enumerate(zip(names, offsets, strict=True)):
            colour = trace_colour(name, position)
            rows = results[results["method"] == name]
            label = name
            for c, category in enumerate(categories):
                y = rows.loc[rows[group].astype(str) == category, metric].to_numpy(float)
                y = y[np.isfinite(y)]
                if not y.size:
                    continue
                box = ax.boxplot(
                    [y], positions=[c + offset], widths=width, showfliers=False, patch_artist=True
                )
                for patch in box["boxes"]:
                    patch.set(facecolor=colour, alpha=0.35, edgecolor=colour)
                x = c + offset + jitter.uniform(-width / 3, width / 3, y.size)
                ax.plot(x, y, ".", color=colour, markersize=3, label=label)
                label = None  # one legend entry per method
        ax.set_title(metric, fontsize="medium")
        ax.set_ylabel((ylabels or {}).get(metric, metric))
    return finish_statistics_figure(fig, axes, categories, group, path)
