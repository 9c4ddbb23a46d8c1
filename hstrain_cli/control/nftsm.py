"""NFTSM control laws: ``impso-nftsm`` and the ``nftsm`` baseline (model.md §8, Eqs. 19-26).

Both use the surface s = e_v + a1 sig^g1(e_x) + a2 sig^g2(e_x) (Eq. 19) and the law
u = eta^-1 (v_d' + a1 g1 |e_x|^(g1-1) e_v + sat(theta_z)) + f_hat + K1 s + K2 sign(s) (Eq. 26),
theta_z = a2 g2 |e_x|^(g2-1) e_v saturated at +-varpi (Eq. 25). ``impso-nftsm`` takes f_hat from
an online RBF network and compensates the network delay; ``nftsm`` uses the nominal Davis curve
and the stale sample.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hstrain_cli.control import kernel
from hstrain_cli.control.base import Observation, field_types, per_loop_arrays
from hstrain_cli.control.compensation import NO_ACTUATOR, predict_state, reference_ahead
from hstrain_cli.control.kernel import EX_FLOOR_M
from hstrain_cli.control.space import Dimension, SearchSpace
from hstrain_cli.estimation.rbfnn import WIDTH_FLOOR, Z_PER_MPS, RBFNetwork, RBFParams
from hstrain_cli.numpy_loops import LOOPS
from hstrain_cli.params import RangeError, check_ranges, ranged
from hstrain_cli.plant.resistance import davis_resistance
from hstrain_cli.plant.train import NOMINAL_DAVIS

__all__ = [
    "IMPSO_NFTSM_SPACE",
    "IMPSO_TABLE2",
    "NFTSM_REF29",
    "NFTSM_SPACE",
    "ImpsoNFTSMParams",
    "NFTSMController",
    "NFTSMParams",
    "nftsm_command",
    "saturate",
    "sig",
    "sliding_surface",
]


@dataclass(frozen=True)
class NFTSMParams:
    """Gains of Eqs. 19-26 (SI: e_x in m, e_v in m/s, u in N/kN).

    ``boundary_layer_mps`` (m/s) = 0 uses sign(s) as printed; > 0 uses sat(s / layer).
    """

    K1: float = ranged(gt=0)
    K2: float = ranged(ge=0)
    gamma1: float = ranged(ge=1)
    gamma2: float = ranged(gt=0, lt=1)
    alpha1: float = ranged(gt=0)
    alpha2: float = ranged(gt=0)
    varpi: float = ranged(gt=0)
    boundary_layer_mps: float = ranged(0.0, ge=0)

    def __post_init__(self) -> None:
        check_ranges(self)


IMPSO_TABLE2 = NFTSMParams(
    K1=30.85, K2=31.56, gamma1=1.06, gamma2=0.06, alpha1=0.81, alpha2=2.31, varpi=0.45
)
"""The paper's IMPSO-tuned gains (Table 2)."""

NFTSM_REF29 = NFTSMParams(
    K1=1.0, K2=1.0, gamma1=1.2, gamma2=0.8, alpha1=0.5, alpha2=5.0, varpi=0.02
)
"""The printed gains of the NFTSM baseline of ref. [29] (section 6.3)."""


NFTSM_SPACE = SearchSpace(
    (
        Dimension("K1", 1e-3, 200.0, "log"),
        Dimension("K2", 1e-4, 100.0, "log"),
        Dimension("gamma1", 1.0, 2.0),
        Dimension("gamma2", 0.01, 0.99),
        Dimension("alpha1", 0.01, 30.0, "log"),
        Dimension("alpha2", 0.01, 30.0, "log"),
        Dimension("varpi", 1e-3, 10.0, "log"),
    )
)
"""Default search space of the NFTSM gains (model.md §7): gains spanning decades on a log
scale; it contains the printed gains of both NFTSM variants (Table 2 and ref. [29])."""

IMPSO_NFTSM_SPACE = SearchSpace(
    NFTSM_SPACE.dims
    + (
        Dimension("learning_rate", 1e-3, 0.5, "log"),
        Dimension("momentum", 0.0, 0.9),
    ),
    bits_key="neuron_mask",
    bits_count_key="max_neurons",
)
"""impso-nftsm: the gains, the RBF learning rate and momentum, then one bit per candidate
neuron (``[tune] max_neurons`` of them)."""


