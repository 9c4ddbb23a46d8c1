"""The online RBF network's arithmetic compiled with numba: Gaussians, estimate and Eq. 5.

These are the equations of ``rbfnn.RBFNetwork.predict`` and ``update`` (model.md §6, Eq. 5),
written for one network row at a time so that a prediction or an update costs one kernel call
instead of some thirty numpy calls on arrays of B x K (docs/performance.md). The NumPy
methods stay the reference (``compiled=False``): every operation here is the same IEEE
operation in the same order, sums over the neurons follow numpy's pairwise summation
(``row_sum``), and the exponential is numpy's own loop (``numpy_loops``: its vectorised ``exp``
and the C library's differ in the last bit, and the closed loop amplifies that), so the results
are bit for bit those of the reference.

A row selection travels as ``rows`` (an index array) and ``every`` (use all rows in order,
``rows`` ignored); row i of a compact (n, K) array belongs to network ``row(i, rows, every)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hstrain_cli.numpy_loops import EXP, apply_loop
from hstrain_cli.plant.kernel import INLINED, KERNEL, np_maximum

__all__ = ["ALL_ROWS", "exponents", "predict", "predict_sum", "row_sum", "update", "update_rows"]

PW_BLOCKSIZE = 128
"""numpy sums up to this many terms in one block of 8 accumulators, longer sums in halves."""

ALL_ROWS = np.empty(0, dtype=np.int64)
"""The ``rows`` argument that goes with ``every = True``."""


@njit(**INLINED)
def block_sum(a, lo, n):
    """numpy's pairwise sum of a[lo:lo + n] for n <= PW_BLOCKSIZE (no split).

    Fewer than 8 terms: left to right from -0. Otherwise 8 accumulators over strides of 8,
    combined ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the rest one by one.
    """
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for j in range(lo + i, lo + n):
        res += a[j]
    return res


@njit(**KERNEL)
def left_half(n):
    """Length of the first half numpy splits a sum of n > PW_BLOCKSIZE terms into."""
    n2 = n // 2
    return n2 - n2 % 8


@njit(**KERNEL)
def split_sum(a, lo, n):
    """numpy's pairwise sum of n > PW_BLOCKSIZE terms: sum(first half) + sum(second half).

    The first half is ``left_half(n)`` long, and the halves split again until they fit a
    ``block_sum``. The recursion is walked with an explicit stack, since numba cannot load a
    recursive function from its cache.
    """
    starts = np.empty(64, dtype=np.int64)  # the halving leaves fewer than 64 levels
    sizes = np.empty(64, dtype=np.int64)
    left_sums = np.empty(64)
    left_done = np.zeros(64, dtype=np.bool_)
    top = 0
    starts[0], sizes[0] = lo, n
    while True:
        if sizes[top] > PW_BLOCKSIZE:  # descend into the first half
            starts[top + 1], sizes[top + 1] = starts[top], left_half(sizes[top])
            left_done[top + 1] = False
            top += 1
            continue
        value = block_sum(a, starts[top], sizes[top])
        top -= 1
        while top >= 0 and left_done[top]:  # both halves summed: pass the sum up
            value = left_sums[top] + value
            top -= 1
        if top < 0:
            return value
        left_sums[top], left_done[top] = value, True  # now the second half
        n2 = left_half(sizes[top])
        starts[top + 1], sizes[top + 1] = starts[top] + n2, sizes[top] - n2
        left_done[top + 1] = False
        top += 1


@njit(**INLINED)
def row_sum(a):
    """``a.sum()`` of a 1-D float array as numpy's add.reduce computes it: 0 + the pairwise
    sum of ``DOUBLE_pairwise_sum`` (numpy/_core/src/umath/loops_utils.h.src).

    Up to PW_BLOCKSIZE terms ``block_sum``, else ``split_sum`` (an if statement: a
    conditional expression here costs a fifth of ``predict_sum``'s time).
    """
    if a.size <= PW_BLOCKSIZE:
        return 0.0 + block_sum(a, 0, a.size)
    return 0.0 + split_sum(a, 0, a.size)


@njit(**INLINED)
def row(i, rows, every):
    """The network of row i of a compact selection."""
    return i if every else rows[i]


@njit(**KERNEL)
def exponents(v_mps, z_per_mps, centres, widths, rows, every):
    """u = (z - c) / b and -u^2 / 2 as ``(-0.5 * u) * u``, (n, K), z = v z_per_mps (model.md §6).

    numpy's ``np.exp`` of the second gives phi = exp(-(z - c)^2 / (2 b^2)).
    """
    n = v_mps.size if every else rows.size
    K = centres.shape[1]
    u = np.empty((n, K))
    half_u2 = np.empty((n, K))
    for i in range(n):
        r = row(i, rows, every)
        z = v_mps[r] * z_per_mps
        for k in range(K):
            u[i, k] = (z - centres[r, k]) / widths[r, k]
            half_u2[i, k] = -0.5 * u[i, k] * u[i, k]
    return u, half_u2


@njit(**KERNEL)
def predict_sum(mask_f, weights, phi):
    """y_hat_r = sum_k (m_rk w_rk) phi_rk, (B,), summed as numpy sums a row (model.md §6)."""
    B, K = phi.shape
    y = np.empty(B)
    terms = np.empty(K)
    for r in range(B):
        for k in range(K):
            terms[k] = mask_f[r, k] * weights[r, k] * phi[r, k]
        y[r] = row_sum(terms)
    return y


@njit(**KERNEL)
def update_rows(net, steps, rates, target_nkn, u, phi, rows, every, width_floor):
    """One step of Eq. 5 on the selected rows, in place (model.md §6).

    ``net`` is (mask_f, weights, centres, widths), ``steps`` the momentum memory (w, c, b),
    ``rates`` (beta, delta, shape step scale, spacing), each (B, K) or (B,); ``u`` and ``phi``
    are the compact (n, K) distances and activations of ``exponents``. Per row, with m phi
    the masked activation:

        e = y - sum_k w_k (m_k phi_k)
        dw = e m phi,  dc = dw w u / b  (descent directions of w and c; that of b is dc u)
        step_w = beta dw + delta step_w,  step_c = beta s dc + delta step_c  (s: scale)
        b' = max(b + beta s dc u + delta step_b, floor spacing),  step_b = b' - b
        w' = w + step_w,  c' = c + step_c
    """
    mask_f, weights, centres, widths = net
    step_w, step_c, step_b = steps
    beta_r, delta_r, scale_r, spacing_r = rates
    n, K = u.shape
    masked = np.empty(K)
    terms = np.empty(K)
    for i in range(n):
        r = row(i, rows, every)
        for k in range(K):
            masked[k] = phi[i, k] * mask_f[r, k]
            terms[k] = weights[r, k] * masked[k]
        error = target_nkn[r] - row_sum(terms)
        beta, delta = beta_r[r], delta_r[r]
        beta_cb = beta * scale_r[r]
        floor = width_floor * spacing_r[r]
        for k in range(K):
            w, c, b, u_k = weights[r, k], centres[r, k], widths[r, k], u[i, k]
            descent_w = error * masked[k]
            descent_c = descent_w * w * u_k / b
            new_w_step = beta * descent_w + delta * step_w[r, k]
            new_c_step = beta_cb * descent_c + delta * step_c[r, k]
            new_b = np_maximum(b + beta_cb * descent_c * u_k + delta * step_b[r, k], floor)
            weights[r, k] = w + new_w_step
            centres[r, k] = c + new_c_step
            widths[r, k] = new_b
            step_w[r, k] = new_w_step
            step_c[r, k] = new_c_step
            step_b[r, k] = new_b - b


@njit(**KERNEL)
def gaussians(v_mps, z_per_mps, centres, widths, rows, every, loops):
    """u = (z - c) / b and phi = exp(-u^2 / 2), each (n, K), with numpy's ``exp`` (model.md §6)."""
    u, half_u2 = exponents(v_mps, z_per_mps, centres, widths, rows, every)
    phi = np.empty_like(half_u2)
    apply_loop(loops, EXP, half_u2, phi)
    return u, phi


@njit(**KERNEL)
def predict(v_mps, z_per_mps, net, loops):
    """RBFNetwork.predict: y_hat of every network at its speed, (B,) (model.md §6).

    ``net`` is (mask_f, weights, centres, widths); ``loops`` is ``numpy_loops.LOOPS``.
    """
    mask_f, weights, centres, widths = net
    _, phi = gaussians(v_mps, z_per_mps, centres, widths, ALL_ROWS, True, loops)
    return predict_sum(mask_f, weights, phi)


@njit(**KERNEL)
def update(v_mps, target_nkn, net, steps, rates, rows, every, z_per_mps, width_floor, loops):
    """RBFNetwork.update: one step of Eq. 5 on the selected rows, in place (``update_rows``)."""
    u, phi = gaussians(v_mps, z_per_mps, net[2], net[3], rows, every, loops)
    update_rows(net, steps, rates, target_nkn, u, phi, rows, every, width_floor)
