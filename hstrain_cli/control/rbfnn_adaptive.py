"""The `rbfnn` baseline: backstepping adaptive neural control, one degree of freedom (model.md §9).

Our reconstruction of ref. [5] (He, Chen & Yin, IEEE Trans. Cybern. 2016) from the Kong & Zhang
paper's description and model.md §9, not from the original paper's text; see docs/baselines.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hstrain_cli.control import kernel
from hstrain_cli.control.base import Observation, Stopwatch, per_loop_arrays
from hstrain_cli.control.space import Dimension, SearchSpace
from hstrain_cli.numpy_loops import LOOPS
from hstrain_cli.params import check_ranges, ranged
from hstrain_cli.units import KMH_PER_MPS, V_MAX_KMH

__all__ = ["RBFNN_SPACE", "RBFNNAdaptiveController", "RBFNNAdaptiveParams", "node_centres"]

_BARRIER_RATIO_MAX = 0.999
"""|z1| / k_b_m is held below this once the barrier is reached, so the barrier gain stays finite."""


@dataclass(frozen=True)
class RBFNNAdaptiveParams:
    """Gains of one `rbfnn` loop (model.md §8, 9); the first five are the paper's printed values.

    Attributes
    ----------
    c1 : float
        Virtual-control gain in alpha = v_d - c1 z1, 1/s.
    beta : float
        Feedback gain K on z2 (the term -K z2 / eta), 1/s.
    gamma : float
        sigma-modification leakage in the weight law, (m/s)/(N/kN); must be > 0.
    G : float
        Adaptation gain Gamma of the weight law, (N/kN)/m. With `gamma` it sets the leakage rate
        G * gamma (1/s) and the quasi-steady weight -S z2 / gamma.
    eps_f : float
        Gaussian width of the nodes of S(Z) in normalised input units (dimensionless).
    nodes_per_axis : int
        Centres per input axis; the network has nodes_per_axis**3 nodes on a grid of cell centres
        (equal for every loop of a batch). 1 by default: node spacing no finer than the width
        eps_f, which already exceeds the normalised input span (docs/baselines.md).
    speed_scale_mps : float
        Scale dividing v and alpha in Z, m/s (V_max = 350 km/h: both map to [0, 1]).
    accel_scale_mps2 : float
        Scale dividing alpha_dot in Z, m/s^2 (maps the usual +-1 m/s^2 to [-1, 1]).
    k_b_m : float
        Barrier bound on |z1|, m; inf (default) switches the barrier term off.
    alpha_dot_feedforward : bool
        Add the model-based feedforward alpha_dot / eta (True, default) or leave it to the
        network as model.md §9 writes the law (False).
    """

    c1: float = ranged(0.2, gt=0)
    beta: float = ranged(3.0, gt=0)
    gamma: float = ranged(0.005, gt=0)
    G: float = ranged(50000.0, gt=0)
    eps_f: float = ranged(2.0, gt=0)
    nodes_per_axis: int = ranged(1, ge=1)
    speed_scale_mps: float = ranged(V_MAX_KMH / KMH_PER_MPS, gt=0)
    accel_scale_mps2: float = ranged(1.0, gt=0)
    k_b_m: float = ranged(math.inf, gt=0)
    alpha_dot_feedforward: bool = True

    def __post_init__(self) -> None:
        check_ranges(self)


RBFNN_SPACE = SearchSpace(
    (
        Dimension("c1", 0.01, 10.0, "log"),
        Dimension("beta", 0.01, 100.0, "log"),
        Dimension("gamma", 1e-4, 1.0, "log"),
        Dimension("G", 10.0, 1e7, "log"),
        Dimension("eps_f", 0.1, 10.0, "log"),
    )
)
"""Default search space of `rbfnn` (model.md §7): gains on a log scale over decades around the
printed values. ``nodes_per_axis`` stays the scenario's: a batch shares one node grid."""


def node_centres(nodes_per_axis: int) -> np.ndarray:
    """Centres of S(Z): a grid of cell centres over the normalised input box.

    Parameters
    ----------
    nodes_per_axis : int
        Centres per axis, n.

    Returns
    -------
    ndarray (n**3, 3)
        Rows (v / v_s, alpha / v_s, alpha_dot / a_s); the first two axes cover [0, 1], the third
        [-1, 1].
    """
    cells = (np.arange(nodes_per_axis) + 0.5) / nodes_per_axis
    v_axis, alpha_axis, alpha_dot_axis = np.meshgrid(cells, cells, 2.0 * cells - 1.0, indexing="ij")
    return np.stack([v_axis.ravel(), alpha_axis.ravel(), alpha_dot_axis.ravel()], axis=1)


