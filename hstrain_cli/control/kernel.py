"""The control room's per-computation arithmetic compiled with numba (model.md §5, §8, §9).

These are the equations of ``compensation.predict_state``, the ``nftsm`` controllers' step and
the ``smar`` and ``rbfnn`` baselines' steps, written for one loop at a time, so that an ATO
computation of an NFTSM group costs one call (``nftsm_step``) instead of some forty numpy calls
on arrays of B loops (docs/performance.md). The NumPy forms stay the reference
(``compiled=False``): every operation here is the same IEEE operation in the same order,
numpy's choices where two answers are possible (ties, NaN, signed zeros) are copied by the
helpers of ``plant.kernel``, a sum over an axis runs as numpy's does, and the powers and the RBF
exponentials are computed by numpy's own loops (``numpy_loops``: numpy's vectorised ``pow`` and
``exp`` can differ in the last bit from the C library's), so the results are bit for bit those
of the NumPy forms (only a NaN's sign bit is not fixed).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hstrain_cli.estimation import kernel as rbf_kernel
from hstrain_cli.numpy_loops import EXP, EXPM1, POWER, apply_loop, apply_loop2
from hstrain_cli.plant.kernel import (
    INLINED,
    KERNEL,
    actuate_one,
    np_clip,
    np_maximum,
    np_minimum,
    np_sign,
)
from hstrain_cli.units import KMH_PER_MPS

__all__ = [
    "EX_FLOOR_M",
    "RBFNN_GAINS",
    "nftsm_command",
    "nftsm_step",
    "predict_states",
    "rbfnn_adapt",
    "rbfnn_inputs",
    "rbfnn_step",
    "smar_law",
]

EX_FLOOR_M = 1e-9
"""Floor on |e_x| before a negative power (model.md §9)."""


# --- delay compensation (model.md §5) ----------------------------------------------------------


@njit(**INLINED)
def constant_accel_one(x, v, a, dt):
    """compensation.constant_accel for one loop: a braking train moves only until v / |a|."""
    t = np_minimum(dt, v / -a) if a < 0 else dt
    return x + v * t + 0.5 * a * t * t, np_maximum(v + a * t, 0.0)


@njit(**KERNEL)
def predict_states(x, v, u_held, f_hat, eta, horizon, pending_at, pending_u, actuator):
    """compensation.predict_state for a batch: (x, v) after ``horizon`` s, each (B,).

    Each loop runs from the sample under the held command, then switches to every command in
    flight at its predicted time (those at or beyond the horizon never apply), the command
    passed through the actuator envelope at the speed reached (``actuator``: the settings of
    ``plant.kernel``, empty if unknown); every piece is a constant-acceleration motion under
    v' = eta (u - f_hat).
    """
    x_out, v_out = np.empty(x.size), np.empty(x.size)
    for b in range(x.size):
        xb, vb, ub, t = x[b], v[b], u_held[b], 0.0
        for k in range(pending_at.size):
            at = pending_at[k]
            if at >= horizon:
                break
            if at > t:
                xb, vb = constant_accel_one(xb, vb, eta * (ub - f_hat[b]), at - t)
                t = at
            ub = pending_u[b, k]
            if actuator.size:
                ub = actuate_one(ub, vb, actuator)
        if horizon > t:
            xb, vb = constant_accel_one(xb, vb, eta * (ub - f_hat[b]), horizon - t)
        x_out[b], v_out[b] = xb, vb
    return x_out, v_out


# --- the NFTSM law (model.md §8, Eqs. 19-26) ---------------------------------------------------


@njit(**KERNEL)
def nftsm_powers(e_x, g1, g2, loops):
    """|e_x|^g1, |e_x|^g2, |e_x|_floor^(g1 - 1), |e_x|_floor^(g2 - 1), each (B,), with numpy's
    power loop on the operands numpy would get (|e_x|_floor = max(|e_x|, EX_FLOOR_M))."""
    n = e_x.size
    magnitude, floored = np.empty(n), np.empty(n)
    g1_less, g2_less = np.empty(n), np.empty(n)
    for b in range(n):
        magnitude[b] = abs(e_x[b])
        floored[b] = np_maximum(magnitude[b], EX_FLOOR_M)
        g1_less[b] = g1[b] - 1.0
        g2_less[b] = g2[b] - 1.0
    powers = (np.empty(n), np.empty(n), np.empty(n), np.empty(n))
    apply_loop2(loops, POWER, magnitude, g1, powers[0])
    apply_loop2(loops, POWER, magnitude, g2, powers[1])
    apply_loop2(loops, POWER, floored, g1_less, powers[2])
    apply_loop2(loops, POWER, floored, g2_less, powers[3])
    return powers


@njit(**KERNEL)
def nftsm_law(e_x, e_v, a_ref, f_hat, eta, gains, powers):
    """nftsm.nftsm_command for a batch: (u, s), each (B,).

    ``gains`` is (K1, K2, alpha1, alpha2, gamma1, gamma2, varpi, boundary_layer_mps), each
    (B,); ``powers`` is (|e_x|^g1, |e_x|^g2, |e_x|_floor^(g1 - 1), |e_x|_floor^(g2 - 1))
    of ``nftsm_powers``. With them:
    s = e_v + a1 sig^g1(e_x) + a2 sig^g2(e_x), sig^p(e) = sign(e) |e|^p (Eq. 19);
    theta_s = a_d + a1 g1 |e_x|^(g1-1) e_v, theta_z = a2 g2 |e_x|^(g2-1) e_v (Eqs. 24-25);
    u = (theta_s + sat(theta_z)) / eta + f_hat + K1 s + K2 sw(s) (Eq. 26), sat at +-varpi and
    sw(s) = sign(s), or sat(s / layer) at +-1 with a boundary layer > 0.
    """
    K1, K2, a1, a2, g1, g2, varpi, layer = gains
    pow1, pow2, sing1, sing2 = powers
    u, s = np.empty(e_x.size), np.empty(e_x.size)
    for b in range(e_x.size):
        sign = np_sign(e_x[b])
        sb = e_v[b] + a1[b] * (sign * pow1[b]) + a2[b] * (sign * pow2[b])
        theta_s = a_ref[b] + a1[b] * g1[b] * sing1[b] * e_v[b]
        theta_z = a2[b] * g2[b] * sing2[b] * e_v[b]
        switching = np_clip(sb / layer[b], -1.0, 1.0) if layer[b] > 0 else np_sign(sb)
        saturated = np_clip(theta_z, -varpi[b], varpi[b])
        u[b] = (theta_s + saturated) / eta + f_hat[b] + K1[b] * sb + K2[b] * switching
        s[b] = sb
    return u, s


@njit(**KERNEL)
def nftsm_command(e_x, e_v, a_ref, f_hat, eta, gains, loops):
    """nftsm.nftsm_command: (u, s) of Eq. 26, each (B,) (``nftsm_powers``, ``nftsm_law``)."""
    powers = nftsm_powers(e_x, gains[4], gains[5], loops)
    return nftsm_law(e_x, e_v, a_ref, f_hat, eta, gains, powers)


@njit(**KERNEL)
def nftsm_resistance(v, estimator):
    """The resistance the NFTSM law compensates at speeds v, (B,): the RBF estimate
    (``estimation.kernel.predict``) or the nominal Davis curve a + V (b + c V), V = 3.6 v."""
    net, _, _, estimating, z_per_mps, _, davis, loops = estimator
    if estimating:
        return rbf_kernel.predict(v, z_per_mps, net, loops)
    a, b, c = davis
    out = np.empty(v.size)
    for r in range(v.size):
        speed_kmh = KMH_PER_MPS * v[r]
        out[r] = a + speed_kmh * (b + c * speed_kmh)
    return out


@njit(**KERNEL)
def nftsm_learn(v, prev_v, u_held, eta, dt_s, estimator):
    """One online RBF update toward y = u_held - (v - v_prev) / (eta dt) at the mean speed
    (model.md §6), in place."""
    net, steps, rates, _, z_per_mps, width_floor, _, loops = estimator
    target_nkn, v_mid_mps = np.empty(v.size), np.empty(v.size)
    for b in range(v.size):
        target_nkn[b] = u_held[b] - (v[b] - prev_v[b]) / (eta * dt_s)
        v_mid_mps[b] = 0.5 * (v[b] + prev_v[b])
    rows = rbf_kernel.ALL_ROWS
    rbf_kernel.update(
        v_mid_mps, target_nkn, net, steps, rates, rows, True, z_per_mps, width_floor, loops
    )


@njit(**KERNEL)
def nftsm_step(measured, timing, ref_now, ref_ahead, pending, actuator, gains, estimator):
    """NFTSMController.step for a batch: (u, f_hat, s), each (B,) (model.md §5, §6, §8).

    ``measured`` is (x, v, v_prev, u_held) of the sample; ``timing`` (eta, sample_dt_s,
    horizon_s, learn, compensate); ``ref_now`` the reference (x_d, v_d, a_d) at the computation,
    (B,) each, ``ref_ahead`` at the predicted application time, floats; ``pending`` (times,
    commands) in flight; ``estimator`` the RBF network's arrays, whether there is one, its
    constants, the nominal Davis coefficients and ``numpy_loops.LOOPS``. In order: learn, then
    (with compensation) predict the state at the application time under the resistance
    estimate at the sampled speed, then the law on the errors with f_hat at the state used.
    """
    x, v, prev_v, u_held = measured
    eta, dt_s, horizon_s, learn, compensate = timing
    if learn:
        nftsm_learn(v, prev_v, u_held, eta, dt_s, estimator)
    n = x.size
    e_x, e_v, a_ref = np.empty(n), np.empty(n), np.empty(n)
    if compensate:
        f_now = nftsm_resistance(v, estimator)
        at_s, commands = pending
        x_used, v_used = predict_states(
            x, v, u_held, f_now, eta, horizon_s, at_s, commands, actuator
        )
        for b in range(n):
            e_x[b] = ref_ahead[0] - x_used[b]
            e_v[b] = ref_ahead[1] - v_used[b]
            a_ref[b] = ref_ahead[2]
    else:
        v_used = np.empty(n)
        for b in range(n):
            e_x[b] = ref_now[0][b] - x[b]
            e_v[b] = ref_now[1][b] - v[b]
            a_ref[b] = ref_now[2][b]
            v_used[b] = v[b]
    f_hat = nftsm_resistance(v_used, estimator)
    u, s = nftsm_command(e_x, e_v, a_ref, f_hat, eta, gains, estimator[7])
    return u, f_hat, s


# --- the smar baseline (model.md §9) -----------------------------------------------------------


@njit(**KERNEL)
def smar_law(x_ref, x, v_ref, v, a_ref, eta, dt, gains, gamma, theta):
    """smar.SMARController.step for a batch: (u, phi(V)^T theta_hat), each (B,).

    ``gains`` (4, B) holds c, k_s, eta_r and phi_mps; ``theta`` (B, 3) is advanced in place.
    With s = e_v + c e_x and phi(V) = (1, V, V^2), V = 3.6 v in km/h:
    theta_hat <- max(theta_hat + Gamma phi(V) s dt, 0), then
    u = (a_d + c e_v) / eta + phi(V)^T theta_hat + k_s s + eta_r sat(s / phi_mps).
    The sum phi^T theta runs as numpy's does over an axis of three: from +0, left to right.
    """
    c, k_s, eta_r, phi_mps = gains[0], gains[1], gains[2], gains[3]
    u, resistance = np.empty(x.size), np.empty(x.size)
    for b in range(x.size):
        e_x = x_ref[b] - x[b]
        e_v = v_ref[b] - v[b]
        s = e_v + c[b] * e_x
        v_kmh = v[b] * KMH_PER_MPS
        total = 0.0
        for k, phi in enumerate((1.0, v_kmh, v_kmh * v_kmh)):
            theta[b, k] = np_maximum(theta[b, k] + gamma[b, k] * (phi * s) * dt, 0.0)
            total = total + phi * theta[b, k]
        robust = k_s[b] * s + eta_r[b] * np_clip(s / phi_mps[b], -1.0, 1.0)
        u[b] = (a_ref[b] + c[b] * e_v) / eta + total + robust
        resistance[b] = total
    return u, resistance


# --- the rbfnn baseline (model.md §9) ----------------------------------------------------------

RBFNN_GAINS = (
    "c1",
    "beta",
    "gamma",
    "G",
    "eps_f",
    "speed_scale_mps",
    "accel_scale_mps2",
    "k_b_m",
    "alpha_dot_feedforward",
)
"""The rows of the ``gains`` array of ``rbfnn_inputs``."""


@njit(**KERNEL)
def rbfnn_inputs(x_ref, x, v_ref, v, a_ref, eta, dt, barrier_max, gains, centres):
    """rbfnn_adaptive.RBFNNAdaptiveController.step up to its exponentials, for a batch.

    With z1 = x - x_d, alpha = v_d - c1 z1, z2 = v - alpha, alpha_dot = a_d - c1 (v - v_d) and
    Z = (v / v_s, alpha / v_s, alpha_dot / a_s), returns the exponent -|Z - mu_i|^2 / eps_f^2
    of every node (B, N), -G gamma dt (B,), z2 (B,) and the network-free part of the command,
    (alpha_dot / eta if fed forward) - (K z2 + b(z1) z1) / eta (B,), b(z1) = 1 / (1 - r^2),
    r = min(|z1| / k_b_m, barrier_max). The squared distance sums its three terms as numpy's
    sum over an axis of three: from +0, left to right.
    """
    c1, beta, gamma, G, eps_f = gains[0], gains[1], gains[2], gains[3], gains[4]
    v_s, a_s, k_b, feedforward = gains[5], gains[6], gains[7], gains[8]
    B, N = x.size, centres.shape[0]
    exponent, neg_rate = np.empty((B, N)), np.empty(B)
    z2, head = np.empty(B), np.empty(B)
    for b in range(B):
        z1 = x[b] - x_ref[b]
        alpha = v_ref[b] - c1[b] * z1
        z2[b] = v[b] - alpha
        alpha_dot = a_ref[b] - c1[b] * (v[b] - v_ref[b])
        z = (v[b] / v_s[b], alpha / v_s[b], alpha_dot / a_s[b])
        for i in range(N):
            distance2 = 0.0
            for j in range(3):
                gap = z[j] - centres[i, j]
                distance2 = distance2 + gap * gap
            exponent[b, i] = -distance2 / (eps_f[b] * eps_f[b])
        neg_rate[b] = -(G[b] * gamma[b] * dt)
        ratio = np_minimum(abs(z1) / k_b[b], barrier_max)
        feedback = beta[b] * z2[b] + 1.0 / (1.0 - ratio * ratio) * z1
        head[b] = (feedforward[b] * alpha_dot - feedback) / eta
    return exponent, neg_rate, z2, head


@njit(**KERNEL)
def rbfnn_adapt(weights, basis, z2, decay, settled, gamma):
    """W <- e^(-G gamma dt) W - (1 - e^(-G gamma dt)) S(Z) z2 / gamma in place, from ``decay``
    and ``settled`` computed by numpy; returns the products W_i S_i(Z) (B, N) for the sum."""
    products = np.empty(weights.shape)
    for b in range(weights.shape[0]):
        for i in range(weights.shape[1]):
            forcing = basis[b, i] * z2[b]
            weights[b, i] = decay[b] * weights[b, i] - settled[b] * forcing / gamma[b]
            products[b, i] = weights[b, i] * basis[b, i]
    return products


@njit(**KERNEL)
def rbfnn_step(x_ref, x, v_ref, v, a_ref, eta, dt, barrier_max, gains, centres, weights, loops):
    """rbfnn_adaptive.RBFNNAdaptiveController.step for a batch: (u, W^T S(Z)), each (B,), the
    weights W (B, N) advanced in place.

    ``rbfnn_inputs``, then S(Z) = exp(exponent), e^(-G gamma dt) and 1 - e^(-G gamma dt) =
    -expm1(-G gamma dt) with numpy's loops, ``rbfnn_adapt``, and the node sum of each loop as
    numpy sums a row (``estimation.kernel.row_sum``).
    """
    exponent, neg_rate, z2, head = rbfnn_inputs(
        x_ref, x, v_ref, v, a_ref, eta, dt, barrier_max, gains, centres
    )
    basis, decay, settled = np.empty_like(exponent), np.empty(x.size), np.empty(x.size)
    apply_loop(loops, EXP, exponent, basis)
    apply_loop(loops, EXP, neg_rate, decay)
    apply_loop(loops, EXPM1, neg_rate, settled)
    for b in range(x.size):
        settled[b] = -settled[b]
    products = rbfnn_adapt(weights, basis, z2, decay, settled, gains[2])
    u, output = np.empty(x.size), np.empty(x.size)
    for b in range(x.size):
        output[b] = rbf_kernel.row_sum(products[b])
        u[b] = head[b] + output[b]
    return u, output
