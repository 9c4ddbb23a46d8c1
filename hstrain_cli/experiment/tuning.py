"""The tuning problem of Eq. 35 for any tunable method, on one or several seeds (model.md §7).

A particle is a point of the method's :class:`~hstrain_cli.control.space.SearchSpace` (log10 of
log-scaled parameters, then the bits, e.g. impso-nftsm's neuron mask); the registry's
``params_from_flat`` turns it into controller parameters over the scenario's. All candidates of
a swarm run in one batch per seed realisation (train, network, sensor noise: common random
numbers); the fitness is the mean of Eq. 35 over the seeds, a diverging candidate counting
PENALTY on that seed. The seeds can run in parallel through an executor.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hstrain_cli.control.registry import get_method, proposed_method
from hstrain_cli.control.space import SearchSpace
from hstrain_cli.errors import HstrainError
from hstrain_cli.experiment.build import (
    ENGINE_BYTES_PER_SAMPLE_LOOP,
    Experiment,
    build_experiment,
    check_memory,
    loops_that_fit,
    prepare,
)
from hstrain_cli.experiment.engine import LoopGroup, run_batch
from hstrain_cli.experiment.executor import Executor, InlineExecutor
from hstrain_cli.experiment.metrics import fitness
from hstrain_cli.interrupts import plain_interrupts
from hstrain_cli.params import RangeError

__all__ = [
    "PENALTY",
    "TuningProblem",
    "search_space_for",
    "tuning_problem",
    "tuning_scenario",
    "tuning_seeds",
    "validate",
    "validation_seeds",
]

PENALTY = 1e12
"""Fitness of a diverged candidate: far above any finite run's sum of km/h errors."""


