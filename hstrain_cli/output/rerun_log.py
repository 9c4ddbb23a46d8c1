"""Rerun recordings of runs and tunes; the only module that imports rerun (libraries.md).

A run's recording holds one entity subtree per loop, ``methods/<label>/<quantity>``, so a method
can be toggled in the viewer, plus the shared ``reference/*``, ``network/*`` and ``track/*``
series; what it holds is the tables of `recording_series`, where each view opens (y range,
legend corner) is decided by `plot_ranges`. The blueprint groups the views in tabs of grids on
the ``sim_time`` timeline (seconds), every view over the whole run. Lines are drawn sample by
sample (aggregation off), so chattering shows at any zoom (docs/recordings.md, model.md §12).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from hstrain_cli.experiment.result import SimulationResult
from hstrain_cli.output.plot_ranges import (
    Placement,
    Trace,
    nominal_plot_px,
    outliers,
    placement,
)
from hstrain_cli.output.recording_series import (
    RUN_VIEWS,
    Entity,
    View,
    delay_histograms,
    run_entities,
    state_lanes,
)
from hstrain_cli.output.report_tables import format_number
from hstrain_cli.output.swarm_trace import SwarmTrace
from hstrain_cli.scenario import Scenario

__all__ = ["log_run", "log_tune", "run_blueprint", "tune_blueprint"]

RUN_TIMELINE = "sim_time"
TUNE_TIMELINE = "iteration"
TUNE_COLOURS = (
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
"""Colours of the tune recording's coordinates and strategies, in order."""
SWARM_COLOUR = (140, 140, 140)
POINT_SIZE = 2.0
DEFAULT_TAB = "Tracking"


def columns(count: int) -> int:
    """Grid columns for ``count`` views: as many as rows, or one more (2 for 4, 3 for 5 or 6)."""
    return math.ceil(math.sqrt(count))


def grid_shape(count: int) -> tuple[int, int]:
    """Rows and columns of a grid of ``count`` views."""
    cols = columns(count)
    return math.ceil(count / cols), cols


def time_span(t_s: np.ndarray):
    """The boundaries of ``t_s``'s first and last time on ``sim_time``."""
    import rerun.blueprint as rrb

    return (
        rrb.TimeRangeBoundary.absolute(seconds=float(t_s.min())),
        rrb.TimeRangeBoundary.absolute(seconds=float(t_s.max())),
    )


def off_scale(title: str, traces: Sequence[Trace]) -> str:
    """``title`` naming the series left out of the range, with their extremes."""
    if not traces:
        return title
    parts = [
        f"{t.name} {format_number(t.values.min())} to {format_number(t.values.max())}"
        for t in traces
    ]
    return f"{title}; off scale (zoom out): {', '.join(parts)}"


def plot_view(title: str, styles: dict, where: Placement, span, timeline: str):
    """A time-series view of the entities ``styles`` maps to their style, over ``span`` of
    ``timeline``, opening on ``where``.

    The styles are set in the blueprint too (as overrides), which the viewer reads first: while a
    large recording loads, its series are drawn in their colours from the start. The views share
    the time cursor. Their axes are not linked for zooming: in rerun 0.41 a linked axis ignores
    ``view_range`` and opens on a 60 s window around the cursor.
    """
    import rerun.blueprint as rrb

    start, end = span
    return rrb.TimeSeriesView(
        origin="/",
        contents=list(styles),
        overrides={path: style.visualizer() for path, style in styles.items()},
        name=off_scale(title, where.off_scale),
        time_ranges=rrb.VisibleTimeRange(timeline, start=start, end=end),
        axis_x=rrb.TimeAxis(link="Independent", view_range=rrb.TimeRange(start, end)),
        axis_y=rrb.ScalarAxis(range=(where.low, where.high)),
        plot_legend=rrb.PlotLegend(corner=where.corner or "RightTop", visible=bool(where.corner)),
    )


def view_title(view: View, label: str = "") -> str:
    """A view's title with its unit, after the loop it shows (a narrow view cuts the end)."""
    title = f"{label}: {view.title}" if label else view.title
    return f"{title} ({view.unit})" if view.unit else title


