"""Online RBF network estimating the basic running resistance f0 (model.md §6, paper section 4.1).

A batch of B Gaussian RBF networks of one input, z = V / V_max, each with up to K candidate
neurons switched on or off by a boolean mask (the structure IMPSO tunes, model.md §7), trained
online
by gradient descent with momentum (Eq. 5). `table3` reproduces the experiment of the paper's
Table 3 (approximation error and training time against the number of neurons).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from hstrain_cli.estimation import kernel
from hstrain_cli.numpy_loops import LOOPS
from hstrain_cli.params import RangeError, check_ranges, ranged
from hstrain_cli.plant.resistance import davis_resistance
from hstrain_cli.plant.train import NOMINAL_DAVIS, TrainSpec
from hstrain_cli.units import KMH_PER_MPS, V_MAX_KMH

__all__ = [
    "CENTRE_MARGIN",
    "NOMINAL_DAVIS",
    "OUTPUT_SCALE_NKN",
    "TABLE2_DAVIS_RANGES",
    "WIDTH_FLOOR",
    "Z_PER_MPS",
    "RBFNetwork",
    "RBFParams",
    "first_neurons_mask",
    "table3",
]

TABLE2_DAVIS_RANGES = (TrainSpec.davis_a, TrainSpec.davis_b, TrainSpec.davis_c)
"""Ranges of the Davis coefficients a, b, c (Table 2, as read in model.md §2)."""

CENTRE_MARGIN = 0.1
"""Active centres start evenly spaced over [-margin, 1 + margin] in z (docs/estimation.md)."""

WIDTH_FLOOR = 0.1
"""Lower bound of every width b_k, as a share of the row's initial centre spacing."""

OUTPUT_SCALE_NKN = 10.0
"""Output scale Y (N/kN) of the coordinates in which centres and widths descend (Eq. 5)."""

Z_PER_MPS = KMH_PER_MPS / V_MAX_KMH
"""Network input z per m/s of speed: z = V / V_max with V in km/h (model.md §6)."""

_PRETRAIN_POINTS = 101
_PRETRAIN_RIDGE = 1e-6


@dataclass(frozen=True)
class RBFParams:
    """Parameters of the RBF resistance estimator (model.md §6; Table 2 defaults).

    Parameters
    ----------
    neurons : int
        Active neurons K when no mask is given (the first `neurons` of `max_neurons`).
    learning_rate : float
        Learning rate beta of Eq. 5 (tuned by IMPSO, model.md §7).
    momentum : float
        Momentum factor delta of Eq. 5, in [0, 1) (tuned by IMPSO).
    max_neurons : int
        Candidate neurons; IMPSO switches each on or off with one bit (model.md §7).
    width : float
        Initial Gaussian width b_k as a multiple of the spacing of the active centres.
    pretrain : bool
        Fit the output weights to the nominal Davis curve (Table 1) before the run starts.
    """

    neurons: int = ranged(13, ge=1)
    learning_rate: float = ranged(0.05, gt=0)
    momentum: float = ranged(0.35, ge=0, lt=1)
    max_neurons: int = ranged(20, ge=1)
    width: float = ranged(1.0, gt=0)
    pretrain: bool = True

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.neurons > self.max_neurons:
            raise RangeError(
                "neurons", f"must be in [1, max_neurons = {self.max_neurons}], got {self.neurons}"
            )


def first_neurons_mask(batch: int, max_neurons: int, neurons: int) -> np.ndarray:
    """Mask (batch, max_neurons) with the first `neurons` candidates of every row active."""
    return np.broadcast_to(np.arange(max_neurons) < neurons, (batch, max_neurons)).copy()


def _per_row(value: float | ArrayLike, batch: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float), (batch,)).copy()


def _row_values(values: ArrayLike, batch: int) -> np.ndarray:
    """`values` as floats of shape (batch,), broadcast only if they are not already."""
    values = np.asarray(values, dtype=float)
    return values if values.shape == (batch,) else np.broadcast_to(values, (batch,))


def _inputs(v_mps: np.ndarray) -> np.ndarray:
    """z = V / V_max with V in km/h (model.md §6); any shape."""
    return np.asarray(v_mps, dtype=float) * Z_PER_MPS


