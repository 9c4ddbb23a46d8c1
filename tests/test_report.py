"""Tests of hstrain_cli.output.report: files, figures, parse-back of tables, bad inputs."""

from __future__ import annotations

import base64
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from spec_tables import TABLE4_ROWS

from hstrain_cli.errors import HstrainError
from hstrain_cli.experiment.result import MEASUREMENT_COLUMNS
from hstrain_cli.output import figures, report_figures, runs_io
from hstrain_cli.output.report import write_report

METHODS = ("impso-nftsm", "nftsm", "rbfnn", "smar", "pid")
NO_COMP = "impso-nftsm (no compensation)"
METRICS = tuple(TABLE4_ROWS)
TUNED = "scenarios/crh3.tuned.toml"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MIN_PNG_BYTES = 5_000


# --- synthetic run directories ------------------------------------------------------------------


def reference_speed_kmh(kind: str, t_s: np.ndarray) -> np.ndarray:
    """A sine, or a traction-cruise-brake trapezoid, in km/h."""
    if kind == "sine":
        return 150.0 + 50.0 * np.sin(2.0 * np.pi * t_s / 60.0)
    return np.clip(np.minimum(t_s, t_s[-1] - t_s) * 1.5, 0.0, 300.0)


def loop_rows(label: str, kind: str, t_s: np.ndarray, rng: np.random.Generator) -> pd.DataFrame:
    """One closed loop's rows in the timeseries.csv layout, NaN where a method lacks a value."""
    n = t_s.size
    v_ref = reference_speed_kmh(kind, t_s)
    v = v_ref + rng.normal(0.0, 2.0, n).cumsum() * 0.05
    dt = t_s[1] - t_s[0]
    ours = label.startswith("impso-nftsm")
    f_true = 1.0 + 0.01 * v + rng.normal(0.0, 0.05, n)
    frame = pd.DataFrame(
        {
            "method": label,
            "t_s": t_s,
            "x_m": np.cumsum(v / 3.6) * dt,
            "x_ref_m": np.cumsum(v_ref / 3.6) * dt,
            "v_kmh": v,
            "v_ref_kmh": v_ref,
            "u_nkn": rng.normal(0.0, 5.0, n).cumsum(),
            "u_applied_nkn": rng.normal(0.0, 5.0, n).cumsum(),
            "tau_sc_ms": rng.uniform(60.0, 80.0, n),
            "tau_ca_ms": np.where(rng.random(n) < 0.05, np.nan, rng.uniform(60.0, 200.0, n)),
            "tau_ca_pred_ms": rng.uniform(80.0, 150.0, n) if ours else np.nan,
            "f_true_nkn": f_true,
            "f_hat_nkn": f_true + rng.normal(0.0, 0.2, n) if label != "smar" else np.nan,
            "s": rng.normal(0.0, 1.0, n) if "nftsm" in label else np.nan,
        }
    )
    frame["x_meas_m"], frame["v_meas_kmh"] = frame["x_m"], frame["v_kmh"]
    frame["u_delivered_nkn"] = frame["u_applied_nkn"]
    return frame


def synthetic_table4(labels: tuple[str, ...], rng: np.random.Generator) -> pd.DataFrame:
    """Values spanning many decades (to exercise %.4g), one missing, diverged as 0/1."""
    values = {
        label: rng.uniform(1.0, 10.0, len(METRICS)) * 10.0 ** rng.integers(-8, 4, len(METRICS))
        for label in labels
    }
    table = pd.DataFrame(values, index=pd.Index(METRICS, name="metric"))
    table.loc["diverged"] = 0.0
    table.iloc[2, -1] = np.nan
    return table.reset_index()


def manifest(
    command: str,
    kind: str,
    labels,
    period_ms=64,
    compensation=True,
    optimizer=None,
    params_file="",
):
    """A manifest.json body in the model.md §12 layout (empty ``params_file``: printed)."""
    body = {
        "hstrain_version": "0.1.0",
        "command": command,
        "argv": ["hstrain", command],
        "scenario_file": f"scenarios/{kind}.toml",
        "params_file": params_file,
        "scenario": {
            "name": f"crh3-{kind}",
            "seed": 7,
            "train": {"cars": 8},
            "line": {"length_m": 80000.0},
            "reference": {"kind": kind},
            "network": {"characteristic_period_ms": period_ms, "compensation": compensation},
            "controllers": {},
        },
        "seed": 7,
        "labels": list(labels),
        "methods": list(labels),
        "compensation": compensation,
        "packages": {"numpy": np.__version__},
    }
    if optimizer is not None:
        body["optimizer"] = optimizer
    return body


