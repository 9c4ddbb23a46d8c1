"""The train of cars (model.md §2): the chain of masses and couplers against an independent
solve_ivp integration, the stiff limit of the rigid train, the normal modes of a uniform chain,
the energy balance, and what a run of cars records."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from closed_loop_helpers import scenario
from reference import plant as ref_plant
from scipy.integrate import solve_ivp

from hstrain_cli.control.registry import METHODS
from hstrain_cli.errors import ScenarioError
from hstrain_cli.experiment.build import build_experiment
from hstrain_cli.experiment.metrics import metrics
from hstrain_cli.experiment.runs import compare
from hstrain_cli.plant import kernel as plant_kernel
from hstrain_cli.plant.kernel import PlantState
from hstrain_cli.units import KMH_PER_MPS, G

LINE = {  # grades, a curve and a tunnel under the first kilometres
    "length_m": 30_000.0,
    "gradients": [
        {"start_m": 0, "end_m": 600, "permille": 2.0},
        {"start_m": 600, "end_m": 1400, "permille": -3.0},
        {"start_m": 1400, "end_m": 30_000, "permille": 1.0},
    ],
    "curves": [{"start_m": 500, "end_m": 1200, "radius_m": 2500}],
    "tunnels": [{"start_m": 900, "end_m": 2200}],
    "speed_limits": [],
}


def cars_experiment(couplers=None, **train):
    """A drawn 8-car train on LINE, starting at 150 km/h (the coupler disturbance of the
    rigid model off, so the two models can be compared)."""
    sc = scenario(
        60.0,
        train={"model": "cars", "initial_speed_kmh": 150.0, "coupler_deformation_mm": [0, 0]}
        | train,
        line=LINE,
        reference={"kind": "multi-mode", "phases": [{"mode": "coast", "duration_s": 60.0}]},
        couplers=couplers or {},
    )
    return build_experiment(sc, 5)


def settings(exp):
    """The plant kernel's settings of ``exp``."""
    plant = exp.plant
    return (
        plant_kernel.dynamics(plant),
        plant_kernel.actuator_settings(exp.scenario.actuator, plant.train.nominal_mass_kg),
        plant_kernel.coupler_settings(plant),
        plant_kernel.position_table(plant),
        plant_kernel.cars_settings(plant),
    )


def fresh_state(exp, u_nkn: float) -> PlantState:
    """One loop at the scenario's start under the command u."""
    cars = plant_kernel.cars_settings(exp.plant)
    n = cars.inertia_kg.size
    car_x = exp.x0_m - exp.train.car_length_m * np.arange(n)
    u = np.array([u_nkn])
    return PlantState(
        np.array([exp.x0_m]), np.array([exp.v0_mps]), u, u.copy(), u.copy(),
        np.zeros(1, bool), np.zeros(1, np.int64), car_x[None, :].copy(),
        np.full((1, n), exp.v0_mps), np.zeros((1, n), np.int64),
    )  # fmt: skip


def engine_trajectory(exp, commands, t_end_ms: int, every_ms: int = 100):
    """The plant kernel under piecewise-constant commands [(from_ms, u), ...], the state every
    ``every_ms``: times (s), car positions and speeds (T, n)."""
    state = fresh_state(exp, commands[0][1])
    times, xs, vs = [0.0], [state.car_x_m[0].copy()], [state.car_v_mps[0].copy()]
    switches = dict(commands)
    for t0 in range(0, t_end_ms, every_ms):
        if t0 in switches:
            state.u_applied_nkn[0] = state.u_delivered_nkn[0] = switches[t0]
        plant_kernel.integrate_span(state, t0, t0 + every_ms, *settings(exp))
        times.append((t0 + every_ms) / 1000.0)
        xs.append(state.car_x_m[0].copy())
        vs.append(state.car_v_mps[0].copy())
    return np.array(times), np.array(xs), np.array(vs)


