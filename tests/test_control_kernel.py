"""The compiled control-room kernels against their NumPy references, bit for bit (model.md §5, §8).

``kernel.predict_states`` and ``kernel.nftsm_command`` (inside ``kernel.nftsm_step``) compute
what ``compensation.predict_state`` and ``nftsm.nftsm_command`` compute with numpy; the kernels
perform the reference's IEEE operations in the same order, so every result has the same bytes
(signed zeros included; a NaN's sign bit is not fixed).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from closed_loop_helpers import scenario

from hstrain_cli.control import kernel
from hstrain_cli.control.base import ActuatorLimit, Observation
from hstrain_cli.control.compensation import NO_ACTUATOR, predict_state
from hstrain_cli.control.nftsm import (
    IMPSO_TABLE2,
    KERNEL_GAINS,
    NFTSM_REF29,
    NFTSM_SPACE,
    ImpsoNFTSMParams,
    NFTSMController,
    NFTSMParams,
    nftsm_command,
    stack_gains,
)
from hstrain_cli.control.rbfnn_adaptive import RBFNNAdaptiveController, RBFNNAdaptiveParams
from hstrain_cli.control.smar import SMARController, SMARParams
from hstrain_cli.estimation.rbfnn import RBFParams
from hstrain_cli.experiment.build import build_experiment
from hstrain_cli.experiment.engine import nominal_actuator
from hstrain_cli.numpy_loops import LOOPS
from hstrain_cli.plant.actuator import ActuatorParams
from hstrain_cli.plant.kernel import plant_settings

ETA = 0.0098


def compiled_predict_state(obs: Observation, f_hat: np.ndarray):
    """kernel.predict_states on an observation, as kernel.nftsm_step calls it."""
    limit = obs.actuator_limit
    return kernel.predict_states(
        obs.x_m,
        obs.v_mps,
        obs.u_held_nkn,
        f_hat,
        obs.eta,
        obs.tau_sc_s + obs.tau_ca_pred_s,
        obs.pending_at_s,
        obs.pending_u_nkn,
        NO_ACTUATOR if limit is None else limit.settings,
    )


def compiled_nftsm_command(e_x, e_v, a_ref, f_hat, eta, g):
    """kernel.nftsm_command with nftsm_command's arguments (a_ref may be a scalar)."""
    gains = tuple(g[key] for key in KERNEL_GAINS)
    a_ref = np.full(e_x.shape, a_ref, dtype=float)
    return kernel.nftsm_command(e_x, e_v, a_ref, f_hat, eta, gains, LOOPS)


def same_bytes(ours, theirs) -> None:
    """Equal arrays, byte for byte (signed zeros included); a NaN is a NaN, whatever its sign
    bit, which the compiler may take from either NaN operand (as in tests/test_kernel.py)."""
    ours, theirs = np.asarray(ours), np.asarray(theirs)
    assert ours.shape == theirs.shape and ours.dtype == theirs.dtype
    number = ~np.isnan(theirs)
    assert np.array_equal(np.isnan(ours), ~number)
    assert ours[number].tobytes() == theirs[number].tobytes(), np.flatnonzero(
        (ours != theirs) | (np.signbit(ours) != np.signbit(theirs))
    )


@pytest.fixture(scope="module")
def limits() -> dict[str, ActuatorLimit | None]:
    """Unknown actuator, the nominal envelope, and the multistage limit alone."""
    exp = build_experiment(scenario(1.0))
    multistage = ActuatorParams(envelope=False)
    return {
        "none": None,
        "envelope": nominal_actuator(exp),
        "multistage": ActuatorLimit(plant_settings(exp.plant, multistage)),
    }


def random_observation(rng, B: int, m: int, limit) -> tuple[Observation, np.ndarray]:
    """B loops, m commands in flight (some beyond the horizon), with edge-case states."""
    v = rng.uniform(0.0, 90.0, B)
    v[:6] = [0.0, -0.0, 1e-3, 0.05, np.nan, 350 / 3.6]
    u_held = rng.uniform(-150.0, 150.0, B)
    u_held[:5] = [-200.0, -200.0, -200.0, -200.0, -0.0]  # full brake from rest, from a crawl
    f_hat = rng.uniform(0.0, 12.0, B)
    f_hat[6] = np.nan
    pending_u = rng.uniform(-250.0, 250.0, (B, m))
    if m:
        pending_u[7] = -0.0
    tau_sc, tau_ca = rng.uniform(0.0, 0.2, 2)
    horizon = tau_sc + tau_ca
    at = np.sort(rng.uniform(0.0, 1.5 * horizon, m))
    if m >= 3:
        at[1] = at[0]  # two commands switching at one instant
    if m >= 4:
        at[-1] = horizon  # one at the horizon: it never applies
    zeros = np.zeros(B)
    obs = Observation(
        t_s=12.0,
        x_m=rng.uniform(0.0, 3e4, B),
        v_mps=v,
        sample_dt_s=0.064,
        prev_v_mps=v,
        u_held_nkn=u_held,
        tau_sc_s=float(tau_sc),
        tau_ca_pred_s=float(tau_ca),
        pending_u_nkn=pending_u,
        pending_at_s=at,
        x_ref_m=zeros,
        v_ref_mps=zeros,
        a_ref_mps2=zeros,
        reference=None,
        eta=ETA,
        actuator_limit=limit,
    )
    return obs, f_hat


