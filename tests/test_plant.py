"""The plant of model.md §2 and the actuator of model.md §4: hand values, edges, integration."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from reference import engine as ref_engine
from reference import plant as ref_plant
from reference.engine import run_oracle
from scipy.integrate import solve_ivp

from hstrain_cli.experiment.build import build_experiment, seed_streams
from hstrain_cli.experiment.engine import LoopGroup, run_batch
from hstrain_cli.experiment.runs import simulate
from hstrain_cli.plant import kernel as plant_kernel
from hstrain_cli.plant.actuator import (
    ActuatorParams,
    applied_force_nkn,
    brake_limit_kn,
    multistage_limit_kn,
    traction_limit_kn,
)
from hstrain_cli.plant.kernel import CouplerTerms, PlantState, coupler_force_nkn
from hstrain_cli.plant.line import LineSpec, Segment, line_tables, segment_table
from hstrain_cli.plant.resistance import (
    coupler_terms,
    curve_resistance,
    davis_resistance,
    ramp_resistance,
    tunnel_resistance,
)
from hstrain_cli.plant.train import NOMINAL_DAVIS, TrainSpec, build_plant, realise_train
from hstrain_cli.scenario import load_scenario

G = 9.81
ETA = G / (1000.0 * 1.06)
NOMINAL_MASS_KG = 8 * 50_000.0
NOMINAL_WEIGHT_KN = NOMINAL_MASS_KG * G / 1000.0
CRH3 = Path(__file__).resolve().parents[1] / "scenarios" / "crh3.toml"
STRAIGHT_LEVEL = {"length_m": 80_000.0, "gradients": [], "curves": [], "tunnels": []}


def coupler_disturbance(t_s, amplitude_m, period_s, phase, masses_kg):
    """The kernel's f_l at times t_s (any shape)."""
    terms = CouplerTerms(*coupler_terms(amplitude_m, period_s, phase, masses_kg))
    t = np.asarray(t_s, dtype=float)
    return np.vectorize(lambda ti: coupler_force_nkn(ti, terms))(t)


def plant_coupler(plant, t_s: float) -> float:
    """The plant's f_l at t_s."""
    return coupler_force_nkn(t_s, plant_kernel.coupler_settings(plant))


def actuate(u_nkn, v_mps, params: ActuatorParams, mass_kg: float):
    """applied_force_nkn on arrays."""
    return np.vectorize(lambda u, v: applied_force_nkn(u, v, params, mass_kg))(u_nkn, v_mps)


def multistage_limit(force_kn):
    """multistage_limit_kn on arrays."""
    return np.vectorize(multistage_limit_kn)(force_kn)


def davis_by_hand(V_kmh: float) -> float:
    """Table 1: 0.53 + 0.0039 V + 0.000114 V^2 (N/kN, V in km/h)."""
    return 0.53 + 0.0039 * V_kmh + 0.000114 * V_kmh**2


# --- resistances by hand -------------------------------------------------------------------------


def test_davis_at_200_kmh_with_table1_coefficients() -> None:
    expected = davis_by_hand(200.0)
    assert expected == pytest.approx(5.87, abs=1e-12)  # 0.53 + 0.78 + 4.56
    assert davis_resistance(200.0 / 3.6, *NOMINAL_DAVIS) == pytest.approx(expected, rel=1e-12)
    speeds = np.array([[0.0, 100.0], [300.0, 350.0]])
    got = davis_resistance(speeds / 3.6, *NOMINAL_DAVIS)
    assert got.shape == (2, 2)
    np.testing.assert_allclose(got, davis_by_hand(speeds), rtol=1e-12)
    assert got[0, 0] == pytest.approx(0.53)


def test_ramp_is_the_gradient_in_per_mille_positive_uphill() -> None:
    assert ramp_resistance(3.0) == pytest.approx(3.0)
    assert ramp_resistance(-2.0) == pytest.approx(-2.0)
    line = LineSpec(
        10_000.0,
        gradients=(Segment(0.0, 4000.0, 3.0), Segment(4000.0, 8000.0, -2.0)),
    )
    tables = line_tables(line)
    np.testing.assert_allclose(tables.car_resistance(np.array([100.0, 5000.0, 9000.0])), [3, -2, 0])


