"""The online RBF network's equations compiled with numba: the estimate (Eq. 4) and one step of
Eq. 5 for each network of a batch (model.md §6).

Network r computes y_hat_r = sum_k m_rk w_rk phi_rk(z), phi_rk = exp(-(z - c_rk)^2 / (2 b_rk^2)),
z = V / V_max, over its active neurons (mask m_rk = 1). The state of a batch is an ``RBFState``
of arrays, changed in place by ``update``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hstrain_cli.jit import kernel

__all__ = ["RBFState", "activations", "estimate", "learn", "predict", "update"]


class RBFState(NamedTuple):
    """A batch of B networks of K candidate neurons; arrays (B, K) unless noted.

    ``step_*`` are the last steps of w, c and b (Eq. 5's momentum memory); ``shape_scale`` (B,)
    scales the step of c and b (model.md §6); ``width_floor`` (B,) is the smallest width.
    """

    mask_f: np.ndarray
    weights: np.ndarray
    centres: np.ndarray
    widths: np.ndarray
    step_w: np.ndarray
    step_c: np.ndarray
    step_b: np.ndarray
    learning_rate: np.ndarray
    """beta (B,)."""
    momentum: np.ndarray
    """delta (B,)."""
    shape_scale: np.ndarray
    width_floor: np.ndarray
    z_per_mps: float


@kernel(inline="always")
def estimate(net, r, v_mps):
    """y_hat of network r at speed v (m/s), N/kN (Eq. 4, model.md §6)."""
    z = v_mps * net.z_per_mps
    total = 0.0
    for k in range(net.weights.shape[1]):
        if net.mask_f[r, k] != 0.0:
            u = (z - net.centres[r, k]) / net.widths[r, k]
            total += net.weights[r, k] * math.exp(-0.5 * u * u)
    return total


@kernel(inline="always")
def learn(net, r, v_mps, target_nkn, scratch):
    """One step of Eq. 5 on network r toward y = target at speed v, in place (model.md §6).

    With u_k = (z - c_k) / b_k and phi_k the masked activation, e = y - sum_k w_k phi_k, the
    descent directions are dw = e phi, dc = dw w u / b (and dc u for b); then
    step_w = beta dw + delta step_w, step_c = beta s dc + delta step_c (s: the shape scale),
    b' = max(b + beta s dc u + delta step_b, floor), step_b = b' - b. ``scratch`` is (2, K):
    phi and u of each neuron, computed once.
    """
    z = v_mps * net.z_per_mps
    K = net.weights.shape[1]
    phi, scaled = scratch[0], scratch[1]
    error = target_nkn
    for k in range(K):
        phi[k] = 0.0
        if net.mask_f[r, k] != 0.0:
            scaled[k] = (z - net.centres[r, k]) / net.widths[r, k]
            phi[k] = math.exp(-0.5 * scaled[k] * scaled[k])
            error -= net.weights[r, k] * phi[k]
    beta, delta = net.learning_rate[r], net.momentum[r]
    beta_shape = beta * net.shape_scale[r]
    for k in range(K):
        if net.mask_f[r, k] == 0.0:  # a masked neuron neither acts nor learns
            continue
        w, c, b, u = net.weights[r, k], net.centres[r, k], net.widths[r, k], scaled[k]
        descent_w = error * phi[k]
        descent_c = descent_w * w * u / b
        step_w = beta * descent_w + delta * net.step_w[r, k]
        step_c = beta_shape * descent_c + delta * net.step_c[r, k]
        new_b = max(b + beta_shape * descent_c * u + delta * net.step_b[r, k], net.width_floor[r])
        net.weights[r, k] = w + step_w
        net.centres[r, k] = c + step_c
        net.widths[r, k] = new_b
        net.step_w[r, k], net.step_c[r, k], net.step_b[r, k] = step_w, step_c, new_b - b


@kernel
def predict(net, v_mps, out):
    """y_hat of every network at its own speed v (B,), into ``out`` (B,)."""
    for r in range(v_mps.size):
        out[r] = estimate(net, r, v_mps[r])


@kernel
def update(net, v_mps, target_nkn, valid):
    """One step of Eq. 5 on every network whose ``valid`` (B,) is set, at its own speed and
    target (B,); the other networks keep their whole state."""
    scratch = np.empty((2, net.weights.shape[1]))
    for r in range(v_mps.size):
        if valid[r]:
            learn(net, r, v_mps[r], target_nkn[r], scratch)


@kernel
def activations(net, v_mps):
    """Masked activations m_k phi_k (B, N, K) of every network on a speed grid v (N,)."""
    B, K = net.weights.shape
    out = np.zeros((B, v_mps.size, K))
    for r in range(B):
        for i in range(v_mps.size):
            z = v_mps[i] * net.z_per_mps
            for k in range(K):
                if net.mask_f[r, k] != 0.0:
                    u = (z - net.centres[r, k]) / net.widths[r, k]
                    out[r, i, k] = math.exp(-0.5 * u * u)
    return out
