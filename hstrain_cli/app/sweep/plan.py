"""The sweep's plan (docs/sweeps.md): seeds, grid and parameter sets parsed, and every cell's
resolved inputs checked before any cell runs.

A cell is one (scenario, parameter file, grid point, seed); its id is a hash of its resolved
inputs and hstrain's version (:func:`cell_id`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hstrain_cli.assignments import (
    Assignment,
    check_distinct,
    nested,
    parse_assignment,
    parse_values,
)
from hstrain_cli.errors import HstrainError, ScenarioError
from hstrain_cli.experiment.build import check_memory
from hstrain_cli.experiment.runs import parse_methods
from hstrain_cli.output.tables import package_versions
from hstrain_cli.reference import nominal_reference
from hstrain_cli.scenario import Scenario, load_scenario, scenario_to_dict

__all__ = [
    "PARAMS_JOIN",
    "VERSION",
    "CellSpec",
    "GridAxis",
    "SweepPlan",
    "Variant",
    "cell_id",
    "parse_grid",
    "parse_seeds",
    "point_text",
    "prepare_sweep",
]

VERSION = package_versions()["hstrain"]
"""The hstrain version a cell id and a cell's inputs include."""
SEED_PART = re.compile(r"(\d+)(?:-(\d+))?")
MAX_CELLS = 100_000
"""The most cells a sweep holds: its plan, manifest and tables stay small enough to check and
write in seconds (larger studies: several sweeps)."""
GRID_FORM = "KEY.PATH=V1,V2,..., e.g. network.packet_loss=0,0.05"


def seed_ranges(text: str) -> list[range]:
    """``1-30``, ``1,2,5-7`` as ranges (inclusive bounds in the text), not yet expanded."""
    ranges = []
    for part in (p.strip() for p in text.split(",")):
        match = SEED_PART.fullmatch(part)
        if match is None:
            raise HstrainError(
                f"--seeds: {part!r} is not a seed or a range of seeds; e.g. 1-30 or 1,2,5-7"
            )
        lo, hi = int(match[1]), int(match[2] or match[1])
        if hi < lo:
            raise HstrainError(f"--seeds: the range {part} runs backwards; write {hi}-{lo}")
        ranges.append(range(lo, hi + 1))
    return ranges


def parse_seeds(text: str, most: int = MAX_CELLS) -> tuple[int, ...]:
    """``1-30``, ``1,2,5-7``: seeds >= 0, ranges inclusive, each seed once; at most ``most``
    (counted before any is listed)."""
    ranges = seed_ranges(text)
    count = sum(len(r) for r in ranges)
    if count > most:
        raise HstrainError(
            f"--seeds {text}: {count} seeds; this sweep holds at most {most} ({MAX_CELLS} "
            "cells); split it into sweeps of fewer seeds, each with its own --out"
        )
    seeds = [seed for r in ranges for seed in r]
    counts = Counter(seeds)
    repeated = next((s for s in seeds if counts[s] > 1), None)
    if repeated is not None:
        raise HstrainError(f"--seeds: seed {repeated} is given twice")
    return tuple(seeds)


@dataclass(frozen=True)
class GridAxis:
    """One ``--grid key.path=v1,v2,...``: a dotted scenario key and its values."""

    key: str
    values: tuple


def toml_text(value) -> str:
    """A grid value as written on the command line (JSON and TOML agree for scalars/arrays)."""
    return json.dumps(value, default=str)


def parse_grid_axis(text: str) -> Assignment:
    """``key.path=v1,v2,...`` (the rule of `hstrain_cli.assignments`): at least one value,
    each once; the seed is not a grid key."""
    axis = parse_values(text, "--grid", GRID_FORM)
    if axis.key == "seed":
        raise HstrainError("--grid seed: the seeds are an axis of their own; use --seeds")
    if not axis.value:
        raise HstrainError(f"--grid {axis.key}: give at least one value")
    texts = [toml_text(v) for v in axis.value]
    repeated = next((t for n, t in enumerate(texts) if t in texts[:n]), None)
    if repeated is not None:
        raise HstrainError(f"--grid {axis.key}: the value {repeated} is given twice")
    return axis


def parse_grid(texts: Sequence[str]) -> tuple[GridAxis, ...]:
    """Every ``--grid``; no key twice, none inside another (``network`` and ``network.x``)."""
    axes = [parse_grid_axis(t) for t in texts]
    check_distinct(axes, "--grid")
    return tuple(GridAxis(axis.key, axis.value) for axis in axes)


