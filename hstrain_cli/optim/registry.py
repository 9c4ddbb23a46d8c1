"""The optimisers by name, one interface for all (model.md §7; docs/impso.md).

``minimize(name, fun, bounds, ...)`` runs any of them to an ``OptimizeResult``; ``make_solver``
builds the step-wise solver; ``load_solver`` resumes any checkpoint. ``parse_options`` turns
``key=value`` strings (the command line's one rule, docs/scenarios.md) into validated options
for a chosen optimiser, with one-line errors that name the allowed keys.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args, get_origin, get_type_hints

from hstrain_cli.assignments import check_distinct, parse_assignment
from hstrain_cli.errors import HstrainError
from hstrain_cli.optim.cmaes import CMAESSolver
from hstrain_cli.optim.common import Callback, Objective, Solver, read_checkpoint
from hstrain_cli.optim.de import DESolver
from hstrain_cli.optim.impso import IMPSOSolver
from hstrain_cli.optim.pso import PSOSolver

if TYPE_CHECKING:
    from scipy.optimize import OptimizeResult

__all__ = [
    "OPTIMIZERS",
    "OptionError",
    "impso",
    "load_solver",
    "make_options",
    "make_solver",
    "minimize",
    "option_keys",
    "parse_options",
    "pso",
    "solver_class",
]

OPTIMIZERS: dict[str, type[Solver]] = {
    cls.name: cls for cls in (IMPSOSolver, PSOSolver, DESolver, CMAESSolver)
}
"""Optimiser name -> solver class; each class names its options dataclass ``options_type``."""


class OptionError(HstrainError, ValueError):
    """An optimiser name or option that cannot be used (a one-line message)."""


def solver_class(name: str) -> type[Solver]:
    """The solver class of optimiser ``name``.

    Raises
    ------
    OptionError
        If no optimiser has that name.
    """
    try:
        return OPTIMIZERS[name]
    except KeyError:
        raise OptionError(f"unknown optimizer {name!r}; allowed: {', '.join(OPTIMIZERS)}") from None


def option_keys(name: str) -> list[str]:
    """The option names of optimiser ``name``, in declaration order."""
    return [f.name for f in fields(solver_class(name).options_type)]


def coerce(value: Any, hint: Any) -> Any:
    """``value`` as type ``hint`` (float, int, bool, str, a Literal, a tuple or a union).

    Raises
    ------
    TypeError
        If it is not of that type; the message says what is expected.
    """
    origin = get_origin(hint)
    if origin is Literal:
        if value in get_args(hint):
            return value
        raise TypeError(f"expected one of {', '.join(repr(a) for a in get_args(hint))}")
    if origin is tuple:
        items = get_args(hint)
        if isinstance(value, list | tuple) and len(value) == len(items):
            return tuple(coerce(v, h) for v, h in zip(value, items))
        raise TypeError(f"expected a list of {len(items)} numbers")
    if get_args(hint):  # a union such as float | tuple[float, float]
        for member in get_args(hint):
            try:
                return coerce(value, member)
            except TypeError:
                continue
        raise TypeError(f"expected {hint}")
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise TypeError("expected true or false")
    accepted = (int, float) if hint is float else (hint,)
    if isinstance(value, bool) or not isinstance(value, accepted):
        raise TypeError(f"expected {'a number' if hint is float else hint.__name__}")
    return hint(value)


def make_options(name: str, options: Mapping[str, Any] | None = None) -> Any:
    """The options dataclass of optimiser ``name`` from ``options``, every key and type checked.

    Raises
    ------
    OptionError
        For an unknown key, a value of the wrong type or out of range; the message is one line
        and names the allowed keys.
    """
    cls = solver_class(name)
    options = dict(options or {})
    allowed = option_keys(name)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise OptionError(
            f"{name}: unknown option {', '.join(unknown)}; allowed: {', '.join(allowed)}"
        )
    hints = get_type_hints(cls.options_type)
    values = {}
    for key, value in options.items():
        try:
            values[key] = coerce(value, hints[key])
        except TypeError as exc:
            raise OptionError(f"{name} option {key}={value!r}: {exc}") from None
    try:
        return cls.options_type(**values)
    except ValueError as exc:
        raise OptionError(f"{name} option: {exc}") from None


def parse_options(name: str, items: Iterable[str]) -> Any:
    """Validated options of optimiser ``name`` from ``key=value`` strings (``--option``).

    Values are read by the rule of `hstrain_cli.assignments` (TOML values, e.g.
    ``velocity_clamp=0.2``, ``mutation=[0.5, 1.0]``, ``partners="positions"``; a bare word such
    as ``partners=positions`` is a string; each key once).

    Raises
    ------
    OptionError
        For a string without ``=``, an unreadable value, a key given twice or anything
        ``make_options`` rejects.
    """
    label = f"{name} option"
    form = f"key=value; keys: {', '.join(option_keys(name))}"
    try:
        given = [parse_assignment(item, label, form) for item in items]
        check_distinct(given, label)
    except HstrainError as exc:
        raise OptionError(str(exc)) from None
    return make_options(name, {a.key: a.value for a in given})


def make_solver(
    name: str,
    fun: Objective,
    bounds: Sequence[tuple[float, float]],
    *,
    swarm: int = 80,
    iterations: int = 80,
    seed: int | None = None,
    binary: int = 0,
    callback: Callback | None = None,
    options: Any = None,
) -> Solver:
    """A step-wise solver of optimiser ``name``; ``options`` a mapping or its options dataclass."""
    cls = solver_class(name)
    if not isinstance(options, cls.options_type):
        options = make_options(name, options)
    return cls(
        fun,
        bounds,
        swarm=swarm,
        iterations=iterations,
        seed=seed,
        binary=binary,
        callback=callback,
        options=options,
    )


def minimize(
    name: str,
    fun: Objective,
    bounds: Sequence[tuple[float, float]],
    *,
    swarm: int = 80,
    iterations: int = 80,
    seed: int | None = None,
    binary: int = 0,
    callback: Callback | None = None,
    options: Any = None,
) -> OptimizeResult:
    """Minimise a vectorised ``fun`` over a box with optimiser ``name`` (model.md §7).

    Parameters
    ----------
    name : {"impso", "pso", "de", "cmaes"}
        The optimiser.
    fun : callable
        ndarray (swarm, dim) -> ndarray (swarm,); non-finite values count as BAD_FITNESS.
    bounds : sequence of (low, high)
        Finite box bounds, low < high; no evaluated point leaves them.
    swarm : int
        Population per iteration (particles, DE members, CMA-ES samples).
    iterations : int
        Iterations; ``swarm * (iterations + 1)`` evaluations in all (the initial population
        plus one population per iteration; for CMA-ES the first iteration samples twice).
    seed : int or None
        Seed of the run's own Generator; one seed gives one bit-identical result.
    binary : int
        The last ``binary`` dimensions are bits: bounds (0, 1), evaluated at 0.0 or 1.0 only.
    callback : callable, optional
        ``callback(state: IterationState)`` after each iteration; a true return stops the run.
    options : mapping or options dataclass, optional
        Options of that optimiser (``option_keys(name)``); validated by ``make_options``.

    Returns
    -------
    OptimizeResult
        ``x``, ``fun``, ``nit``, ``nfev``, ``success``, ``message``, ``history`` (DataFrame:
        iteration, best_fitness, mean_fitness, inertia, p_s1..p_s4; NaN where not applicable)
        and ``near_bounds`` (coordinates within 1 % of a bound).
    """
    solver = make_solver(
        name,
        fun,
        bounds,
        swarm=swarm,
        iterations=iterations,
        seed=seed,
        binary=binary,
        callback=callback,
        options=options,
    )
    while not solver.done:
        solver.step()
    return solver.result()


def load_solver(
    path: str | os.PathLike[str], fun: Objective, *, callback: Callback | None = None
) -> Solver:
    """Resume the checkpoint ``path`` of any optimiser (its name is in the file).

    Raises
    ------
    ValueError
        If the file names no known optimiser or cannot be replayed.
    """
    _, meta = read_checkpoint(Path(path))
    name = meta.get("optimizer")
    if name not in OPTIMIZERS:
        raise ValueError(f"{path} is not an optimiser checkpoint")
    return OPTIMIZERS[name].load_state(path, fun, callback=callback)


def keyword_shortcut(name: str, equations: str) -> Callable[..., OptimizeResult]:
    """``minimize(name, ...)`` taking the optimiser's option fields as keywords."""

    def shortcut(
        fun: Objective,
        bounds: Sequence[tuple[float, float]],
        *,
        swarm: int = 80,
        iterations: int = 80,
        seed: int | None = None,
        binary: int = 0,
        callback: Callback | None = None,
        **options: Any,
    ) -> OptimizeResult:
        return minimize(
            name,
            fun,
            bounds,
            swarm=swarm,
            iterations=iterations,
            seed=seed,
            binary=binary,
            callback=callback,
            options=options,
        )

    shortcut.__name__ = shortcut.__qualname__ = name
    shortcut.__doc__ = f"``minimize({name!r}, ...)`` with its options as keywords ({equations})."
    return shortcut


impso = keyword_shortcut("impso", "Eqs. 10-16")
pso = keyword_shortcut("pso", "Eq. 6")