def loop_run(directory: Path, command: str, kind: str, labels, **options) -> Path:
    """A simulate or compare run directory with timeseries.csv and table4.csv."""
    directory.mkdir(parents=True)
    rng = np.random.default_rng(abs(hash(directory.name)) % 2**32)
    (directory / "manifest.json").write_text(json.dumps(manifest(command, kind, labels, **options)))
    t_s = np.arange(0.0, 240.0, 0.5)
    frames = [loop_rows(label, kind, t_s, rng) for label in labels]
    pd.concat(frames, ignore_index=True).to_csv(directory / "timeseries.csv", index=False)
    synthetic_table4(tuple(labels), rng).to_csv(directory / "table4.csv", index=False)
    return directory


def tune_run(directory: Path, optimizer: str) -> Path:
    """A tune run directory with history.csv, table3.csv and tuned.toml."""
    directory.mkdir(parents=True)
    manifest_body = manifest("tune", "multi-mode", [], optimizer=optimizer)
    (directory / "manifest.json").write_text(json.dumps(manifest_body))
    iteration = np.arange(80)
    best = 5_000.0 * np.exp(-iteration / (10.0 if optimizer == "impso" else 25.0)) + 100.0
    history = pd.DataFrame(
        {"iteration": iteration, "best_fitness": best, "mean_fitness": 2.0 * best, "inertia": 0.5}
    )
    if optimizer == "impso":
        history = history.assign(p_s1=0.25, p_s2=0.25, p_s3=0.25, p_s4=0.25)
    history.to_csv(directory / "history.csv", index=False)
    table3 = pd.DataFrame(
        {
            "neurons": [3, 8, 13],
            "approximation_error": [0.91234, 0.51111, 0.33333],
            "train_time_s": [1.1111e-5, 2.2222e-5, 3.3333e-5],
        }
    )
    table3.to_csv(directory / "table3.csv", index=False)
    (directory / "tuned.toml").write_text('[controllers.impso-nftsm]\nK1 = 12.5\nneurons = "13"\n')
    return directory


def build_sweep(root: Path) -> Path:
    """A folder of runs: multi-mode and sine compares, compensation on/off at 128 ms, tunes."""
    loop_run(root / "compare-mm", "compare", "multi-mode", METHODS)
    loop_run(root / "compare-sine", "compare", "sine", METHODS)
    loop_run(root / "sim-on-128", "simulate", "sine", ["impso-nftsm"], period_ms=128)
    loop_run(
        root / "sim-off-128", "simulate", "sine", ["impso-nftsm"], period_ms=128, compensation=False
    )
    tune_run(root / "tune-impso", "impso")
    tune_run(root / "tune-pso", "pso")
    return root


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    """A fresh sweep folder, for tests that change it."""
    return build_sweep(tmp_path / "sweep")


