"""What every optimiser shares (model.md §7, 9): the box, evaluation, history, results, checkpoints.

A :class:`Solver` is one run advanced one iteration per ``step()``. Every optimiser works in the
unit cube of its box and spends ``swarm`` evaluations per iteration plus ``swarm`` for its initial
population, so ``swarm * (iterations + 1)`` in all. The base class evaluates (through one
function that checks shapes, clips into the box and sanitises), keeps the best point ever
evaluated, the history and the callback, and writes checkpoints as a *replay*: the generator's
initial state, the settings and every fitness value seen, in an ``.npz`` without pickle.
``load_state`` rebuilds the run and feeds it those values instead of calling the objective, so the
resumed run is the uninterrupted one bit for bit, whatever state a library keeps inside
(docs/impso.md, "Checkpoints").
"""

from __future__ import annotations

import hashlib
import json
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import (
    TYPE_CHECKING,
    Any,
    ClassVar,
    Literal,
    Self,
    get_args,
    get_origin,
    get_type_hints,
)

import numpy as np

if TYPE_CHECKING:
    import pandas as pd
    from scipy.optimize import OptimizeResult

from hstrain_cli.atomic import atomic_write

__all__ = [
    "BAD_FITNESS",
    "HISTORY_COLUMNS",
    "N_STRATEGIES",
    "BoundHit",
    "Callback",
    "check_choices",
    "IterationState",
    "Objective",
    "SearchSpace",
    "Solver",
    "evaluate",
    "generator_from_state",
    "near_bounds",
    "read_checkpoint",
    "sanitise_fitness",
    "search_space",
    "write_checkpoint",
]

BAD_FITNESS = 1e150
"""Fitness given to a non-finite objective value: worse than any value an objective should
report, yet small enough that its square (the variance of Eq. 16) stays finite."""

HISTORY_COLUMNS = (
    "iteration",
    "best_fitness",
    "mean_fitness",
    "inertia",
    "p_s1",
    "p_s2",
    "p_s3",
    "p_s4",
)
N_STRATEGIES = 4
CHECKPOINT_FORMAT = "hstrain-optim-checkpoint/2"
NEAR_BOUND = 0.01
"""A coordinate within this fraction of its range from a bound is reported by ``near_bounds``."""

Objective = Callable[[np.ndarray], np.ndarray]


def check_choices(options: Any) -> None:
    """Raise ValueError naming the allowed values if a ``Literal`` field of ``options`` is off."""
    for name, hint in get_type_hints(type(options)).items():
        if get_origin(hint) is Literal and getattr(options, name) not in get_args(hint):
            allowed = ", ".join(repr(a) for a in get_args(hint))
            raise ValueError(f"{name} must be one of {allowed}; got {getattr(options, name)!r}")


@dataclass(frozen=True)
class IterationState:
    """What a callback sees after one iteration.

    Attributes
    ----------
    iteration : int
        Iterations completed (1 after the first move of the swarm).
    x : ndarray (dim,)
        Best position found so far, in the objective's units.
    fun : float
        Its fitness.
    mean_fun : float
        Mean fitness of the current population (swarm positions, DE members, CMA-ES samples).
    inertia : float
        Inertia weight used in this iteration; NaN for DE and CMA-ES.
    probabilities : ndarray (4,) or None
        IMPSO strategy probabilities (S1..S4) averaged over particles; None otherwise.
    """

    iteration: int
    x: np.ndarray
    fun: float
    mean_fun: float
    inertia: float
    probabilities: np.ndarray | None


Callback = Callable[[IterationState], Any]


@dataclass(frozen=True)
class SearchSpace:
    """A box search space whose last ``n_binary`` dimensions are bits.

    The optimisers live in the unit cube; ``to_real`` maps it onto the box.

    Attributes
    ----------
    lower, upper : ndarray (dim,)
        Finite bounds, lower < upper; (0, 1) for every bit.
    n_binary : int
        Number of trailing bit dimensions.
    """

    lower: np.ndarray
    upper: np.ndarray
    n_binary: int

    @property
    def dim(self) -> int:
        """Number of dimensions."""
        return self.lower.size

    @property
    def bits(self) -> slice:
        """The bit dimensions."""
        return slice(self.dim - self.n_binary, self.dim)

    def to_real(self, unit: np.ndarray) -> np.ndarray:
        """Map unit-cube positions (n, dim) to the box (clipped against rounding)."""
        return np.clip(self.lower + unit * (self.upper - self.lower), self.lower, self.upper)

    def bounds(self) -> np.ndarray:
        """The (dim, 2) array of (low, high)."""
        return np.column_stack([self.lower, self.upper])


