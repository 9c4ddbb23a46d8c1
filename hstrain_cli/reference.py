"""Reference trajectories: multi-mode (traction/cruise/coast/brake) and sine (model.md §11).

x_d is the exact integral of v_d: the multi-mode profile is tabulated with a_d linear inside
each cell, so v_d is piecewise quadratic and x_d piecewise cubic, evaluated in closed form.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from hstrain_cli.params import RangeError, check_ranges, ranged
from hstrain_cli.plant.actuator import ActuatorParams, brake_limit_kn, traction_limit_kn
from hstrain_cli.plant.line import LineSpec, Segment, segment_table
from hstrain_cli.plant.resistance import davis_resistance
from hstrain_cli.plant.train import NOMINAL_DAVIS, Train, TrainSpec, build_plant, realise_train
from hstrain_cli.units import KMH_PER_MPS, G

__all__ = [
    "MODES",
    "MultiModeSpec",
    "Phase",
    "PhaseError",
    "SineReference",
    "SineSpec",
    "TabulatedReference",
    "build_reference",
    "first_infeasible_phase",
    "first_speed_limit_exceeded",
    "initial_state",
    "nominal_reference",
    "reference_for",
]

MODES = ("traction", "cruise", "coast", "brake")
GRID_DT_S = 0.01
MAX_PHASE_S = 7200.0
FEASIBILITY_SLACK_NKN = 0.05
"""Demand may exceed the envelope by this much (the grid's one-step lag at margin 1)."""
SPEED_TOLERANCE_MPS = 0.1 / KMH_PER_MPS
"""A phase whose target lies this close to the speed it starts at is empty, not an error."""


class PhaseError(ValueError):
    """A multi-mode phase that cannot be tabulated; ``index`` is its 0-based position."""

    def __init__(self, index: int, message: str):
        super().__init__(message)
        self.index = index


@dataclass(frozen=True)
class Phase:
    """One phase of a multi-mode reference; which fields apply depends on the mode."""

    mode: str = ranged(choices=MODES)
    to_kmh: float | None = ranged(None, ge=0, le=400)
    accel: float | None = ranged(None, gt=0)
    decel: float | None = ranged(None, gt=0)
    duration_s: float | None = ranged(None, gt=0)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class MultiModeSpec:
    """``kind = "multi-mode"``: phases in order, joined with jerk ``jerk`` (m/s^3)."""

    phases: tuple[Phase, ...]
    jerk: float = ranged(0.5, gt=0)
    envelope_margin: float = ranged(0.8, gt=0, le=1)
    allow_infeasible: bool = False

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class SineSpec:
    """``kind = "sine"``: v_d = mean - amplitude cos(2 pi t / period), so v_d'(0) = 0."""

    mean_kmh: float = ranged(ge=0, le=400)
    amplitude_kmh: float = ranged(ge=0)
    period_s: float = ranged(gt=0)
    duration_s: float = ranged(gt=0)
    allow_infeasible: bool = False

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.amplitude_kmh > self.mean_kmh:
            raise RangeError(
                "amplitude_kmh",
                f"must be in [0, mean_kmh = {self.mean_kmh:g}] so the speed stays >= 0, "
                f"got {self.amplitude_kmh!r}",
            )


@dataclass(frozen=True)
class TabulatedReference:
    """A reference on a uniform grid with a_d linear in each cell (exact x_d, v_d).

    ``phase`` gives the index of the phase each cell belongs to.
    """

    dt_s: float
    x_m: np.ndarray
    v_mps: np.ndarray
    a_mps2: np.ndarray
    phase: np.ndarray

    @property
    def duration_s(self) -> float:
        """Time of the last grid point."""
        return self.dt_s * (self.v_mps.size - 1)

    def at(self, t_s):
        """(x_d, v_d, a_d) at times t_s (any shape); the final state is held after the end."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        i = np.minimum((t / self.dt_s).astype(int), self.v_mps.size - 2)
        tau = t - i * self.dt_s
        a0, a1 = self.a_mps2[i], self.a_mps2[i + 1]
        jerk = (a1 - a0) / self.dt_s
        v = self.v_mps[i] + a0 * tau + 0.5 * jerk * tau**2
        x = self.x_m[i] + self.v_mps[i] * tau + 0.5 * a0 * tau**2 + jerk * tau**3 / 6.0
        beyond = np.asarray(t_s, dtype=float) - t
        return x + self.v_mps[-1] * beyond, v, np.where(beyond > 0, 0.0, a0 + jerk * tau)


@dataclass(frozen=True)
class SineReference:
    """v_d(t) = m - A cos(w t), x_d(t) = x0 + m t - (A / w) sin(w t) (model.md §11 `sine`)."""

    spec: SineSpec
    x0_m: float

    @property
    def duration_s(self) -> float:
        """Length of the run."""
        return self.spec.duration_s

    def at(self, t_s):
        """(x_d, v_d, a_d) at times t_s."""
        t = np.asarray(t_s, dtype=float)
        m = self.spec.mean_kmh / KMH_PER_MPS
        amp = self.spec.amplitude_kmh / KMH_PER_MPS
        w = 2.0 * np.pi / self.spec.period_s
        return (
            self.x0_m + m * t - amp / w * np.sin(w * t),
            m - amp * np.cos(w * t),
            amp * w * np.sin(w * t),
        )


def level_traction_accel(
    v_mps: float, actuator: ActuatorParams, eta: float, weight_kn: float
) -> float:
    """Acceleration the traction envelope gives on level track at speed v, m/s^2 (model.md §4)."""
    u_max = traction_limit_kn(v_mps, actuator) * 1000.0 / weight_kn
    return eta * (u_max - float(davis_resistance(v_mps, *NOMINAL_DAVIS)))


def phase_target(phase: Phase, v: float, margin: float, actuator, eta, weight_kn) -> float:
    """Acceleration a phase asks for at speed v, before the jerk limit (model.md §11)."""
    if phase.mode == "traction":
        return min(phase.accel, margin * level_traction_accel(v, actuator, eta, weight_kn))
    if phase.mode == "coast":
        return -eta * float(davis_resistance(v, *NOMINAL_DAVIS))
    if phase.mode == "brake":
        return -phase.decel
    return 0.0


def check_reachable(index, phase, v, target_v, margin, actuator, eta, weight_kn) -> None:
    """A traction phase must speed up, a brake phase slow down, to a speed the envelope allows."""
    start, to = v * KMH_PER_MPS, phase.to_kmh
    if phase.mode == "traction" and target_v < v - SPEED_TOLERANCE_MPS:
        raise PhaseError(
            index, f"traction phase cannot slow the train from {start:g} to {to:g} km/h; use brake"
        )
    if phase.mode == "brake" and target_v > v + SPEED_TOLERANCE_MPS:
        raise PhaseError(
            index, f"brake phase cannot speed the train up from {start:g} to {to:g} km/h"
        )
    if (
        phase.mode == "traction"
        and target_v > v + SPEED_TOLERANCE_MPS
        and margin * level_traction_accel(target_v, actuator, eta, weight_kn) <= 0.0
    ):
        raise PhaseError(
            index,
            f"traction phase never reaches {to:g} km/h: the traction envelope gives no "
            "acceleration on level track at that speed",
        )


@functools.lru_cache(maxsize=16)
def tabulate_multimode(
    spec: MultiModeSpec,
    v0_mps: float,
    x0_m: float,
    actuator: ActuatorParams,
    eta: float,
    weight_kn: float,
) -> TabulatedReference:
    """Integrate the phases with the jerk limit so that a_d is continuous (model.md §11).

    A pure function of its arguments, the same for every seed of a scenario: tabulated once per
    process (a Python loop of ~0.3 s) and shared, its arrays read-only.
    """
    dt, j = GRID_DT_S, spec.jerk
    v, a = v0_mps, 0.0
    vs, acc, ph = [v], [a], []
    for index, phase in enumerate(spec.phases):
        steps, settling = 0, False
        target_v = None if phase.to_kmh is None else phase.to_kmh / KMH_PER_MPS
        n_steps = None if phase.duration_s is None else round(phase.duration_s / dt)
        if target_v is not None:
            check_reachable(
                index, phase, v, target_v, spec.envelope_margin, actuator, eta, weight_kn
            )
        while True:
            if target_v is not None:
                gap = target_v - v
                settling = settling or abs(gap) <= a * a / (2.0 * j) + abs(a) * dt or gap * a < 0
                if settling and abs(a) <= j * dt:
                    break
                goal = (
                    0.0
                    if settling
                    else phase_target(phase, v, spec.envelope_margin, actuator, eta, weight_kn)
                )
            else:
                if steps >= n_steps:
                    break
                goal = phase_target(phase, v, spec.envelope_margin, actuator, eta, weight_kn)
            if steps * dt > MAX_PHASE_S:
                raise PhaseError(index, f"{phase.mode} phase never reaches {phase.to_kmh:g} km/h")
            a_new = a + min(max(goal - a, -j * dt), j * dt)  # plain floats: fast
            v = v + 0.5 * dt * (a + a_new)
            if v <= 0.0:  # a stopped reference stays stopped: no deceleration at rest
                v, a_new = 0.0, max(a_new, 0.0)
            a = a_new
            vs.append(v)
            acc.append(a)
            ph.append(index)
            steps += 1
    while a != 0.0:  # end at a_d = 0, as held after the end, without breaking the jerk limit
        a_new = a + min(max(-a, -j * dt), j * dt)
        v = max(v + 0.5 * dt * (a + a_new), 0.0)
        a = a_new
        vs.append(v)
        acc.append(a)
        ph.append(ph[-1] if ph else 0)
    v_arr = np.asarray(vs)
    a_arr = np.asarray(acc)
    dx = dt * 0.5 * (v_arr[1:] + v_arr[:-1]) - dt**2 * (a_arr[1:] - a_arr[:-1]) / 12.0
    x_arr = x0_m + np.concatenate([[0.0], np.cumsum(dx)])
    table = (x_arr, v_arr, a_arr, np.asarray(ph + [ph[-1] if ph else 0]))
    for array in table:
        array.setflags(write=False)
    return TabulatedReference(dt, *table)


def build_reference(
    spec, v0_mps: float, x0_m: float, actuator: ActuatorParams, eta: float, mass_kg: float
):
    """The reference object for a scenario's ``[reference]`` spec."""
    if isinstance(spec, SineSpec):
        return SineReference(spec, x0_m)
    return tabulate_multimode(spec, v0_mps, x0_m, actuator, eta, mass_kg * G / 1000.0)


def first_infeasible_phase(reference, plant, actuator: ActuatorParams) -> int | None:
    """Index of the first phase whose demand exceeds the traction or brake envelope, or None.

    The demand is u = a_d / eta + f0 + ramp/curve/tunnel resistance at x_d for the nominal
    train (its mean unit resistance, model.md §2), checked every 0.1 s of the reference.
    """
    t = np.arange(0.0, reference.duration_s, 0.1)
    x_d, v_d, a_d = reference.at(t)
    eta = plant.train.eta
    weight_kn = plant.train.nominal_mass_kg * G / 1000.0
    demand = a_d / eta + plant.basic_resistance(v_d) + plant.position_resistance(x_d)
    mass_kg = plant.train.nominal_mass_kg
    u_max = np.array([traction_limit_kn(v, actuator) for v in v_d.tolist()]) * 1000.0 / weight_kn
    u_min = np.array([-brake_limit_kn(v, actuator, mass_kg) for v in v_d.tolist()])
    u_min *= 1000.0 / weight_kn
    slack = FEASIBILITY_SLACK_NKN
    bad = np.flatnonzero((demand > u_max + slack) | (demand < u_min - slack))
    if bad.size == 0:
        return None
    if isinstance(reference, TabulatedReference):
        return int(reference.phase[min(int(t[bad[0]] / reference.dt_s), reference.phase.size - 1)])
    return 0


def first_speed_limit_exceeded(reference, line: LineSpec) -> int | None:
    """Index into ``line.speed_limits`` of the first limit v_d exceeds at x_d, or None."""
    if not line.speed_limits:
        return None
    which = segment_table(
        [Segment(seg.start_m, seg.end_m, i) for i, seg in enumerate(line.speed_limits)], -1.0
    )
    t = np.arange(0.0, reference.duration_s, 0.1)
    x_d, v_d, _ = reference.at(t)
    index = which.lookup(x_d).astype(int)
    limits = np.array([seg.value for seg in line.speed_limits] + [np.inf])
    over = np.flatnonzero(v_d * KMH_PER_MPS > limits[index] + 1e-6)
    return None if over.size == 0 else int(index[over[0]])


def initial_state(train: Train, initial_speed_kmh: float) -> tuple[float, float]:
    """x(0) = n L_car (the rear at the origin, model.md §2) and v(0) in m/s."""
    return train.masses_kg.size * train.car_length_m, initial_speed_kmh / KMH_PER_MPS


def reference_for(spec, train: Train, initial_speed_kmh: float, actuator: ActuatorParams):
    """The reference of ``spec`` for ``train``, starting at its initial state."""
    x0, v0 = initial_state(train, initial_speed_kmh)
    return build_reference(spec, v0, x0, actuator, train.eta, train.nominal_mass_kg)


def nominal_reference(train: TrainSpec, line: LineSpec, spec, actuator: ActuatorParams):
    """The reference for the nominal train and the index of its first infeasible phase (or None).

    Every car nominal (50 t, Table 1 Davis), so the check does not depend on a seed's draws.
    """
    nominal = realise_train(dataclasses.replace(train, randomize=False), np.random.default_rng(0))
    reference = reference_for(spec, nominal, train.initial_speed_kmh, actuator)
    return reference, first_infeasible_phase(reference, build_plant(nominal, line), actuator)