def point_text(point: Sequence[tuple[str, Any]]) -> str:
    """``key=value key=value`` for messages."""
    return " ".join(f"{k}={toml_text(v)}" for k, v in point)


PARAMS_JOIN = ","
"""``--params a.toml,b.toml``: one parameter set made of several files, merged in order."""


@dataclass(frozen=True)
class Variant:
    """One scenario file with one parameter set (none, or files merged in order): the sweep's
    first axis."""

    scenario_file: Path
    params_files: tuple[Path, ...] = ()
    sets: tuple[Assignment, ...] = ()
    """``--set`` (and ``--duration``) over every cell."""

    def load(self, point: Sequence[tuple[str, Any]] = ()) -> Scenario:
        """The resolved scenario at a grid point: the parameter files merged in order (as
        ``compare --params`` does), then ``--set``, then the grid point over them."""
        params = list(self.params_files) or None
        given = [*self.sets, *(Assignment(tuple(k.split(".")), v) for k, v in point)]
        name = "" if point else "--set"  # a point's errors are the grid's (load_point)
        return load_scenario(self.scenario_file, params, nested(given, "--set") or None, name)


def parse_params(values: Sequence[Path | str]) -> tuple[tuple[Path, ...], ...]:
    """Each ``--params`` value is one parameter set: a file, or files joined with ``,``."""
    sets = []
    for value in values:
        parts = [part.strip() for part in str(value).split(PARAMS_JOIN)]
        if not all(parts):
            raise HstrainError(
                f"--params {value}: an empty file name; e.g. a.toml or a.toml,b.toml"
            )
        sets.append(tuple(Path(part) for part in parts))
    return tuple(sets)


def load_point(variant: Variant, point: tuple[tuple[str, Any], ...]) -> Scenario:
    """The scenario at a grid point; an invalid point names the grid key at fault."""
    try:
        return variant.load(point)
    except ScenarioError as exc:
        error = exc
    for key, value in point:
        try:
            variant.load(((key, value),))
        except ScenarioError as exc:
            raise HstrainError(f"--grid {key}={toml_text(value)}: {exc}") from None
    raise HstrainError(f"--grid {point_text(point)} (together): {error}") from None


@dataclass(frozen=True)
class CellSpec:
    """Everything one cell needs: picklable, so that a pool or Dask worker can run it."""

    cell_id: str
    scenario: Scenario
    scenario_file: str
    params_file: str
    point: tuple[tuple[str, Any], ...]
    seed: int
    methods: tuple[str, ...]
    version: str
    timeseries: bool = False

    def keys(self) -> dict[str, Any]:
        """The cell's coordinates, as results.csv columns (grid keys by their path)."""
        grid = {k: v if isinstance(v, int | float | str) else toml_text(v) for k, v in self.point}
        return {
            "cell_id": self.cell_id,
            "scenario": self.scenario.name,
            "scenario_file": self.scenario_file,
            "params_file": self.params_file,
            **grid,
            "seed": self.seed,
        }