def search_space(bounds: Sequence[tuple[float, float]], binary: int = 0) -> SearchSpace:
    """Validate scipy-style ``bounds`` and the number of trailing bit dimensions.

    Raises
    ------
    ValueError
        If bounds are not (dim, 2), not finite, not low < high, or a bit is not (0, 1).
    """
    try:
        pairs = np.array(bounds, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"bounds must be a sequence of (low, high) pairs: {exc}") from exc
    if pairs.ndim != 2 or pairs.shape[0] == 0 or pairs.shape[1] != 2:
        raise ValueError(f"bounds must have shape (dim, 2), dim >= 1; got shape {pairs.shape}")
    lower, upper = pairs[:, 0].copy(), pairs[:, 1].copy()
    not_finite = np.flatnonzero(~np.isfinite(pairs).all(axis=1))
    if not_finite.size:
        raise ValueError(f"bounds must be finite; dimension(s) {not_finite.tolist()} are not")
    inverted = np.flatnonzero(lower >= upper)
    if inverted.size:
        raise ValueError(f"bounds need low < high; dimension(s) {inverted.tolist()} do not")
    dim = lower.size
    if not 0 <= binary <= dim:
        raise ValueError(f"binary must be in [0, {dim}]; got {binary}")
    bits = slice(dim - binary, dim)
    if not (np.all(lower[bits] == 0.0) and np.all(upper[bits] == 1.0)):
        raise ValueError(f"the last {binary} (binary) dimensions must have bounds (0, 1)")
    return SearchSpace(lower, upper, int(binary))


@dataclass(frozen=True)
class BoundHit:
    """A continuous coordinate that ended within ``NEAR_BOUND`` of its range from a bound.

    Attributes
    ----------
    index : int
        Dimension.
    value : float
        The coordinate.
    side : {"lower", "upper"}
        The bound it is near.
    bound : float
        That bound's value.
    """

    index: int
    value: float
    side: Literal["lower", "upper"]
    bound: float


def near_bounds(
    x: np.ndarray,
    bounds: Sequence[tuple[float, float]],
    binary: int = 0,
    tol: float = NEAR_BOUND,
) -> tuple[BoundHit, ...]:
    """Every continuous coordinate of ``x`` within ``tol * (high - low)`` of a bound.

    Bits (the last ``binary`` dimensions) always sit on a bound and are not reported. A hit says
    the box, not the optimiser, may be deciding that coordinate (model.md §7).
    """
    space = search_space(bounds, binary)
    x = np.asarray(x, dtype=float)
    margin = tol * (space.upper - space.lower)
    hits = []
    for i in range(space.dim - space.n_binary):
        if x[i] - space.lower[i] <= margin[i]:
            hits.append(BoundHit(i, float(x[i]), "lower", float(space.lower[i])))
        elif space.upper[i] - x[i] <= margin[i]:
            hits.append(BoundHit(i, float(x[i]), "upper", float(space.upper[i])))
    return tuple(hits)


def sanitise_fitness(values: np.ndarray) -> np.ndarray:
    """Non-finite fitness becomes BAD_FITNESS; finite fitness is clipped to +-BAD_FITNESS."""
    return np.where(np.isfinite(values), np.clip(values, -BAD_FITNESS, BAD_FITNESS), BAD_FITNESS)


def evaluate(fun: Objective, x: np.ndarray) -> np.ndarray:
    """Fitness of a population ``x`` (n, dim) from a vectorised objective.

    Raises
    ------
    ValueError
        If ``fun`` does not return a real-valued ndarray of shape (n,).
    """
    values = fun(x)
    expected = (x.shape[0],)
    if not isinstance(values, np.ndarray) or values.shape != expected:
        got = f"shape {values.shape}" if isinstance(values, np.ndarray) else type(values).__name__
        raise ValueError(
            f"the objective must return an ndarray of shape {expected} for a population of "
            f"shape {x.shape}; it returned {got}"
        )
    if values.dtype.kind not in "iuf":
        raise ValueError(f"the objective must return real numbers; got dtype {values.dtype}")
    return sanitise_fitness(values.astype(float))