@dataclass(frozen=True, eq=False)
class PlannedView:
    """A view to build: its kind, title and entities (time series) or entity paths."""

    kind: str
    title: str
    entities: tuple[Entity, ...] = ()
    paths: tuple[str, ...] = ()


def split_outliers(view: View, entities: Sequence[Entity]) -> list[PlannedView]:
    """One view of the batch's series and the typical loops, and one per outlier loop."""
    loops = [e for e in entities if e.loop is not None]
    flags = outliers([Trace(e.t_s, e.values, e.name) for e in loops])
    odd = [e for e, outlier in zip(loops, flags) if outlier]
    main = tuple(e for e in entities if e not in odd)
    parts = [PlannedView("time", view_title(view), main)] if main else []
    for e in odd:
        label = f"{e.name} (own scale)"
        parts.append(PlannedView("time", view_title(view, label), (e,)))
    return parts


def view_parts(view: View, entities: Sequence[Entity], labels: Sequence[str]) -> list[PlannedView]:
    """The time-series views ``view`` stands for: one per loop, or the view of all loops with
    each outlier loop apart (plot_ranges)."""
    mine = [e for e in entities if view.key in e.series.view_keys]
    if not view.per_loop:
        return split_outliers(view, mine)
    parts = []
    for b, label in enumerate(labels):
        own = tuple(e for e in mine if e.loop == b)
        if own:
            parts.append(PlannedView("time", view_title(view, label), own))
    return parts


def planned_views(result: SimulationResult, scenario: Scenario) -> dict[str, list[PlannedView]]:
    """Every view of the run, by tab in RUN_VIEWS order; views without data are left out."""
    entities = run_entities(result, scenario)
    lanes = tuple(f"/{lane.path}" for lane in state_lanes(result, scenario))
    bars = tuple(f"/{h.path}" for h in delay_histograms(result))
    planned: dict[str, list[PlannedView]] = {}
    for view in RUN_VIEWS:
        if view.kind == "time":
            parts = view_parts(view, entities, result.labels)
        else:
            paths = lanes if view.kind == "states" else bars
            parts = [PlannedView(view.kind, view_title(view), paths=paths)] if paths else []
        if parts:
            planned.setdefault(view.tab, []).extend(parts)
    return planned


def built_view(planned: PlannedView, run_span, plot_px):
    """One planned view as a blueprint view; a time series opens on its own samples' span."""
    import rerun.blueprint as rrb

    if planned.kind == "states":
        start, end = run_span
        return rrb.StateTimelineView(
            origin="/",
            contents=list(planned.paths),
            name=planned.title,
            time_view=rrb.TimeAxis(link="Independent", view_range=rrb.TimeRange(start, end)),
            time_ranges=rrb.VisibleTimeRange(RUN_TIMELINE, start=start, end=end),
        )
    if planned.kind == "bars":
        return rrb.BarChartView(origin="/", contents=list(planned.paths), name=planned.title)
    entities = planned.entities
    where = placement([Trace(e.t_s, e.values, e.name) for e in entities], plot_px)
    span = time_span(np.concatenate([e.t_s for e in entities]))
    styles = {f"/{e.path}": entity_style(e) for e in entities}
    return plot_view(planned.title, styles, where, span, RUN_TIMELINE)


def tab_views(result: SimulationResult, scenario: Scenario) -> dict[str, list]:
    """The blueprint views of every tab, sized for the tab's grid."""
    run_span = time_span(result.t_s)
    tabs = {}
    for tab, views in planned_views(result, scenario).items():
        plot_px = nominal_plot_px(*grid_shape(len(views)))
        tabs[tab] = [built_view(planned, run_span, plot_px) for planned in views]
    return tabs


def run_blueprint(result: SimulationResult, scenario: Scenario, active_tab: str = DEFAULT_TAB):
    """Tabs of view grids on ``sim_time`` (seconds), the whole run in view, opening on
    ``active_tab`` (model.md §12)."""
    import rerun.blueprint as rrb

    tabs = tab_views(result, scenario)
    grids = [
        rrb.Grid(*views, name=tab, grid_columns=columns(len(views))) for tab, views in tabs.items()
    ]
    return rrb.Blueprint(
        rrb.Tabs(*grids, active_tab=list(tabs).index(active_tab)),
        rrb.TimePanel(timeline=RUN_TIMELINE, state="collapsed", play_state="paused"),
        collapse_panels=True,
    )