def test_curve_resistance_is_600_over_radius() -> None:
    assert curve_resistance(2000.0) == pytest.approx(0.3)
    assert curve_resistance(np.inf) == 0.0
    assert curve_resistance(2000.0, coefficient=700.0) == pytest.approx(0.35)
    tables = line_tables(LineSpec(10_000.0, curves=(Segment(1000.0, 3000.0, 2000.0),)))
    np.testing.assert_allclose(tables.car_resistance(np.array([500.0, 2000.0])), [0.0, 0.3])


def test_tunnel_resistance_is_0_00013_times_the_tunnel_length() -> None:
    assert tunnel_resistance(6000.0) == pytest.approx(0.78)
    assert tunnel_resistance(2500.0) == pytest.approx(0.325)
    line = LineSpec(50_000.0, tunnels=(Segment(9000.0, 15_000.0), Segment(22_000.0, 24_500.0)))
    got = line_tables(line).car_resistance(np.array([8999.0, 9000.0, 12_000.0, 15_000.0, 23_000.0]))
    np.testing.assert_allclose(got, [0.0, 0.78, 0.78, 0.0, 0.325])


def test_coupler_disturbance_of_one_coupler_by_hand() -> None:
    masses = np.array([50_000.0, 40_000.0])
    A, P, phi, t = 1.2e-3, 4.0, 0.3, 1.7
    omega = 2.0 * math.pi / P
    accel = -A * omega**2 * math.sin(omega * t + phi)  # second derivative of A sin(w t + phi)
    expected = accel * 40_000.0 / (90_000.0 * G / 1000.0)  # mass behind / W in kN
    assert expected == pytest.approx(-0.0228585, rel=1e-5)
    got = coupler_disturbance(t, np.array([A]), np.array([P]), np.array([phi]), masses)
    assert float(got) == pytest.approx(expected, rel=1e-12)


def test_coupler_disturbance_uses_the_mass_behind_each_coupler() -> None:
    masses = np.array([50_000.0, 40_000.0, 30_000.0])
    W_kn = masses.sum() * G / 1000.0
    t = np.linspace(0.0, 10.0, 41)
    periods, phases = np.array([3.0, 5.0]), np.array([0.1, 2.0])
    amps = np.array([1.0e-3, 1.4e-3])
    got = coupler_disturbance(t, amps, periods, phases, masses)
    omega = 2.0 * np.pi / periods
    expected = (
        -amps[0] * omega[0] ** 2 * np.sin(omega[0] * t + phases[0]) * 70_000.0
        - amps[1] * omega[1] ** 2 * np.sin(omega[1] * t + phases[1]) * 30_000.0
    ) / W_kn
    assert got.shape == t.shape
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


# --- segment edges and the train's position table ------------------------------------------------


def test_segment_start_is_inside_and_end_is_outside() -> None:
    table = segment_table(
        [Segment(500.0, 600.0, 2.0), Segment(100.0, 200.0, 3.0), Segment(200.0, 300.0, -1.0)]
    )
    x = np.array([99.999, 100.0, 150.0, 199.999, 200.0, 299.999, 300.0, 450.0, 500.0, 600.0])
    np.testing.assert_array_equal(table.lookup(x), [0, 3, 3, 3, -1, -1, 0, 0, 2, 0])
    assert float(table.lookup(100.0)) == 3.0


def test_car_resistance_on_batch_by_cars_positions() -> None:
    line = LineSpec(
        20_000.0,
        gradients=(Segment(1000.0, 2000.0, 3.0),),
        curves=(Segment(1500.0, 2500.0, 2000.0),),
        tunnels=(Segment(1800.0, 2000.0),),
    )
    tables = line_tables(line)
    offsets = (np.arange(8) + 0.5) * 25.0
    lead = np.array([[1000.0 + 12.5], [2000.0 + 12.5], [1800.0 + 100.0]])
    got = tables.car_resistance(lead - offsets[None, :])
    assert got.shape == (3, 8)
    # Batch 0: car 1's centre sits exactly on start_m = 1000: inside; the rest are behind it.
    np.testing.assert_allclose(got[0], [3.0] + [0.0] * 7)
    # Batch 1: car 1's centre exactly on end_m = 2000 of grade and tunnel: outside both.
    np.testing.assert_allclose(got[1], [0.3] + [3.0 + 0.3 + 0.026] * 7)
    # Batch 2: lead at 1900: centres 1887.5 ... 1712.5; the tunnel starts at 1800.
    centres = 1900.0 - offsets
    expected = 3.0 + 0.3 + np.where(centres >= 1800.0, 0.026, 0.0)
    np.testing.assert_allclose(got[2], expected)


