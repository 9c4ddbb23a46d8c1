"""The Rerun recordings read back (model.md §12, docs/recordings.md): timelines, per-method
entities drawn sample by sample, the /track subtree, the measurement views, view ranges and
legends off the data, the delay histogram, blueprints and the tune's swarm."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from hstrain_cli.app import tune_run
from hstrain_cli.app.tune_run import TuneSettings, run_tune
from hstrain_cli.bundled import bundled_file
from hstrain_cli.control.registry import REGISTRY
from hstrain_cli.experiment.result import SimulationResult
from hstrain_cli.experiment.runs import compare
from hstrain_cli.output import plot_ranges
from hstrain_cli.output.plot_ranges import Trace, legend_box, nominal_plot_px, outliers
from hstrain_cli.output.recording_series import RUN_SERIES, RUN_VIEWS, entity_names
from hstrain_cli.output.rerun_log import grid_shape, log_run
from hstrain_cli.output.swarm_trace import SwarmTrace
from hstrain_cli.scenario import load_scenario
from hstrain_cli.units import KMH_PER_MPS

SCALARS = "Scalars:scalars"
CONTAINER_TABS, CONTAINER_GRID = 1, 4  # rerun's ContainerKind values
AGGREGATION_OFF = 1  # rerun's AggregationPolicy.Off
CORNERS = {1: "LeftTop", 2: "RightTop", 3: "LeftBottom", 4: "RightBottom"}  # Corner2D values


def read_store(path: Path, blueprint: bool = False) -> dict[str, dict]:
    """Every entity of the recording (or of its blueprint) -> its rows' columns, merged."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = reader.blueprints()[0] if blueprint else reader.recordings()[0]
    entities: dict[str, dict] = {}
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        merged = entities.setdefault(str(chunk.entity_path), {})
        for name in batch.schema.names:
            merged.setdefault(name, []).extend(batch.column(name).to_pylist())
    return entities


def series(entities: dict, path: str, timeline: str = "sim_time") -> tuple[np.ndarray, np.ndarray]:
    """Times (ns, or sequence numbers) and values (n, k) of a scalar entity, sorted by time."""
    data = entities[path]
    times = np.array(data[timeline], dtype="timedelta64[ns]").astype(np.int64)  # ns or seq
    rows = [row for row in data[SCALARS] if row is not None]
    order = np.argsort(times)
    return times[order], np.array(rows)[order]


def static_component(entities: dict, path: str, component: str) -> list:
    """A static component (names, colours, aggregation) of ``path``."""
    return next(v for v in entities[path][component] if v is not None)


def colour_of(entities: dict, path: str, kind: str = "SeriesLines") -> str:
    """The packed RGBA colour of a series as hex."""
    return f"{static_component(entities, path, f'{kind}:colors')[0]:08x}"


def strict_log(result: SimulationResult, scenario, path: Path) -> Path:
    """log_run with rerun's strict mode on (bad data is an error, not a warning)."""
    import rerun as rr

    strict = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        return log_run(result, scenario, path, recording_id=path.stem)
    finally:
        rr.set_strict_mode(strict)


def short_run(directory: Path, scenario_name: str, seconds: float):
    """A compare of every method over the first ``seconds`` of a bundled scenario, logged."""
    params = directory / "short.toml"
    params.write_text(f"[simulation]\nduration_s = {seconds}\n")
    scenario = load_scenario(bundled_file(scenario_name), params)
    result = compare(scenario)
    return result, scenario, strict_log(result, scenario, directory / "run.rrd")


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[SimulationResult, object, Path]:
    """A 60 s compare of every method on crh3.toml (ideal sensors) and its recording."""
    return short_run(tmp_path_factory.mktemp("run"), "crh3.toml", 60.0)