@pytest.fixture(scope="module")
def reported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A sweep folder reported once: (folder, report.md, report.html), read-only for tests."""
    root = build_sweep(tmp_path_factory.mktemp("reported") / "sweep")
    return (root, *write_report(root))


# --- parsing the report back --------------------------------------------------------------------


def markdown_tables(text: str) -> dict[str, list[dict[str, str]]]:
    """Every pipe table of a Markdown text, keyed by the heading above it, as row dicts."""
    tables: dict[str, list[dict[str, str]]] = {}
    heading = ""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("#"):
            heading = lines[i].lstrip("#").strip()
        if not lines[i].startswith("|"):
            i += 1
            continue
        block = []
        while i < len(lines) and lines[i].startswith("|"):
            cells = re.split(r"(?<!\\)\|", lines[i].strip()[1:-1])
            block.append([cell.strip().replace("\\|", "|") for cell in cells])
            i += 1
        header, rows = block[0], block[2:]
        tables[heading] = [dict(zip(header, row, strict=True)) for row in rows]
    return tables


def parse_number(text: str) -> float:
    """A report cell back to a float (the missing mark is NaN)."""
    return math.nan if text == "—" else float(text)


def same_at_4g(printed: str, value: float) -> bool:
    """Whether a printed cell equals ``value`` rounded to four significant digits."""
    expected = float(f"{value:.4g}")
    parsed = parse_number(printed)
    return (math.isnan(parsed) and math.isnan(expected)) or parsed == expected


def assert_valid_png(data: bytes) -> None:
    """PNG signature and a size no blank or failed figure reaches."""
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > MIN_PNG_BYTES


def figure_files(root: Path) -> set[str]:
    """Names of the PNGs under root/figures."""
    return {file.name for file in (root / "figures").glob("*.png")}


def run_table(tables: dict[str, list[dict[str, str]]], kind: str, run: str) -> list[dict[str, str]]:
    """The one table headed ``<kind> — run `<run>` (...)``."""
    prefix = f"{kind} — run `{run}` ("
    [heading] = [heading for heading in tables if heading.startswith(prefix)]
    return tables[heading]


def compensation_pair(root: Path, period_ms: float, params_file: str = "") -> None:
    """A simulate run of impso-nftsm with compensation on and one with it off."""
    stem = f"{period_ms:g}-{Path(params_file).stem or 'printed'}"
    loop_run(
        root / f"on-{stem}",
        "simulate",
        "sine",
        ["impso-nftsm"],
        period_ms=period_ms,
        params_file=params_file,
    )
    loop_run(
        root / f"off-{stem}",
        "simulate",
        "sine",
        [NO_COMP],
        period_ms=period_ms,
        compensation=False,
        params_file=params_file,
    )


# --- tests --------------------------------------------------------------------------------------


def test_writes_markdown_and_html(reported: tuple[Path, Path, Path]) -> None:
    sweep, md, page = reported
    assert (md, page) == (sweep / "report.md", sweep / "report.html")
    assert md.read_text().startswith("# hstrain report")
    assert page.read_text().startswith("<!DOCTYPE html>")
    assert not list(sweep.glob(".report-*"))


def test_every_html_image_is_embedded_or_exists(reported: tuple[Path, Path, Path]) -> None:
    sweep, _, page = reported
    sources = re.findall(r'<img src="([^"]+)"', page.read_text())
    assert len(sources) == len(figure_files(sweep)) > 0
    for source in sources:
        if source.startswith("data:image/png;base64,"):
            assert_valid_png(base64.b64decode(source.split(",", 1)[1]))
        else:
            assert (sweep / source).is_file()


def test_markdown_images_exist(reported: tuple[Path, Path, Path]) -> None:
    sweep, md, _ = reported
    targets = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md.read_text())
    assert targets
    for target in targets:
        assert (sweep / target).is_file()


def test_figures_are_valid_pngs_for_the_data_present(reported: tuple[Path, Path, Path]) -> None:
    sweep, _, _ = reported
    assert figure_files(sweep) == {
        "figure3_compensation_printed.png",
        "figure4_sine_compare-sine.png",
        "figure5_multimode_compare-mm.png",
        "tuning_convergence.png",
        "delay_predictor_compare-mm.png",
        "rbf_resistance_compare-mm.png",
    }
    for file in (sweep / "figures").glob("*.png"):
        assert_valid_png(file.read_bytes())


@pytest.mark.parametrize("run", ["compare-mm", "compare-sine", "sim-on-128", "sim-off-128"])
def test_table4_numbers_parse_back_to_table4_csv(
    reported: tuple[Path, Path, Path], run: str
) -> None:
    sweep, md, _ = reported
    tables = markdown_tables(md.read_text())
    printed = run_table(tables, "Table 4", run) + run_table(tables, "Extra metrics", run)
    expected = pd.read_csv(sweep / run / "table4.csv", index_col="metric")
    metres = ["max_position_error_m", "min_position_error_m", "mean_position_error_m"]
    in_km = [row for row in printed if row["metric"] not in metres]
    assert [row["metric"] for row in in_km] == list(expected.index)
    for row in in_km:
        for label in expected.columns:
            assert same_at_4g(row[label], expected.at[row["metric"], label]), (row, label)
    in_m = {row["metric"]: row for row in printed if row["metric"] in metres}
    assert list(in_m) == metres
    for metric, row in in_m.items():
        km = metric.removesuffix("_m") + "_km"
        assert row["quantity"].endswith("(m)")
        for label in expected.columns:
            assert same_at_4g(row[label], 1000.0 * expected.at[km, label]), (row, label)


def test_paper_table4_beside_multimode_only(reported: tuple[Path, Path, Path]) -> None:
    _, md, _ = reported
    tables = markdown_tables(md.read_text())
    multimode = {row["metric"]: row for row in run_table(tables, "Table 4", "compare-mm")}
    assert multimode["max_speed_error_kmh"]["nftsm (paper)"] == "94.506"
    assert float(multimode["min_speed_error_kmh"]["impso-nftsm (paper)"]) == 9.724e-8
    assert float(multimode["mean_position_error_km"]["smar (paper)"]) == 0.02
    sine_header = run_table(tables, "Table 4", "compare-sine")[0]
    assert not [column for column in sine_header if column.endswith("(paper)")]


def test_table3_beside_paper(reported: tuple[Path, Path, Path]) -> None:
    sweep, md, _ = reported
    tables = markdown_tables(md.read_text())
    rows = {row["neurons"]: row for row in run_table(tables, "Table 3", "tune-impso")}
    ours = pd.read_csv(sweep / "tune-impso" / "table3.csv")
    for neurons, error, time_s in ours.itertuples(index=False):
        assert same_at_4g(rows[str(neurons)]["approximation error"], error)
        assert same_at_4g(rows[str(neurons)]["training time (s)"], time_s)
    assert float(rows["13"]["approximation error (paper)"]) == 0.358
    assert float(rows["17"]["training time (s) (paper)"]) == 3.7213e-5
    assert rows["17"]["approximation error"] == "—"
    assert rows["8"]["approximation error (paper)"] == "—"


def test_lone_tune_dir_gives_only_convergence(tmp_path: Path) -> None:
    run = tune_run(tmp_path / "tune", "impso")
    md, _ = write_report(run)
    assert figure_files(run) == {"tuning_convergence.png"}
    text = md.read_text()
    assert "Figure 5" not in text and "Table 4" not in text
    assert "Table 3 — run `tune`" in text and "K1 = 12.5" in text


def test_multimode_compare_alone_has_no_compensation_or_sine_figure(tmp_path: Path) -> None:
    run = loop_run(tmp_path / "mm", "compare", "multi-mode", METHODS)
    write_report(run)
    names = figure_files(run)
    assert "figure5_multimode_mm.png" in names
    assert not [name for name in names if name.startswith(("figure3", "figure4", "tuning"))]


def test_compensation_figure_needs_both_loops(tmp_path: Path) -> None:
    loop_run(tmp_path / "on", "simulate", "sine", ["impso-nftsm"], period_ms=128)
    write_report(tmp_path)
    assert not [name for name in figure_files(tmp_path) if name.startswith("figure3")]


def test_compensation_figure_from_one_run_holding_both_labels(tmp_path: Path) -> None:
    run = loop_run(tmp_path / "both", "compare", "sine", ["impso-nftsm", NO_COMP])
    write_report(run)
    assert "figure3_compensation_printed.png" in figure_files(run)


def test_compensation_groups_pair_by_period(sweep: Path) -> None:
    loop_run(sweep / "sim-on-64", "simulate", "sine", ["impso-nftsm"], period_ms=64)
    loop_run(sweep / "sim-off-64", "simulate", "sine", [NO_COMP], period_ms=64, compensation=False)
    groups = report_figures.compensation_groups(runs_io.reported_runs(sweep)[0])
    assert list(groups) == [""]
    assert [title for title, _ in groups[""]] == [
        "T_c = 64 ms (sine reference)",
        "T_c = 128 ms (sine reference)",
    ]
    for _, frame in groups[""]:
        assert list(frame["method"].unique()) == ["impso-nftsm", NO_COMP]


def test_printed_and_tuned_pairs_give_one_figure3_each(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    compensation_pair(tmp_path, 128)
    compensation_pair(tmp_path, 64, TUNED)
    compensation_pair(tmp_path, 128, TUNED)
    # A printed uncompensated run at 64 ms: pairing it with the tuned compensated one is wrong.
    loop_run(
        tmp_path / "lone-off-64", "simulate", "sine", [NO_COMP], period_ms=64, compensation=False
    )
    drawn = {}

    def recording(*args, **kwargs):
        fig = build(*args, **kwargs)
        drawn[fig.get_suptitle()] = fig
        return fig

    build = figures.build_figure
    monkeypatch.setattr(figures, "build_figure", recording)
    md, _ = write_report(tmp_path)
    assert {name for name in figure_files(tmp_path) if name.startswith("figure3")} == {
        "figure3_compensation_printed.png",
        "figure3_compensation_crh3.tuned.png",
    }
    for name in ("figure3_compensation_printed.png", "figure3_compensation_crh3.tuned.png"):
        assert_valid_png((tmp_path / "figures" / name).read_bytes())
    text = md.read_text()
    assert "### Figure 3 equivalent: delay compensation — printed parameters" in text
    assert "### Figure 3 equivalent: delay compensation — parameters from crh3.tuned.toml" in text

    printed = drawn["Delay compensation of impso-nftsm — printed parameters"]
    tuned = drawn["Delay compensation of impso-nftsm — parameters from crh3.tuned.toml"]
    for fig, periods in ((printed, [128]), (tuned, [64, 128])):
        axes = fig.axes
        assert len(axes) == 2 * len(periods)
        speed, error = axes[: len(periods)], axes[len(periods) :]
        assert [ax.get_ylabel() for ax in speed] == [figures.SPEED_LABEL] * len(periods)
        assert [ax.get_ylabel() for ax in error] == [figures.SPEED_ERROR_LABEL] * len(periods)
        assert [ax.get_title() for ax in error] == [
            f"T_c = {period} ms (sine reference): speed error" for period in periods
        ]
        for ax in error:
            assert sorted(line.get_label() for line in ax.get_lines()) == ["impso-nftsm", NO_COMP]

    # The tuned 64 ms error panel plots v_d − v of the tuned runs, not of the lone printed one.
    expected = {}
    for directory, label in (("on-64-crh3.tuned", "impso-nftsm"), ("off-64-crh3.tuned", NO_COMP)):
        rows = pd.read_csv(tmp_path / directory / "timeseries.csv")
        expected[label] = (rows["v_ref_kmh"] - rows["v_kmh"]).to_numpy()
    for line in tuned.axes[2].get_lines():
        np.testing.assert_allclose(line.get_ydata(), expected[line.get_label()])


def test_same_params_file_name_in_two_folders_gives_two_figure3_files(tmp_path: Path) -> None:
    compensation_pair(tmp_path / "a", 64, "one/tuned.toml")
    compensation_pair(tmp_path / "b", 64, "two/tuned.toml")
    runs = [run for folder in ("a", "b") for run in runs_io.reported_runs(tmp_path / folder)[0]]
    jobs = [job for job in report_figures.figure_jobs(runs) if job.file.startswith("figure3")]
    assert [job.file for job in jobs] == [
        "figure3_compensation_tuned.png",
        "figure3_compensation_tuned-2.png",
    ]
    assert "`one/tuned.toml`" in jobs[0].caption and "`two/tuned.toml`" in jobs[1].caption


def test_runs_are_labelled_with_their_parameter_set(tmp_path: Path) -> None:
    loop_run(tmp_path / "mm-printed", "compare", "multi-mode", METHODS)
    loop_run(tmp_path / "sine-tuned", "compare", "sine", METHODS, params_file=TUNED)
    md, _ = write_report(tmp_path)
    text = md.read_text()
    tables = markdown_tables(text)
    parameters = {row["run"]: row["parameters"] for row in tables["Runs"]}
    assert parameters == {"mm-printed": "printed", "sine-tuned": "crh3.tuned.toml"}
    assert "Table 4 — run `mm-printed` (scenario crh3-multi-mode, printed parameters)" in tables
    assert (
        "Table 4 — run `sine-tuned` (scenario crh3-sine, parameters from crh3.tuned.toml)" in tables
    )
    assert (
        "Speed tracking under a sine wave (paper Figure 4), run `sine-tuned` "
        "(scenario crh3-sine, parameters from crh3.tuned.toml)" in text
    )
    assert "run `mm-printed` (scenario crh3-multi-mode, printed parameters)." in text


def test_build_figure_needs_whole_rows() -> None:
    panel = figures.Panel("p", "y", ())
    assert len(figures.build_figure([panel] * 4, "grid", columns=2).axes) == 4
    with pytest.raises(ValueError, match="3 panel"):
        figures.build_figure([panel] * 3, "grid", columns=2)


@pytest.mark.parametrize("kind", ["missing", "file", "empty"])
def test_bad_input_names_the_path(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "target"
    if kind == "file":
        path.write_text("not a run")
    elif kind == "empty":
        path.mkdir()
    with pytest.raises(HstrainError, match=re.escape(str(path))):
        write_report(path)
    assert not (tmp_path / "report.md").exists()


def test_unreadable_manifest_names_the_file(tmp_path: Path) -> None:
    run = loop_run(tmp_path / "bad", "compare", "sine", METHODS)
    (run / "manifest.json").write_text("{not json")
    with pytest.raises(HstrainError, match=re.escape(str(run / "manifest.json"))):
        write_report(run)


def test_timeseries_missing_column_is_an_error(tmp_path: Path) -> None:
    run = loop_run(tmp_path / "cut", "compare", "sine", METHODS)
    frame = pd.read_csv(run / "timeseries.csv").drop(columns="v_ref_kmh")
    frame.to_csv(run / "timeseries.csv", index=False)
    with pytest.raises(HstrainError, match="v_ref_kmh"):
        write_report(run)


def test_failure_leaves_previous_report(sweep: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    md, page = write_report(sweep)
    before = (md.read_text(), page.read_text(), figure_files(sweep))

    def broken(*args, **kwargs):
        raise RuntimeError("drawing failed")

    monkeypatch.setattr(figures, "multimode_figure", broken)
    with pytest.raises(RuntimeError, match="drawing failed"):
        write_report(sweep)
    assert (md.read_text(), page.read_text(), figure_files(sweep)) == before
    assert not list(sweep.glob(".report-*"))


def test_a_run_from_before_the_measurement_columns_still_reports(tmp_path: Path) -> None:
    run = loop_run(tmp_path / "old", "compare", "sine", METHODS)
    frame = pd.read_csv(run / "timeseries.csv")
    frame = frame.drop(columns=[c for c in MEASUREMENT_COLUMNS if c in frame])
    frame.to_csv(run / "timeseries.csv", index=False)
    md, _ = write_report(run)
    assert md.exists()


# --- sweeps ---------------------------------------------------------------------------------------

MC_GRID = ("simulation.duration_s=5", "network.packet_loss=0,0.1")
INTERVAL = re.compile(r"(\S+) \[(\S+), (\S+)\]")


@pytest.fixture(scope="module")
def monte_carlo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding a small real sweep (5 s horizon, 2 loss values x 3 seeds, inline) and a
    synthetic multi-mode compare run, reported once as a folder."""
    from hstrain_cli.app.sweep import sweep as run_sweep
    from hstrain_cli.bundled import bundled_file

    root = tmp_path_factory.mktemp("mc")
    run_sweep(
        root / "sweep-loss",
        [bundled_file("crh3.toml")],
        seeds="1-3",
        grid=MC_GRID,
        workers=1,
        quiet=True,
    )
    loop_run(root / "compare-mm", "compare", "multi-mode", METHODS)
    write_report(root)
    return root