def direct_train_resistance(line: LineSpec, masses: np.ndarray, car_m: float, x: np.ndarray):
    """model.md §2: sum m_i w_i(x - (i - 1/2) L) / sum m_i."""
    offsets = (np.arange(masses.size) + 0.5) * car_m
    per_car = ref_plant.car_line_resistance(line, x[:, None] - offsets[None, :])
    return per_car @ masses / masses.sum()


def test_train_position_table_is_the_mass_weighted_mean_of_the_cars() -> None:
    line = load_scenario(CRH3).line
    train = realise_train(TrainSpec(), np.random.default_rng(3))
    plant = build_plant(train, line)
    rng = np.random.default_rng(0)
    x = rng.uniform(-100.0, line.length_m + 300.0, 5000)
    line_edges = np.unique(
        [s.start_m for s in line.gradients + line.curves + line.tunnels]
        + [s.end_m for s in line.gradients + line.curves + line.tunnels]
    )
    # Lead positions that put some car's centre exactly on a line edge.
    on_edges = (line_edges[:, None] + train.car_offsets_m[None, :]).ravel()
    for probe in (x, on_edges, on_edges - 1e-6):
        got = plant.position_resistance(probe)
        expected = direct_train_resistance(line, train.masses_kg, 25.0, probe)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    assert np.ptp(plant.position_resistance(x)) > 3.0  # the line is not flat


# --- integration against solve_ivp ---------------------------------------------------------------


def coupler_by_hand(train, t: float) -> float:
    """f_l(t) of model.md §2 written out: sum_i A_i w_i^2 (-sin(w_i t + phi_i)) M_behind,i / W."""
    behind = np.cumsum(train.masses_kg[::-1])[::-1][1:]
    W_kn = train.mass_kg * G / 1000.0
    total = 0.0
    for A, P, phi, m in zip(
        train.coupler_amplitude_m, train.coupler_period_s, train.coupler_phase, behind
    ):
        w = 2.0 * math.pi / P
        total -= A * w * w * math.sin(w * t + phi) * m / W_kn
    return total


def reference_solution(exp, switch_s, u_values, t_end: float, t_eval: np.ndarray) -> np.ndarray:
    """solve_ivp (DOP853, rtol 1e-10) of v' = eta (r u - f(x, v) - f_l(t)), x' = v.

    The run is cut at every switch of u and at every lead position where some car's centre
    crosses a line edge (terminal events); inside each piece the position resistance is the
    constant of that piece, computed straight from the segment lists, so every piece is smooth.
    Returns (x, v) at ``t_eval``, shape (2, len(t_eval)).
    """
    train, line = exp.train, exp.scenario.line
    segs = line.gradients + line.curves + line.tunnels
    line_edges = np.unique([s.start_m for s in segs] + [s.end_m for s in segs])
    edges = np.unique((line_edges[:, None] + train.car_offsets_m[None, :]).ravel())
    a, b, c = (float(train.mass_share @ k) for k in (train.davis_a, train.davis_b, train.davis_c))
    r = train.nominal_mass_kg / train.mass_kg
    eta = train.eta
    t, x, v = 0.0, exp.x0_m, exp.v0_mps
    seg = int(np.searchsorted(edges, x, side="right"))
    k, ends = 0, [*switch_s, t_end]
    pieces = []
    while t < t_end:
        if edges.size == 0:
            probe = x
        elif seg == 0:
            probe = edges[0] - 1.0
        elif seg == edges.size:
            probe = edges[-1] + 1.0
        else:
            probe = 0.5 * (edges[seg - 1] + edges[seg])
        hi = edges[seg] if seg < edges.size else math.inf
        f_pos = float(direct_train_resistance(line, train.masses_kg, 25.0, np.array([probe]))[0])
        u = u_values[k]

        def rhs(tt, y, f_pos=f_pos, u=u):
            V = 3.6 * y[1]
            f = a + b * V + c * V * V + f_pos + coupler_by_hand(train, tt)
            return [y[1], eta * (r * u - f)]

        def crossing(tt, y, hi=hi):
            return y[0] - hi

        crossing.terminal, crossing.direction = True, 1.0
        sol = solve_ivp(
            rhs,
            (t, ends[k]),
            [x, v],
            method="DOP853",
            rtol=1e-10,
            atol=1e-9,
            events=crossing if seg < edges.size else None,
            dense_output=True,
        )
        assert sol.success
        pieces.append((t, sol.sol))
        if sol.status == 1:
            t, (x, v) = float(sol.t_events[0][0]), sol.y_events[0][0]
            seg += 1
        else:
            t, (x, v) = ends[k], sol.y[:, -1]
            k += 1
    starts = np.array([p[0] for p in pieces])
    out = np.empty((2, t_eval.size))
    for i, te in enumerate(t_eval):
        j = max(int(np.searchsorted(starts, te, side="right")) - 1, 0)
        out[:, i] = pieces[j][1](te)
    return out