@pytest.fixture(scope="module")
def realistic(tmp_path_factory) -> tuple[SimulationResult, object, Path]:
    """The same on crh3_realistic.toml: sensors, odometry and balises, actuator dynamics."""
    return short_run(tmp_path_factory.mktemp("realistic"), "crh3_realistic.toml", 60.0)


def blueprint_views(path: Path) -> tuple[dict[str, dict], dict[str, dict]]:
    """The blueprint's views (id -> title, contents, axes, legend, overrides) and containers."""
    store = read_store(path, blueprint=True)
    views: dict[str, dict] = {}
    containers: dict[str, dict] = {}
    for entity, data in store.items():
        parts = entity.strip("/").split("/")
        if parts[0] == "view":
            view = views.setdefault(parts[1], {"overrides": {}})
            first = {k.split(":")[-1]: v[0] for k, v in data.items() if ":" in k}
            if "overrides" in parts:
                target = "/" + "/".join(parts[parts.index("overrides") + 1 : -2])
                view["overrides"].setdefault(target, {}).update(first)
            else:
                view.update(first)
        elif parts[0] == "container":
            containers[parts[1]] = {k.split(":")[-1]: v[0] for k, v in data.items()}
    return views, containers


def tabs_of(path: Path) -> dict[str, list[dict]]:
    """Tab name -> its views, in order."""
    views, containers = blueprint_views(path)
    (tabs,) = [c for c in containers.values() if c["container_kind"] == [CONTAINER_TABS]]
    grids = [containers[ref.split("/")[1]] for ref in tabs["contents"]]
    assert all(g["container_kind"] == [CONTAINER_GRID] for g in grids)
    return {
        g["display_name"][0]: [views[ref.split("/")[1]] for ref in g["contents"]] for g in grids
    }


def time_series(view: dict) -> bool:
    """Whether a blueprint view is a time-series plot."""
    return view["class_identifier"] == ["TimeSeries"]


# --- entities and values --------------------------------------------------------------------------


def test_run_recording_has_one_subtree_per_method(run) -> None:
    result, _, path = run
    entities = read_store(path)
    names = entity_names(result.labels)
    assert names == result.labels  # compare labels are path-safe method names
    for b, (label, name) in enumerate(zip(result.labels, names)):
        times, speed = series(entities, f"/methods/{name}/speed")
        np.testing.assert_array_equal(times, np.round(result.t_s * 1e9).astype(np.int64))
        np.testing.assert_allclose(speed[:, 0], result.v_mps[b] * KMH_PER_MPS, rtol=1e-12)
        _, error = series(entities, f"/methods/{name}/position_error")
        np.testing.assert_allclose(error[:, 0], result.x_ref_m - result.x_m[b], atol=1e-9)
        lines = f"/methods/{name}/speed"
        assert static_component(entities, lines, "SeriesLines:names") == [label]
        colour = REGISTRY[result.methods[b]].colour.lstrip("#")
        assert colour_of(entities, lines) == f"{colour}ff"  # the registry's colour, opaque
    surfaces = {p for p in entities if p.endswith("/surface")}
    assert surfaces == {f"/methods/{m}/surface" for m in ("impso-nftsm", "nftsm")}  # s: NFTSM
    assert not [p for p in entities if p.endswith("/position")]  # the 0-45 km view is gone


def test_every_line_is_drawn_sample_by_sample(run) -> None:
    """Aggregation off: the viewer draws every sample, so chattering shows at any zoom."""
    _, _, path = run
    entities = read_store(path)
    lines = [p for p, data in entities.items() if "SeriesLines:names" in data]
    assert len(lines) > 20
    for path_ in lines:
        assert static_component(entities, path_, "SeriesLines:aggregation_policy") == [
            AGGREGATION_OFF
        ], path_
    overrides = [
        o for view in blueprint_views(path)[0].values() for o in view["overrides"].values()
    ]
    styled = [o for o in overrides if "aggregation_policy" in o]
    assert len(styled) > 20 and all(o["aggregation_policy"] == [AGGREGATION_OFF] for o in styled)