@pytest.mark.parametrize("limit", ["none", "envelope", "multistage"])
@pytest.mark.parametrize("m", [0, 1, 2, 3, 5])
def test_predict_state_kernel_is_the_reference_bit_for_bit(limits, limit, m) -> None:
    rng = np.random.default_rng(100 * m + len(limit))
    for _ in range(20):
        obs, f_hat = random_observation(rng, 40, m, limits[limit])
        ours = compiled_predict_state(obs, f_hat)
        theirs = predict_state(obs, f_hat)
        for a, b in zip(ours, theirs):
            same_bytes(a, b)


def test_predict_state_kernel_edge_cases(limits) -> None:
    rng = np.random.default_rng(7)
    obs, f_hat = random_observation(rng, 40, 3, limits["envelope"])
    cases = {
        "all beyond the horizon": dict(pending_at_s=np.array([0.5, 0.6, 0.7]), tau_sc_s=0.1),
        "zero horizon": dict(tau_sc_s=0.0, tau_ca_pred_s=0.0),
        "a command at the sample instant": dict(pending_at_s=np.array([0.0, 0.01, 0.02])),
        "a command in the past": dict(pending_at_s=np.array([-0.01, 0.01, 0.02])),
        "a NaN time": dict(pending_at_s=np.array([0.01, np.nan, 0.02])),
    }
    for change in cases.values():
        case = dataclasses.replace(obs, **change)
        for a, b in zip(compiled_predict_state(case, f_hat), predict_state(case, f_hat)):
            same_bytes(a, b)
    # braking to a stop inside the piece: the train stays at v = 0 (+0, not -0), ahead of x
    x, v = compiled_predict_state(
        dataclasses.replace(obs, **cases["all beyond the horizon"]), f_hat
    )
    same_bytes(v[:4], np.zeros(4))
    assert np.all(x[2:4] > obs.x_m[2:4]) and np.all(x[:2] == obs.x_m[:2])


def nftsm_inputs(rng, B: int):
    """Errors with zeros of both signs, NaN, tiny and large values; gains from the space."""
    e_x = rng.normal(0.0, 5.0, B) * 10.0 ** rng.uniform(-12, 1, B)
    e_x[:8] = [0.0, -0.0, np.nan, 1e-12, -1e-12, 1e-9, -1e-9, 300.0]
    e_v = rng.normal(0.0, 0.5, B)
    e_v[8:12] = [0.0, -0.0, np.nan, 40.0]
    e_v[:2] = [0.0, -0.0]
    a_ref = rng.normal(0.0, 0.3, B)
    f_hat = rng.uniform(0.0, 10.0, B)
    f_hat[12] = np.nan
    return e_x, e_v, a_ref, f_hat


def random_gains(rng, B: int) -> list[NFTSMParams]:
    """B gain sets of the NFTSM search space, a third with a boundary layer."""
    sets = []
    for b in range(B):
        low, high = np.array(NFTSM_SPACE.bounds()).T
        values = NFTSM_SPACE.decode(rng.uniform(low, high))
        layer = float(rng.uniform(0.01, 1.0)) if b % 3 == 0 else 0.0
        sets.append(NFTSMParams(**values, boundary_layer_mps=layer))
    return sets


def test_nftsm_kernel_is_the_reference_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    B = 200
    for _ in range(10):
        e_x, e_v, a_ref, f_hat = nftsm_inputs(rng, B)
        g = stack_gains(random_gains(rng, B))
        ours = compiled_nftsm_command(e_x, e_v, a_ref, f_hat, ETA, g)
        theirs = nftsm_command(e_x, e_v, a_ref, f_hat, ETA, g)
        for a, b in zip(ours, theirs):
            same_bytes(a, b)


