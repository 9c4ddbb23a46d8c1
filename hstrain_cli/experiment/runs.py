"""Experiments as pure functions of (scenario, parameters, seed, method) -> SimulationResult."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from hstrain_cli.control.registry import ALL_METHODS, METHODS, REGISTRY
from hstrain_cli.errors import HstrainError
from hstrain_cli.experiment.build import build_experiment
from hstrain_cli.experiment.engine import LoopGroup, run_batch
from hstrain_cli.experiment.result import SimulationResult
from hstrain_cli.interrupts import plain_interrupts
from hstrain_cli.scenario import Scenario

__all__ = ["compare", "method_group", "parse_methods", "simulate"]

NO_COMPENSATION = " (no compensation)"


def parse_methods(text: str) -> tuple[str, ...]:
    """A comma-separated list of method names, checked; ``all`` stands for the methods of
    Table 4 and combines with others (``all,coast``)."""
    names: list[str] = []
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        if token != "all" and token not in ALL_METHODS:
            raise HstrainError(
                f"--methods: unknown method {token!r}; allowed: all, {', '.join(ALL_METHODS)}"
            )
        for name in METHODS if token == "all" else (token,):
            if name in names:
                raise HstrainError(f"--methods: {name} is given twice in {text!r}")
            names.append(name)
    if not names:
        raise HstrainError(f"--methods: name at least one method, got {text!r}")
    return tuple(names)


def method_group(scenario: Scenario, method: str, compensation: bool | None = None) -> LoopGroup:
    """One loop of ``method`` with the scenario's parameters; a method that can compensate
    does so as the scenario (or ``compensation``) says."""
    spec = REGISTRY.get(method)
    if spec is None:
        raise HstrainError(
            f"--method: unknown method {method!r}; allowed: {', '.join(ALL_METHODS)}"
        )
    compensates = scenario.compensates(method)
    if compensation is not None:
        compensates = compensation and spec.compensates
    label = method + (NO_COMPENSATION if spec.compensates and not compensates else "")
    params = scenario.controller_params(method) if spec.has_params else None
    return LoopGroup(method, (params,), label, compensates)


def simulate(
    scenario: Scenario,
    method: str = "impso-nftsm",
    *,
    seed: int | None = None,
    compensation: bool | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """One closed loop of ``method`` on the scenario's train, line and network (model.md §12)."""
    group = method_group(scenario, method, compensation)
    with plain_interrupts():  # Ctrl-C inside a compiled kernel: a KeyboardInterrupt
        return run_batch(build_experiment(scenario, seed), [group], progress, record_cars=True)


def compare(
    scenario: Scenario,
    methods: Sequence[str] = METHODS,
    *,
    seed: int | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Every method in one batch on one realisation (common random numbers, model.md §12)."""
    groups = [method_group(scenario, m) for m in methods]
    with plain_interrupts():
        exp = build_experiment(scenario, seed, len(groups))
        return run_batch(exp, groups, progress, record_cars=True)
