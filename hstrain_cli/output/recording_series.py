"""What a run's recording holds: its views, its series and their values (docs/recordings.md).

Every quantity of ``run.rrd`` is one row of :data:`RUN_SERIES` (entity, view, values, style) or
of :data:`TRACK_STATES`, and every view one row of :data:`RUN_VIEWS` (title, unit, tab); adding a
quantity is one row, a view one more. Values are computed here from a SimulationResult and its
Scenario, in the units of model.md §12; `rerun_log` writes them. Colours follow one rule: the
truth (reference, true resistance, realised delays) is light grey, a loop's own series have its
method's colour (the registry's, as in the report), paler for a second signal of the same loop.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from hstrain_cli.experiment.result import SimulationResult
from hstrain_cli.output.figures import trace_colour
from hstrain_cli.plant.line import LineSpec, Segment, SegmentTable, segment_table
from hstrain_cli.scenario import Scenario
from hstrain_cli.units import KMH_PER_MPS

__all__ = [
    "RUN_SERIES",
    "RUN_VIEWS",
    "TRACK_STATES",
    "Entity",
    "Series",
    "StateLane",
    "TrackState",
    "View",
    "delay_histograms",
    "entity_names",
    "run_entities",
    "state_lanes",
]

Colour = tuple[int, int, int]
TRUTH_COLOUR: Colour = (128, 128, 128)
"""The reference and every true value: mid grey, visible on the viewer's light and dark themes."""
LIMIT_COLOUR: Colour = (200, 150, 0)
SAMPLE_AGE_COLOUR: Colour = (23, 190, 207)
GRADIENT_COLOUR: Colour = (140, 86, 75)
CURVATURE_COLOUR: Colour = (227, 119, 194)
PALE_SHARE = 0.5
"""How far a loop's second signal (force at the wheels) is mixed towards white."""
HISTOGRAM_MAX_BINS = 120


@dataclass(frozen=True)
class View:
    """One view of the run blueprint: title, the unit of all its series, the tab it sits in.

    ``kind`` is a time-series plot, a state timeline or a bar chart; a ``per_loop`` view is
    repeated for every loop with its own y range.
    """

    key: str
    title: str
    unit: str
    tab: str
    kind: Literal["time", "states", "bars"] = "time"
    per_loop: bool = False


Values = Callable[[SimulationResult, Scenario], np.ndarray]


@dataclass(frozen=True)
class Series:
    """One logged quantity.

    ``values(result, scenario)`` returns (B, N), logged to ``methods/<loop>/<entity>`` for every
    loop and named after its label (plus ``name``), or (N,), logged once to ``<entity>`` and named
    ``name``. ``colour`` "loop" is the loop's method colour, "pale" a paler shade of it, else a
    fixed colour. ``when`` keeps a series to the scenarios it applies to (a sensor model on).
    """

    entity: str
    views: str | tuple[str, ...]
    values: Values
    name: str = ""
    style: Literal["line", "step", "points"] = "line"
    colour: Literal["loop", "pale"] | Colour = "loop"
    when: Callable[[Scenario], bool] | None = None

    @property
    def view_keys(self) -> tuple[str, ...]:
        """The views the series is drawn in."""
        return (self.views,) if isinstance(self.views, str) else self.views


def of(attribute: str, scale: float = 1.0) -> Values:
    """``scale * result.<attribute>``."""
    return lambda result, scenario: scale * getattr(result, attribute)


def minus(attribute: str, other: str, scale: float = 1.0) -> Values:
    """``scale * (result.<attribute> - result.<other>)``."""
    return lambda result, scenario: scale * (getattr(result, attribute) - getattr(result, other))


def gradient_table(line: LineSpec) -> SegmentTable:
    """The line's gradient in ‰ (uphill positive), 0 where none is given (model.md §2)."""
    return segment_table(line.gradients)


def curvature_table(line: LineSpec) -> SegmentTable:
    """The curvature 1/R of the line in 1/km, 0 on straight track."""
    return segment_table([Segment(s.start_m, s.end_m, 1000.0 / s.value) for s in line.curves])