class RBFNNAdaptiveController:
    """Adaptive neural backstepping control of B loops (model.md §9, ref. [5] in 1 DOF).

    Parameters
    ----------
    params : sequence of RBFNNAdaptiveParams
        One per loop, or one for every loop. All must share `nodes_per_axis`.
    compiled : bool
        Run a step in one call of ``kernel.rbfnn_step`` (True, default), or with the NumPy
        reference below (False); the numbers are the same, bit for bit.

    Notes
    -----
    With z1 = x - x_d, alpha = v_d - c1 z1, z2 = v - alpha and
    alpha_dot = a_d - c1 (v - v_d), the command (N/kN) is

        u = alpha_dot / eta + W^T S(Z) - K z2 / eta - b(z1) z1 / eta,

    b(z1) = k_b_m^2 / (k_b_m^2 - z1^2) (1 without a barrier), the z1 term carrying an implicit unit
    gain of 1/s^2. Z = (v / v_s, alpha / v_s, alpha_dot / a_s) and
    S_i(Z) = exp(-|Z - mu_i|^2 / eps_f^2). The weights follow
    W_dot = -G (S(Z) z2 + gamma W), integrated exactly over the time dt since the previous call
    with S(Z) z2 of the newest sample held:
    W <- e^(-G gamma dt) W - (1 - e^(-G gamma dt)) S(Z) z2 / gamma.
    """

    name = "rbfnn"

    def __init__(self, params: Sequence[RBFNNAdaptiveParams], compiled: bool = True) -> None:
        if not params:
            raise ValueError("rbfnn: at least one parameter set is needed")
        nodes = {p.nodes_per_axis for p in params}
        if len(nodes) != 1:
            raise ValueError(f"rbfnn: a batch needs one nodes_per_axis for every loop, got {nodes}")
        self._params = tuple(params)
        self.compiled = compiled
        self._centres = node_centres(nodes.pop())
        self.reset(len(self._params))

    def reset(self, batch: int) -> None:
        """Zero the weights of `batch` loops and forget the previous call time."""
        self._p = per_loop_arrays(self._params, batch, "rbfnn", ("nodes_per_axis",))
        self._gains = np.stack([self._p[name] for name in kernel.RBFNN_GAINS])
        self._weights = np.zeros((batch, self._centres.shape[0]))
        self._network_output = np.zeros(batch)
        self._clock = Stopwatch()

    def step(self, obs: Observation) -> np.ndarray:
        """Return u (N/kN, shape (B,)) for the sampled state and the reference at obs.t_s."""
        if self.compiled:
            return self._step_compiled(obs)
        p = self._p
        z1 = obs.x_m - obs.x_ref_m
        alpha = obs.v_ref_mps - p["c1"] * z1
        z2 = obs.v_mps - alpha
        alpha_dot = obs.a_ref_mps2 - p["c1"] * (obs.v_mps - obs.v_ref_mps)
        basis = self._basis(obs.v_mps, alpha, alpha_dot)
        self._adapt(basis * z2[:, None], self._clock.elapsed(obs.t_s))
        self._network_output = np.sum(self._weights * basis, axis=1)
        feedback = p["beta"] * z2 + self._barrier_gain(z1) * z1
        return (p["alpha_dot_feedforward"] * alpha_dot - feedback) / obs.eta + self._network_output

    def _step_compiled(self, obs: Observation) -> np.ndarray:
        """step in one call of ``kernel.rbfnn_step``: the same operations, bit for bit."""
        u, self._network_output = kernel.rbfnn_step(
            obs.x_ref_m,
            obs.x_m,
            obs.v_ref_mps,
            obs.v_mps,
            obs.a_ref_mps2,
            obs.eta,
            self._clock.elapsed(obs.t_s),
            _BARRIER_RATIO_MAX,
            self._gains,
            self._centres,
            self._weights,
            LOOPS,
        )
        return u

    def signals(self) -> dict[str, np.ndarray]:
        """No extra signals."""
        return {}

    def resistance_estimate(self) -> np.ndarray:
        """W^T S(Z) of the last step, N/kN (B,), where it stands in for the resistance alone.

        NaN for loops without the alpha_dot feedforward, whose network stands in for
        f + alpha_dot / eta instead.
        """
        return np.where(self._p["alpha_dot_feedforward"] > 0.0, self._network_output, np.nan)

    def _basis(self, v_mps: np.ndarray, alpha: np.ndarray, alpha_dot: np.ndarray) -> np.ndarray:
        """S(Z), shape (B, N), for the normalised input Z of every loop."""
        p = self._p
        speeds = np.stack([v_mps, alpha], axis=1) / p["speed_scale_mps"][:, None]
        z = np.column_stack([speeds, alpha_dot / p["accel_scale_mps2"]])
        distance2 = np.sum((z[:, None, :] - self._centres[None, :, :]) ** 2, axis=2)
        return np.exp(-distance2 / p["eps_f"][:, None] ** 2)

    def _adapt(self, forcing: np.ndarray, dt_s: float) -> None:
        """Advance W over dt_s under W_dot = -G (forcing + gamma W), forcing (B, N) held."""
        p = self._p
        rate = p["G"] * p["gamma"] * dt_s
        decay = np.exp(-rate)[:, None]
        settled = -np.expm1(-rate)[:, None]
        self._weights = decay * self._weights - settled * forcing / p["gamma"][:, None]

    def _barrier_gain(self, z1: np.ndarray) -> np.ndarray:
        """k_b_m^2 / (k_b_m^2 - z1^2), dimensionless (B,); 1 for k_b_m = inf."""
        ratio = np.minimum(np.abs(z1) / self._p["k_b_m"], _BARRIER_RATIO_MAX)
        return 1.0 / (1.0 - ratio**2)
