"""Machinery of the two particle swarms, IMPSO and PSO (paper section 4.2, Eqs. 6-8; model.md §9).

Particles in the unit cube with velocities, personal bests and bits (Eqs. 7-8); the clamped
velocity move. The solvers differ in their inertia, their move and what they learn.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass, fields, replace
from typing import ClassVar, Self

import numpy as np

from hstrain_cli.optim.common import SearchSpace, Solver, check_choices

__all__ = [
    "Swarm",
    "SwarmOptions",
    "SwarmSolver",
    "advance",
    "cognitive_social_velocity",
    "sample_bits",
    "velocity_limit",
]


@dataclass(frozen=True)
class SwarmOptions:
    """Options shared by both swarms.

    Attributes
    ----------
    w_max, w_min : float
        Largest and smallest inertia weight (model.md §7: 0.9 and 0.4).
    velocity_clamp : float
        Velocity limit of the continuous dimensions as a fraction of their range, in (0, 1];
        1.0 is model.md §9's clip at +-(upper - lower), i.e. no clamp inside the box.
    bit_velocity_limit : float
        Velocity limit of the bit dimensions (the argument of the sigmoid of Eq. 8); 1.0 caps
        the chance of a 1 at 0.73, 4.0 (binary-PSO usage) at 0.98.
    """

    w_max: float = 0.9
    w_min: float = 0.4
    velocity_clamp: float = 0.2
    bit_velocity_limit: float = 4.0

    def __post_init__(self) -> None:
        check_choices(self)
        if not 0.0 <= self.w_min <= self.w_max:
            raise ValueError(f"need 0 <= w_min <= w_max; got {self.w_min}, {self.w_max}")
        if not 0.0 < self.velocity_clamp <= 1.0:
            raise ValueError(f"velocity_clamp must lie in (0, 1]; got {self.velocity_clamp}")
        if not self.bit_velocity_limit > 0.0:
            raise ValueError(f"bit_velocity_limit must be > 0; got {self.bit_velocity_limit}")


def velocity_limit(space: SearchSpace, options: SwarmOptions) -> np.ndarray:
    """Velocity limit per dimension in unit-cube terms (the range of a dimension is 1)."""
    limit = np.full(space.dim, options.velocity_clamp)
    limit[space.bits] = options.bit_velocity_limit
    return limit


def sample_bits(velocity: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Bits 1.0 where rand < 1 / (1 + exp(-v)), else 0.0 (Eqs. 7-8)."""
    from scipy.special import expit  # scipy.special costs 0.2 s to import: only when tuning

    return (rng.random(velocity.shape) < expit(velocity)).astype(float)


def cognitive_social_velocity(
    x: np.ndarray,
    v: np.ndarray,
    w: float,
    best_x: np.ndarray,
    leader_x: np.ndarray,
    r1: np.ndarray,
    r2: np.ndarray,
    c1: float = 1.0,
    c2: float = 1.0,
) -> np.ndarray:
    """v <- w v + c1 r1 (p_i - x) + c2 r2 (p_g - x) (Eq. 6; Eq. 10 has c1 = c2 = 1)."""
    return w * v + c1 * r1 * (best_x - x) + c2 * r2 * (leader_x - x)


def advance(
    x: np.ndarray,
    velocity: np.ndarray,
    limit: np.ndarray,
    n_binary: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Clamp the velocity, move, clip to the unit cube and resample the bits (Eqs. 6-8).

    Returns
    -------
    x, v : ndarray (n, dim)
        New unit-cube positions (bits exactly 0.0 or 1.0) and the clamped velocities.
    """
    v = np.clip(velocity, -limit, limit)
    moved = np.clip(x + v, 0.0, 1.0)
    if n_binary:
        moved[:, -n_binary:] = sample_bits(v[:, -n_binary:], rng)
    return moved, v


@dataclass(frozen=True)
class Swarm:
    """Particles in the unit cube.

    Attributes
    ----------
    x, v : ndarray (n, dim)
        Positions and velocities.
    f : ndarray (n,)
        Fitness of the positions.
    best_x, best_f : ndarray (n, dim), (n,)
        Personal best positions and their fitness.
    """

    x: np.ndarray
    v: np.ndarray
    f: np.ndarray
    best_x: np.ndarray
    best_f: np.ndarray

    @property
    def leader(self) -> int:
        """Index of the particle holding the global best (first on ties)."""
        return int(np.argmin(self.best_f))

    def arrays(self) -> dict[str, np.ndarray]:
        """Every field by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def moved_to(self, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> Self:
        """This swarm after a move, personal bests updated on strict improvement."""
        better = f < self.best_f
        return replace(
            self,
            x=x,
            v=v,
            f=f,
            best_x=np.where(better[:, None], x, self.best_x),
            best_f=np.where(better, f, self.best_f),
        )


class SwarmSolver(Solver):
    """A particle swarm: uniform start, zero velocities, one move and evaluation per iteration."""

    options_type: ClassVar[type[SwarmOptions]]

    def _setup(self) -> None:
        self._limit = velocity_limit(self._space, self._options)
        self._inertia_used = np.nan

    def _start(self) -> None:
        """Uniform positions in the unit cube, fair random bits, zero velocities."""
        x = self._rng.random((self._size, self._space.dim))
        x[:, self._space.bits] = x[:, self._space.bits] < 0.5
        f = self._evaluate(self._space.to_real(x))
        self._swarm = self._initial_swarm(
            Swarm(x=x, v=np.zeros_like(x), f=f, best_x=x.copy(), best_f=f.copy())
        )

    @property
    def swarm(self) -> Swarm:
        """The particles after the last step (unit-cube positions; for inspection)."""
        return self._swarm

    def _initial_swarm(self, base: Swarm) -> Swarm:
        """The swarm a solver starts from, given the evaluated initial particles."""
        return base

    def _iterate(self) -> None:
        self._inertia_used = self._inertia(self._nit)
        x, v, choice = self._move(self._inertia_used)
        f = self._evaluate(self._space.to_real(x))
        self._swarm = self._learn(self._swarm, self._swarm.moved_to(x, v, f), choice)

    @abstractmethod
    def _inertia(self, k: int) -> float:
        """Inertia weight of the move from iteration k to k + 1."""

    @abstractmethod
    def _move(self, inertia: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """New positions and velocities (n, dim) and, for IMPSO, the strategy of each particle."""

    def _learn(self, before: Swarm, after: Swarm, choice: np.ndarray | None) -> Swarm:
        """Anything learnt from the move; plain PSO learns nothing beyond its bests."""
        return after

    def _mean_probabilities(self) -> np.ndarray | None:
        """Strategy probabilities averaged over particles, if the solver has strategies."""
        return None

    def _summary(self) -> tuple[float, float, np.ndarray | None]:
        return float(np.mean(self._swarm.f)), float(self._inertia_used), self._mean_probabilities()