def grid_value(heading: str) -> float:
    """The packet loss named in a sweep table's heading."""
    return float(re.search(r"network\.packet_loss = (\S+?)(,|$)", heading)[1])


def test_a_sweep_reports_its_figures_beside_the_runs(monte_carlo: Path) -> None:
    names = figure_files(monte_carlo)
    sweep_figures = {"sweep_sweep-loss_ci_network.packet_loss.png", "sweep_sweep-loss_spread.png"}
    assert sweep_figures <= names
    assert "figure5_multimode_compare-mm.png" in names
    for name in sweep_figures:
        assert_valid_png((monte_carlo / "figures" / name).read_bytes())
    text = (monte_carlo / "report.md").read_text()
    assert "1 run(s) and 1 sweep(s)" in text and "### Table 4 — run `compare-mm`" in text
    md, _ = write_report(monte_carlo / "sweep-loss")  # the sweep directory on its own
    assert figure_files(monte_carlo / "sweep-loss") == sweep_figures
    assert "## Runs" not in md.read_text()


def test_sweep_summary_numbers_are_summary_csv(monte_carlo: Path) -> None:
    summary = pd.read_csv(monte_carlo / "sweep-loss" / "summary.csv")
    tables = markdown_tables((monte_carlo / "report.md").read_text())
    headings = [h for h in tables if h.startswith("Summary — ")]
    assert sorted(grid_value(h) for h in headings) == [0.0, 0.1]
    for heading in headings:
        rows = summary[np.isclose(summary["network.packet_loss"], grid_value(heading))]
        assert len(tables[heading]) == len(METRICS)
        for row in tables[heading]:
            for method in METHODS:
                printed = row[f"{method} (n = 3)"]
                [expected] = rows[
                    (rows.method == method) & (rows.metric == row["metric"])
                ].itertuples()
                if np.isnan(expected.mean):  # no loop stopped: no stop error
                    assert printed == "—", printed
                    continue
                match = INTERVAL.fullmatch(printed)
                assert match, printed
                top = 1.0 if row["metric"] in ("diverged", "commands_delivered") else math.inf
                low, high = max(expected.ci_low, 0.0), min(expected.ci_high, top)  # clipped
                for text, value in zip(match.groups(), (expected.mean, low, high)):
                    assert same_at_4g(text, value), (heading, row["metric"], method)