def send_values(rec, rr, path: str, index, values: np.ndarray) -> None:
    """One entity's values (n,) or (n, k) in one column send."""
    rec.send_columns(
        path,
        indexes=[index],
        columns=rr.Scalars.columns(scalars=np.ascontiguousarray(values, dtype=float)),
    )


def line_style(names: list[str], colours: list, step: bool = False):
    """SeriesLines drawn sample by sample (no aggregation), as steps if ``step``."""
    import rerun as rr

    kwargs = {"names": names, "colors": colours, "aggregation_policy": "Off"}
    if step:
        kwargs["interpolation_mode"] = "StepAfter"
    return rr.SeriesLines(**kwargs)


def points_style(names: list[str], colours: list):
    """SeriesPoints: unjoined samples."""
    import rerun as rr

    return rr.SeriesPoints(names=names, colors=colours, marker_sizes=[POINT_SIZE] * len(names))


def entity_style(entity: Entity):
    """How one run series is drawn: unjoined points, or a line (steps for a held value)."""
    if entity.series.style == "points":
        return points_style([entity.name], [entity.colour])
    return line_style([entity.name], [entity.colour], step=entity.series.style == "step")


def duration_column(t_s: np.ndarray):
    """``sim_time`` at ``t_s`` seconds, rounded to whole nanoseconds."""
    import rerun as rr

    return rr.TimeColumn(RUN_TIMELINE, duration=np.round(t_s * 1e9).astype("timedelta64[ns]"))


def log_track_states(rec, rr, result: SimulationResult, scenario: Scenario) -> None:
    """The tunnel and balise lanes, one state change per feature entered or left."""
    for lane in state_lanes(result, scenario):
        rec.send_columns(
            lane.path,
            indexes=[duration_column(lane.t_s)],
            columns=rr.StateChange.columns(state=lane.states),
        )


def log_histograms(rec, rr, result: SimulationResult) -> None:
    """The delays' histograms, static (one per run)."""
    for h in delay_histograms(result):
        chart = rr.BarChart(h.counts, abscissa=h.centres_ms, widths=h.widths_ms, color=h.colour)
        rec.log(h.path, chart, static=True)


def log_run(
    result: SimulationResult,
    scenario: Scenario,
    path: Path,
    recording_id: str,
    active_tab: str = DEFAULT_TAB,
) -> Path:
    """Write ``result`` (a run of ``scenario``) to ``path`` (.rrd) with its blueprint."""
    import rerun as rr

    rec = rr.RecordingStream("hstrain", recording_id=recording_id)
    rec.save(str(path), default_blueprint=run_blueprint(result, scenario, active_tab))
    entities = run_entities(result, scenario)
    for entity in entities:
        rec.log(entity.path, entity_style(entity), static=True)
    for entity in entities:
        send_values(rec, rr, entity.path, duration_column(entity.t_s), entity.values)
    log_track_states(rec, rr, result, scenario)
    log_histograms(rec, rr, result)
    rec.disconnect()
    return path


TUNE_VIEWS = (
    "Fitness log10 g, g of Eq. 35 in km/h: particles (grey), best so far (red)",
    "Best particle, each coordinate normalised to its bounds (0 = low, 1 = high)",
    "IMPSO strategy probabilities S1..S4, mean over particles (dimensionless)",
    "Inertia weight w, Eq. 11 (dimensionless)",
)
"""Titles of the tune recording's views, in grid order."""
BEST_COLOUR = (214, 39, 40)


@dataclass(frozen=True, eq=False)
class TuneSeries:
    """One entity of the tune recording: values (K, k) per iteration, a name and colour per
    column, drawn as points or lines, in view ``view`` (index into TUNE_VIEWS)."""

    path: str
    view: int
    values: np.ndarray
    names: list[str]
    colours: list[tuple[int, int, int]]
    points: bool = False