def speed_limit_table(line: LineSpec) -> SegmentTable:
    """The speed limit in km/h, NaN where the line sets none."""
    return segment_table(line.speed_limits, outside=np.nan)


def at_front(table: Callable[[LineSpec], SegmentTable]) -> Values:
    """A line table read at the train's front on the reference, x_d(t) (N,).

    Every tracking loop's front is within its position error (metres) of x_d, while the track
    changes over hundreds of metres; x_d is the same for all loops and defined after a loop froze.
    """
    return lambda result, scenario: table(scenario.line).lookup(result.x_ref_m)


def sensor_model_on(scenario: Scenario) -> bool:
    """Whether the ATO sees measurements that differ from the true state (model.md §2)."""
    return not scenario.sensors.ideal


def actuator_dynamic(scenario: Scenario) -> bool:
    """Whether the force at the wheels lags the applied one (model.md §4)."""
    return scenario.actuator.dynamic


def train_of_cars(scenario: Scenario) -> bool:
    """Whether the plant is a chain of cars on couplers (model.md §2)."""
    return scenario.train.model == "cars"


RUN_VIEWS: tuple[View, ...] = (
    View("speed", "Speed v and reference v_d (grey)", "km/h", "Tracking"),
    View("speed_error", "Speed error v_d − v", "km/h", "Tracking"),
    View("position_error", "Position error x_d − x", "m", "Tracking"),
    View("control", "Command u (step) and force at the actuator u_a (paler)", "N/kN", "Control",
         per_loop=True),
    View("surface", "Sliding surface s (Eq. 19)", "m/s", "Control", per_loop=True),
    View("resistance", "Resistance f + f_l: true (grey) and the controller's estimate", "N/kN",
         "Resistance", per_loop=True),
    View("couplers", "Coupler tension: largest |F| over the couplers and RMS (paler)", "kN",
         "Couplers", per_loop=True),
    View("delays", "Delays: τ_sc and realised τ_ca (points), predicted τ̂_ca (lines)", "ms",
         "Network"),
    View("delay_histogram", "Delays over the run (histogram)", "ms", "Network", "bars"),
    View("speed_measurement", "Speed measurement error v_meas − v", "km/h", "Measurement"),
    View("position_measurement", "Position measurement error x_meas − x (odometry, reset at "
         "balises)", "m", "Measurement"),
    View("gradient", "Gradient at the train's front (uphill > 0)", "‰", "Track"),
    View("curvature", "Curvature 1/R at the train's front", "1/km", "Track"),
    View("track_speed", "Speed limit at the train's front and reference speed v_d", "km/h",
         "Track"),
    View("track_states", "Tunnels and balises at the train's front", "", "Track", "states"),
)  # fmt: skip
"""Every view of run.rrd, tab by tab in order (model.md §12)."""

KMH = KMH_PER_MPS
RUN_SERIES: tuple[Series, ...] = (
    Series("reference/speed", ("speed", "track_speed"), of("v_ref_mps", KMH), "reference v_d",
           colour=TRUTH_COLOUR),
    Series("track/speed_limit", "track_speed", at_front(speed_limit_table),
           "speed limit", "step", LIMIT_COLOUR),
    Series("speed", "speed", of("v_mps", KMH)),
    Series("speed_error", "speed_error", minus("v_ref_mps", "v_mps", KMH)),
    Series("position_error", "position_error", minus("x_ref_m", "x_m")),
    Series("control", "control", of("u_nkn"), "u", style="step"),
    Series("force/applied", "control", of("u_applied_nkn"), "u_a", colour="pale"),
    Series("force/delivered", "control", of("u_delivered_nkn"), "u_d at the wheels",
           colour=TRUTH_COLOUR, when=actuator_dynamic),
    Series("surface", "surface", of("s"), "s"),
    Series("resistance/true", "resistance", of("f_true_nkn"), "true", colour=TRUTH_COLOUR),
    Series("resistance/estimate", "resistance", of("f_hat_nkn"), "estimate"),
    Series("couplers/largest", "couplers", of("coupler_force_max_kn"), "largest |F|",
           when=train_of_cars),
    Series("couplers/rms", "couplers", of("coupler_force_rms_kn"), "RMS", colour="pale",
           when=train_of_cars),
    Series("network/tau_sc", "delays", of("tau_sc_ms"), "τ_sc sample age", "points",
           SAMPLE_AGE_COLOUR),
    Series("network/tau_ca", "delays", of("tau_ca_ms"), "τ_ca realised", "points", TRUTH_COLOUR),
    Series("tau_ca_predicted", "delays", of("tau_ca_pred_ms"), "τ̂_ca predicted"),
    Series("measurement/speed_error", "speed_measurement", minus("v_meas_mps", "v_mps", KMH),
           when=sensor_model_on),
    Series("measurement/position_error", "position_measurement", minus("x_meas_m", "x_m"),
           when=sensor_model_on),
    Series("track/gradient", "gradient", at_front(gradient_table), "gradient", "step",
           GRADIENT_COLOUR),
    Series("track/curvature", "curvature", at_front(curvature_table), "1/R", "step",
           CURVATURE_COLOUR),
)  # fmt: skip
"""Every time series of run.rrd; a new quantity is one more row."""


