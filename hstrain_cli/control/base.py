"""The controller interface shared by every method (model.md §8) and the observation it receives."""

from __future__ import annotations

import dataclasses
import functools
import typing
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hstrain_cli.plant.kernel import actuate_batch

__all__ = [
    "ActuatorLimit",
    "Controller",
    "Observation",
    "ReferenceLike",
    "Stopwatch",
    "field_types",
    "per_loop_arrays",
]


class ReferenceLike(Protocol):
    """A desired trajectory: position, speed and acceleration at times t (s, any shape)."""

    def at(self, t_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (x_d in m, v_d in m/s, a_d in m/s^2) at t_s."""
        ...


@dataclass(frozen=True, eq=False)
class ActuatorLimit:
    """What the actuator applies for commands u (N/kN, (B,)) at speeds v (m/s, (B,)), as the
    ATO knows it: the envelope of model.md §4 with the nominal train's mass.

    ``settings`` is the array of ``plant.kernel.plant_settings``, which compiled callers read
    directly; a call is ``plant.kernel.actuate_batch``, bit for bit ``plant.actuator.actuate``.
    """

    settings: np.ndarray

    def __call__(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return actuate_batch(np.ascontiguousarray(u), np.ascontiguousarray(v), self.settings)


@dataclass(frozen=True)
class Observation:
    """What the ATO knows at one of its computations, for a (sub-)batch of B loops.

    Attributes
    ----------
    t_s : float
        ATO computation time on the simulation clock, s; the reference is evaluated on it.
        (The ATO's clock error after correction enters through the measured delays.)
    x_m, v_mps : ndarray (B,)
        Newest received sample of position (m) and speed (m/s).
    sample_dt_s : float
        Time between this sample and the previously used one, s (for finite differences).
    prev_v_mps : ndarray (B,)
        Speed of the previously used sample (m/s); equals v_mps at the first computation.
    u_held_nkn : ndarray (B,)
        Command the actuator reported holding when the sample was taken (N/kN).
    tau_sc_s : float
        Measured age of the sample at computation time (feedback delay plus ATO wait), s.
    tau_ca_pred_s : float
        Predicted forward delay of the command now computed (model.md §5), s.
    pending_u_nkn : ndarray (B, m)
        Commands sent earlier whose predicted application lies after the sample instant.
    pending_at_s : ndarray (m,)
        Their predicted application times, relative to the sample instant, s (increasing).
    x_ref_m, v_ref_mps, a_ref_mps2 : ndarray (B,)
        Reference at t_s (what a controller without compensation tracks).
    reference : ReferenceLike
        The reference itself, for a controller that predicts ahead (model.md §5).
    eta : float
        Acceleration coefficient, (m/s^2)/(N/kN), nominal (model.md §1).
    actuator_limit : ActuatorLimit, optional
        What the actuator applies for command u at speed v, as the ATO knows it (the nominal
        train's envelope, model.md §4); None if unknown.
    reference_ahead : (float, float, float), optional
        ``reference.at(t_s + tau_ca_pred_s)``, the reference at the command's predicted
        application time (what a compensating controller tracks, model.md §5), when the
        engine has tabulated it; None: evaluate it on ``reference``.
    """

    t_s: float
    x_m: np.ndarray
    v_mps: np.ndarray
    sample_dt_s: float
    prev_v_mps: np.ndarray
    u_held_nkn: np.ndarray
    tau_sc_s: float
    tau_ca_pred_s: float
    pending_u_nkn: np.ndarray
    pending_at_s: np.ndarray
    x_ref_m: np.ndarray
    v_ref_mps: np.ndarray
    a_ref_mps2: np.ndarray
    reference: ReferenceLike
    eta: float
    actuator_limit: ActuatorLimit | None = None
    reference_ahead: tuple[float, float, float] | None = None


class Controller(Protocol):
    """One method for a group of B loops; state lives in arrays with the batch axis first.

    A controller that compiles its step keeps its NumPy step as the reference behind a boolean
    attribute ``compiled``, which ``run_batch(..., compiled=False)`` sets to False.
    """

    name: str

    def reset(self, batch: int) -> None:
        """Allocate and clear the state of `batch` loops."""
        ...

    def step(self, obs: Observation) -> np.ndarray:
        """Return the command u (N/kN), shape (B,), for one ATO computation."""
        ...

    def resistance_estimate(self) -> np.ndarray:
        """Resistance (N/kN, shape (B,)) the last step used, for logging as f_hat."""
        ...

    def signals(self) -> dict[str, np.ndarray]:
        """Extra per-loop signals of the last step, by name (e.g. the sliding surface ``s``);
        the method's registry entry lists the names."""
        ...


@functools.cache
def field_types(cls) -> dict[str, object]:
    """Field name -> type hint of a parameter dataclass (read once per class: callers must not
    change the returned table)."""
    found = typing.get_type_hints(cls)
    return {f.name: found[f.name] for f in dataclasses.fields(cls)}


def per_loop_arrays(
    params, batch: int, method: str, skip: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    """Every numeric field of a parameter dataclass as a (batch,) float array.

    ``params`` holds one parameter object per loop; a single object serves every loop.
    """
    if len(params) not in (1, batch):
        raise ValueError(f"{method}: {len(params)} parameter sets for a batch of {batch} loops")
    return {
        f.name: np.broadcast_to(np.array([getattr(p, f.name) for p in params], float), (batch,))
        for f in dataclasses.fields(params[0])
        if f.name not in skip
    }


class Stopwatch:
    """Time between successive calls, s; 0 at the first call (adaptation laws integrate it)."""

    def __init__(self) -> None:
        self.last_s: float | None = None

    def elapsed(self, t_s: float) -> float:
        """Seconds since the previous call, and remember t_s."""
        elapsed = 0.0 if self.last_s is None else t_s - self.last_s
        self.last_s = t_s
        return elapsed