class Solver(ABC):
    """One optimisation run, advanced one iteration per ``step()`` (scipy style).

    Parameters
    ----------
    fun : callable
        Vectorised objective: ndarray (swarm, dim) -> ndarray (swarm,). A non-finite value counts
        as BAD_FITNESS (1e150), worse than any finite one.
    bounds : sequence of (low, high)
        Finite box bounds, low < high; no evaluated point leaves them.
    swarm : int
        Population size: particles, DE members or CMA-ES samples per generation.
    iterations : int
        Number of iterations; ``swarm * (iterations + 1)`` evaluations in all.
    seed : int, Generator or None
        Seed of the run's own ``numpy.random.Generator`` (a Generator is used as it is); one seed
        gives one bit-identical run.
    binary : int
        The last ``binary`` dimensions are bits with bounds (0, 1); they are evaluated at 0.0 or
        1.0 only.
    callback : callable, optional
        Called with an :class:`IterationState` after each iteration; a true return stops.
    options : options dataclass, optional
        An instance of the solver's ``options_type``; None for its defaults.
    """

    name: ClassVar[str]
    options_type: ClassVar[type]
    min_swarm: ClassVar[int] = 1

    def __init__(
        self,
        fun: Objective,
        bounds: Sequence[tuple[float, float]],
        *,
        swarm: int = 80,
        iterations: int = 80,
        seed: int | np.random.Generator | None = None,
        binary: int = 0,
        callback: Callback | None = None,
        options: Any = None,
    ) -> None:
        options = self.options_type() if options is None else options
        if not isinstance(options, self.options_type):
            raise TypeError(f"options must be a {self.options_type.__name__}")
        if swarm < self.min_swarm:
            raise ValueError(f"{self.name} needs swarm >= {self.min_swarm}; got {swarm}")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1; got {iterations}")
        self._fun = fun
        self._space = search_space(bounds, binary)
        self._size = int(swarm)
        self._iterations = int(iterations)
        self._callback = callback
        self._options = options
        self._rng = np.random.default_rng(seed)
        self._initial_rng_state = self._rng.bit_generator.state
        self._nit = 0
        self._nfev = 0
        self._stopped = False
        self._history: list[np.ndarray] = []
        self._fitness: list[np.ndarray] = []
        self._replay: list[np.ndarray] = []
        self._replaying = False
        self._digest = hashlib.sha256()
        self._best_x: np.ndarray | None = None
        self._best_f = np.inf
        self._setup()

    @abstractmethod
    def _setup(self) -> None:
        """Build the optimiser's own state from the settings (no evaluation yet)."""

    @abstractmethod
    def _start(self) -> None:
        """Evaluate the initial population (called once, at the start of the first step)."""

    @abstractmethod
    def _iterate(self) -> None:
        """One iteration: move or sample, evaluate ``swarm`` points, learn."""

    @abstractmethod
    def _summary(self) -> tuple[float, float, np.ndarray | None]:
        """Mean fitness of the current population, inertia used, mean strategy probabilities."""

    def _evaluate(self, x: np.ndarray) -> np.ndarray:
        """Fitness of real points ``x`` (n, dim), clipped into the box; recorded for checkpoints.

        While a checkpoint is replayed the recorded values are returned instead of calling the
        objective.
        """
        x = np.clip(x, self._space.lower, self._space.upper)
        self._digest.update(np.ascontiguousarray(x, dtype=float).tobytes())
        f = self._replay.pop(0) if self._replay else evaluate(self._fun, x)
        self._fitness.append(f)
        self._nfev += f.size
        i = int(np.argmin(f))
        if f[i] < self._best_f:
            self._best_f, self._best_x = float(f[i]), x[i].copy()
        return f

    @property
    def done(self) -> bool:
        """True once all iterations ran or the callback asked to stop."""
        return self._stopped or self._nit >= self._iterations

    @property
    def nit(self) -> int:
        """Iterations completed."""
        return self._nit

    @property
    def nfev(self) -> int:
        """Objective evaluations so far (one per point evaluated)."""
        return self._nfev

    @property
    def fitness(self) -> np.ndarray:
        """Fitness of the population evaluated last (the swarm after this move), (n,), a copy."""
        return self._fitness[-1].copy()

    @property
    def options(self) -> Any:
        """The validated options."""
        return self._options

    @property
    def space(self) -> SearchSpace:
        """The search space."""
        return self._space

    def step(self) -> IterationState:
        """Advance one iteration, record history and call the callback.

        Raises
        ------
        RuntimeError
            If the run is already done.
        """
        if self.done:
            raise RuntimeError("the run is done; call result()")
        if self._nit == 0:
            self._start()
        self._iterate()
        self._nit += 1
        mean_fun, inertia, probabilities = self._summary()
        state = IterationState(
            iteration=self._nit,
            x=self._best_x.copy(),
            fun=self._best_f,
            mean_fun=mean_fun,
            inertia=inertia,
            probabilities=probabilities,
        )
        self._history.append(history_row(state))
        if not self._replaying and self._callback is not None and self._callback(state):
            self._stopped = True
        return state

    @property
    def history(self) -> pd.DataFrame:
        """One row per iteration, columns HISTORY_COLUMNS (NaN where not applicable)."""
        import pandas as pd

        rows = np.array(self._history).reshape(-1, len(HISTORY_COLUMNS))
        frame = pd.DataFrame(rows, columns=list(HISTORY_COLUMNS))
        return frame.astype({"iteration": int})

    def result(self) -> OptimizeResult:
        """The best point evaluated so far as a ``scipy.optimize.OptimizeResult``.

        ``success`` is True when every iteration ran and some fitness was below BAD_FITNESS;
        ``near_bounds`` lists the continuous coordinates of ``x`` within 1 % of a bound.

        Raises
        ------
        RuntimeError
            Before the first step.
        """
        from scipy.optimize import OptimizeResult

        if self._best_x is None:
            raise RuntimeError("no iteration has run yet")
        if self._stopped:
            message = f"Stopped by the callback after iteration {self._nit}."
        elif self.done:
            message = f"Completed {self._iterations} iterations."
        else:
            message = f"Interrupted after iteration {self._nit} of {self._iterations}."
        found = self._best_f < BAD_FITNESS
        if not found:
            message += f" No finite objective value below {BAD_FITNESS:g} was found."
        return OptimizeResult(
            x=self._best_x.copy(),
            fun=self._best_f,
            nit=self._nit,
            nfev=self._nfev,
            success=found and self.done and not self._stopped,
            message=message,
            history=self.history,
            near_bounds=near_bounds(self._best_x, self._space.bounds(), self._space.n_binary),
        )

    def save_state(self, path: str | os.PathLike[str]) -> None:
        """Write a checkpoint .npz (no pickle) from which ``load_state`` resumes bit for bit."""
        meta = {
            "format": CHECKPOINT_FORMAT,
            "optimizer": self.name,
            "binary": self._space.n_binary,
            "swarm": self._size,
            "iterations": self._iterations,
            "options": asdict(self._options),
            "nit": self._nit,
            "stopped": self._stopped,
            "rng": self._initial_rng_state,
            "digest": self._digest.hexdigest(),
        }
        arrays = {
            "lower": self._space.lower,
            "upper": self._space.upper,
            "fitness": np.array(self._fitness).reshape(-1, self._size),
        }
        write_checkpoint(Path(path), arrays, meta)

    @classmethod
    def load_state(
        cls,
        path: str | os.PathLike[str],
        fun: Objective,
        *,
        callback: Callback | None = None,
    ) -> Self:
        """Resume a run saved by ``save_state`` (same optimiser) with objective ``fun``.

        The run is rebuilt from its settings and initial generator state and replayed with the
        recorded fitness values; ``fun`` is not called during the replay.

        Raises
        ------
        ValueError
            If the file is not a checkpoint of this optimiser, or the replay does not retrace the
            recorded points (another version of the optimiser or of its library wrote it).
        """
        arrays, meta = read_checkpoint(Path(path))
        if meta.get("format") != CHECKPOINT_FORMAT or meta.get("optimizer") != cls.name:
            raise ValueError(f"{path} is not a checkpoint of the {cls.name} optimiser")
        solver = cls(
            fun,
            np.column_stack([arrays["lower"], arrays["upper"]]),
            swarm=meta["swarm"],
            iterations=meta["iterations"],
            seed=generator_from_state(meta["rng"]),
            binary=meta["binary"],
            callback=callback,
            options=options_from_meta(cls.options_type, meta["options"]),
        )
        solver._replay = list(arrays["fitness"])
        solver._replaying = True
        while solver._replay:
            solver.step()
        solver._replaying = False
        if solver._nit != meta["nit"] or solver._digest.hexdigest() != meta["digest"]:
            raise ValueError(
                f"{path}: replaying the checkpoint did not retrace the recorded run "
                f"(written by another version of {cls.name} or of its library)"
            )
        solver._stopped = meta["stopped"]
        return solver


def options_from_meta(options_type: type, values: dict[str, Any]) -> Any:
    """An options dataclass from its JSON form (lists back to tuples)."""
    return options_type(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def history_row(state: IterationState) -> np.ndarray:
    """One history row in HISTORY_COLUMNS order."""
    probabilities = (
        np.full(N_STRATEGIES, np.nan) if state.probabilities is None else state.probabilities
    )
    head = [state.iteration, state.fun, state.mean_fun, state.inertia]
    return np.concatenate([np.array(head, dtype=float), probabilities])


def write_checkpoint(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Write arrays plus a JSON ``meta`` string to ``path`` atomically (no pickle)."""

    def write(part: Path) -> None:
        with part.open("wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)

    atomic_write(path, write)


def read_checkpoint(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and the decoded ``meta`` of a checkpoint, without unpickling anything."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files if name != "meta"}
        meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
    return arrays, meta


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A PCG64 Generator restored from ``bit_generator.state``."""
    if state.get("bit_generator") != "PCG64":
        raise ValueError(f"unsupported bit generator {state.get('bit_generator')!r}")
    bit_generator = np.random.PCG64()
    bit_generator.state = state
    return np.random.Generator(bit_generator)