def chain_rhs(exp, u_of_t):
    """dy/dt of the chain, y = (x_1..x_n, v_1..v_n), written out from model.md §2."""
    tr, cp, line = exp.train, exp.scenario.couplers, exp.scenario.line
    m = tr.masses_kg * G / (1000.0 * tr.eta)  # m_i (1 + d)
    weight_kn = tr.masses_kg * G / 1000.0
    k, c, half = cp.stiffness_kn_per_m * 1e3, cp.damping_kns_per_m * 1e3, cp.slack_m / 2
    W_nom = tr.nominal_mass_kg * G / 1000.0

    def rhs(t, y):
        n = tr.masses_kg.size
        x, v = y[:n], np.maximum(y[n:], 0.0)
        stretch = x[:-1] - x[1:] - tr.car_length_m
        dz = np.sign(stretch) * np.maximum(np.abs(stretch) - half, 0.0)
        F = k * dz + c * (v[:-1] - v[1:])
        ahead, behind = np.concatenate([[0.0], F]), np.concatenate([F, [0.0]])
        V = v * KMH_PER_MPS
        f0 = tr.davis_a + tr.davis_b * V + tr.davis_c * V**2
        R = weight_kn * (f0 + ref_plant.car_line_resistance(line, x - tr.car_length_m / 2))
        u = u_of_t(t)
        share = tr.traction_share if u > 0 else tr.mass_share
        return np.concatenate([v, (u * W_nom * share - R - behind + ahead) / m])

    return rhs


def ivp_trajectory(exp, commands, t_end_ms: int, times):
    """solve_ivp (DOP853, rtol 1e-10, steps of at most 5 ms) of the same chain."""
    n = exp.train.masses_kg.size
    y0 = np.concatenate([exp.x0_m - exp.train.car_length_m * np.arange(n), np.full(n, exp.v0_mps)])
    starts = np.array([c[0] for c in commands]) / 1000.0
    values = [c[1] for c in commands]
    u_of_t = lambda t: values[int(np.searchsorted(starts, t, side="right")) - 1]  # noqa: E731
    sol = solve_ivp(
        chain_rhs(exp, u_of_t), (0.0, t_end_ms / 1000.0), y0, method="DOP853",
        rtol=1e-10, atol=1e-9, max_step=0.005, t_eval=times,
    )  # fmt: skip
    assert sol.success
    return sol.y[:n].T, sol.y[n:].T


def coupler_forces_kn(exp, x, v) -> np.ndarray:
    """Each coupler's tension (kN) at states (T, n)."""
    cp, L = exp.scenario.couplers, exp.train.car_length_m
    stretch = x[:, :-1] - x[:, 1:] - L
    dz = np.sign(stretch) * np.maximum(np.abs(stretch) - cp.slack_m / 2, 0.0)
    return cp.stiffness_kn_per_m * dz + cp.damping_kns_per_m * (v[:, :-1] - v[:, 1:])


CASES = {
    "coasting": [(0, 0.0)],
    "traction-then-brake": [(0, 40.0), (20_000, 0.0), (30_000, -60.0)],
}


@pytest.mark.parametrize("couplers", [{}, {"slack_m": 0.02, "stiffness_kn_per_m": 5000.0}],
                         ids=["default", "slack"])  # fmt: skip
@pytest.mark.parametrize("case", CASES)
def test_the_chain_follows_solve_ivp_over_60_s(case, couplers) -> None:
    exp = cars_experiment(couplers)
    commands = CASES[case]
    times, x, v = engine_trajectory(exp, commands, 60_000)
    x_ivp, v_ivp = ivp_trajectory(exp, commands, 60_000, times)
    assert np.abs(v[:, 0] - v_ivp[:, 0]).max() * KMH_PER_MPS < 0.05
    assert np.abs(x[:, 0] - x_ivp[:, 0]).max() < 0.5
    ours, theirs = coupler_forces_kn(exp, x, v), coupler_forces_kn(exp, x_ivp, v_ivp)
    largest = np.abs(theirs).max()
    assert abs(np.abs(ours).max() - largest) < 0.1 * largest
    assert largest > 5.0  # the couplers carry force: the comparison is not of zeros
    assert x[-1, 0] - x[0, 0] > 1500.0  # the head crossed the grades, the curve and the tunnel