CASES = [
    pytest.param(True, 0.01, id="straight-level"),
    pytest.param(False, 0.01, id="crh3-line"),
]


@cache
def coast_experiment(level: bool):
    """Coast-down from 300 km/h for 600 s, randomized train (coupler disturbance on)."""
    overrides = {
        "train": {"initial_speed_kmh": 300.0, "randomize": True},
        "reference": {"kind": "multi-mode", "phases": [{"mode": "coast", "duration_s": 600.0}]},
        "simulation": {"duration_s": 600.0},
        "line": {"length_m": 80_000.0},
    }
    if level:
        overrides["line"] = STRAIGHT_LEVEL
    return build_experiment(load_scenario(CRH3, overrides=overrides))


class LoopState:
    """What the integrators below advance: x, v and the applied command of a few loops."""

    def __init__(self, x_m, v_mps, u_nkn):
        self.x, self.v, self.u_applied = (np.array(a, dtype=float) for a in (x_m, v_mps, u_nkn))


def integrate_kernel(exp, state: LoopState, t0_ms: int, t1_ms: int) -> None:
    """The kernel the engine runs between two events (plant.kernel.integrate_span)."""
    B = state.x.size
    plant_state = PlantState(
        state.x, state.v, state.u_applied, state.u_applied.copy(), np.zeros(B),
        np.zeros(B, bool), np.zeros(B, np.int64), np.zeros((B, 0)), np.zeros((B, 0)),
        np.zeros((B, 0), np.int64),
    )  # fmt: skip
    plant = exp.plant
    plant_kernel.integrate_span(
        plant_state, t0_ms, t1_ms, plant_kernel.dynamics(plant),
        plant_kernel.actuator_settings(exp.scenario.actuator, plant.train.nominal_mass_kg),
        plant_kernel.coupler_settings(plant), plant_kernel.position_table(plant),
        plant_kernel.cars_settings(plant),
    )  # fmt: skip


def integrate_oracle(exp, state: LoopState, t0_ms: int, t1_ms: int) -> None:
    """The NumPy oracle of the same (tests/reference/engine.py)."""
    u = state.u_applied
    frozen = np.zeros(u.size, bool)
    state.x, state.v, _ = ref_engine.integrate(
        exp, state.x, state.v, u, u.copy(), u.copy(), frozen, t0_ms, t1_ms
    )


INTEGRATORS = [
    pytest.param(integrate_oracle, id="numpy"),
    pytest.param(integrate_kernel, id="kernel"),
]


def loop_state(x_m, v_mps, u_nkn) -> LoopState:
    """A LoopState of len(x_m) loops without actuator dynamics."""
    return LoopState(x_m, v_mps, u_nkn)


@cache
def coast_errors(level: bool, engine: bool = True) -> tuple[float, float]:
    """Largest |x - x_ivp| (m) and |v - v_ivp| (m/s) of a 600 s coast-down by the engine (or
    its NumPy oracle)."""
    exp = coast_experiment(level)
    assert np.ptp(exp.train.masses_kg) > 0 and exp.train.coupler_amplitude_m.min() > 0
    run = run_batch if engine else run_oracle
    result = run(exp, [LoopGroup("coast", (None,), "coast")])
    assert result.t_s[-1] == 600.0
    ref = reference_solution(exp, [], [0.0], 600.0, result.t_s)
    assert ref[1].min() > 150.0 / 3.6  # the train keeps moving: no stop in the reference
    assert ref[0, -1] - exp.x0_m > 30_000.0
    return np.abs(result.x_m[0] - ref[0]).max(), np.abs(result.v_mps[0] - ref[1]).max()


@pytest.mark.parametrize("engine", [True, False], ids=["engine", "numpy"])
@pytest.mark.parametrize(("level", "tolerance_m"), CASES)
def test_coast_down_run_batch_matches_solve_ivp(level, tolerance_m, engine) -> None:
    dx, dv = coast_errors(level, engine)
    assert dx < tolerance_m
    assert dv < tolerance_m / 100.0


