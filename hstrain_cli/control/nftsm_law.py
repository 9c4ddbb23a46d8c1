"""The NFTSM laws, compiled: ``impso-nftsm`` and the ``nftsm`` baseline (model.md §8, Eqs. 19-26).

Both use the surface s = e_v + a1 sig^g1(e_x) + a2 sig^g2(e_x) (Eq. 19) and the law
u = eta^-1 (v_d' + a1 g1 |e_x|^(g1-1) e_v + sat(theta_z)) + f_hat + K1 s + K2 sign(s) (Eq. 26),
theta_z = a2 g2 |e_x|^(g2-1) e_v saturated at +-varpi (Eq. 25). ``impso-nftsm`` takes f_hat from
an online RBF network (model.md §6) and compensates the network delay (model.md §5); ``nftsm``
uses the nominal Davis curve and the stale sample. A step of a group of loops is one kernel
call (``nftsm_step``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from hstrain_cli.control.base import BlockController, per_loop_arrays
from hstrain_cli.control.compensation import front_end
from hstrain_cli.control.nftsm import ImpsoNFTSMParams, NFTSMParams
from hstrain_cli.estimation.kernel import RBFState, estimate, learn
from hstrain_cli.estimation.rbfnn import RBFNetwork
from hstrain_cli.jit import kernel
from hstrain_cli.plant.resistance import davis_resistance
from hstrain_cli.plant.train import NOMINAL_DAVIS

__all__ = [
    "EX_FLOOR_M",
    "NFTSMGains",
    "NFTSMLoops",
    "nftsm_command",
    "nftsm_controller",
    "nftsm_loops",
    "nftsm_step",
]

EX_FLOOR_M = 1e-9
"""Floor on |e_x| before a negative power (model.md §9)."""


class NFTSMGains(NamedTuple):
    """The gains of Eqs. 19-26 per loop, each (B,) (``NFTSMParams``' fields)."""

    K1: np.ndarray
    K2: np.ndarray
    gamma1: np.ndarray
    gamma2: np.ndarray
    alpha1: np.ndarray
    alpha2: np.ndarray
    varpi: np.ndarray
    boundary_layer_mps: np.ndarray


@kernel(inline="always")
def sign_of(x):
    """-1, 0 or 1."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@kernel(inline="always")
def nftsm_command(e_x, e_v, a_ref, f_hat, eta, g, b):
    """u of Eq. 26 and s of Eq. 19 for loop b (gains ``g``), N/kN and m/s.

    s = e_v + a1 sig^g1(e_x) + a2 sig^g2(e_x), sig^p(e) = sign(e) |e|^p (Eq. 19);
    theta_s = a_d + a1 g1 |e_x|^(g1-1) e_v, theta_z = a2 g2 |e_x|^(g2-1) e_v (Eqs. 24-25), with
    |e_x| floored at EX_FLOOR_M before the negative powers;
    u = (theta_s + sat(theta_z)) / eta + f_hat + K1 s + K2 sw(s) (Eq. 26), sat at +-varpi and
    sw(s) = sign(s), or sat(s / layer) at +-1 with a boundary layer > 0.
    """
    a1, a2, g1, g2 = g.alpha1[b], g.alpha2[b], g.gamma1[b], g.gamma2[b]
    magnitude = abs(e_x)
    power1, power2 = magnitude**g1, magnitude**g2
    if magnitude >= EX_FLOOR_M:  # |e_x|^(g - 1) = |e_x|^g / |e_x|: two powers, not four
        singular1, singular2 = power1 / magnitude, power2 / magnitude
    else:
        singular1, singular2 = EX_FLOOR_M ** (g1 - 1.0), EX_FLOOR_M ** (g2 - 1.0)
    direction = sign_of(e_x)
    s = e_v + a1 * direction * power1 + a2 * direction * power2
    theta_s = a_ref + a1 * g1 * singular1 * e_v
    theta_z = a2 * g2 * singular2 * e_v
    varpi, layer = g.varpi[b], g.boundary_layer_mps[b]
    switching = min(max(s / layer, -1.0), 1.0) if layer > 0.0 else sign_of(s)
    saturated = min(max(theta_z, -varpi), varpi)
    return (theta_s + saturated) / eta + f_hat + g.K1[b] * s + g.K2[b] * switching, s


@kernel(inline="always")
def nftsm_resistance(net, estimating, b, v_mps):
    """The resistance the law compensates at speed v: loop b's RBF estimate, or the nominal
    Davis curve of Table 1 (N/kN)."""
    if estimating:
        return estimate(net, b, v_mps)
    return davis_resistance(v_mps, NOMINAL_DAVIS[0], NOMINAL_DAVIS[1], NOMINAL_DAVIS[2])


class NFTSMLoops(NamedTuple):
    """A block of NFTSM loops, each (B,) unless noted: which rows of the batch they are and which
    delay view (predictor) each uses, whether each compensates and estimates (impso-nftsm) or
    takes the nominal Davis curve (nftsm), their gains, RBF networks (rows of non-estimating
    loops unused), and the outputs of the last step."""

    rows: np.ndarray
    predictor: np.ndarray
    compensate: np.ndarray
    estimating: np.ndarray
    learning: np.ndarray
    """Whether each estimating loop's network learns online (else it keeps its pretraining)."""
    gains: NFTSMGains
    net: RBFState
    u_nkn: np.ndarray
    f_hat_nkn: np.ndarray
    s: np.ndarray


@kernel
def nftsm_step(obs, loops):
    """One ATO computation of a block of NFTSM loops, into its outputs (model.md §5, §6, §8);
    ``obs`` holds the block's loops in order.

    Per loop: one online RBF update toward y = u_held - (v - v_prev) / (eta dt) at the mean
    speed of the two samples (model.md §6; not at the first computation, dt = 0); with
    compensation, the state predicted at the application time under the estimate at the
    sampled speed (``front_end``); then the law on the errors there, with f_hat at the state
    used.
    """
    net = loops.net
    scratch = np.empty((2, net.weights.shape[1]))
    for b in range(loops.rows.size):
        estimating, compensate = loops.estimating[b], loops.compensate[b]
        v_now = obs.v_mps[b]
        if estimating and loops.learning[b] and obs.sample_dt_s > 0.0:
            target = obs.u_held_nkn[b] - (v_now - obs.prev_v_mps[b]) / (obs.eta * obs.sample_dt_s)
            learn(net, b, 0.5 * (v_now + obs.prev_v_mps[b]), target, scratch)
        f_now = nftsm_resistance(net, estimating, b, v_now) if compensate else 0.0
        x, v, x_d, v_d, a_d = front_end(obs, b, compensate, f_now)
        f_hat = nftsm_resistance(net, estimating, b, v)
        loops.f_hat_nkn[b] = f_hat
        loops.u_nkn[b], loops.s[b] = nftsm_command(
            x_d - x, v_d - v, a_d, f_hat, obs.eta, loops.gains, b
        )


def nftsm_gains(gains: Sequence[NFTSMParams], batch: int) -> NFTSMGains:
    """One (B,) array per gain (a single set broadcasts to ``batch``)."""
    table = per_loop_arrays(list(gains), batch, "nftsm")
    return NFTSMGains(**{name: table[name] for name in NFTSMGains._fields})


def nftsm_loops(
    gains: Sequence[NFTSMParams], estimator: Sequence[ImpsoNFTSMParams] | None, compensate: bool
) -> NFTSMLoops:
    """The block of ``len(gains)`` loops of one method (rows 0.., the first delay view)."""
    batch = len(gains)
    if estimator is None:  # rows of zero networks: nftsm estimates nothing
        net = RBFNetwork(batch, 1, neurons=1).state
        net.mask_f[:] = 0.0
    else:
        net = estimator_network(estimator, batch).state
    return NFTSMLoops(
        rows=np.arange(batch),
        predictor=np.zeros(batch, dtype=np.int64),
        compensate=np.full(batch, compensate),
        estimating=np.full(batch, estimator is not None),
        learning=np.array([True] * batch if estimator is None else learning_of(estimator, batch)),
        gains=nftsm_gains(gains, batch),
        net=net,
        u_nkn=np.full(batch, np.nan),
        f_hat_nkn=np.full(batch, np.nan),
        s=np.full(batch, np.nan),
    )


def learning_of(estimator: Sequence[ImpsoNFTSMParams], batch: int) -> list[bool]:
    """Each loop's ``rbf_learning`` (a single set broadcasts)."""
    flags = [p.rbf_learning for p in estimator]
    return flags * batch if len(flags) == 1 else flags


def nftsm_controller(
    gains: Sequence[NFTSMParams],
    estimator: Sequence[ImpsoNFTSMParams] | None = None,
    compensation: bool = False,
) -> BlockController:
    """The controller of ``len(gains)`` NFTSM loops: with ``estimator`` (RBF settings per loop)
    ``impso-nftsm``, without it ``nftsm`` (the nominal Davis resistance); ``compensation``
    predicts the state over tau_sc + tau_ca_hat (model.md §5) before computing u."""
    name = "impso-nftsm" if estimator is not None else "nftsm"
    loops = nftsm_loops(gains, estimator, compensation)
    return BlockController(name, loops, nftsm_step, ("s",))


def estimator_network(params: Sequence[ImpsoNFTSMParams], batch: int) -> RBFNetwork:
    """The batch of RBF networks of impso-nftsm loops (per-loop masks, beta, delta)."""
    params = list(params) * batch if len(params) == 1 else list(params)
    masks = None
    if any(p.neuron_mask is not None for p in params):
        masks = [
            p.neuron_mask or [k < p.rbf.neurons for k in range(p.rbf.max_neurons)] for p in params
        ]
    return RBFNetwork.from_params([p.rbf for p in params], batch, masks)