def test_very_stiff_couplers_move_as_the_rigid_train() -> None:
    commands = [(0, 30.0), (20_000, -30.0)]
    stiff = cars_experiment({"stiffness_kn_per_m": 1e6, "damping_kns_per_m": 200.0})
    rigid = cars_experiment(model="rigid")
    _, _, v_cars = engine_trajectory(stiff, commands, 40_000)
    state = fresh_state(rigid, commands[0][1])
    v_rigid = [state.v_mps[0]]
    for t0 in range(0, 40_000, 100):
        if t0 == 20_000:
            state.u_applied_nkn[0] = -30.0
        plant_kernel.integrate_span(state, t0, t0 + 100, *settings(rigid))
        v_rigid.append(state.v_mps[0])
    assert plant_kernel.dynamics(stiff.plant).max_step_ms < 5.0  # the step follows stiffness
    assert np.abs(v_cars[:, 0] - np.array(v_rigid)).max() * KMH_PER_MPS < 0.05
    assert np.ptp(v_rigid) * KMH_PER_MPS > 5.0


def test_the_chain_has_the_normal_modes_of_a_uniform_chain() -> None:
    """omega_j = 2 sqrt(k / m_eff) sin(j pi / 2n), j = 0..n-1: the eigenvalues of the chain's
    accelerations against the car positions, without damping and slack."""
    exp = cars_experiment({"damping_kns_per_m": 0.0}, randomize=False)
    cars = plant_kernel.cars_settings(exp.plant)
    n = cars.inertia_kg.size
    x0 = 1000.0 - exp.train.car_length_m * np.arange(n)
    v0, position, out = np.full(n, 40.0), np.zeros(n), np.empty(n)
    jacobian = np.empty((n, n))
    base = np.empty(n)
    plant_kernel.chain_accelerations(x0, v0, 0.0, position, cars, base)
    for j in range(n):
        x = x0.copy()
        x[j] += 1e-4
        plant_kernel.chain_accelerations(x, v0, 0.0, position, cars, out)
        jacobian[:, j] = (out - base) / 1e-4
    omega = np.sort(np.sqrt(np.maximum(-np.linalg.eigvals(jacobian).real, 0.0)))
    m_eff = exp.train.masses_kg[0] * (1 + exp.scenario.train.rotary_mass_coefficient)
    k = exp.scenario.couplers.stiffness_kn_per_m * 1e3
    expected = 2.0 * np.sqrt(k / m_eff) * np.sin(np.arange(n) * math.pi / (2 * n))
    np.testing.assert_allclose(omega, expected, rtol=1e-6, atol=1e-6)


def test_the_work_of_the_force_at_the_wheels_is_kinetic_spring_resistance_and_damper_energy():
    exp = cars_experiment({"slack_m": 0.01})
    tr, cp = exp.train, exp.scenario.couplers
    m_eff, weight_kn = tr.masses_kg * G / (1000.0 * tr.eta), tr.masses_kg * G / 1000.0
    W_nom = tr.nominal_mass_kg * G / 1000.0
    state = fresh_state(exp, 40.0)
    power, dt = [], 0.001

    def powers(u):
        x, v = state.car_x_m[0], state.car_v_mps[0]
        share = tr.traction_share if u > 0 else tr.mass_share
        V = v * KMH_PER_MPS
        f0 = tr.davis_a + tr.davis_b * V + tr.davis_c * V**2
        R = weight_kn * (
            f0 + ref_plant.car_line_resistance(exp.scenario.line, x - tr.car_length_m / 2)
        )
        damper = cp.damping_kns_per_m * 1e3 * (v[:-1] - v[1:]) ** 2
        return np.array([np.sum(u * W_nom * share * v), np.sum(R * v), np.sum(damper)])

    def energy():
        x, v = state.car_x_m[0], state.car_v_mps[0]
        stretch = x[:-1] - x[1:] - tr.car_length_m
        dz = np.sign(stretch) * np.maximum(np.abs(stretch) - cp.slack_m / 2, 0.0)
        return 0.5 * np.sum(m_eff * v**2) + 0.5 * cp.stiffness_kn_per_m * 1e3 * np.sum(dz**2)

    start = energy()
    for step in range(40_000):
        u = 40.0 if step < 20_000 else -50.0
        state.u_applied_nkn[0] = state.u_delivered_nkn[0] = u
        before = powers(u)
        plant_kernel.integrate_span(state, step, step + 1, *settings(exp))
        power.append(0.5 * (before + powers(u)) * dt)
    traction, resistance, damper = np.sum(power, axis=0)
    balance = traction - (energy() - start) - resistance - damper
    assert abs(traction) > 1e7 and damper > 0.0
    assert abs(balance) < 1e-4 * abs(traction)