def run_engine_piecewise(integrator, exp, switch_ms, u_values, t_end_ms: int, eval_ms):
    """``integrator`` under a piecewise-constant applied command; (x, v) at ``eval_ms``."""
    state = loop_state([exp.x0_m], [exp.v0_mps], [0.0])
    marks = sorted({*switch_ms, *eval_ms.tolist(), t_end_ms})
    k, t, out = 0, 0, {}
    state.u_applied = np.array([u_values[0]])
    for m in marks:
        integrator(exp, state, t, m)
        t = m
        out[m] = (state.x[0], state.v[0])
        if k < len(switch_ms) and m == switch_ms[k]:
            k += 1
            state.u_applied = np.array([u_values[k]])
    return np.array([out[m] for m in eval_ms.tolist()]).T


@cache
def piecewise_errors(level: bool, integrator) -> tuple[float, float]:
    """Largest x and v errors of ``integrator`` under a command switching at odd ms."""
    exp = coast_experiment(level)
    switch_ms = [61_237, 150_001, 233_333, 377_777, 480_500]
    u_values = [12.0, -6.0, 3.0, 25.0, -10.0, 0.0]
    eval_ms = np.arange(0, 600_001, 2500)
    got = run_engine_piecewise(integrator, exp, switch_ms, u_values, 600_000, eval_ms)
    ref = reference_solution(exp, [s / 1000.0 for s in switch_ms], u_values, 600.0, eval_ms / 1e3)
    assert ref[1].min() > 150.0 / 3.6
    # The command matters: coasting alone would end elsewhere.
    coast = reference_solution(exp, [], [0.0], 600.0, eval_ms[-1:] / 1e3)
    assert abs(coast[0, -1] - ref[0, -1]) > 1000.0
    return np.abs(got[0] - ref[0]).max(), np.abs(got[1] - ref[1]).max()


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize(("level", "tolerance_m"), CASES)
def test_piecewise_constant_force_matches_solve_ivp(level, tolerance_m, integrator) -> None:
    dx, dv = piecewise_errors(level, integrator)
    assert dx < tolerance_m
    assert dv < tolerance_m / 100.0


# --- coasting and stopping ------------------------------------------------------------------------


def test_coasting_on_level_straight_track_slows_strictly() -> None:
    scenario = load_scenario(
        CRH3,
        overrides={
            "train": {"initial_speed_kmh": 300.0, "randomize": False},
            "line": STRAIGHT_LEVEL,
            "reference": {"kind": "multi-mode", "phases": [{"mode": "coast", "duration_s": 120.0}]},
            "simulation": {"duration_s": 120.0},
        },
    )
    result = simulate(scenario, "coast")
    v = result.v_mps[0]
    assert v.size == 1876  # floor(120 000 / 64) + 1 samples
    assert np.all(np.diff(v) < 0.0)
    assert np.all(result.u_applied_nkn[0] == 0.0)
    # Initial deceleration is eta * f0(300 km/h) of the nominal train.
    slope = (v[1] - v[0]) / 0.064
    assert slope == pytest.approx(-ETA * davis_by_hand(300.0), rel=2e-3)


@cache
def level_experiment():
    overrides = {"train": {"randomize": False}, "line": STRAIGHT_LEVEL}
    return build_experiment(load_scenario(CRH3, overrides=overrides))


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_a_stopped_train_under_braking_stays_at_zero_speed(integrator) -> None:
    exp = level_experiment()
    state = loop_state([200.0, 200.0], [0.0, 3.0], [-30.0, -30.0])
    speeds = []
    for k in range(30):
        integrator(exp, state, 1000 * k, 1000 * (k + 1))
        speeds.append(state.v.copy())
    speeds = np.array(speeds)
    assert np.all(speeds[:, 0] == 0.0)  # never moves off zero, never negative
    assert np.all(speeds >= 0.0)
    assert np.all(speeds[-5:, 1] == 0.0)  # the moving one has stopped and stays stopped


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_a_stopped_train_under_braking_does_not_move_backwards_in_the_engine(integrator) -> None:
    exp = level_experiment()
    state = loop_state([200.0], [0.0], [-30.0])
    integrator(exp, state, 0, 10_000)
    assert state.x[0] >= 200.0