def _gaussians(
    z: np.ndarray, centres: np.ndarray, widths: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised distance u = (z - c) / b and phi = exp(-u^2 / 2) (model.md §6), broadcast."""
    u = (z - centres) / widths
    return u, np.exp(-0.5 * u * u)


def _initial_centres(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Evenly spaced centres of each row's active neurons and their spacing.

    Returns
    -------
    centres : ndarray (B, K)
        Active neuron j of n sits at -m + j (1 + 2m) / (n - 1) (m = CENTRE_MARGIN), a single
        one at 0.5; an inactive neuron shares the position of the active one before it.
    spacing : ndarray (B,)
        (1 + 2m) / (n - 1), or 1 + 2m when n = 1.
    """
    active = mask.sum(axis=1)
    if np.any(active < 1):
        raise ValueError("every network needs at least one active neuron (model.md §7)")
    span = 1.0 + 2.0 * CENTRE_MARGIN
    spacing = span / np.maximum(active - 1, 1)
    rank = np.maximum(np.cumsum(mask, axis=1) - 1, 0)
    centres = np.where((active == 1)[:, None], 0.5, -CENTRE_MARGIN + rank * spacing[:, None])
    return centres, spacing


class RBFNetwork:
    """A batch of B online RBF networks estimating f0 (N/kN) from the speed (model.md §6).

    Network r computes y_hat_r = sum_k m_rk w_rk phi_rk with
    phi_rk = exp(-(z - c_rk)^2 / (2 b_rk^2)), z = V / V_max (section 4.1, model.md §6)
    and m_rk its neuron mask. Rows differ in mask, learning rate and momentum.

    Parameters
    ----------
    batch : int
        Number of networks B.
    max_neurons : int
        Candidate neurons K per network.
    learning_rate, momentum : float or array_like (B,)
        beta and delta of Eq. 5.
    mask : array_like of bool (B, K), optional
        Active neurons; default: the first `neurons` of every row.
    neurons : int
        Active neurons per row when `mask` is None.
    width : float or array_like (B,)
        Initial width b_k as a multiple of the row's centre spacing.

    Attributes
    ----------
    mask : ndarray of bool (B, K)
    weights : ndarray (B, K)
        Output weights w_k, N/kN; zero until trained or pretrained.
    centres, widths : ndarray (B, K)
        Gaussian centres c_k and widths b_k, in units of z.
    spacing : ndarray (B,)
        Initial spacing of each row's active centres, in z.
    learning_rate, momentum : ndarray (B,)

    Notes
    -----
    Eq. 5 descends E = (y - y_hat)^2 / 2 with the weights as printed and with the centres and
    widths in the coordinates c / spacing, b / spacing, the loss in units of OUTPUT_SCALE_NKN;
    in physical units their learning rate is beta (spacing / OUTPUT_SCALE_NKN)^2. This makes
    the curvature of all three groups of order one, so that one beta suits them all
    (docs/estimation.md).
    """

    def __init__(
        self,
        batch: int,
        max_neurons: int = 20,
        *,
        learning_rate: float | ArrayLike = 0.05,
        momentum: float | ArrayLike = 0.35,
        mask: ArrayLike | None = None,
        neurons: int = 13,
        width: float | ArrayLike = 1.0,
    ) -> None:
        if mask is None:
            mask = first_neurons_mask(batch, max_neurons, neurons)
        self.mask = np.array(mask, dtype=bool)
        if self.mask.shape != (batch, max_neurons):
            raise ValueError(f"mask must have shape ({batch}, {max_neurons})")
        self.learning_rate = _per_row(learning_rate, batch)
        self.momentum = _per_row(momentum, batch)
        self.centres, self.spacing = _initial_centres(self.mask)
        self.widths = np.broadcast_to(
            _per_row(width, batch)[:, None] * self.spacing[:, None], self.mask.shape
        ).copy()
        self.weights = np.zeros(self.mask.shape)
        self._mask_f = self.mask.astype(float)
        self._shape_step_scale = (self.spacing / OUTPUT_SCALE_NKN) ** 2
        self._clear_momentum()

    @classmethod
    def from_params(
        cls,
        params: RBFParams | Sequence[RBFParams],
        batch: int = 1,
        mask: ArrayLike | None = None,
    ) -> RBFNetwork:
        """B networks, one parameter set each (a single set serves all B), pretrained on the
        nominal Davis curve if `pretrain`.

        A given `mask` (B, max_neurons) overrides each set's `neurons`. Every set must share
        `max_neurons` and `pretrain`.
        """
        rows = [params] * batch if isinstance(params, RBFParams) else list(params)
        if len(rows) == 1:
            rows = rows * batch
        if len(rows) != batch:
            raise ValueError(f"{len(rows)} RBF parameter sets for a batch of {batch}")
        first = rows[0]
        if any(p.max_neurons != first.max_neurons or p.pretrain != first.pretrain for p in rows):
            raise ValueError("every network of a batch needs the same max_neurons and pretrain")
        if mask is None:
            mask = [[k < p.neurons for k in range(first.max_neurons)] for p in rows]
        network = cls(
            batch,
            first.max_neurons,
            learning_rate=np.array([p.learning_rate for p in rows]),
            momentum=np.array([p.momentum for p in rows]),
            mask=mask,
            width=np.array([p.width for p in rows]),
        )
        if first.pretrain:
            network.pretrain_davis(*NOMINAL_DAVIS)
        return network

    @property
    def batch(self) -> int:
        """Number of networks B."""
        return self.mask.shape[0]

    @property
    def state(self) -> tuple[np.ndarray, ...]:
        """(mask as floats, w, c, b), each (B, K), as the kernels read them."""
        return self._mask_f, self.weights, self.centres, self.widths

    @property
    def momentum_state(self) -> tuple[np.ndarray, ...]:
        """The last steps of w, c and b (Eq. 5's momentum memory), each (B, K)."""
        return self._step_w, self._step_c, self._step_b

    @property
    def rates(self) -> tuple[np.ndarray, ...]:
        """(beta, delta, the shape-step scale, the initial spacing), each (B,)."""
        return self.learning_rate, self.momentum, self._shape_step_scale, self.spacing

    def _clear_momentum(self) -> None:
        self._step_w = np.zeros(self.mask.shape)
        self._step_c = np.zeros(self.mask.shape)
        self._step_b = np.zeros(self.mask.shape)

    def predict(self, v_mps: np.ndarray, *, compiled: bool = True) -> np.ndarray:
        """Resistance estimate y_hat (N/kN), shape (B,), of network r at speed v_mps[r] (m/s).

        y_hat_r = sum_k m_rk w_rk phi_rk (model.md §6). ``compiled = False`` runs the NumPy
        reference; the numba kernels give the same bits (estimation/kernel.py).
        """
        if not compiled:
            return self._predict_reference(v_mps)
        return kernel.predict(_row_values(v_mps, self.batch), Z_PER_MPS, self.state, LOOPS)

    def _predict_reference(self, v_mps: np.ndarray) -> np.ndarray:
        """`predict` with numpy (model.md §6)."""
        _, phi = _gaussians(_inputs(v_mps)[:, None], self.centres, self.widths)
        return (self._mask_f * self.weights * phi).sum(axis=1)

    def design(self, v_mps: np.ndarray) -> np.ndarray:
        """Masked activations m_k phi_k (B, N, K) of every network on a speed grid v_mps (N,)."""
        z = _inputs(v_mps)[None, :, None]
        _, phi = _gaussians(z, self.centres[:, None, :], self.widths[:, None, :])
        return phi * self._mask_f[:, None, :]

    def predict_grid(self, v_mps: np.ndarray) -> np.ndarray:
        """Resistance estimate (N/kN), shape (B, N), of every network on a speed grid (N,)."""
        return np.einsum("bnk,bk->bn", self.design(v_mps), self.weights)

    def update(
        self,
        v_mps: np.ndarray,
        target_nkn: np.ndarray,
        valid: np.ndarray | None = None,
        *,
        compiled: bool = True,
    ) -> None:
        """One step of gradient descent with momentum on w, c, b (Eq. 5, model.md §6).

        Parameters
        ----------
        v_mps : ndarray (B,)
            Speed of each loop, m/s.
        target_nkn : ndarray (B,)
            Training target y, N/kN (model.md §6: the resistance inferred from two samples).
        valid : ndarray of bool (B,), optional
            Rows to train; the others (no usable target) keep their whole state.

        Notes
        -----
        theta(t+1) = theta(t) - beta dE/dtheta + delta (theta(t) - theta(t-1)) (Eq. 5) with
        E = (y - y_hat)^2 / 2; the step of c and b is scaled as the class Notes say, and b is
        floored at WIDTH_FLOOR times the spacing. Inactive neurons have zero gradient.
        ``compiled = False`` runs the NumPy reference; the numba kernels give the same bits
        (estimation/kernel.py).
        """
        if not compiled:
            self._update_reference(v_mps, target_nkn, valid)
            return
        every = valid is None
        kernel.update(
            _row_values(v_mps, self.batch),
            _row_values(target_nkn, self.batch),
            self.state,
            self.momentum_state,
            self.rates,
            kernel.ALL_ROWS if every else np.flatnonzero(valid),
            every,
            Z_PER_MPS,
            WIDTH_FLOOR,
            LOOPS,
        )

    def _update_reference(
        self, v_mps: np.ndarray, target_nkn: np.ndarray, valid: np.ndarray | None
    ) -> None:
        """`update` with numpy (Eq. 5, model.md §6)."""
        rows = slice(None) if valid is None else np.flatnonzero(valid)
        w, c, b = self.weights[rows], self.centres[rows], self.widths[rows]
        u, phi = _gaussians(_inputs(v_mps[rows])[:, None], c, b)
        phi *= self._mask_f[rows]
        error = np.asarray(target_nkn, dtype=float)[rows] - (w * phi).sum(axis=1)
        descent_w = error[:, None] * phi
        descent_c = descent_w * w * u / b
        beta = self.learning_rate[rows, None]
        beta_cb = beta * self._shape_step_scale[rows, None]
        delta = self.momentum[rows, None]
        step_w = beta * descent_w + delta * self._step_w[rows]
        step_c = beta_cb * descent_c + delta * self._step_c[rows]
        new_b = np.maximum(
            b + beta_cb * descent_c * u + delta * self._step_b[rows],
            WIDTH_FLOOR * self.spacing[rows, None],
        )
        step_b = new_b - b  # before the write below: b may be a view of self.widths
        self.weights[rows] = w + step_w
        self.centres[rows] = c + step_c
        self.widths[rows] = new_b
        self._step_w[rows] = step_w
        self._step_c[rows] = step_c
        self._step_b[rows] = step_b

    def pretrain_davis(
        self,
        a: float = NOMINAL_DAVIS[0],
        b: float = NOMINAL_DAVIS[1],
        c: float = NOMINAL_DAVIS[2],
        *,
        v_max_kmh: float = V_MAX_KMH,
    ) -> None:
        """Set the weights to the ridge least-squares fit of a Davis curve (model.md §6, offline).

        Parameters
        ----------
        a, b, c : float
            Davis coefficients, N/kN, N/kN per km/h, N/kN per (km/h)^2 (default Table 1).
        v_max_kmh : float
            Top of the fitted speed range [0, v_max_kmh], km/h.

        Notes
        -----
        Centres and widths keep their initial values; the weights solve
        (Phi^T Phi + lambda N I) w = Phi^T f0 on N = 101 evenly spaced speeds, lambda = 1e-6,
        for every row at once (inactive neurons get zero weight). Deterministic; the momentum
        memory is cleared.
        """
        v_kmh = np.linspace(0.0, v_max_kmh, _PRETRAIN_POINTS)
        phi = self.design(v_kmh / KMH_PER_MPS)
        gram = np.einsum("bnk,bnl->bkl", phi, phi)
        gram += _PRETRAIN_RIDGE * _PRETRAIN_POINTS * np.eye(self.mask.shape[1])
        rhs = np.einsum("bnk,n->bk", phi, davis_resistance(v_kmh / KMH_PER_MPS, a, b, c))
        self.weights = np.linalg.solve(gram, rhs[..., None])[..., 0]
        self._clear_momentum()

    def select(self, rows: ArrayLike) -> RBFNetwork:
        """A new network holding copies of the given rows (index array or boolean mask)."""
        rows = np.asarray(rows)
        picked = copy.copy(self)
        for name, value in vars(self).items():
            if isinstance(value, np.ndarray):
                setattr(picked, name, value[rows].copy())
        return picked


def _mean_update_time_s(network: RBFNetwork, v_mps: np.ndarray, target_nkn: np.ndarray) -> float:
    """Train `network` (B = 1) on the samples in order; mean wall time of one update, s.

    A throwaway copy takes one update first, so that no compilation or cache load of the
    kernels is timed.
    """
    copy.deepcopy(network).update(v_mps[:1], target_nkn[:1])
    samples = list(zip(v_mps[:, None], target_nkn[:, None], strict=True))
    start = time.perf_counter()
    for v_row, target_row in samples:
        network.update(v_row, target_row)
    return (time.perf_counter() - start) / len(samples)


def table3(
    neurons: tuple[int, ...] = (3, 6, 9, 12, 13, 14, 17),
    *,
    rng: np.random.Generator,
    params: RBFParams = RBFParams(),
    updates: int = 20000,
    noise_nkn: float = 0.1,
    test_points: int = 101,
) -> pd.DataFrame:
    """Approximation error and training time against the number of neurons (Table 3).

    One set of Davis coefficients is drawn uniformly from the Table 2 ranges and `updates`
    speeds uniformly from 0-350 km/h. One network per size (B = 1, centres and widths as the
    controller initialises them, zero weights, no pretraining) takes one `RBFNetwork.update`
    per sample, the target being the Davis resistance at that speed plus Gaussian noise.
    Every size sees the same samples (common random numbers).

    Parameters
    ----------
    neurons : tuple of int
        Network sizes K.
    rng : numpy.random.Generator
        Draws the Davis coefficients, the speeds and the target noise.
    params : RBFParams
        Learning rate, momentum and width (`neurons` and `pretrain` are not used).
    updates : int
        Training samples, one update each.
    noise_nkn : float
        Standard deviation of the target noise, N/kN.
    test_points : int
        Speeds, evenly spaced over 0-350 km/h, of the error grid.

    Returns
    -------
    pandas.DataFrame
        Columns `neurons`, `approximation_error` (RMS of y_hat - f0 on the test grid after
        training, noise-free f0, N/kN) and `train_time_s` (mean wall time of one update, s);
        `attrs` holds the drawn coefficients, the number of updates and these definitions.

    Notes
    -----
    Speeds are drawn at random rather than along a run 0 -> 350 -> 0 km/h: a monotone sweep
    is not persistently exciting, and the online fit then holds only near the current speed
    (docs/estimation.md).
    """
    davis = tuple(float(rng.uniform(lo, hi)) for lo, hi in TABLE2_DAVIS_RANGES)
    v_mps = rng.uniform(0.0, V_MAX_KMH / KMH_PER_MPS, updates)
    targets = davis_resistance(v_mps, *davis) + noise_nkn * rng.standard_normal(updates)
    v_test_kmh = np.linspace(0.0, V_MAX_KMH, test_points)
    f0_test = davis_resistance(v_test_kmh / KMH_PER_MPS, *davis)
    rows = []
    for size in neurons:
        network = RBFNetwork(
            1,
            max(params.max_neurons, size),
            learning_rate=params.learning_rate,
            momentum=params.momentum,
            neurons=size,
            width=params.width,
        )
        train_time_s = _mean_update_time_s(network, v_mps, targets)
        error = network.predict_grid(v_test_kmh / KMH_PER_MPS)[0] - f0_test
        rows.append((size, float(np.sqrt(np.mean(error**2))), train_time_s))
    table = pd.DataFrame(rows, columns=["neurons", "approximation_error", "train_time_s"])
    table.attrs = {
        "davis_abc": davis,
        "updates": updates,
        "approximation_error": "RMS of y_hat - f0 over 0-350 km/h after training, N/kN",
        "train_time_s": "mean wall time of one RBFNetwork.update at B = 1, s",
    }
    return table