def entity_names(labels: Sequence[str]) -> list[str]:
    """One entity path part per loop: the label made path-safe; repeated labels get ``-<loop>``."""
    slugs = [re.sub(r"[^A-Za-z0-9_.-]+", "-", label).strip("-") for label in labels]
    return [f"{s}-{b}" if slugs.count(s) > 1 else s for b, s in enumerate(slugs)]


def rgb(colour: str) -> Colour:
    """A matplotlib colour (hex or 'tab:' name) as 0-255 RGB."""
    from matplotlib.colors import to_rgb

    return tuple(round(255 * c) for c in to_rgb(colour))


def paler(colour: Colour) -> Colour:
    """``colour`` mixed PALE_SHARE of the way towards white."""
    return tuple(round(c + PALE_SHARE * (255 - c)) for c in colour)


@dataclass(frozen=True, eq=False)
class Entity:
    """One logged series: path, row, legend name, colour, the loop it belongs to (None: the
    batch), and its times (s) and values at the samples where it has one."""

    path: str
    series: Series
    name: str
    colour: Colour
    loop: int | None
    t_s: np.ndarray
    values: np.ndarray


def series_entities(
    series: Series, values: np.ndarray, t_s: np.ndarray, result: SimulationResult
) -> list[Entity]:
    """The entities of one row: one per loop for (B, N) values, else one."""
    if values.ndim == 1:
        colour = series.colour if isinstance(series.colour, tuple) else TRUTH_COLOUR
        return [Entity(series.entity, series, series.name, colour, None, t_s, values)]
    entities = []
    for b, (part, label) in enumerate(zip(entity_names(result.labels), result.labels)):
        colour = rgb(trace_colour(label, b))
        if isinstance(series.colour, tuple):
            colour = series.colour
        elif series.colour == "pale":
            colour = paler(colour)
        name = " ".join(filter(None, (label, series.name)))
        path = f"methods/{part}/{series.entity}"
        entities.append(Entity(path, series, name, colour, b, t_s, values[b]))
    return entities


def run_entities(result: SimulationResult, scenario: Scenario) -> list[Entity]:
    """Every series of the recording that applies to ``scenario`` and has a value somewhere,
    each cut to its finite samples (a sample the ATO never used is not logged)."""
    entities: list[Entity] = []
    for series in RUN_SERIES:
        if series.when is None or series.when(scenario):
            values = np.asarray(series.values(result, scenario), dtype=float)
            entities += series_entities(series, values, result.t_s, result)
    kept = []
    for e in entities:
        finite = np.isfinite(e.values)
        if finite.any():
            kept.append(Entity(e.path, e.series, e.name, e.colour, e.loop, e.t_s[finite],
                               e.values[finite]))  # fmt: skip
    return kept


# --- the track's discrete features: state lanes -------------------------------------------------


@dataclass(frozen=True)
class TrackState:
    """A lane of the track view: the label of the feature at each position ("": none, a gap)."""

    entity: str
    labels: Callable[[Scenario, np.ndarray], list[str]]
    when: Callable[[Scenario], bool] | None = None