@dataclass(frozen=True)
class ImpsoNFTSMParams:
    """Gains, RBF estimator and (optionally) its neuron mask for ``impso-nftsm``."""

    gains: NFTSMParams = IMPSO_TABLE2
    rbf: RBFParams = field(
        default_factory=lambda: RBFParams(learning_rate=0.05, momentum=0.35, neurons=13)
    )
    neuron_mask: tuple[bool, ...] | None = None

    @staticmethod
    def keys() -> dict[str, object]:
        """The keys a ``[controllers.impso-nftsm]`` table may set, with their types."""
        return {
            **field_types(NFTSMParams),
            **field_types(RBFParams),
            "neuron_mask": tuple[bool, ...],
        }

    @classmethod
    def from_flat(cls, values: dict) -> ImpsoNFTSMParams:
        """Parameters from a flat key table over the defaults (Table 2)."""
        base = cls()
        gains = {k: v for k, v in values.items() if k in field_types(NFTSMParams)}
        rbf = {k: v for k, v in values.items() if k in field_types(RBFParams)}
        mask = values.get("neuron_mask", base.neuron_mask)
        if mask is not None:
            max_neurons = rbf.get("max_neurons", base.rbf.max_neurons)
            if len(mask) != max_neurons:
                raise RangeError(
                    "neuron_mask", f"has {len(mask)} entries, max_neurons is {max_neurons}"
                )
            if not any(mask):
                raise RangeError(
                    "neuron_mask", "switches every neuron off; at least one must be on"
                )
            rbf["neurons"] = int(sum(mask))
            mask = tuple(bool(b) for b in mask)
        rbf_params = dataclasses.replace(base.rbf, **rbf)
        return cls(dataclasses.replace(base.gains, **gains), rbf_params, mask)

    def to_flat(self) -> dict:
        """The flat key table (inverse of from_flat)."""
        flat = {**dataclasses.asdict(self.gains), **dataclasses.asdict(self.rbf)}
        if self.neuron_mask is not None:
            flat["neuron_mask"] = list(self.neuron_mask)
        return flat


def sig(e, power):
    """sig^p(e) = sign(e) |e|^p, elementwise."""
    return np.sign(e) * np.abs(e) ** power


def saturate(value, bound):
    """sat(value) at +-bound (Eq. 25)."""
    return np.clip(value, -bound, bound)


def stack_gains(gains: Sequence[NFTSMParams], batch: int | None = None) -> dict[str, np.ndarray]:
    """One (B,) array per gain (a single set broadcasts to ``batch``)."""
    return per_loop_arrays(list(gains), batch or len(gains), "nftsm")


def sliding_surface(e_x, e_v, g: dict[str, np.ndarray]):
    """s = e_v + a1 sig^g1(e_x) + a2 sig^g2(e_x) (Eq. 19)."""
    return e_v + g["alpha1"] * sig(e_x, g["gamma1"]) + g["alpha2"] * sig(e_x, g["gamma2"])


KERNEL_GAINS = ("K1", "K2", "alpha1", "alpha2", "gamma1", "gamma2", "varpi", "boundary_layer_mps")
"""The gains in the order ``kernel.nftsm_law`` reads them."""


def nftsm_command(e_x, e_v, a_ref, f_hat, eta: float, g: dict[str, np.ndarray]):
    """u of Eq. 26 with the saturated singular term; returns (u, s).

    ``kernel.nftsm_command`` computes the same numbers, bit for bit, inside the compiled NFTSM
    step.
    """
    abs_ex = np.maximum(np.abs(e_x), EX_FLOOR_M)
    s = sliding_surface(e_x, e_v, g)
    theta_s = a_ref + g["alpha1"] * g["gamma1"] * abs_ex ** (g["gamma1"] - 1.0) * e_v
    theta_z = g["alpha2"] * g["gamma2"] * abs_ex ** (g["gamma2"] - 1.0) * e_v
    layer = g["boundary_layer_mps"]
    switching = np.where(
        layer > 0, np.clip(s / np.where(layer > 0, layer, 1.0), -1.0, 1.0), np.sign(s)
    )
    u = (theta_s + saturate(theta_z, g["varpi"])) / eta + f_hat + g["K1"] * s + g["K2"] * switching
    return u, s


NO_NETWORK = ((np.empty((0, 0)),) * 4, (np.empty((0, 0)),) * 3, (np.empty(0),) * 4)
"""``kernel.nftsm_step``'s RBF arrays for ``nftsm``, which has no network."""
NO_REFERENCE = (np.nan, np.nan, np.nan)
"""``kernel.nftsm_step``'s reference ahead when the controller does not compensate."""


def nominal_resistance(v_mps):
    """Nominal Davis resistance of Table 1, N/kN."""
    return davis_resistance(v_mps, *NOMINAL_DAVIS)