def test_sweep_paired_numbers_are_paired_csv(monte_carlo: Path) -> None:
    paired = pd.read_csv(monte_carlo / "sweep-loss" / "paired.csv")
    tables = markdown_tables((monte_carlo / "report.md").read_text())
    headings = [h for h in tables if h.startswith("Paired tests — ")]
    assert len(headings) == 2
    for heading in headings:
        rows = paired[np.isclose(paired["network.packet_loss"], grid_value(heading))]
        ours = rows[rows.method_a == "impso-nftsm"]
        zero = (ours.mean_diff == 0) & (ours.ci_low.fillna(0) == 0) & (ours.ci_high.fillna(0) == 0)
        assert zero.any()  # diverged and commands_delivered: the same for every loop
        zero |= ours.n == 0  # the stop error of runs that never stop: no pair
        assert len(tables[heading]) == (~zero).sum() < (len(METHODS) - 1) * len(METRICS)
        printed = {(row["metric"], row["b"]) for row in tables[heading]}
        assert not printed & set(zip(ours[zero].metric, ours[zero].method_b))
        for row in tables[heading]:
            [expected] = ours[
                (ours.method_b == row["b"]) & (ours.metric == row["metric"])
            ].itertuples()
            assert row["a"] == "impso-nftsm" and int(row["n"]) == expected.n == 3
            mean = INTERVAL.fullmatch(row["mean a − b [95 % CI]"])
            mean = mean[1] if mean else row["mean a − b [95 % CI]"]  # a zero-width interval
            assert same_at_4g(mean, expected.mean_diff)
            assert same_at_4g(row["win rate of a"], expected.win_rate)
            assert same_at_4g(row["Wilcoxon p"], expected.wilcoxon_p)


