"""The compiled plant side against its NumPy reference (docs/performance.md, model.md §2, §4).

The kernel performs the reference's IEEE operations in the same order, the lag's exp and log
with numpy's own loops (numpy_loops), so whole closed-loop runs agree bit for bit, actuator
dynamics, freezing and end-of-line included.
"""

from __future__ import annotations

import numpy as np
import pytest
from closed_loop_helpers import LEVEL_STRAIGHT, result_arrays, scenario

from hstrain_cli.control.registry import METHODS
from hstrain_cli.experiment.build import build_experiment
from hstrain_cli.experiment.engine import DelayBook, commands_in_flight, coupler_grid, run_batch
from hstrain_cli.experiment.runs import method_group
from hstrain_cli.numpy_loops import LOOPS
from hstrain_cli.plant.actuator import ActuatorParams, actuate, deliver
from hstrain_cli.plant.kernel import (
    actuate_batch,
    coupler_arrays,
    coupler_at,
    deliver_one,
    plant_settings,
)
from hstrain_cli.scenario import load_scenario
from hstrain_cli.units import G

SENSORS = {"speed_noise_kmh": 0.2, "speed_resolution_kmh": 0.1, "position_noise_m": 0.5}


def both_engines(sc, methods=METHODS, seed: int = 3):
    """The same batch run by the compiled engine and by the NumPy references (plant side and
    every controller)."""
    groups = [method_group(sc, m) for m in methods]
    groups += [method_group(sc, m, compensation=False) for m in methods if m == "impso-nftsm"]
    exp = build_experiment(sc, seed, sum(g.size for g in groups))
    return run_batch(exp, groups), run_batch(exp, groups, compiled=False)


@pytest.mark.parametrize(
    "tables",
    [
        {"network": {"packet_loss": 0.2}, "sensors": SENSORS},
        {"network": {"characteristic_period_ms": 128}},
        {"simulation": {"duration_s": 20.0, "divergence_speed_error_kmh": 0.3}},
        {"line": {"length_m": 600.0, **LEVEL_STRAIGHT}, "train": {"initial_speed_kmh": 200.0}},
        {
            "actuator": {"dead_time_ms": 37, "jerk_limit_mps3": 0.75},
            "network": {"packet_loss": 0.1},
        },
        {"actuator": {"dead_time_ms": 100}, "network": {"ack_applied_command": True}},
    ],
    ids=["loss-and-noise", "tc128", "some-diverge", "end-of-line", "dead-time-jerk", "dead-ack"],
)
def test_without_lags_the_kernel_gives_the_reference_bit_for_bit(tables) -> None:
    """Dead time and jerk limit alone need no exp or log: bit for bit too."""
    compiled, reference = both_engines(scenario(20.0, **tables))
    ours, theirs = result_arrays(compiled), result_arrays(reference)
    for name in ours:
        assert ours[name].tobytes() == theirs[name].tobytes(), name
    assert compiled.notes == reference.notes
    if "divergence_speed_error_kmh" in tables.get("simulation", {}):
        assert 0 < compiled.diverged.sum() < compiled.diverged.size
    if "length_m" in tables.get("line", {}):
        assert compiled.end_of_line.any()


def test_with_actuator_dynamics_the_kernel_gives_the_reference_bit_for_bit() -> None:
    # lags, dead time, jerk limit, sensor noise, bursty loss: the realistic train, 20 s
    sc = load_scenario("crh3_realistic", overrides={"simulation": {"duration_s": 20.0}})
    assert sc.actuator.dynamic
    compiled, reference = both_engines(sc, seed=1)
    ours, theirs = result_arrays(compiled), result_arrays(reference)
    for name in ours:
        assert ours[name].tobytes() == theirs[name].tobytes(), name


