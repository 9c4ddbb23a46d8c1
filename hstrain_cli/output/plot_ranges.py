"""The y range and the legend corner of a recording's time-series view (docs/recordings.md).

An outlier is a series whose spread (max − min) is more than OUTLIER_RATIO times the median
spread of the view's other series: `rerun_log` gives an outlier loop a view of its own, and a
view of one loop leaves its outliers out of its range (naming them in the title), so one
chattering signal cannot flatten the others. The legend goes into the corner of the plot that
needs the least extra room to stay clear of every sample, at the nominal size of the view in a
1280 × 800 viewer window; a legend taller than MAX_LEGEND_SHARE of the view is hidden.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "CORNERS",
    "Placement",
    "Trace",
    "legend_box",
    "nominal_plot_px",
    "placement",
    "outliers",
]

OUTLIER_RATIO = 5.0
MARGIN_SHARE = 0.04
"""Room left above and below the data, as a share of its range."""
WINDOW_PX = (1280, 800)
CHROME_PX = (0, 94)
"""The viewer's own bars (top, tabs, collapsed time panel) around the views."""
VIEW_FRAME_PX = (34, 45)
"""A view's axis labels and title bar around its plot area (measured in the rerun 0.41 web
viewer at 1280 × 800)."""
LEGEND_ROW_PX, LEGEND_CHAR_PX, LEGEND_EXTRA_PX = 23, 7, 34
"""Legend size in the viewer: one row per series, characters of the longest name, marker and
padding (measured in the rerun 0.41 web viewer)."""
MAX_LEGEND_SHARE = 0.55
CLEARANCE_SHARE = 0.02
"""Room kept between the legend and the nearest sample, as a share of the view's height."""
CORNERS = ("RightTop", "LeftTop", "RightBottom", "LeftBottom")
"""Legend corners, in order of preference when two need the same room."""


@dataclass(frozen=True, eq=False)
class Trace:
    """The samples of one series in a view: times (s), values, legend name."""

    t_s: np.ndarray
    values: np.ndarray
    name: str

    @property
    def spread(self) -> float:
        """max − min of the values."""
        return float(self.values.max() - self.values.min())


@dataclass(frozen=True)
class Placement:
    """Where a view opens: y range, legend corner (None: hidden), the series off its range."""

    low: float
    high: float
    corner: str | None
    off_scale: tuple[Trace, ...]


def outliers(traces: Sequence[Trace]) -> list[bool]:
    """Which of ``traces`` are outliers (see the module docstring)."""
    flags = []
    for k, trace in enumerate(traces):
        others = [t.spread for j, t in enumerate(traces) if j != k]
        reference = float(np.median(others)) if others else 0.0
        flags.append(reference > 0 and trace.spread > OUTLIER_RATIO * reference)
    return flags


def nominal_plot_px(rows: int, columns: int) -> tuple[float, float]:
    """Width and height in pixels of a view's plot area in a grid of ``rows`` × ``columns``."""
    width = (WINDOW_PX[0] - CHROME_PX[0]) / columns - VIEW_FRAME_PX[0]
    height = (WINDOW_PX[1] - CHROME_PX[1]) / rows - VIEW_FRAME_PX[1]
    return width, height


def legend_box(names: Sequence[str], plot_px: tuple[float, float]) -> tuple[float, float]:
    """The legend's width and height as shares of the plot area."""
    width_px = LEGEND_EXTRA_PX + LEGEND_CHAR_PX * max(map(len, names), default=0)
    height_px = LEGEND_ROW_PX * len(names) + LEGEND_EXTRA_PX / 2
    return width_px / plot_px[0], height_px / plot_px[1]


def data_range(traces: Sequence[Trace]) -> tuple[float, float]:
    """The values' range with a margin; a constant series gets ± 1."""
    low = min(float(t.values.min()) for t in traces)
    high = max(float(t.values.max()) for t in traces)
    if high == low:
        return low - 1.0, high + 1.0
    margin = MARGIN_SHARE * (high - low)
    return low - margin, high + margin


def corner_range(
    traces: Sequence[Trace], corner: str, span: tuple[float, float], box: tuple[float, float]
) -> tuple[float, float]:
    """The y range ``span`` widened so that no sample lies under a legend of size ``box`` in
    ``corner`` (time axis from the first to the last sample of the traces)."""
    t0 = min(float(t.t_s.min()) for t in traces)
    t1 = max(float(t.t_s.max()) for t in traces)
    width = box[0] * (t1 - t0)
    inside = (
        (lambda t: t >= t1 - width) if corner.startswith("Right") else (lambda t: t <= t0 + width)
    )
    values = np.concatenate([t.values[inside(t.t_s)] for t in traces])
    low, high = span
    values = values[(values >= low) & (values <= high)]
    if not values.size:
        return span
    share = box[1] + CLEARANCE_SHARE
    if corner.endswith("Top"):
        top = float(values.max())
        return low, max(high, (top - share * low) / (1.0 - share))
    bottom = float(values.min())
    return min(low, (bottom - share * high) / (1.0 - share)), high


def widening(
    traces: Sequence[Trace], span: tuple[float, float], widened: tuple[float, float]
) -> tuple[bool, float]:
    """How much room a legend corner costs: first whether it widens the range of data that
    keeps to one side of zero further across it (a negative speed axis), then the extra height."""
    low = min(float(t.values.min()) for t in traces)
    high = max(float(t.values.max()) for t in traces)
    crosses = (low >= 0 and widened[0] < span[0]) or (high <= 0 and widened[1] > span[1])
    return crosses, (widened[1] - widened[0]) - (span[1] - span[0])


def placement(
    traces: Sequence[Trace], plot_px: tuple[float, float], robust: bool = True
) -> Placement:
    """The range of the typical traces (of all of them unless ``robust``) and the legend
    corner that widens it least."""
    flags = outliers(traces) if robust else [False] * len(traces)
    kept = [t for t, outlier in zip(traces, flags) if not outlier]
    left_out = tuple(t for t, outlier in zip(traces, flags) if outlier)
    span = data_range(kept)
    box = legend_box([t.name for t in traces], plot_px)
    if box[1] > MAX_LEGEND_SHARE or box[0] > 1.0:
        return Placement(*span, None, left_out)
    options = [(corner, corner_range(kept, corner, span, box)) for corner in CORNERS]
    corner, (low, high) = min(options, key=lambda option: widening(kept, span, option[1]))
    if not math.isfinite(low) or not math.isfinite(high):
        return Placement(*span, None, left_out)
    return Placement(low, high, corner, left_out)