@pytest.mark.parametrize("a_ref", [0.0, -0.0, 0.25, np.float64(-0.4)])
@pytest.mark.parametrize("gains", [IMPSO_TABLE2, NFTSM_REF29], ids=["table2", "ref29"])
@pytest.mark.parametrize("layer", [0.0, 0.3])
def test_nftsm_kernel_with_one_gain_set_and_a_scalar_reference(a_ref, gains, layer) -> None:
    # one set broadcast over the batch (stride-0 gains) and a_d from reference.at(t): a scalar
    rng = np.random.default_rng(5)
    e_x, e_v, _, f_hat = nftsm_inputs(rng, 60)
    g = stack_gains([dataclasses.replace(gains, boundary_layer_mps=layer)], 60)
    ours = compiled_nftsm_command(e_x, e_v, a_ref, f_hat, ETA, g)
    theirs = nftsm_command(e_x, e_v, a_ref, f_hat, ETA, g)
    for a, b in zip(ours, theirs):
        same_bytes(a, b)
    # both sides of the saturation of theta_z and of the boundary layer are exercised
    with np.errstate(all="ignore"):
        theta_z = (
            gains.alpha2
            * gains.gamma2
            * np.maximum(np.abs(e_x), 1e-9) ** (gains.gamma2 - 1.0)
            * e_v
        )
    assert (np.abs(theta_z) > gains.varpi).any() and (np.abs(theta_z) < gains.varpi).any()
    if layer:
        s = ours[1]
        assert (np.abs(s) > layer).any() and (np.abs(s) < layer).any()


def nftsm_observations(rng, B: int, n: int, limit, reference) -> list[Observation]:
    """n successive observations of B loops near a reference, with zero and NaN speeds, a
    repeated sample (dt = 0) and changing commands in flight."""
    observations, prev_v = [], rng.uniform(0.0, 90.0, B)
    for j in range(n):
        obs, _ = random_observation(rng, B, int(rng.integers(0, 5)), limit)
        t_s = 12.0 + 0.064 * j
        x_ref, v_ref, a_ref = reference.at(np.full(B, t_s))
        v = np.clip(v_ref + rng.normal(0.0, 0.5, B), 0.0, None)
        v[:3] = [0.0, -0.0, np.nan if j == n - 1 else 1e-3]
        observations.append(
            dataclasses.replace(
                obs,
                t_s=t_s,
                x_m=x_ref + rng.normal(0.0, 1.0, B) * 10.0 ** rng.uniform(-9, 1, B),
                v_mps=v,
                prev_v_mps=prev_v,
                sample_dt_s=0.0 if j == 3 else 0.064,
                x_ref_m=x_ref,
                v_ref_mps=v_ref,
                a_ref_mps2=a_ref,
                reference=reference,
            )
        )
        prev_v = v
    return observations


def impso_params(rng, B: int) -> list[ImpsoNFTSMParams]:
    """B impso-nftsm parameter sets: gains of the space, learning rates, momenta, masks."""
    params = []
    for gains in random_gains(rng, B):
        mask = tuple(bool(b) for b in rng.random(20) < 0.6) or (True,) * 20
        rbf = RBFParams(
            learning_rate=float(10.0 ** rng.uniform(-3, -0.3)),
            momentum=float(rng.uniform(0.0, 0.9)),
            neurons=max(1, sum(mask)),
        )
        params.append(ImpsoNFTSMParams(gains, rbf, mask if any(mask) else None))
    return params


@pytest.mark.parametrize("method", ["impso-nftsm", "nftsm"])
@pytest.mark.parametrize("compensation", [True, False])
@pytest.mark.parametrize("limit", ["none", "envelope"])
@pytest.mark.parametrize("tabulated", [True, False])
def test_nftsm_step_kernel_is_the_reference_bit_for_bit(
    limits, method, compensation, limit, tabulated
) -> None:
    # the whole step in one kernel: RBF update and estimates, prediction, powers and law
    rng = np.random.default_rng(len(method) + 2 * compensation + 4 * tabulated + len(limit))
    B, reference = 40, build_experiment(scenario(1.0)).reference
    if method == "impso-nftsm":
        estimator = impso_params(rng, B)
        gains = [p.gains for p in estimator]
    else:
        estimator, gains = None, random_gains(rng, B)
    ours = NFTSMController(gains, estimator, compensation)
    theirs = NFTSMController(gains, estimator, compensation, compiled=False)
    for obs in nftsm_observations(rng, B, 25, limits[limit], reference):
        if tabulated:
            ahead = reference.at(obs.t_s + obs.tau_ca_pred_s)
            obs = dataclasses.replace(obs, reference_ahead=ahead)
        same_bytes(ours.step(obs), theirs.step(obs))
        same_bytes(ours.resistance_estimate(), theirs.resistance_estimate())
        same_bytes(ours.signals()["s"], theirs.signals()["s"])
    if estimator is not None:
        for a, b in zip(
            ours.rbf.state + ours.rbf.momentum_state, theirs.rbf.state + theirs.rbf.momentum_state
        ):
            same_bytes(a, b)
        assert not np.array_equal(ours.rbf.weights, estimator_network_start(estimator, B))