class NFTSMController:
    """Batch NFTSM controller; with ``estimator`` it is ``impso-nftsm``, without it ``nftsm``.

    Parameters
    ----------
    gains : sequence of NFTSMParams, one per loop (length 1 broadcasts).
    estimator : ImpsoNFTSMParams sequence or None
        RBF settings per loop; None uses the nominal Davis resistance.
    compensation : bool
        Predict the state over tau_sc + tau_ca_hat (model.md §5) before computing u.
    compiled : bool
        Run a step as one call of ``kernel.nftsm_step``; False runs the NumPy reference
        (``reference_step``, the same numbers bit for bit).
    """

    def __init__(
        self,
        gains: Sequence[NFTSMParams],
        estimator: Sequence[ImpsoNFTSMParams] | None = None,
        compensation: bool = False,
        compiled: bool = True,
    ):
        self.name = "impso-nftsm" if estimator is not None else "nftsm"
        self.gains = list(gains)
        self.estimator_params = None if estimator is None else list(estimator)
        self.compensation = compensation
        self.compiled = compiled
        self.reset(len(self.gains))

    def reset(self, batch: int) -> None:
        """Clear the state of ``batch`` loops (a single parameter set broadcasts)."""
        self.g = stack_gains(self.gains, batch)
        self.kernel_gains = tuple(self.g[key] for key in KERNEL_GAINS)
        self.batch = batch
        self.rbf = (
            None
            if self.estimator_params is None
            else estimator_network(self.estimator_params, batch)
        )
        self.f_hat = np.full(batch, np.nan)
        self.s = np.full(batch, np.nan)
        self.started = False

    def resistance(self, v_mps):
        """The resistance the law compensates: RBF estimate or nominal Davis (N/kN)."""
        if self.rbf is None:
            return nominal_resistance(v_mps)
        return self.rbf.predict(v_mps, compiled=False)

    def learn(self, obs: Observation) -> None:
        """One online RBF update toward y = u_a - dv / (eta dt) (model.md §6)."""
        if not self.learns(obs):
            return
        target = obs.u_held_nkn - (obs.v_mps - obs.prev_v_mps) / (obs.eta * obs.sample_dt_s)
        self.rbf.update(0.5 * (obs.v_mps + obs.prev_v_mps), target, compiled=False)

    def learns(self, obs: Observation) -> bool:
        """Whether this step trains the RBF network: it has one, and a previous sample."""
        return self.rbf is not None and self.started and obs.sample_dt_s > 0

    def step(self, obs: Observation) -> np.ndarray:
        """u (N/kN) for every loop of the group, Eq. 26."""
        if not self.compiled:
            return self.reference_step(obs)
        limit = obs.actuator_limit
        u, self.f_hat, self.s = kernel.nftsm_step(
            (obs.x_m, obs.v_mps, obs.prev_v_mps, obs.u_held_nkn),
            (
                obs.eta,
                obs.sample_dt_s,
                obs.tau_sc_s + obs.tau_ca_pred_s,
                self.learns(obs),
                self.compensation,
            ),
            (obs.x_ref_m, obs.v_ref_mps, obs.a_ref_mps2),
            reference_ahead(obs) if self.compensation else NO_REFERENCE,
            (obs.pending_at_s, obs.pending_u_nkn),
            NO_ACTUATOR if limit is None else limit.settings,
            self.kernel_gains,
            self.kernel_estimator(),
        )
        self.started = True
        return u

    def kernel_estimator(self) -> tuple:
        """The ``estimator`` argument of ``kernel.nftsm_step``."""
        rbf = self.rbf
        arrays = NO_NETWORK if rbf is None else (rbf.state, rbf.momentum_state, rbf.rates)
        return (
            *arrays,
            rbf is not None,
            Z_PER_MPS,
            WIDTH_FLOOR,
            NOMINAL_DAVIS,
            LOOPS,
        )

    def reference_step(self, obs: Observation) -> np.ndarray:
        """``step`` with numpy (Eqs. 19-26, model.md §5, §6)."""
        self.learn(obs)
        self.started = True
        if self.compensation:
            x, v = predict_state(obs, self.resistance(obs.v_mps))
            x_ref, v_ref, a_ref = reference_ahead(obs)
        else:
            x, v = obs.x_m, obs.v_mps
            x_ref, v_ref, a_ref = obs.x_ref_m, obs.v_ref_mps, obs.a_ref_mps2
        self.f_hat = self.resistance(v)
        u, self.s = nftsm_command(x_ref - x, v_ref - v, a_ref, self.f_hat, obs.eta, self.g)
        return u

    def resistance_estimate(self) -> np.ndarray:
        """f_hat used by the last step, N/kN."""
        return self.f_hat

    def signals(self) -> dict[str, np.ndarray]:
        """The sliding surface s (Eq. 19) of the last step."""
        return {"s": self.s}


def estimator_network(params: Sequence[ImpsoNFTSMParams], batch: int) -> RBFNetwork:
    """The batch of RBF networks of impso-nftsm loops (per-loop masks, beta, delta)."""
    params = list(params) * batch if len(params) == 1 else list(params)
    masks = None
    if any(p.neuron_mask is not None for p in params):
        masks = [
            p.neuron_mask or [k < p.rbf.neurons for k in range(p.rbf.max_neurons)] for p in params
        ]
    return RBFNetwork.from_params([p.rbf for p in params], batch, masks)
