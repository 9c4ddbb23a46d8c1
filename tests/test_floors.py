"""The import floors of docs/design.md: modules import only from their own floor or below, and
no two modules import each other, directly or through others (lazy imports included)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "hstrain_cli"

FLOORS = (
    (
        "hstrain_cli.units",
        "hstrain_cli.errors",
        "hstrain_cli.params",
        "hstrain_cli.jitable",
        "hstrain_cli.jit",
        "hstrain_cli.atomic",
        "hstrain_cli.assignments",
        "hstrain_cli.interrupts",
    ),
    (
        "hstrain_cli.plant",
        "hstrain_cli.network",
        "hstrain_cli.estimation",
        "hstrain_cli.control",
        "hstrain_cli.optim",
        "hstrain_cli.reference",
    ),
    ("hstrain_cli.scenario", "hstrain_cli.bundled"),
    ("hstrain_cli.experiment",),
    ("hstrain_cli.output",),
    ("hstrain_cli.app",),
    ("hstrain_cli.cli", "hstrain_cli.__main__", "hstrain_cli"),
)
"""Lowest first; a module belongs to the floor of its longest matching prefix."""


def module_name(path: Path) -> str:
    """Dotted name of a source file of the package."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def floor_of(module: str) -> int:
    """Index into FLOORS of the room ``module`` lies in."""
    matches = [
        (len(prefix), level)
        for level, prefixes in enumerate(FLOORS)
        for prefix in prefixes
        if module == prefix or module.startswith(prefix + ".")
    ]
    assert matches, f"{module} lies on no floor; add its room to FLOORS"
    return max(matches)[1]


def imported_modules(path: Path, known: set[str]) -> set[str]:
    """Every hstrain_cli module ``path`` imports, at module level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        found |= {name for name in names if name in known}
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports."""
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    known = set(files)
    return {name: imported_modules(path, known) - {name} for name, path in files.items()}


GRAPH = import_graph()


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_a_module_imports_nothing_from_a_higher_floor(module: str) -> None:
    upward = sorted(m for m in GRAPH[module] if floor_of(m) > floor_of(module))
    assert not upward, f"{module} (floor {floor_of(module)}) imports from above: {upward}"


def test_no_import_cycle() -> None:
    """Depth-first search over the whole graph (the root package imports its API lazily)."""
    graph = GRAPH
    state: dict[str, str] = {}

    def visit(module: str, path: list[str]) -> None:
        state[module] = "open"
        for dep in sorted(graph[module]):
            if state.get(dep) == "open":
                cycle = path[path.index(dep) :] + [dep]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, [*path, dep])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_the_floor_rule_can_fail() -> None:
    """The checker sees a scenario-level import from a model room as upward."""
    assert floor_of("hstrain_cli.scenario") > floor_of("hstrain_cli.plant.train")
    assert floor_of("hstrain_cli.app.tune_run") > floor_of("hstrain_cli.output.tables")