def test_command_samples_the_ato_never_used_are_left_out(run) -> None:
    result, _, path = run
    entities = read_store(path)
    times, control = series(entities, "/methods/nftsm/control")
    used = np.isfinite(result.u_nkn[result.labels.index("nftsm")])
    assert len(times) == used.sum() < result.t_s.size
    assert np.isfinite(control).all()
    assert "sim_time" in entities["/methods/nftsm/speed"]
    assert "step" not in entities["/methods/nftsm/speed"]


def test_truth_and_estimates_are_told_apart_by_colour(run) -> None:
    """Realised delay and true resistance are grey (the truth), a loop's prediction and estimate
    its own colour; the applied force is a paler shade of the loop's command."""
    _, _, path = run
    entities = read_store(path)
    grey = colour_of(entities, "/network/tau_ca", "SeriesPoints")
    assert grey == colour_of(entities, "/methods/nftsm/resistance/true")
    red = REGISTRY["impso-nftsm"].colour.lstrip("#") + "ff"
    assert colour_of(entities, "/methods/impso-nftsm/tau_ca_predicted") == red != grey
    assert colour_of(entities, "/methods/impso-nftsm/resistance/estimate") == red
    command = int(colour_of(entities, "/methods/smar/control")[:6], 16)
    applied = int(colour_of(entities, "/methods/smar/force/applied")[:6], 16)
    channels = [(c >> s) & 255 for c in (command, applied) for s in (16, 8, 0)]
    assert all(p >= c for c, p in zip(channels[:3], channels[3:]))  # lighter in every channel
    assert sum(channels[3:]) > sum(channels[:3])


def test_track_subtree_follows_the_line_at_the_front(run) -> None:
    """Gradient ‰, curvature 1/R, speed limit and tunnels at x_d(t), against time."""
    result, scenario, path = run
    entities = read_store(path)
    line = scenario.line
    x_m = result.x_ref_m
    _, gradient = series(entities, "/track/gradient")
    expected = np.zeros_like(x_m)
    for s in line.gradients:
        expected[(x_m >= s.start_m) & (x_m < s.end_m)] = s.value
    np.testing.assert_array_equal(gradient[:, 0], expected)
    assert set(gradient[:, 0]) >= {0.9}  # the 60 s run is on the first grade
    _, curvature = series(entities, "/track/curvature")
    assert curvature.min() == 0.0  # straight track at the start
    _, limit = series(entities, "/track/speed_limit")
    np.testing.assert_array_equal(limit[:, 0], 350.0)
    assert "/track/balise" not in entities  # crh3.toml places no balises


def lane(entities: dict, path: str) -> tuple[np.ndarray, list]:
    """Times (s) and states of a state lane, in time order."""
    data = entities[path]
    t_s = np.array(data["sim_time"], dtype="timedelta64[ns]").astype(np.int64) / 1e9
    order = np.argsort(t_s)
    return t_s[order], [data["StateChange:state"][k] for k in order]


def test_tunnel_and_balise_lanes_change_where_the_front_passes(realistic, tmp_path) -> None:
    result, scenario, _ = realistic
    x_m = result.x_ref_m
    start_m, end_m = np.round(np.quantile(x_m, [0.25, 0.75]))
    tunnel = type(scenario.line.tunnels[0])(float(start_m), float(end_m))
    line = dataclasses.replace(scenario.line, tunnels=(tunnel,))
    sensors = dataclasses.replace(scenario.sensors, balise_spacing_m=100.0)
    changed = dataclasses.replace(scenario, line=line, sensors=sensors)
    entities = read_store(strict_log(result, changed, tmp_path / "tunnel.rrd"))
    t_s, states = lane(entities, "/track/tunnel")
    name = f"{start_m / 1000:g}–{end_m / 1000:g} km"
    assert states == [[""], [name], [""]]  # "" ends a state: a gap in the lane
    np.testing.assert_allclose(np.interp(t_s[1:], result.t_s, x_m), [start_m, end_m], atol=2.0)
    _, balises = lane(entities, "/track/balise")
    passed = np.floor(x_m / 100.0)
    assert len(balises) == int(passed[-1] - passed[0]) + 1  # one state per balise passed
    assert balises[-1] == [f"{passed[-1] / 10:g} km"]


