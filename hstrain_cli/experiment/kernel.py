"""The plant side of the event loop, compiled: every event up to the next ATO computation.

``advance`` runs what ``engine.PlantSide.advance_reference`` runs with numpy, one loop at a time:
the integration between events, the actuator switching to an applied command (APPLY), the lag
taking it up after the dead time (ENGAGE), and the sensor sample with its divergence and
end-of-line checks (SAMPLE) (model.md §2-§4). It stops before a COMPUTE event, which stays in
Python where the controllers live (the controller protocol is unchanged).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hstrain_cli.plant.kernel import KERNEL, P_DYNAMIC, actuate_one, integrate_span

__all__ = ["APPLY", "COMPUTE", "ENGAGE", "SAMPLE", "advance"]

APPLY, ENGAGE, SAMPLE, COMPUTE = 0, 1, 2, 3


@njit(**KERNEL)
def apply_command(i, U, x, v, u_app, u_del, frozen, awaiting, p):
    """APPLY: the actuator turns command i into a force (a frozen loop gets none), model.md §4."""
    for b in range(x.size):
        u_app[b] = 0.0 if frozen[b] else actuate_one(U[i, b], v[b], p)
        if p[P_DYNAMIC] != 0.0:
            awaiting[i, b] = u_app[b]
        else:
            u_del[b] = u_app[b]


@njit(**KERNEL)
def take_sample(
    k, t_s, v_ref_mps, bound_mps, line_end_m, x, v, u_app, u_del, frozen, record, flags
):
    """SAMPLE k: store the true state; freeze loops that diverged or reached the end of the line
    (model.md §3, §12).

    ``record`` is (x, v, u_applied, u_delivered), each (B, N); ``flags`` is (diverged,
    diverged_at_s, end_of_line, end_of_line_at_s), each (B,).
    """
    x_m, v_mps, u_applied, u_delivered = record
    diverged, diverged_at, at_end, at_end_at = flags
    for b in range(x.size):
        x_m[b, k], v_mps[b, k] = x[b], v[b]
        u_applied[b, k], u_delivered[b, k] = u_app[b], u_del[b]
        if frozen[b]:
            continue
        if not (np.isfinite(x[b]) and np.isfinite(v[b]) and abs(v_ref_mps - v[b]) <= bound_mps[b]):
            if not diverged[b]:
                diverged_at[b] = t_s
            diverged[b] = frozen[b] = True
        elif x[b] >= line_end_m:
            if not at_end[b]:
                at_end_at[b] = t_s
            at_end[b] = frozen[b] = True


@njit(**KERNEL)
def advance(e, t_cur_ms, events, plant_state, U, awaiting, samples, record, flags, plant):
    """Run events from ``e`` up to the next COMPUTE.

    Returns (its position, t_cur_ms, the last sample taken or -1, whether every loop is frozen at
    a sample); the position is the number of events when the run is over. ``events`` is
    (times, kinds, index); ``plant_state`` is (x, v, u_applied, u_delivered, u_engaged,
    frozen, segment) as ``integrate_span`` reads it; ``samples`` is (t_s, v_ref_mps, bound_mps,
    line_end_m); ``plant`` is (coupler terms, settings, position table) of ``plant.kernel`` and
    ``numpy_loops.LOOPS``.
    """
    times, kinds, index = events
    x, v, u_app, u_del, u_eng, frozen, _ = plant_state
    t_samples_s, v_ref_mps, bound_mps, line_end_m = samples
    coupler, p, table, loops = plant
    last_k = -1
    while e < times.size:
        t_ms, kind, i = times[e], kinds[e], index[e]
        if kind == COMPUTE:
            return e, t_cur_ms, last_k, False
        if t_ms > t_cur_ms:
            integrate_span(plant_state, t_cur_ms, t_ms, coupler, p, table, loops)
            t_cur_ms = t_ms
        if kind == APPLY:
            apply_command(i, U, x, v, u_app, u_del, frozen, awaiting, p)
        elif kind == ENGAGE:
            u_eng[:] = awaiting[i]
        else:
            take_sample(
                i,
                t_samples_s[i],
                v_ref_mps[i],
                bound_mps,
                line_end_m,
                x,
                v,
                u_app,
                u_del,
                frozen,
                record,
                flags,
            )
            last_k = i
            if frozen.all():
                return times.size, t_cur_ms, last_k, True
        e += 1
    return e, t_cur_ms, last_k, False