def test_an_unfinished_sweep_is_one_line_naming_the_missing_table(
    monte_carlo: Path, tmp_path
) -> None:
    copy = tmp_path / "sweep-loss"
    shutil.copytree(monte_carlo / "sweep-loss", copy)
    (copy / "summary.csv").unlink()
    with pytest.raises(HstrainError, match="is a sweep without summary.csv"):
        write_report(copy)


@pytest.mark.parametrize(
    ("name", "content"),
    [("figures/notes.txt", "mine"), ("report.md", "# My own notes\n"), ("report.html", "<p>")],
)
def test_a_report_never_replaces_files_it_did_not_write(sweep: Path, name: str, content: str):
    """A user's figures/, report.md or report.html in a folder of runs is refused, kept intact."""
    mine = sweep / name
    mine.parent.mkdir(exist_ok=True)
    mine.write_text(content)
    with pytest.raises(HstrainError, match="not write|not written"):
        write_report(sweep)
    assert mine.read_text() == content
    assert not (sweep / "report.md").exists() or name == "report.md"


def test_a_report_replaces_its_own_earlier_report(sweep: Path) -> None:
    first_md, _ = write_report(sweep)
    figures_before = sorted(p.name for p in (sweep / "figures").iterdir())
    second_md, _ = write_report(sweep)
    assert second_md == first_md and figures_before
    assert sorted(p.name for p in (sweep / "figures").iterdir()) == figures_before


