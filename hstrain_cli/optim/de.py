"""Differential evolution: scipy's solver, one generation per step (docs/impso.md, "de").

``scipy.optimize.differential_evolution``'s solver class is driven one generation at a time
with ``vectorized=True`` (each generation is one batch of the objective, hence
``updating="deferred"``), bits as ``integrality`` on (0, 1), ``polish`` off and no tolerance
stop. The population is exactly ``swarm`` members: a Latin hypercube drawn from the run's
Generator and passed as ``init``. Step 1 evaluates the initial population and the first
generation, so ``swarm * (iterations + 1)`` evaluations in all, as for the swarms.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from hstrain_cli.optim.common import Solver, check_choices

__all__ = ["DEOptions", "DESolver", "latin_hypercube"]

Strategy = Literal[
    "best1bin",
    "best1exp",
    "rand1bin",
    "rand1exp",
    "rand2bin",
    "rand2exp",
    "randtobest1bin",
    "randtobest1exp",
    "currenttobest1bin",
    "currenttobest1exp",
    "best2bin",
    "best2exp",
]


@dataclass(frozen=True)
class DEOptions:
    """Options of differential evolution (scipy's defaults).

    Attributes
    ----------
    strategy : str
        scipy's mutation/crossover strategy (default "best1bin").
    mutation : float or (float, float)
        Differential weight F, or a (min, max) range dithered per generation (default (0.5, 1)).
    recombination : float
        Crossover probability CR in [0, 1] (default 0.7).
    """

    strategy: Strategy = "best1bin"
    mutation: float | tuple[float, float] = (0.5, 1.0)
    recombination: float = 0.7

    def __post_init__(self) -> None:
        check_choices(self)
        scales = self.mutation if isinstance(self.mutation, tuple) else (self.mutation,)
        if not all(0.0 <= m < 2.0 for m in scales) or sorted(scales) != list(scales):
            raise ValueError(
                f"mutation must be in [0, 2), a range low <= high; got {self.mutation}"
            )
        if not 0.0 <= self.recombination <= 1.0:
            raise ValueError(f"recombination must lie in [0, 1]; got {self.recombination}")


def latin_hypercube(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """n points in the unit cube, one in each of n equal slices of every dimension.

    Drawn from ``rng`` itself: ``scipy.stats.qmc`` derives its own generator from the seed
    sequence, which a generator restored from a checkpoint does not have.
    """
    slices = rng.permuted(np.tile(np.arange(n), (dim, 1)), axis=1).T
    return (slices + rng.random((n, dim))) / n


class DESolver(Solver):
    """scipy differential evolution, one generation per ``step()``; parameters as Solver."""

    name = "de"
    options_type = DEOptions
    min_swarm = 5

    def _setup(self) -> None:
        space, opts = self._space, self._options
        integral = np.zeros(space.dim, dtype=bool)
        integral[space.bits] = True
        unit = latin_hypercube(self._size, space.dim, self._rng)
        # Bits start uniform over scipy's integral range (-0.5, 1.5), so half round to each value.
        low = np.where(integral, -0.5, space.lower)
        high = np.where(integral, 1.5, space.upper)
        from scipy.optimize._differentialevolution import DifferentialEvolutionSolver

        self._de = DifferentialEvolutionSolver(
            lambda x: self._evaluate(x.T),
            space.bounds(),
            strategy=opts.strategy,
            maxiter=self._iterations,
            popsize=1,
            tol=0.0,
            mutation=opts.mutation,
            recombination=opts.recombination,
            rng=self._rng,
            polish=False,
            init=low + unit * (high - low),
            atol=0.0,
            updating="deferred",
            vectorized=True,
            integrality=integral if space.n_binary else None,
        )

    def _start(self) -> None:
        """Nothing: scipy evaluates the initial population in the first generation's call."""

    def _iterate(self) -> None:
        try:
            next(self._de)
        except RuntimeError as exc:  # scipy wraps the objective's ValueError
            if isinstance(exc.__cause__, ValueError):
                raise exc.__cause__ from None
            raise

    def _summary(self) -> tuple[float, float, None]:
        return float(np.mean(self._de.population_energies)), np.nan, None
