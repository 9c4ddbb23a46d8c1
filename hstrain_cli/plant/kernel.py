"""The plant's equations compiled per loop with numba: RK4 under the held force, the actuator's
envelope and lag (model.md §2, §4).

These are the equations of ``train.rk4_step``, ``actuator.actuate`` and ``actuator.deliver``,
written for one loop at a time so that a whole span between two events costs one call instead
of a dozen numpy calls per RK4 step (docs/performance.md). The NumPy functions stay the
reference: every operation here is the same IEEE operation in the same order, and the helpers
below copy numpy's choices where two answers are possible (which operand ``maximum`` returns
on a tie, NaN propagation), the lag's ``exp`` and ``log`` and the coupler's ``sin`` are numpy's
own loops (``numpy_loops``: the C library's can differ in the last bit), and the position
table's segment is looked for first where the loop's last step found it (``segment_of``),
which gives searchsorted's answer; so the results are bit for bit those of the NumPy engine
(tests/test_kernel.py).

Scalar settings travel in one float array indexed by the ``P_*`` constants (``plant_settings``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hstrain_cli.numpy_loops import EXP, LOG, SIN, loop_one
from hstrain_cli.plant.actuator import LAG_PHASES, ActuatorParams
from hstrain_cli.plant.resistance import coupler_terms
from hstrain_cli.plant.train import HALF_MS_S, MAX_STEP_MS, MIN_SWEPT_M, Plant
from hstrain_cli.units import KMH_PER_MPS, G

__all__ = [
    "KERNEL",
    "P_DYNAMIC",
    "actuate_batch",
    "actuate_one",
    "coupler_arrays",
    "coupler_at",
    "deliver_one",
    "integrate_span",
    "np_clip",
    "np_maximum",
    "np_minimum",
    "np_sign",
    "plant_settings",
    "segment_of",
    "table_arrays",
]

(
    P_A0,
    P_B1,
    P_C1,
    P_ETA,
    P_FORCE_RATIO,
    P_WEIGHT_KN,
    P_MASS_KG,
    P_MULTISTAGE,
    P_ENVELOPE,
    P_MAX_TRACTION_KN,
    P_MAX_POWER_KW,
    P_BRAKE_LOW_MPS2,
    P_BRAKE_HIGH_MPS2,
    P_BRAKE_KNEE_KMH,
    P_BRAKE_TOP_KMH,
    P_TRACTION_LAG_S,
    P_BRAKE_LAG_S,
    P_RATE_NKN_PER_S,
    P_DYNAMIC,
    N_SETTINGS,
) = range(20)

KERNEL = {"cache": True, "error_model": "numpy"}
"""numba options of every kernel: compiled once, cached on disk; x / 0 gives inf as in numpy."""

BORROWING = {**KERNEL, "_nrt": False}
"""Options of ``integrate_span`` and what it calls: they only read arrays their caller holds and
allocate nothing, so they run without numba's reference counts (``_nrt=False``, as numba's own
sort and string helpers do). With them, a helper taking arrays counted each one up and down,
atomically, at every call: most of the time of an RK4 step (docs/performance.md)."""

INLINED = {**BORROWING, "inline": "always"}
"""Options of the per-loop helpers of ``integrate_span``: inlined in numba's IR, so no call per
loop and step passes array structures and tuples."""


def plant_settings(plant: Plant, actuator: ActuatorParams) -> np.ndarray:
    """The scalars the kernels read, computed as the NumPy functions compute them."""
    a0, b0, c0 = plant.davis
    nominal = plant.train.nominal_mass_kg
    p = np.zeros(N_SETTINGS)
    p[P_A0], p[P_B1], p[P_C1] = a0, b0 * KMH_PER_MPS, c0 * KMH_PER_MPS**2
    p[P_ETA], p[P_FORCE_RATIO] = plant.train.eta, plant.force_ratio
    p[P_WEIGHT_KN], p[P_MASS_KG] = nominal * G / 1000.0, nominal
    p[P_MULTISTAGE], p[P_ENVELOPE] = actuator.multistage_limit, actuator.envelope
    p[P_MAX_TRACTION_KN], p[P_MAX_POWER_KW] = actuator.max_traction_kn, actuator.max_power_kw
    p[P_BRAKE_LOW_MPS2], p[P_BRAKE_HIGH_MPS2] = (
        actuator.brake_decel_low_mps2,
        actuator.brake_decel_high_mps2,
    )
    p[P_BRAKE_KNEE_KMH], p[P_BRAKE_TOP_KMH] = actuator.brake_knee_kmh, actuator.brake_top_kmh
    p[P_TRACTION_LAG_S], p[P_BRAKE_LAG_S] = actuator.traction_lag_s, actuator.brake_lag_s
    p[P_RATE_NKN_PER_S], p[P_DYNAMIC] = actuator.force_rate_nkn_per_s, actuator.dynamic
    return p


def coupler_arrays(plant: Plant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The coupler force's terms (C, omega, phi) as ``coupler_at`` reads them."""
    tr = plant.train
    return coupler_terms(
        tr.coupler_amplitude_m, tr.coupler_period_s, tr.coupler_phase, tr.masses_kg
    )