def tune_series(history: pd.DataFrame, swarm: SwarmTrace) -> list[TuneSeries]:
    """Every particle's fitness, the best so far, the best particle's coordinates, the strategy
    probabilities (IMPSO only) and the inertia (absent for DE and CMA-ES), per iteration of
    ``swarm``; a series without a finite value is left out."""
    n = swarm.fitness.shape[1]
    history = history.set_index("iteration").loc[swarm.iteration]
    best = np.log10(history["best_fitness"].to_numpy(dtype=float))[:, None]
    series = [
        TuneSeries("fitness/particles", 0, np.log10(swarm.fitness),
                   [f"particle {i}" for i in range(n)], [SWARM_COLOUR] * n, points=True),
        TuneSeries("fitness/best", 0, best, ["best so far"], [BEST_COLOUR]),
    ]  # fmt: skip
    for k, name in enumerate(swarm.names):
        colour = TUNE_COLOURS[k % len(TUNE_COLOURS)]
        series.append(
            TuneSeries(f"best/{name}", 1, swarm.best_unit[:, k : k + 1], [name], [colour])
        )
    probabilities = history[[f"p_s{k}" for k in range(1, 5)]].to_numpy(dtype=float)
    names = ["S1", "S2", "S3", "S4"]
    series.append(
        TuneSeries("strategy/probability", 2, probabilities, names, list(TUNE_COLOURS[:4]))
    )
    inertia = history["inertia"].to_numpy(dtype=float)[:, None]
    series.append(TuneSeries("inertia/w", 3, inertia, ["w"], [TUNE_COLOURS[0]]))
    return [s for s in series if np.isfinite(s.values).any()]


def tune_traces(series: Sequence[TuneSeries], iterations: np.ndarray) -> list[Trace]:
    """Every column of ``series`` with a finite value as a trace (of its finite values) against
    the iteration."""
    traces = []
    for s in series:
        for k, name in enumerate(s.names):
            finite = np.isfinite(s.values[:, k])
            if finite.any():
                traces.append(Trace(iterations[finite].astype(float), s.values[finite, k], name))
    return traces


def tune_style(series: TuneSeries):
    """Points for the swarm, lines for the rest."""
    if series.points:
        return points_style(series.names, series.colours)
    return line_style(series.names, series.colours)


def tune_blueprint(series: Sequence[TuneSeries], iterations: np.ndarray):
    """Swarm fitness, best coordinates, strategy probabilities and inertia on ``iteration``."""
    import rerun.blueprint as rrb

    span = (
        rrb.TimeRangeBoundary.absolute(seq=0),
        rrb.TimeRangeBoundary.absolute(seq=int(iterations.max(initial=1))),
    )
    shown = [k for k in range(len(TUNE_VIEWS)) if any(s.view == k for s in series)]
    plot_px = nominal_plot_px(*grid_shape(len(shown)))
    views = []
    for k in shown:
        own = [s for s in series if s.view == k]
        traces = tune_traces(own, iterations)
        where = placement(traces, plot_px, robust=False)
        styles = {f"/{s.path}": tune_style(s) for s in own}
        views.append(plot_view(TUNE_VIEWS[k], styles, where, span, TUNE_TIMELINE))
    return rrb.Blueprint(
        rrb.Grid(*views, grid_columns=columns(len(views))),
        rrb.TimePanel(timeline=TUNE_TIMELINE, state="collapsed", play_state="paused"),
        collapse_panels=True,
    )


def log_tune(history: pd.DataFrame, swarm: SwarmTrace, path: Path, recording_id: str) -> Path:
    """Write a tune (history.csv rows and the swarm trace) on an ``iteration`` timeline."""
    import rerun as rr

    series = tune_series(history, swarm)
    rec = rr.RecordingStream("hstrain-tune", recording_id=recording_id)
    rec.save(str(path), default_blueprint=tune_blueprint(series, swarm.iteration))
    index = rr.TimeColumn(TUNE_TIMELINE, sequence=swarm.iteration)
    for s in series:
        rec.log(s.path, tune_style(s), static=True)
    for s in series:
        send_values(rec, rr, s.path, index, s.values)
    rec.disconnect()
    return path