def test_measurement_views_only_with_a_sensor_model(run, realistic) -> None:
    result, _, path = run
    ideal = read_store(path)
    assert not [p for p in ideal if "measure" in p]
    assert "Measurement" not in tabs_of(path)
    result, scenario, path = realistic
    noisy = read_store(path)
    for b, name in enumerate(entity_names(result.labels)):
        _, speed = series(noisy, f"/methods/{name}/measurement/speed_error")
        used = np.isfinite(result.v_meas_mps[b])
        expected = (result.v_meas_mps[b] - result.v_mps[b])[used] * KMH_PER_MPS
        np.testing.assert_allclose(speed[:, 0], expected, atol=1e-12)
        _, odometry = series(noisy, f"/methods/{name}/measurement/position_error")
        assert odometry.max() > 1.0  # 0.5 % of up to 2 km since the last balise
    measurement = tabs_of(path)["Measurement"]
    assert [v["display_name"][0].split(" (")[0] for v in measurement] == [
        "Speed measurement error v_meas − v",
        "Position measurement error x_meas − x",
    ]
    assert "/methods/smar/force/delivered" in noisy  # actuator dynamics: u_d apart from u_a


def test_delay_histogram_counts_every_delay(run) -> None:
    result, _, path = run
    entities = read_store(path)
    for name, delays in (("tau_sc", result.tau_sc_ms), ("tau_ca", result.tau_ca_ms)):
        data = entities[f"/network/histogram/{name}"]
        counts = np.array(static_component({"x": data}, "x", "BarChart:values")[0]["buffer"])
        assert counts.sum() == np.isfinite(delays).sum()
    network = tabs_of(path)["Network"]
    assert [v["class_identifier"] for v in network] == [["TimeSeries"], ["BarChart"]]


# --- layout ---------------------------------------------------------------------------------------


def test_tabs_and_their_views(run, realistic) -> None:
    result, _, path = run
    tabs = tabs_of(path)
    assert list(tabs) == ["Tracking", "Control", "Resistance", "Network", "Track"]
    assert list(tabs_of(realistic[2])) == [
        "Tracking", "Control", "Resistance", "Network", "Measurement", "Track",
    ]  # fmt: skip
    control = [v["display_name"][0] for v in tabs["Control"]]
    assert [t.split(":")[0] for t in control] == [*result.labels, "impso-nftsm", "nftsm"]
    track = [v["class_identifier"][0] for v in tabs["Track"]]
    assert track == ["TimeSeries"] * 3  # no tunnel in the first minute, no balises
    realistic_track = [v["class_identifier"][0] for v in tabs_of(realistic[2])["Track"]]
    assert realistic_track == ["TimeSeries"] * 3 + ["StateTimeline"]  # balises
    end_ns = round(result.t_s[-1] * 1e9)
    for view in tabs["Tracking"]:
        assert view["view_range"] == [{"start": 0, "end": end_ns}]  # the whole run
        assert view["display_name"][0].endswith(("(km/h)", "(m)"))  # every title has its unit
    store = read_store(path, blueprint=True)
    assert store["/time_panel"]["TimePanelBlueprint:timeline"][0] == ["sim_time"]