def table_arrays(plant: Plant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The position table as the kernel reads it: edges, F at the edges, (value before, after)."""
    table = plant.position_table
    ends = np.array([table.values[0], table.values[-1]])
    return table.edges, table.integral_at_edges, ends


# --- numpy's elementwise choices ---------------------------------------------------------------


@njit(**KERNEL)
def np_maximum(a, b):
    """np.maximum: NaN wins, a tie returns b."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a > b else b


@njit(**KERNEL)
def np_minimum(a, b):
    """np.minimum: NaN wins, a tie returns b."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a < b else b


@njit(**KERNEL)
def np_clip(x, lo, hi):
    """np.clip: NaN wins, a value on a bound is kept as it is."""
    if x != x:
        return x
    if lo != lo:
        return lo
    if hi != hi:
        return hi
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(**KERNEL)
def np_sign(x):
    """np.sign: -1, +0 or 1, NaN stays."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0 if x == 0.0 else x


# --- the plant (model.md §2) -------------------------------------------------------------------


@njit(**BORROWING)
def coupler_at(half_ms, coupler, loops):
    """Plant.coupler at t = half_ms * 0.5 ms (RK4 stages fall on half milliseconds), from the terms
    (C, omega, phi) of ``resistance.coupler_terms``, summed in the same order, with numpy's
    ``sin`` (Eq. 3)."""
    c, omega, phase = coupler
    t = half_ms * HALF_MS_S
    total = 0.0
    for i in range(c.size):
        total -= c[i] * loop_one(loops, SIN, omega[i] * t + phase[i])
    return total


HINT_STEPS = 2
"""How many segments ``segment_of`` walks from its hint before it searches the whole table."""


@njit(**INLINED)
def segment_of(x, edges, hint):
    """np.searchsorted(edges, x, side="right") - 1 for sorted ``edges`` (NaN last, as np.sort
    puts it), for every x and any integer hint: the segment ``hint`` (clipped to -1..n-1) is
    checked first, then up to HINT_STEPS segments forwards or backwards, then the binary search.
    The comparisons are searchsorted's: an edge is at or before x if edge <= x, and a NaN x
    lies after every edge. A loop moves a few metres per RK4 step over segments of tens to
    hundreds of metres, so its last step's segment is nearly always the answer or next to it
    (model.md §2)."""
    n = edges.size
    if x != x:
        return n - 1
    j = min(max(hint, -1), n - 1)
    for _ in range(HINT_STEPS + 1):
        if j >= 0 and not edges[j] <= x:
            j -= 1
        elif j + 1 < n and edges[j + 1] <= x:
            j += 1
        else:
            return j
    return np.searchsorted(edges, x, side="right") - 1


@njit(**INLINED)
def table_integral(x, hint, edges, F_edges, ends):
    """SegmentTable.integral: np.interp of F over the edges, linear beyond the outer ones (the
    segment from ``segment_of``, the same as searchsorted's); and that segment, or ``hint``
    when x is NaN or the table empty."""
    n = edges.size
    if n == 0:
        return ends[0] * x, hint
    if x != x:
        F, j = x, hint
    else:
        j = segment_of(x, edges, hint)
        if j < 0:
            F = F_edges[0]
        elif j >= n - 1:
            F = F_edges[n - 1]
        elif edges[j] == x:
            F = F_edges[j]
        else:
            slope = (F_edges[j + 1] - F_edges[j]) / (edges[j + 1] - edges[j])
            F = slope * (x - edges[j]) + F_edges[j]
            if F != F:
                F = slope * (x - edges[j + 1]) + F_edges[j + 1]
                if F != F and F_edges[j] == F_edges[j + 1]:
                    F = F_edges[j]
    if ends[0] != 0.0:
        F = F + ends[0] * np_minimum(x - edges[0], 0.0)
    if ends[1] != 0.0:
        F = F + ends[1] * np_maximum(x - edges[n - 1], 0.0)
    return F, j


@njit(**INLINED)
def rk4_one(x, v, hint, u0, um, u1, f0, fm, f1, h_s, p, edges, F_edges, ends):
    """train.rk4_step for one loop: forces u and coupler f_l at the start, middle and end; also
    the segment of x (``table_integral``), the hint of the next step."""
    b1, c1, eta, ratio, a0 = p[P_B1], p[P_C1], p[P_ETA], p[P_FORCE_RATIO], p[P_A0]
    swept = np_maximum(h_s * v, MIN_SWEPT_M)
    fx, j = table_integral(x, hint, edges, F_edges, ends)
    fs, _ = table_integral(x + swept, j, edges, F_edges, ends)
    position = (fs - fx) / swept
    base0 = ratio * u0 - a0 - position
    basem = ratio * um - a0 - position
    base1 = ratio * u1 - a0 - position
    k1 = eta * (base0 - f0 - v * (b1 + c1 * v))
    v2 = np_maximum(v + 0.5 * h_s * k1, 0.0)
    k2 = eta * (basem - fm - v2 * (b1 + c1 * v2))
    v3 = np_maximum(v + 0.5 * h_s * k2, 0.0)
    k3 = eta * (basem - fm - v3 * (b1 + c1 * v3))
    v4 = np_maximum(v + h_s * k3, 0.0)
    k4 = eta * (base1 - f1 - v4 * (b1 + c1 * v4))
    x_new = x + h_s / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + h_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x_new, np_maximum(v_new, 0.0), j


# --- the actuator (model.md §4) ----------------------------------------------------------------


@njit(**INLINED)
def actuate_one(u, v, p):
    """actuator.actuate for one loop: Eq. 36, then the traction and brake envelopes."""
    weight = p[P_WEIGHT_KN]
    F = u * weight / 1000.0
    if p[P_MULTISTAGE] != 0.0:
        mag = abs(F)
        if mag > 4000.0:
            limited = 0.6 * mag + 1000.0
        elif mag >= 800.0:
            limited = 0.8 * mag + 200.0
        else:
            limited = mag
        F = np_sign(F) * limited
    if p[P_ENVELOPE] != 0.0:
        V = KMH_PER_MPS * v
        knee, top = p[P_BRAKE_KNEE_KMH], p[P_BRAKE_TOP_KMH]
        share = np_clip((V - knee) / (top - knee), 0.0, 1.0)
        decel = p[P_BRAKE_LOW_MPS2] + share * (p[P_BRAKE_HIGH_MPS2] - p[P_BRAKE_LOW_MPS2])
        brake = decel * p[P_MASS_KG] / 1000.0
        traction = np_minimum(p[P_MAX_TRACTION_KN], p[P_MAX_POWER_KW] / np_maximum(v, 1e-6))
        F = np_clip(F, -brake, traction)
    return F * 1000.0 / weight


@njit(**KERNEL)
def actuate_batch(u, v, p):
    """actuator.actuate for a batch: (B,) commands at (B,) speeds."""
    out = np.empty(u.size)
    for b in range(u.size):
        out[b] = actuate_one(u[b], v[b], p)
    return out


@njit(**BORROWING)
def lag_piece_one(u, c, left, p, loops):
    """actuator.lag_piece for one loop: the new force and the time left (model.md §4); its
    ``log`` and ``exp`` are numpy's (``numpy_loops.LOOPS``)."""
    rate = p[P_RATE_NKN_PER_S]
    tractive = (u > 0) or (u == 0 and c > 0)
    tau = p[P_TRACTION_LAG_S] if tractive else p[P_BRAKE_LAG_S]
    crosses = (c < 0) if tractive else (c > 0)
    step = np_sign(c - u)
    gap = abs(c - u)
    ramp = gap > rate * tau * (1.0 + 1e-12)
    zero_ramp = abs(u) / rate if crosses else math.inf
    ramp_end = np_minimum((gap - rate * tau) / rate, zero_ramp)
    ratio = (c - u) / (1.0 if c == 0 else c)
    exp_end = tau * loop_one(loops, LOG, ratio) if crosses else math.inf
    end = ramp_end if ramp else exp_end
    dt = np_minimum(left, end)
    reached = dt >= end
    decayed = c + (u - c) * loop_one(loops, EXP, -dt / tau) if tau > 0 else c
    moved = u + step * rate * dt if ramp else decayed
    at_zero = reached and crosses and (zero_ramp <= ramp_end if ramp else True)
    if at_zero:
        moved = 0.0
    elif reached and ramp:
        moved = c - step * rate * tau
    return moved, (left - end if reached else 0.0)


@njit(**BORROWING)
def deliver_one(u, c, dt, p, loops):
    """actuator.deliver for one loop: the force dt after it was u, under the lag input c
    (model.md §4)."""
    left = dt
    for _ in range(LAG_PHASES):
        if not (left > 0 and u != c):
            break
        u, left = lag_piece_one(u, c, left, p, loops)
    return u


# --- a span between two events -------------------------------------------------------------------


@njit(**BORROWING)
def integrate_span(state, t0_ms, t1_ms, coupler, p, table, loops):
    """engine.integrate: every non-frozen loop from t0 to t1 in RK4 steps of at most 64 ms, in
    place; f_l at each stage time, the lag's force too (model.md §2, §4).

    ``state`` is (x, v, u_applied, u_delivered, u_engaged, frozen, segment), each (B,), where
    ``segment`` is each loop's position-table segment of the last step, the hint of the next
    (any integers will do: a wrong hint costs time, not bits); ``coupler`` is
    ``coupler_arrays``, ``table`` is ``table_arrays``, ``loops`` ``numpy_loops.LOOPS``.
    """
    x, v, u_app, u_del, u_eng, frozen, segment = state
    edges, F_edges, ends = table
    span = t1_ms - t0_ms
    steps = -(-span // MAX_STEP_MS)
    dynamic = p[P_DYNAMIC] != 0.0
    for n in range(steps):
        lo_ms = t0_ms + span * n / steps
        hi_ms = t0_ms + span * (n + 1) / steps
        f0 = coupler_at(int(np.rint(2 * lo_ms)), coupler, loops)
        fm = coupler_at(int(np.rint(lo_ms + hi_ms)), coupler, loops)
        f1 = coupler_at(int(np.rint(2 * hi_ms)), coupler, loops)
        h_s = (hi_ms - lo_ms) / 1000.0
        for b in range(x.size):
            if frozen[b]:
                continue
            if dynamic:
                u = u_del[b]
                um = deliver_one(u, u_eng[b], 0.5 * h_s, p, loops)
                u1 = deliver_one(u, u_eng[b], 1.0 * h_s, p, loops)
                x[b], v[b], segment[b] = rk4_one(
                    x[b], v[b], segment[b], u, um, u1, f0, fm, f1, h_s, p, edges, F_edges, ends
                )
                u_del[b] = u1
            else:
                u = u_app[b]
                x[b], v[b], segment[b] = rk4_one(
                    x[b], v[b], segment[b], u, u, u, f0, fm, f1, h_s, p, edges, F_edges, ends
                )