def test_rk4_steps_keep_a_stopped_braking_train_in_place() -> None:
    exp = level_experiment()
    state = loop_state([200.0, 200.0], [0.0, 5.0], [-30.0, -30.0])
    xs = [state.x.copy()]
    for k in range(400):
        integrate_kernel(exp, state, 64 * k, 64 * (k + 1))
        xs.append(state.x.copy())
    xs = np.array(xs)
    assert np.all(xs[:, 0] == 200.0)
    assert np.all(np.diff(xs[:, 1]) >= 0.0)
    assert state.v[1] == 0.0
    # Braking from 5 m/s at eta (r u + f0) stops within about 5^2 / (2 * 0.28) = 45 m.
    assert 200.0 + 40.0 < xs[-1, 1] < 200.0 + 50.0
    # Traction moves a stopped train forward: the floor only stops backward motion.
    start = loop_state([200.0], [0.0], [30.0])
    integrate_kernel(exp, start, 0, 64)
    assert start.v[0] == pytest.approx(0.064 * ETA * (30.0 - 0.53), rel=1e-4)
    assert start.x[0] > 200.0


def test_plant_total_resistance_on_level_track_by_hand() -> None:
    plant = level_experiment().plant
    dynamics, table = plant_kernel.dynamics(plant), plant_kernel.position_table(plant)
    f, _ = plant_kernel.resistance_at(5000.0, 200.0 / 3.6, 0.25, dynamics, table, 0)
    assert f == pytest.approx(5.87 + 0.25)
    # one 1 ms RK4 step from cruise under u = 10 N/kN: v' = eta (r u - f0 - f_l)
    state = loop_state([5000.0], [200.0 / 3.6], [10.0])
    integrate_kernel(level_experiment(), state, 0, 1)
    accel = ETA * (plant.force_ratio * 10.0 - 5.87)
    assert (state.v[0] - 200.0 / 3.6) / 0.001 == pytest.approx(accel, rel=1e-3)


# --- actuator ---------------------------------------------------------------------------------


def test_multistage_limit_hand_values_and_odd_symmetry() -> None:
    F = np.array([500.0, 1000.0, 5000.0, 800.0, 4000.0, 799.0])
    expected = np.array([500.0, 0.8 * 1000 + 200, 0.6 * 5000 + 1000, 840.0, 3400.0, 799.0])
    np.testing.assert_allclose(expected[:3], [500.0, 1000.0, 4000.0])
    np.testing.assert_allclose(multistage_limit(F), expected)
    np.testing.assert_allclose(multistage_limit(-F), -expected)
    grid = np.linspace(-12_000.0, 12_000.0, 2001)
    np.testing.assert_array_equal(multistage_limit(-grid), -multistage_limit(grid))
    assert multistage_limit_kn(0.0) == 0.0


def test_traction_envelope_clips_at_max_force_then_power() -> None:
    p = ActuatorParams()
    assert traction_limit_kn(10.0, p) == pytest.approx(300.0)  # P / v = 880 kN there
    assert traction_limit_kn(300.0 / 3.6, p) == pytest.approx(8800.0 / (300.0 / 3.6))
    assert traction_limit_kn(8800.0 / 300.0, p) == pytest.approx(300.0)  # the knee, 105.6 km/h
    # actuate converts with the nominal weight: u = 200 N/kN is 784.8 kN, clipped to 300 kN.
    low = actuate(200.0, 10.0, p, NOMINAL_MASS_KG)
    assert low == pytest.approx(300.0 * 1000.0 / NOMINAL_WEIGHT_KN)
    high = actuate(200.0, 300.0 / 3.6, p, NOMINAL_MASS_KG)
    assert high == pytest.approx(105.6 * 1000.0 / NOMINAL_WEIGHT_KN)
    small = actuate(5.0, 300.0 / 3.6, p, NOMINAL_MASS_KG)
    assert small == pytest.approx(5.0)


def test_brake_envelope_is_1_below_160_and_0_65_at_350_kmh() -> None:
    p = ActuatorParams()
    speeds = np.array([0.0, 100.0, 160.0, 255.0, 350.0, 380.0]) / 3.6
    decel = np.array([brake_limit_kn(v, p, NOMINAL_MASS_KG) for v in speeds])
    decel *= 1000.0 / NOMINAL_MASS_KG
    np.testing.assert_allclose(decel, [1.0, 1.0, 1.0, 0.825, 0.65, 0.65])
    # u = -200 N/kN is -784.8 kN: clipped to 1.0 or 0.65 m/s^2 times the 400 t.
    u = actuate(np.array([-200.0, -200.0]), np.array([100.0, 350.0]) / 3.6, p, NOMINAL_MASS_KG)
    np.testing.assert_allclose(u, np.array([-400.0, -260.0]) * 1000.0 / NOMINAL_WEIGHT_KN)


