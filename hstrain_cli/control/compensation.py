"""Delay compensation: the ATO's state prediction over tau_sc + tau_ca_hat (model.md §5).

The sampled state is propagated with the ATO's own nominal model, v' = eta (u - f_hat),
under the command the actuator held at the sample and then the commands still in flight, each
switched in at its predicted application time.
"""

from __future__ import annotations

import numpy as np

from hstrain_cli.control.base import Observation

__all__ = ["application_time", "constant_accel", "predict_state", "reference_ahead"]

NO_ACTUATOR = np.empty(0)
"""The kernel's actuator settings when the actuator is unknown (no envelope applied)."""


def application_time(t_s, tau_ca_pred_s):
    """ATO time at which a command computed at t_s is predicted to apply, s (any shape)."""
    return t_s + tau_ca_pred_s


def reference_ahead(obs: Observation) -> tuple[float, float, float]:
    """(x_d, v_d, a_d) at the predicted application time of the command now computed: the
    engine's tabulated ``obs.reference_ahead``, else evaluated on ``obs.reference``."""
    if obs.reference_ahead is not None:
        return obs.reference_ahead
    ahead = obs.reference.at(application_time(obs.t_s, obs.tau_ca_pred_s))
    return tuple(float(a) for a in ahead)


def predict_state(obs: Observation, f_hat: np.ndarray):
    """Predicted (x, v) at the command's application time (model.md §5), each of shape (B,).

    Over the horizon (a few hundred ms) the resistance estimate is held at its value at the
    sampled speed, ``f_hat`` (N/kN, (B,)), so each piece under a constant command is a
    constant-acceleration motion, integrated exactly. A command in flight enters as the
    actuator will apply it at the predicted speed (``obs.actuator_limit``): a prediction that
    ignored the traction envelope would expect a saturated train to surge and brake it.
    ``kernel.predict_states`` computes the same numbers, bit for bit, inside the compiled
    NFTSM step.
    """
    horizon = obs.tau_sc_s + obs.tau_ca_pred_s
    x, v, u = obs.x_m, obs.v_mps, obs.u_held_nkn
    t = 0.0
    for k, at in enumerate(obs.pending_at_s):
        if at >= horizon:
            break
        if at > t:
            x, v = constant_accel(x, v, obs.eta * (u - f_hat), at - t)
            t = at
        u = obs.pending_u_nkn[:, k]
        if obs.actuator_limit is not None:
            u = obs.actuator_limit(u, v)
    if horizon > t:
        x, v = constant_accel(x, v, obs.eta * (u - f_hat), horizon - t)
    return x, v


def constant_accel(x, v, a, dt: float):
    """Motion under constant acceleration a for dt; a braking train stops at v = 0 and stays
    there (it does not roll back, model.md §2), so it moves only until v / |a|."""
    braking = a < 0
    t = np.where(braking, np.minimum(dt, v / np.where(braking, -a, 1.0)), dt)
    return x + v * t + 0.5 * a * t * t, np.maximum(v + a * t, 0.0)