def samples_of(entities: dict, contents: list[str]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(times s, values) of each scalar entity of a view."""
    out = []
    for path in contents:
        times, values = series(entities, path)
        out.append((times / 1e9, values[:, 0]))
    return out


@pytest.mark.parametrize("which", ["run", "realistic"])
def test_legends_sit_off_the_data(which, request) -> None:
    """No sample of a view's typical series lies under its legend, at the nominal view size."""
    _, _, path = request.getfixturevalue(which)
    entities = read_store(path)
    checked = 0
    for views in tabs_of(path).values():
        plot_px = nominal_plot_px(*grid_shape(len(views)))
        for view in filter(time_series, views):
            if not view["visible"][0]:
                continue
            contents = view["query"]
            data = samples_of(entities, contents)
            kinds = names_of(entities, contents)
            names = [static_component(entities, p, k)[0] for p, k in zip(contents, kinds)]
            width, height = legend_box(names, plot_px)
            low, high = view["range"][0]
            t0 = min(t.min() for t, _ in data)
            t1 = max(t.max() for t, _ in data)
            corner = CORNERS[view["corner"][0]]
            traces = [Trace(t, v, n) for (t, v), n in zip(data, names)]
            for trace, outlier in zip(traces, outliers(traces)):
                if outlier:
                    continue
                x = (trace.t_s - t0) / (t1 - t0)
                y = (trace.values - low) / (high - low)
                in_x = x >= 1 - width if corner.startswith("Right") else x <= width
                in_y = y >= 1 - height if corner.endswith("Top") else y <= height
                assert not (in_x & in_y).any(), (view["display_name"], trace.name)
            checked += 1
    assert checked >= 8


def names_of(entities: dict, contents: list[str]) -> list[str]:
    """The names component of each entity (lines or points)."""
    return [
        "SeriesLines:names" if "SeriesLines:names" in entities[p] else "SeriesPoints:names"
        for p in contents
    ]


def test_an_outlier_loop_gets_a_view_of_its_own(run, tmp_path) -> None:
    """A loop whose speed error is far larger than the others' is drawn apart, so the others'
    view opens on their own range; a loop's command far beyond its applied force is named in
    the title of the loop's view, which opens on the applied force."""
    result, scenario, _ = run
    wild = dataclasses.replace(result, v_mps=result.v_mps.copy(), u_nkn=result.u_nkn.copy())
    b = result.labels.index("smar")
    wild.v_mps[b] = result.v_ref_mps - 50.0 * (result.v_ref_mps - result.v_mps[b])
    wild.u_nkn[b] = 40.0 * result.u_nkn[b]
    tabs = tabs_of(strict_log(wild, scenario, tmp_path / "wild.rrd"))
    titles = {v["display_name"][0]: v for v in tabs["Tracking"]}
    assert "smar (own scale): Speed error v_d − v (km/h)" in titles
    main = titles["Speed error v_d − v (km/h)"]
    assert "/methods/smar/speed_error" not in main["query"]
    shown = [
        k
        for k, label in enumerate(result.labels)
        if f"/methods/{label}/speed_error" in main["query"]
    ]
    assert shown and b not in shown  # another loop far off the rest may get its own view too
    others = np.concatenate([result.v_ref_mps - result.v_mps[k] for k in shown]) * KMH_PER_MPS
    low, high = main["range"][0]
    assert low <= others.min() and high >= others.max()
    assert high - low < 3 * (others.max() - others.min())  # not the outlier's range
    (smar,) = [v for v in tabs["Control"] if v["display_name"][0].startswith("smar:")]
    assert "off scale" in smar["display_name"][0] and "smar u" in smar["display_name"][0]
    applied = result.u_applied_nkn[b]
    low, high = smar["range"][0]
    assert high - low < 3 * (applied.max() - applied.min())


def test_outliers_and_legend_box() -> None:
    t = np.linspace(0.0, 100.0, 101)
    calm = [Trace(t, np.sin(t) * s, f"loop {s}") for s in (1.0, 1.5, 2.0)]
    wild = Trace(t, 40.0 * np.sin(t), "wild")
    assert outliers([*calm, wild]) == [False, False, False, True]
    assert outliers([calm[0], wild]) == [False, True]  # two loops: the larger one
    assert outliers([calm[0]]) == [False]
    width, height = legend_box(["a", "bbbb"], (400.0, 300.0))
    assert width == pytest.approx((plot_ranges.LEGEND_EXTRA_PX + 4 * 7) / 400.0)
    assert height == pytest.approx((2 * 23 + plot_ranges.LEGEND_EXTRA_PX / 2) / 300.0)
    ramp = Trace(t, t, "ramp")
    where = plot_ranges.placement([ramp], (600.0, 300.0))
    assert where.corner == "LeftTop"  # a rising line leaves the top left free
    many = [Trace(t, t, f"series {k}") for k in range(20)]
    assert plot_ranges.placement(many, (600.0, 300.0)).corner is None  # too tall: hidden


def test_every_series_row_reads_result_arrays_and_has_a_view(run) -> None:
    """Every per-sample array of SimulationResult is read by some row of RUN_SERIES, and every
    row's view is declared (one unit per view, by construction)."""
    result, scenario, _ = run
    n = result.t_s.size
    arrays = {
        f.name
        for f in dataclasses.fields(SimulationResult)
        if isinstance(getattr(result, f.name), np.ndarray)
        and getattr(result, f.name).shape[-1:] == (n,)
    }

    class Reading:
        """Records the attributes a row reads."""

        read: set[str] = set()

        def __getattr__(self, name: str):
            Reading.read.add(name)
            return getattr(result, name)

    for row in RUN_SERIES:
        row.values(Reading(), scenario)
    assert arrays - {"t_s"} <= Reading.read
    keys = {v.key for v in RUN_VIEWS}
    assert {k for row in RUN_SERIES for k in row.view_keys} <= keys


# --- the tune ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tune_dir(tmp_path_factory, crh3_path) -> Path:
    directory = tmp_path_factory.mktemp("tune")
    params = directory / "tune10.toml"
    params.write_text("[simulation]\nduration_s = 10.0\n")
    settings = TuneSettings(
        scenario_file=str(crh3_path),
        params_file=str(params),
        optimizer="impso",
        swarm=5,
        iterations=3,
        seed=7,
    )
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tune_run, "git_commit", lambda: "test")
        patch.setattr(tune_run, "table3", lambda rng, params: __import__("pandas").DataFrame())
        run_tune(settings, directory / "out")
    return directory / "out"