# --- what a reader sees: contents, numbers that never wrap, Table 4 over seeds ------------------


def test_contents_link_every_section(reported: tuple[Path, Path, Path]) -> None:
    _, md, page = reported
    text = md.read_text()
    sections = re.findall(r"^## (.+)$", text, flags=re.M)
    assert sections[0] == "Table 4 beside the paper" and "Figures" in sections
    links = dict(re.findall(r"^- \[([^\]]+)\]\(#([^)]+)\)$", text, flags=re.M))
    assert list(links) == [s.replace("`", "") for s in sections]
    html_page = page.read_text()
    for anchor in links.values():
        assert f'id="{anchor}"' in html_page and f'href="#{anchor}"' in html_page
    assert text.index("- [Table 4 beside the paper]") < text.index("## Table 4 beside the paper")


def test_numbers_in_html_tables_never_wrap(reported: tuple[Path, Path, Path]) -> None:
    _, _, page = reported
    html_page = page.read_text()
    assert ".n{white-space:nowrap}" in html_page
    cells = re.findall(r"<td>(.*?)</td>", html_page)
    exponents = [c for c in cells if re.search(r"\de-\d", c)]
    assert exponents  # %.4g prints small values with an exponent, e.g. 2.5e-05
    for text in cells:
        outside = re.sub(r'<span class="n">[^<\s]+</span>', "", text)
        assert "-" not in re.sub(r"<[^>]+>", "", outside), text  # no hyphen a line can break at