@cache
def cars_run():
    """A 60 s comparison of every method on crh3_cars."""
    from hstrain_cli.scenario import load_scenario

    sc = load_scenario("crh3_cars", overrides={"simulation": {"duration_s": 60.0}})
    return sc, compare(sc, seed=3)


def test_a_run_of_cars_records_the_head_car_and_the_coupler_forces() -> None:
    sc, result = cars_run()
    assert result.car_x_m.shape == (len(METHODS), result.t_s.size, 8)
    np.testing.assert_array_equal(result.x_m, result.car_x_m[:, :, 0])
    np.testing.assert_array_equal(result.v_mps, result.car_v_mps[:, :, 0])
    forces = np.abs(result.car_force_kn[:, :, :-1])
    np.testing.assert_allclose(result.coupler_force_max_kn, forces.max(axis=2), rtol=1e-12)
    assert np.all(np.isnan(result.car_force_kn[:, :, -1]))
    assert 5.0 < result.coupler_force_max_kn.max() < 1000.0
    table = metrics(result)
    np.testing.assert_allclose(table["max_coupler_force_kn"], forces.max(axis=(1, 2)), rtol=1e-12)
    frame = result.cars_frame()
    assert len(frame) == len(METHODS) * result.t_s.size * 8 and frame["car"].max() == 8


def test_a_rigid_run_has_no_coupler_forces() -> None:
    result = compare(scenario(10.0), ("nftsm",))
    assert result.car_x_m.shape[1] == 0 and result.cars_frame() is None
    assert np.all(result.coupler_force_max_kn == 0.0)
    assert metrics(result)["max_coupler_force_kn"][0] == 0.0


@pytest.mark.parametrize(
    ("tables", "needle"),
    [
        ({"train": {"model": "chain"}}, "train.model: must be one of: rigid, cars"),
        ({"train": {"motor_cars": [0, 3]}}, "train.motor_cars: must list distinct cars in 1..8"),
        ({"train": {"motor_cars": [2, 2]}}, "train.motor_cars"),
        ({"couplers": {"stiffness_kn_per_m": 0.0}}, "stiffness_kn_per_m: must be in (0, 1e+06]"),
        ({"couplers": {"stiffness_kn_per_m": 1e7}}, "stiffness_kn_per_m: must be in (0, 1e+06]"),
        ({"couplers": {"slack_m": -0.1}}, "couplers.slack_m: must be in [0, 0.5]"),
        ({"couplers": {"spring": 1.0}}, "couplers.spring: unknown key"),
    ],
)
def test_bad_train_and_coupler_keys_are_one_line_naming_the_key(tables, needle) -> None:
    with pytest.raises(ScenarioError) as info:
        scenario(10.0, **tables)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_traction_goes_to_the_motor_cars_and_braking_to_every_car_by_mass() -> None:
    tr = cars_experiment().train
    assert tr.motor_cars == (1, 3, 6, 8)
    np.testing.assert_allclose(tr.traction_share, [0.25, 0, 0.25, 0, 0, 0.25, 0, 0.25])
    np.testing.assert_allclose(tr.mass_share.sum(), 1.0)
    custom = cars_experiment(motor_cars=[2, 7])
    assert custom.train.traction_share.nonzero()[0].tolist() == [1, 6]
    assert cars_experiment(cars=4).train.motor_cars == (1, 2, 3, 4)  # not 8 cars: all powered