def cell_id(scenario: Scenario, seed: int, methods: Sequence[str], version: str) -> str:
    """16 hex digits of the SHA-256 of the resolved inputs (file names left out) and version."""
    data = scenario_to_dict(scenario)
    data.pop("source")
    data.pop("params_source")
    text = json.dumps(
        {"scenario": data, "seed": seed, "methods": list(methods), "hstrain": version},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SweepPlan:
    """A checked sweep: its axes and its cells in order (variant, grid point, seed)."""

    variants: tuple[Variant, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    grid: tuple[GridAxis, ...]
    timeseries: bool
    cells: tuple[CellSpec, ...]
    sets: tuple[str, ...] = ()
    """``--set`` (and ``--duration``) as given."""

    @property
    def grid_keys(self) -> list[str]:
        """The grid's key paths, in the order given."""
        return [axis.key for axis in self.grid]


def prepare_sweep(
    out: Path,
    scenarios: Sequence[Path],
    params: Sequence[Path] = (),
    methods: str = "all",
    *,
    seeds: str,
    grid: Sequence[str] = (),
    timeseries: bool = False,
    sets: Sequence[str] = (),
) -> SweepPlan:
    """Parse and check everything, before any cell runs: the number of cells, then every grid
    point of every scenario (and parameter file) loaded and validated, and its memory."""
    if not scenarios:
        raise HstrainError("sweep: give at least one --scenario")
    names = parse_methods(methods)
    axes = parse_grid(grid)
    given = parse_sets(sets, axes)
    variants = tuple(
        Variant(Path(s), p, given) for s in scenarios for p in (parse_params(params) or [()])
    )
    n_points = math.prod(len(a.values) for a in axes)
    seed_list = parse_seeds(seeds, MAX_CELLS // (len(variants) * n_points) or 1)
    check_size(len(variants), n_points, len(seed_list))
    points = [
        tuple(zip([a.key for a in axes], values))
        for values in itertools.product(*(a.values for a in axes))
    ]
    cells = [
        CellSpec(
            cell_id=cell_id(scenario, seed, names, VERSION),
            scenario=scenario,
            scenario_file=scenario.origin.name,
            params_file=PARAMS_JOIN.join(origin.name for origin in scenario.params_origins),
            point=point,
            seed=seed,
            methods=names,
            version=VERSION,
            timeseries=timeseries,
        )
        for variant in variants
        for point, scenario in resolve_points(variant, points, len(names))
        for seed in seed_list
    ]
    check_distinct_cells(cells)
    return SweepPlan(variants, names, seed_list, axes, timeseries, tuple(cells), tuple(sets))


def parse_sets(texts: Sequence[str], axes: Sequence[GridAxis]) -> tuple[Assignment, ...]:
    """``--set`` over every cell: each key once, none a grid key too."""
    given = [parse_assignment(text, "--set") for text in texts]
    check_distinct(given, "--set")
    for assignment in given:
        for axis in axes:
            a, b = sorted((assignment.key, axis.key), key=len)
            if a == b or b.startswith(a + "."):
                raise HstrainError(
                    f"--set {assignment.key} and --grid {axis.key} overlap; give one of them"
                )
    return tuple(given)


def check_size(variants: int, points: int, seeds: int) -> None:
    """At most MAX_CELLS cells, checked before any is made."""
    total = variants * points * seeds
    if total > MAX_CELLS:
        raise HstrainError(
            f"sweep: {variants} scenario/parameter set(s) x {points} grid point(s) x {seeds} "
            f"seed(s) = {total} cells, more than a sweep holds ({MAX_CELLS}); split it into "
            "several sweeps, each with its own --out"
        )


def resolve_points(
    variant: Variant, points: Sequence[tuple], loops: int
) -> list[tuple[tuple, Scenario]]:
    """(point, scenario) for every grid point; the scenario's own errors come first, as
    ``compare`` reports them; each point's batch of ``loops`` must fit in memory."""
    base = variant.load()
    resolved = [(point, load_point(variant, point) if point else base) for point in points]
    for point, scenario in resolved:
        check_point_memory(scenario, point, loops)
    return resolved


def check_point_memory(scenario: Scenario, point: tuple, loops: int) -> None:
    """A cell's batch (every method, one seed) must fit in memory (experiment/build.py); an
    error names the grid point."""
    horizon_s = scenario.simulation.duration_s
    if horizon_s is None:
        sc = scenario
        horizon_s = nominal_reference(sc.train, sc.line, sc.reference, sc.actuator)[0].duration_s
    try:
        check_memory(horizon_s, scenario.network.sampling_period_ms, loops)
    except HstrainError as exc:
        where = f"--grid {point_text(point)}: " if point else ""
        raise HstrainError(f"sweep: {where}{exc}") from None


def check_distinct_cells(cells: Sequence[CellSpec]) -> None:
    """Two cells with the same resolved inputs would be one cell counted twice."""
    seen: dict[str, CellSpec] = {}
    for cell in cells:
        other = seen.setdefault(cell.cell_id, cell)
        if other is not cell:
            raise HstrainError(
                f"sweep: {describe_cell(other)} and {describe_cell(cell)} resolve to the same "
                "inputs; give each scenario and grid value once"
            )


def describe_cell(cell: CellSpec) -> str:
    """The cell's coordinates, for messages."""
    params = f" --params {cell.params_file}" if cell.params_file else ""
    grid = f" {point_text(cell.point)}" if cell.point else ""
    return f"({cell.scenario_file}{params}{grid} seed {cell.seed})"