def paper_sweep(tmp_path: Path, kind: str = "multi-mode", horizon_s=None) -> runs_io.Sweep:
    """A finished sweep of the four methods whose summary holds known values."""
    rows = []
    for k, method in enumerate(METHODS):
        for j, metric in enumerate(METRICS):
            mean = (k + 1) * 10.0 ** -(j % 4)
            low, high = (0.2, 1.3) if metric == "commands_delivered" else (mean / 2, mean * 2)
            rows.append(
                {"scenario": "crh3-multimode", "scenario_file": "s.toml", "params_file": "",
                 "method": method, "metric": metric, "n": 30, "mean": mean, "ci_low": low,
                 "ci_high": high}
            )  # fmt: skip
    summary = pd.DataFrame(rows)
    scenario = {"reference": {"kind": kind}, "simulation": {"duration_s": horizon_s}}
    empty = pd.DataFrame()
    return runs_io.Sweep(
        tmp_path / "sweep-mm", {"grid": {}}, empty, summary, empty, {"crh3-multimode": scenario}
    )


def test_table4_beside_the_paper_comes_from_the_sweeps_with_intervals(tmp_path: Path) -> None:
    from hstrain_cli.output.report_document import to_markdown
    from hstrain_cli.output.report_tables import table4_beside_paper

    sweep = paper_sweep(tmp_path)
    tables = markdown_tables(to_markdown(table4_beside_paper([], [sweep])))
    (heading,) = tables
    assert heading.startswith("Table 4 over seeds — sweep `sweep-mm`")
    rows = {row["metric"]: row for row in tables[heading]}
    assert list(rows)[:4] == [*METRICS[:3], "max_position_error_km"]
    summary = sweep.summary.set_index(["metric", "method"])
    for metric, scale in (("max_position_error_km", 1.0), ("max_position_error_m", 1000.0)):
        source = summary.loc[("max_position_error_km", "nftsm")]
        match = INTERVAL.fullmatch(rows[metric]["nftsm (n = 30)"])
        values = [scale * source[c] for c in ("mean", "ci_low", "ci_high")]
        assert all(same_at_4g(text, v) for text, v in zip(match.groups(), values))
    assert rows["max_speed_error_kmh"]["nftsm (paper)"] == "94.506"
    assert rows["max_position_error_m"]["smar (paper)"] == "37"  # 0.037 km
    cut = paper_sweep(tmp_path, horizon_s=60.0)
    assert table4_beside_paper([], [cut]) == []  # cut short: not the paper's Table 4
    assert table4_beside_paper([], [paper_sweep(tmp_path, kind="sine")]) == []


def test_table4_beside_the_paper_falls_back_to_one_seed(tmp_path: Path) -> None:
    loop_run(tmp_path / "compare-mm", "compare", "multi-mode", METHODS)
    md, _ = write_report(tmp_path)
    tables = markdown_tables(md.read_text())
    assert run_table(tables, "Table 4, one seed", "compare-mm")
    assert "one seed (run `hstrain reproduce`" in md.read_text()


def test_share_intervals_stay_between_0_and_1() -> None:
    from hstrain_cli.output.report_tables import bounds, interval

    assert interval(0.98, 0.71, 1.13, bounds("commands_delivered")) == "0.98 [0.71, 1]"
    assert interval(5e-6, -3e-6, 1.4e-5, bounds("min_speed_error_kmh")) == "5e-06 [0, 1.4e-05]"
    assert interval(-0.5, -1.4, 0.3, bounds("diverged", difference=True)) == "-0.5 [-1, 0.3]"
    assert interval(-2.0, -3.0, -1.0, bounds("rms_speed_error_kmh", True)) == "-2 [-3, -1]"


def test_merged_parameter_sets_are_named_by_all_their_files() -> None:
    from hstrain_cli.app.sweep import PARAMS_JOIN

    joined = PARAMS_JOIN.join(
        ["tuned/crh3/impso-nftsm.toml", "tuned/crh3/nftsm.toml", "tuned/crh3/smar.toml"]
    )
    assert runs_io.parameters_name(joined) == "impso-nftsm.toml + nftsm.toml + smar.toml"
    assert runs_io.parameters_name("a/x.toml, b/y.toml") == "x.toml + y.toml"  # run manifests
    assert runs_io.parameters_label("") == "printed parameters"
    assert report_figures.parameters_stem(joined) == "impso-nftsm-nftsm-smar"
