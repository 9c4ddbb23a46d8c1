"""The report figures read well (issue 9): error panels, applied force over a faint command,
integer iteration ticks and labelled log ticks, a 20 s delay window and the error histogram."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from hstrain_cli.output import figures

T_S = np.arange(0.0, 120.0, 0.064)


def loop_frame(labels=("impso-nftsm", "smar")) -> pd.DataFrame:
    """timeseries.csv rows of two loops whose errors and commands are known."""
    rng = np.random.default_rng(3)
    frames = []
    for b, label in enumerate(labels):
        v_ref = 100.0 + 10.0 * np.sin(T_S / 10.0)
        command = 30.0 + 400.0 * rng.standard_normal(T_S.size)  # chattering command
        frames.append(
            pd.DataFrame(
                {
                    "method": label,
                    "t_s": T_S,
                    "v_ref_kmh": v_ref,
                    "v_kmh": v_ref - (b + 1) * 0.1,
                    "x_ref_m": 10.0 * T_S,
                    "x_m": 10.0 * T_S - b,
                    "u_nkn": command,
                    "u_applied_nkn": np.clip(command, -50.0, 60.0),
                    "tau_ca_ms": 30.0 + 5.0 * rng.random(T_S.size),
                    "tau_ca_pred_ms": 32.0 + np.zeros(T_S.size),
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


@pytest.fixture
def drawn(monkeypatch):
    """The matplotlib figures the renderers build, by title."""
    figs = {}
    build = figures.build_figure

    def recording(*args, **kwargs):
        fig = build(*args, **kwargs)
        figs[fig.get_suptitle()] = fig
        return fig

    monkeypatch.setattr(figures, "build_figure", recording)
    return figs


def test_figure4_and_5a_have_a_speed_error_panel(drawn, tmp_path):
    frame = loop_frame()
    figures.sine_figure(frame, "four", tmp_path / "4.png")
    figures.multimode_figure(frame, "five", tmp_path / "5.png")
    four, five = drawn["four"].axes, drawn["five"].axes
    assert [ax.get_ylabel() for ax in four] == [figures.SPEED_LABEL, figures.SPEED_ERROR_LABEL]
    assert five[1].get_ylabel() == figures.SPEED_ERROR_LABEL
    errors = {line.get_label(): line.get_ydata() for line in four[1].get_lines()}
    np.testing.assert_allclose(errors["smar"], 0.2)
    np.testing.assert_allclose(errors["impso-nftsm"], 0.1)


def test_figure5c_has_a_panel_per_method_with_the_applied_force_over_a_faint_command(
    drawn, tmp_path
):
    frame = loop_frame(("impso-nftsm", "smar", "nftsm"))
    figures.multimode_figure(frame, "five", tmp_path / "5.png")
    axes = drawn["five"].axes
    assert len(axes) == 3 + 3  # (a), (a) error, (b), then one force panel per method
    n = T_S.size
    for k, (ax, label) in enumerate(zip(axes[3:], ("impso-nftsm", "smar", "nftsm"))):
        assert ax.get_title().startswith(f"(c) {label}:")
        assert ax.get_xlabel() == figures.TIME_LABEL and ax.get_ylabel() == "Force (N/kN)"
        solid = [line for line in ax.get_lines() if line.get_alpha() is None]
        faint = [line for line in ax.get_lines() if line.get_alpha() == figures.FAINT_ALPHA]
        assert len(solid) == len(faint) == 1
        rows = frame.iloc[k * n : (k + 1) * n]
        np.testing.assert_allclose(solid[0].get_ydata(), rows["u_applied_nkn"])
        np.testing.assert_allclose(faint[0].get_ydata(), rows["u_nkn"])
        assert faint[0].get_zorder() < solid[0].get_zorder()
        low, high = ax.get_ylim()
        assert -60.0 < low < -50.0 and 60.0 < high < 70.0  # the applied range, not the command's
    full = axes[0].get_position().width
    assert axes[3].get_position().width < 0.6 * full  # two force panels to a row
    assert axes[5].get_position().width > 0.9 * full  # the odd one out spans its row


def test_time_axes_tick_at_whole_minutes(drawn, tmp_path):
    """The report's time axes match the Rerun viewer's +1m, +2m (docs/recordings.md)."""
    frame = loop_frame()
    frame = frame.assign(t_s=frame["t_s"] * 6.0)  # 0 .. 720 s
    figures.sine_figure(frame, "minutes", tmp_path / "m.png")
    fig = drawn["minutes"]
    fig.canvas.draw()
    for ax in fig.axes:
        low, high = ax.get_xlim()
        ticks = [x for x in ax.get_xticks() if low <= x <= high]
        assert len(ticks) >= 4 and all(x % 60 == 0 for x in ticks), ticks
        assert ax.get_xlabel() == figures.TIME_LABEL


def test_sweep_figures_label_every_axis_and_tell_grid_values_apart(tmp_path, monkeypatch):
    saved = []
    monkeypatch.setattr(
        figures, "finish_statistics_figure", lambda fig, axes, *a: saved.append(axes)
    )
    rows = [
        {"parameters": p, "series": f"impso-nftsm, T_c={tc}", "metric": m, "mean": 1.0 + tc / 64,
         "ci_low": 0.5, "ci_high": 3.0}
        for p in ("a", "b") for tc in (64, 128) for m in ("mean_speed_error_kmh",)
    ]  # fmt: skip
    summary = pd.DataFrame(rows)
    ylabels = {"mean_speed_error_kmh": "Mean speed tracking error (km/h)"}
    figures.ci_figure(
        summary, "parameters", "series", ["mean_speed_error_kmh"], "t", tmp_path / "c.png", ylabels
    )
    (axes,) = saved
    assert axes[0].get_ylabel() == "Mean speed tracking error (km/h)"
    lines = [c.lines[0] for c in axes[0].containers]
    assert len(lines) == 2
    assert lines[0].get_marker() != lines[1].get_marker()
    assert lines[0].get_color() != lines[1].get_color()


def test_convergence_ticks_are_integers_and_log_ticks_are_labelled(drawn, tmp_path):
    history = pd.DataFrame(
        {"iteration": [1, 2, 3, 4, 5, 6], "best_fitness": [10.5, 9, 9, 9, 9, 8.5]}
    )
    figures.convergence_figure({"IMPSO": history}, tmp_path / "c.png")
    fig = drawn["Tuning convergence"]
    fig.canvas.draw()
    ax = fig.axes[0]
    xs = [t for t in ax.get_xticks() if 1 <= t <= 6]
    assert xs == [int(t) for t in xs] and len(xs) >= 5
    low, high = ax.get_ylim()
    labels = [t.label1.get_text() for t in ax.yaxis.get_major_ticks() if low <= t.get_loc() <= high]
    assert len([text for text in labels if text]) >= 3, labels  # a range under one decade


def test_delay_figure_has_a_20_s_window_and_the_error_histogram(drawn, tmp_path):
    rows = loop_frame(("impso-nftsm",))
    figures.delay_figure(rows, "delay", tmp_path / "d.png")
    whole, window, histogram = drawn["delay"].axes
    assert whole.get_xlim()[1] > 100.0
    assert window.get_xlim()[1] < figures.DELAY_WINDOW_S + 2.0
    assert max(line.get_xdata().max() for line in window.get_lines()) <= figures.DELAY_WINDOW_S
    counts = [patch.get_height() for patch in histogram.patches]
    assert sum(counts) == T_S.size  # one entry per predicted sample
    assert histogram.get_xlabel().startswith("Prediction error")


def test_a_run_directory_figure_shows_speed_and_speed_error(drawn, tmp_path):
    frame = loop_frame()
    path = figures.run_figure(frame, "run", tmp_path / "speed.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    speed, error = drawn["run"].axes
    assert speed.get_ylabel() == figures.SPEED_LABEL
    assert error.get_ylabel() == figures.SPEED_ERROR_LABEL
    assert {line.get_label() for line in speed.get_lines()} == {"reference", "impso-nftsm", "smar"}