def test_tune_recording_holds_every_particle_per_iteration(tune_dir) -> None:
    entities = read_store(tune_dir / "tune.rrd")
    trace = SwarmTrace.load(tune_dir / "swarm.npz")
    iterations, particles = series(entities, "/fitness/particles", "iteration")
    np.testing.assert_array_equal(iterations, [1, 2, 3])
    assert particles.shape == (3, 5)  # one point per particle per iteration
    np.testing.assert_allclose(particles, np.log10(trace.fitness))
    _, best = series(entities, "/fitness/best", "iteration")
    assert np.all(np.diff(best[:, 0]) <= 0) and np.all(best[:, 0] <= particles.min(axis=1))
    manifest = json.loads((tune_dir / "manifest.json").read_text())
    best_x = np.array(manifest["best_x"])
    for k, name in enumerate(trace.names):
        _, unit = series(entities, f"/best/{name}", "iteration")
        assert unit.min() >= 0.0 and unit.max() <= 1.0
        expected = (best_x[k] - trace.lower[k]) / (trace.upper[k] - trace.lower[k])
        assert unit[-1, 0] == pytest.approx(expected)
    assert len(trace.names) == len(manifest["names"]) - sum(
        n.startswith("neuron_") for n in manifest["names"]
    )
    _, probabilities = series(entities, "/strategy/probability", "iteration")
    np.testing.assert_allclose(probabilities.sum(axis=1), 1.0)
    store = read_store(tune_dir / "tune.rrd", blueprint=True)
    assert store["/time_panel"]["TimePanelBlueprint:timeline"][0] == ["iteration"]