def tunnel_labels(scenario: Scenario, x_m: np.ndarray) -> list[str]:
    """The tunnel the front is in, as "<start>–<end> km", "" in the open."""
    tunnels = scenario.line.tunnels
    index = segment_table([Segment(s.start_m, s.end_m, k) for k, s in enumerate(tunnels)], -1.0)
    names = [f"{s.start_m / 1000:g}–{s.end_m / 1000:g} km" for s in tunnels]
    return [names[int(k)] if k >= 0 else "" for k in index.lookup(x_m)]


def balise_labels(scenario: Scenario, x_m: np.ndarray) -> list[str]:
    """The last balise group the front passed, as "<position> km" (one lane state per passage)."""
    spacing_m = scenario.sensors.balise_spacing_m
    passed = np.floor(x_m / spacing_m) * spacing_m
    return [f"{p / 1000:g} km" for p in passed]


def has_balises(scenario: Scenario) -> bool:
    """Whether the scenario places balises (model.md §2)."""
    return scenario.sensors.balise_spacing_m > 0


TRACK_STATES: tuple[TrackState, ...] = (
    TrackState("track/tunnel", tunnel_labels),
    TrackState("track/balise", balise_labels, when=has_balises),
)
"""The state lanes of the Track tab, at the front on the reference x_d(t)."""


@dataclass(frozen=True, eq=False)
class StateLane:
    """A lane as logged: the times (s) where the label changes and the new labels."""

    path: str
    t_s: np.ndarray
    states: list[str]


def changes(labels: Sequence[str]) -> list[int]:
    """Indices where ``labels`` differs from the label before (always 0)."""
    return [k for k in range(len(labels)) if k == 0 or labels[k] != labels[k - 1]]


def state_lanes(result: SimulationResult, scenario: Scenario) -> list[StateLane]:
    """The lanes that apply to ``scenario`` and hold some feature."""
    lanes = []
    for lane in TRACK_STATES:
        if lane.when is not None and not lane.when(scenario):
            continue
        labels = lane.labels(scenario, result.x_ref_m)
        if any(labels):
            at = changes(labels)
            lanes.append(StateLane(lane.entity, result.t_s[at], [labels[k] for k in at]))
    return lanes


# --- the delays' distribution --------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Histogram:
    """Counts of a delay per bin: bin centres and widths in ms."""

    path: str
    colour: Colour
    centres_ms: np.ndarray
    widths_ms: np.ndarray
    counts: np.ndarray


DELAY_HISTOGRAMS = (
    ("network/histogram/tau_sc", "tau_sc_ms", SAMPLE_AGE_COLOUR),
    ("network/histogram/tau_ca", "tau_ca_ms", TRUTH_COLOUR),
)
"""The delays whose distribution the Network tab shows: entity, SimulationResult array, colour."""


def delay_edges_ms(samples: np.ndarray) -> np.ndarray:
    """Common bin edges: whole milliseconds (the network's resolution, model.md §3), wider bins
    when the delays span more than HISTOGRAM_MAX_BINS ms."""
    low, high = np.floor(samples.min()), np.ceil(samples.max()) + 1.0
    width = max(1.0, np.ceil((high - low) / HISTOGRAM_MAX_BINS))
    return np.arange(low, high + width, width)


def delay_histograms(result: SimulationResult) -> list[Histogram]:
    """τ_sc and the realised τ_ca counted in common bins (empty if no delay was recorded)."""
    arrays = [getattr(result, attribute) for _, attribute, _ in DELAY_HISTOGRAMS]
    finite = [a[np.isfinite(a)] for a in arrays]
    if not any(a.size for a in finite):
        return []
    edges = delay_edges_ms(np.concatenate(finite))
    centres, widths = 0.5 * (edges[1:] + edges[:-1]), np.diff(edges)
    return [
        Histogram(path, colour, centres, widths, np.histogram(samples, edges)[0].astype(float))
        for (path, _, colour), samples in zip(DELAY_HISTOGRAMS, finite)
        if samples.size
    ]