def test_actuate_batch_is_actuate_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    u = np.concatenate([rng.normal(0.0, 40.0, 4000), rng.uniform(-200, 200, 4000)])
    u[:4] = [0.0, -0.0, np.nan, 800.0 * 1000.0 / (400_000 * G / 1000.0)]
    v = rng.uniform(0.0, 100.0, u.size)
    v[4:8] = [0.0, 160 / 3.6, 350 / 3.6, np.nan]
    exp = build_experiment(scenario(1.0))
    mass = exp.train.nominal_mass_kg
    for params in (ActuatorParams(), ActuatorParams(multistage_limit=False, envelope=False)):
        settings = plant_settings(exp.plant, params)
        expected = actuate(u, v, params, mass, mass * G / 1000.0)
        got = actuate_batch(u, v, settings)
        number = ~np.isnan(expected)  # a NaN is a NaN, whatever its sign bit
        assert np.array_equal(np.isnan(got), ~number)
        assert got[number].tobytes() == expected[number].tobytes()


@pytest.mark.parametrize(
    "params",
    [
        ActuatorParams(traction_lag_s=0.5, brake_lag_s=0.3),
        ActuatorParams(traction_lag_s=0.5, brake_lag_s=0.3, jerk_limit_mps3=0.75),
        ActuatorParams(jerk_limit_mps3=0.75),
    ],
    ids=["lags", "lags-and-jerk", "jerk-only"],
)
def test_the_kernel_lag_is_the_reference_lag_bit_for_bit(params) -> None:
    rng = np.random.default_rng(1)
    u, c = rng.normal(0.0, 30.0, (2, 5000))
    c[:500] = 0.0
    c[500:1000] = u[500:1000]
    dt = rng.uniform(0.0, 2.0, u.size)
    exp = build_experiment(scenario(1.0))
    settings = plant_settings(exp.plant, params)
    expected = deliver(u, c, dt, params)
    got = np.array([deliver_one(*args, settings, LOOPS) for args in zip(u, c, dt, strict=True)])
    assert got.tobytes() == expected.tobytes()


@pytest.mark.parametrize(
    "network",
    [
        {"packet_loss": 0.2},
        {"packet_loss": 0.2, "ack_applied_command": True, "predictor": "schedule"},
        {"characteristic_period_ms": 128, "predictor": "last"},
    ],
    ids=["loss", "loss-ack-schedule", "tc128-last"],
)
def test_the_in_flight_table_lists_what_commands_in_flight_lists(network) -> None:
    exp = build_experiment(scenario(30.0, network=network))
    table, step_by_step = DelayBook(exp.network), DelayBook(exp.network)
    table.predict_all(exp.reference)
    for j, k in enumerate(exp.network.cmd_sample):
        step_by_step.predict_for(j)
        index, at_s = commands_in_flight(step_by_step, j, int(k))
        got_index, got_at_s = table.in_flight.row(j)
        assert np.array_equal(got_index, index) and got_at_s.tobytes() == at_s.tobytes()
    assert table.pred_s.tobytes() == step_by_step.pred_s.tobytes()
    assert table.in_flight.count.min() == 0 < table.in_flight.count.max()


def test_the_kernel_coupler_force_is_the_grid_of_the_numpy_engine_bit_for_bit() -> None:
    exp = build_experiment(scenario(30.0))
    assert exp.train.coupler_amplitude_m.min() > 0
    grid = coupler_grid(exp, 30_000)
    terms = coupler_arrays(exp.plant)
    got = np.array([coupler_at(m, terms, LOOPS) for m in range(grid.size)])
    assert got.tobytes() == grid.tobytes()
    assert np.ptp(grid) > 0.0


@pytest.mark.parametrize("name", ["crh3", "crh3_sine", "crh3_realistic"])
def test_the_tabulated_reference_ahead_is_the_reference_at_each_application_time(name) -> None:
    # the engine hands compensating controllers reference.at(t_j + tau_hat_j), tabulated once
    exp = build_experiment(load_scenario(name, overrides={"simulation": {"duration_s": 60.0}}))
    book = DelayBook(exp.network)
    book.predict_all(exp.reference)
    t_s = exp.network.cmd_compute_ms / 1000.0
    for j in range(0, t_s.size, 7):
        one = exp.reference.at(t_s[j] + book.pred_s[j])
        assert book.reference_ahead[j] == tuple(float(a) for a in one), j
    assert not book.in_flight.index.flags.writeable and not book.pred_s.flags.writeable