@dataclass(frozen=True)
class TuningProblem:
    """Batch fitness of Eq. 35 of one method, mean over seed realisations (model.md §7).

    Attributes
    ----------
    method : str
        The tuned method (a registry name).
    space : SearchSpace
        Its search space, scenario bounds applied, with the scenario's number of bits.
    base : dict
        The scenario's parameters of the method as flat keys; a particle overrides its
        dimensions.
    experiments : tuple of Experiment
        One realisation per tuning seed.
    compensation : bool
    executor : Executor
        Runs the seeds of a batch (inline by default); not part of the problem's identity.
    """

    method: str
    space: SearchSpace
    base: dict
    experiments: tuple[Experiment, ...]
    compensation: bool
    objective: Any = None
    """The ``[tune] objective`` weights (model.md §7); None: Eq. 35."""
    executor: Executor = field(default_factory=InlineExecutor, compare=False, repr=False)

    @property
    def experiment(self) -> Experiment:
        """The first seed's realisation."""
        return self.experiments[0]

    @property
    def names(self) -> tuple[str, ...]:
        """Coordinate names."""
        return self.space.names

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """Optimiser bounds (log10 for log-scaled dimensions)."""
        return self.space.bounds()

    @property
    def binary(self) -> int:
        """Number of trailing bit coordinates."""
        return self.space.bits

    @property
    def dim(self) -> int:
        """Length of a particle."""
        return self.space.dim

    @property
    def seeds(self) -> tuple[int, ...]:
        """The tuning seeds."""
        return tuple(e.seed for e in self.experiments)

    def flat_for(self, x: np.ndarray) -> dict:
        """The flat ``[controllers.<method>]`` keys a particle stands for."""
        return {**self.base, **self.space.decode(x)}

    def params_for(self, x: np.ndarray):
        """The controller parameters a particle stands for."""
        return get_method(self.method).params_from_flat(self.flat_for(x))

    def on_seed(self, k: int) -> TuningProblem:
        """The single-seed problem of the k-th tuning seed (inline)."""
        return dataclasses.replace(
            self, experiments=(self.experiments[k],), executor=InlineExecutor()
        )

    def simulate(self, X: np.ndarray, k: int = 0):
        """Run every particle of X (P, dim) as one batch on seed k; the SimulationResult."""
        params = tuple(self.params_for(x) for x in np.atleast_2d(X))
        group = LoopGroup(self.method, params, "candidate", self.compensation)
        with plain_interrupts():
            return run_batch(self.experiments[k], [group])

    def per_seed(self, X: np.ndarray) -> np.ndarray:
        """Eq. 35 of every particle on every seed, shape (seeds, P).

        With fewer seeds than the executor has slots, each seed's batch is cut into parts run
        side by side, and so is a batch too large for memory (``part_limit``): a loop's run
        does not depend on the others in its batch, so the numbers are the same.
        """
        X = np.atleast_2d(X)
        seeds = len(self.experiments)
        count = batch_parts(len(X), seeds, self.executor.slots)
        count = max(count, -(-len(X) // part_limit(self.experiment, self.executor.slots)))
        parts = np.array_split(np.arange(len(X)), count)
        items = [(self.on_seed(k), X[part]) for k in range(seeds) for part in parts]
        results = self.executor.map(single_seed_fitness, items)
        return np.array(
            [np.concatenate(results[k * len(parts) : (k + 1) * len(parts)]) for k in range(seeds)]
        )

    def fun(self, X: np.ndarray) -> np.ndarray:
        """Mean Eq. 35 over the seeds for every particle, shape (P,)."""
        return self.per_seed(X).mean(axis=0)


MIN_PART = 16
"""Fewest candidates in a part of a split batch: a batch costs a fixed time per computation
whatever its size (docs/performance.md), so small parts waste the slots they take."""


def batch_parts(candidates: int, seeds: int, slots: int) -> int:
    """Parts to cut each seed's batch into so that ``seeds`` x parts fit in ``slots`` (at least
    one, none smaller than MIN_PART candidates): more items than slots would add a round."""
    return max(1, min(slots // seeds, candidates // MIN_PART))


def part_limit(experiment: Experiment, slots: int) -> int:
    """Most candidates in one part of a batch so that ``slots`` parts running at once fit in
    the memory limit: a tune keeps only each part's fitness, so its series are the engine's
    (``ENGINE_BYTES_PER_SAMPLE_LOOP``) and a swarm of any size runs in bounded memory."""
    T_ms = experiment.scenario.network.sampling_period_ms
    fit = loops_that_fit(experiment.horizon_s, T_ms, ENGINE_BYTES_PER_SAMPLE_LOOP) // slots
    if fit < 1:
        check_memory(experiment.horizon_s, T_ms, slots, ENGINE_BYTES_PER_SAMPLE_LOOP)
    return max(fit, 1)


def single_seed_fitness(item: tuple[TuningProblem, np.ndarray]) -> np.ndarray:
    """Eq. 35 of a batch on a single-seed problem; diverged candidates get PENALTY."""
    problem, X = item
    return fitness(problem.simulate(X), PENALTY, problem.objective)


def search_space_for(scenario, method: str) -> SearchSpace:
    """The method's registry search space with ``[tune.bounds.<method>]`` and the scenario's
    ``[tune] max_neurons`` bits applied; HstrainError for an untunable method."""
    space = get_method(method).search_space
    if space is None:
        raise HstrainError(f"--method: {method} has no parameters to tune")
    return space.with_bounds(scenario.tune.bounds_of(method)).with_bits(scenario.tune.max_neurons)


def tuning_seeds(seed: int, k: int) -> tuple[int, ...]:
    """The K tuning seeds of a tune started with ``seed``: seed, seed + 1, ..."""
    return tuple(range(seed, seed + k))


def validation_seeds(seed: int, k: int, n: int) -> tuple[int, ...]:
    """The n held-out seeds after the K tuning seeds."""
    return tuple(range(seed + k, seed + k + n))


def check_corners(problem: TuningProblem, scenario) -> None:
    """Both corners of the box must give valid parameters (one line naming the bounds)."""
    for corner in (0, 1):
        x = np.array([b[corner] for b in problem.bounds])
        try:
            problem.params_for(x)
        except RangeError as exc:
            raise HstrainError(
                f"{scenario.origin.path}: tune.bounds.{problem.method}.{exc.key}: the search "
                f"space reaches invalid values ({exc.message})"
            ) from None


def tuning_scenario(scenario):
    """The scenario with its horizon set to ``[tune] duration_s`` (when given)."""
    horizon = scenario.tune.duration_s
    if horizon is None:
        return scenario
    simulation = dataclasses.replace(scenario.simulation, duration_s=horizon)
    return dataclasses.replace(scenario, simulation=simulation)


def validate(
    problem: TuningProblem,
    scenario,
    x: np.ndarray,
    seeds,
    on_done: Callable[[int], None] | None = None,
) -> list[float]:
    """Eq. 35 of the particle ``x`` on each of ``seeds`` (held out from the tune), on the tuning
    horizon, through the problem's executor (which also draws each seed's realisation);
    ``on_done(n)`` after each of them (n done so far)."""
    bare = dataclasses.replace(problem, experiments=(), executor=InlineExecutor())
    items = [(bare, tuning_scenario(scenario), s, x) for s in seeds]
    done = itertools.count(1)
    report = None if on_done is None else (lambda index, value: on_done(next(done)))
    return [float(v[0]) for v in problem.executor.map(held_out_fitness, items, on_done=report)]


def held_out_fitness(item: tuple[TuningProblem, object, int, np.ndarray]) -> np.ndarray:
    """Eq. 35 of one particle on the realisation of one seed, drawn here (``validate``)."""
    problem, scenario, seed, x = item
    experiment = build_experiment(scenario, seed, 1)
    return single_seed_fitness((dataclasses.replace(problem, experiments=(experiment,)), x[None]))


def tuning_problem(
    scenario,
    seed: int | None = None,
    *,
    method: str | None = None,
    seeds: int | None = None,
    executor: Executor | None = None,
) -> TuningProblem:
    """The Eq. 35 problem of ``method`` (default: the proposed one) on ``scenario`` over
    ``seeds`` (default ``[tune] seeds``) realisations from ``seed``; a batch of any size runs
    in parts that fit in memory (``part_limit``)."""
    tune = scenario.tune
    method = method or proposed_method().name
    scenario = tuning_scenario(scenario)
    first = scenario.seed if seed is None else seed
    problem = TuningProblem(
        method=method,
        space=search_space_for(scenario, method),
        base=get_method(method).params_to_flat(scenario.controller_params(method)),
        experiments=tuple(
            prepare(build_experiment(scenario, s)) for s in tuning_seeds(first, seeds or tune.seeds)
        ),
        compensation=scenario.compensates(method),
        objective=tune.objective,
        executor=executor or InlineExecutor(),
    )
    check_corners(problem, scenario)
    return problem