def estimator_network_start(params, B: int) -> np.ndarray:
    """The pretrained weights before any update (the test's networks must have learnt)."""
    return NFTSMController([p.gains for p in params], params).rbf.weights


def test_nftsm_step_with_one_broadcast_gain_set(limits) -> None:
    # one parameter set for the whole batch: stride-0 gains, one RBF setting for all rows
    rng = np.random.default_rng(9)
    B, reference = 30, build_experiment(scenario(1.0)).reference
    params = [ImpsoNFTSMParams()]
    ours = NFTSMController([params[0].gains], params, True)
    theirs = NFTSMController([params[0].gains], params, True, compiled=False)
    ours.reset(B), theirs.reset(B)
    for obs in nftsm_observations(rng, B, 20, limits["envelope"], reference):
        same_bytes(ours.step(obs), theirs.step(obs))
        same_bytes(ours.signals()["s"], theirs.signals()["s"])


def smar_observations(rng, B: int, n: int) -> list[Observation]:
    """n successive observations of B loops with errors of every size, at irregular times."""
    times = 12.0 + np.cumsum(rng.uniform(0.0, 0.2, n))
    times[1] = times[0]  # a repeated time: dt = 0
    observations = []
    for t in times:
        v = rng.uniform(0.0, 100.0, B)
        v[:3] = [0.0, -0.0, np.nan]
        x = rng.uniform(0.0, 3e4, B)
        e_x = rng.normal(0.0, 1.0, B) * 10.0 ** rng.uniform(-6, 2, B)
        e_v = rng.normal(0.0, 1.0, B) * 10.0 ** rng.uniform(-6, 1, B)
        e_x[3:5], e_v[3:5] = [0.0, -0.0], [-0.0, 0.0]
        obs, _ = random_observation(rng, B, 0, None)
        observations.append(
            dataclasses.replace(
                obs,
                t_s=float(t),
                x_m=x,
                v_mps=v,
                x_ref_m=x + e_x,
                v_ref_mps=v + e_v,
                a_ref_mps2=rng.normal(0.0, 0.3, B),
            )
        )
    return observations


def test_smar_kernel_is_the_reference_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    B = 60
    params = [
        SMARParams(
            c=float(rng.uniform(0.05, 20.0)),
            k_s=float(rng.uniform(0.0, 10.0)),
            eta_r=float(rng.uniform(0.0, 10.0)),
            phi_mps=float(10.0 ** rng.uniform(-3, 0)),
            gamma_a=float(10.0 ** rng.uniform(-4, 1)),
            theta0_a=float(rng.uniform(0.0, 1.0)) if b % 2 else 0.0,
        )
        for b in range(B)
    ]
    ours, theirs = SMARController(params), SMARController(params, compiled=False)
    for obs in smar_observations(rng, B, 30):
        same_bytes(ours.step(obs), theirs.step(obs))
        same_bytes(ours.resistance_estimate(), theirs.resistance_estimate())
        same_bytes(ours.theta_hat(), theirs.theta_hat())
    # the projection onto theta_hat >= 0 was active somewhere, and the adaptation moved theta
    assert (ours.theta_hat() == 0.0).any() and (ours.theta_hat() > 0.0).any()


@pytest.mark.parametrize("nodes", [1, 2, 3])
def test_rbfnn_kernels_are_the_reference_bit_for_bit(nodes) -> None:
    rng = np.random.default_rng(20 + nodes)
    B = 60
    params = [
        RBFNNAdaptiveParams(
            c1=float(10.0 ** rng.uniform(-2, 1)),
            beta=float(10.0 ** rng.uniform(-2, 2)),
            gamma=float(10.0 ** rng.uniform(-4, 0)),
            G=float(10.0 ** rng.uniform(1, 7)),
            eps_f=float(10.0 ** rng.uniform(-1, 1)),
            nodes_per_axis=nodes,
            k_b_m=float(10.0 ** rng.uniform(-2, 1)) if b % 3 else np.inf,
            alpha_dot_feedforward=bool(b % 4),
        )
        for b in range(B)
    ]
    ours = RBFNNAdaptiveController(params)
    theirs = RBFNNAdaptiveController(params, compiled=False)
    for obs in smar_observations(rng, B, 30):
        same_bytes(ours.step(obs), theirs.step(obs))
        same_bytes(ours.resistance_estimate(), theirs.resistance_estimate())
        same_bytes(ours._weights, theirs._weights)
    # the barrier was reached (|z1| held below k_b_m) in some loop
    z1 = np.abs(obs.x_m - obs.x_ref_m)
    k_b = np.array([p.k_b_m for p in params])
    assert (z1 >= 0.999 * k_b).any() and (z1 < 0.999 * k_b).any()