def test_either_stage_can_be_switched_off() -> None:
    args = (10.0, NOMINAL_MASS_KG)
    u = 300.0  # 1177.2 kN: past Eq. 36's first threshold and past the envelope
    F = u * NOMINAL_WEIGHT_KN / 1000.0
    to_u = 1000.0 / NOMINAL_WEIGHT_KN
    both = actuate(u, args[0], ActuatorParams(), *args[1:])
    only_eq36 = actuate(u, args[0], ActuatorParams(envelope=False), *args[1:])
    only_env = actuate(u, args[0], ActuatorParams(multistage_limit=False), *args[1:])
    neither = actuate(u, args[0], ActuatorParams(multistage_limit=False, envelope=False), *args[1:])
    assert both == pytest.approx(300.0 * to_u)
    assert only_eq36 == pytest.approx((0.8 * F + 200.0) * to_u)
    assert only_env == pytest.approx(300.0 * to_u)
    assert neither == pytest.approx(u)
    # Where Eq. 36 alone binds below the envelope: a 5000 kN brake demand at standstill.
    p = ActuatorParams(envelope=False)
    brake = actuate(-5000.0 / NOMINAL_WEIGHT_KN * 1000.0, 0.0, p, *args[1:])
    assert brake == pytest.approx(-4000.0 * to_u)


# --- drawn trains -----------------------------------------------------------------------------


def test_randomize_false_is_the_nominal_train() -> None:
    train = realise_train(TrainSpec(randomize=False), np.random.default_rng(5))
    np.testing.assert_array_equal(train.masses_kg, np.full(8, 50_000.0))
    assert train.mass_kg == NOMINAL_MASS_KG
    for coef, nominal in zip((train.davis_a, train.davis_b, train.davis_c), NOMINAL_DAVIS):
        np.testing.assert_array_equal(coef, np.full(8, nominal))
    plant = build_plant(train, LineSpec(1000.0))
    assert plant.force_ratio == 1.0
    assert all(plant_coupler(plant, t) == 0.0 for t in np.linspace(0.0, 60.0, 97))
    assert train.eta == pytest.approx(ETA)


def test_randomized_draws_stay_in_table2_ranges() -> None:
    trains = [realise_train(TrainSpec(), seed_streams(seed)[0]) for seed in range(40)]
    masses = np.concatenate([t.masses_kg for t in trains])
    assert masses.min() >= 43_000.0 and masses.max() <= 57_000.0
    assert masses.min() < 44_000.0 and masses.max() > 56_000.0  # the whole +-7 t is used
    checks = [
        ("davis_a", 0.52, 0.57),
        ("davis_b", 0.0038, 0.00393),
        ("davis_c", 0.000112, 0.0001156),
        ("coupler_amplitude_m", 1.0e-3, 1.5e-3),
        ("coupler_period_s", 2.0, 6.0),
        ("coupler_phase", 0.0, 2.0 * np.pi),
    ]
    for name, lo, hi in checks:
        values = np.concatenate([getattr(t, name) for t in trains])
        assert values.min() >= lo and values.max() <= hi, name
        assert np.ptp(values) > 0.8 * (hi - lo), name
    assert all(t.masses_kg.size == 8 and t.coupler_phase.size == 7 for t in trains)
    assert all(t.nominal_mass_kg == NOMINAL_MASS_KG for t in trains)


def test_randomized_draws_are_reproducible_from_the_seed() -> None:
    first = realise_train(TrainSpec(), seed_streams(42)[0]).as_dict()
    again = realise_train(TrainSpec(), seed_streams(42)[0]).as_dict()
    other = realise_train(TrainSpec(), seed_streams(43)[0]).as_dict()
    assert first == again
    for key in first.keys() - {"motor_cars"}:  # the layout is the scenario's, not drawn
        assert first[key] != other[key], key
    scenario = load_scenario(CRH3, overrides={"simulation": {"duration_s": 1.0}})
    assert build_experiment(scenario).train.as_dict() == first  # the scenario's seed is 42
