"""Reading a scenario (model.md §11): TOML files, ``--params`` merged in order, ``--set``
overrides over them, then the checks of `schema`."""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from pathlib import Path

from hstrain_cli.assignments import nested, parse_assignment
from hstrain_cli.bundled import file_origin, resolve_file
from hstrain_cli.errors import ScenarioError
from hstrain_cli.scenario.schema import Context, Scenario, check_feasible, parse_scenario

__all__ = ["load_scenario", "merge_tables", "overrides_from", "read_toml", "unused_params"]


def read_toml(path: Path, what: str) -> dict:
    """Parse a TOML file into a dict; unreadable or malformed files are ScenarioErrors."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: {what} file not found") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: {what} is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file; expected a TOML {what} file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the {what} file ({exc.strerror})") from None


def overrides_from(assignments: typing.Iterable[str]) -> dict:
    """Nested tables from ``--set`` assignments, for ``load_scenario(overrides=...)``
    (the rule of `hstrain_cli.assignments`)."""
    return nested((parse_assignment(text, "--set") for text in assignments), "--set")


def merge_tables(base: dict, overlay: dict, prefix: str = "") -> tuple[dict, set[str]]:
    """Deep-merge ``overlay`` over ``base``; returns the merge and the key paths overlay set.

    A ``[reference]`` table of another ``kind`` replaces the base's whole: the keys of one kind
    mean nothing to another.
    """
    merged = dict(base)
    touched: set[str] = set()
    for key, value in overlay.items():
        path = f"{prefix}{key}"
        if path == "reference" and other_kind(merged.get(key), value):
            merged[key] = value
            touched.add(path)
        elif isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key], sub = merge_tables(merged[key], value, path + ".")
            touched |= sub
        else:
            merged[key] = value
            touched.add(path)
    return merged, touched


def other_kind(base, overlay) -> bool:
    """Both are tables and the overlay names a different ``kind``."""
    return (
        isinstance(base, dict)
        and isinstance(overlay, dict)
        and "kind" in overlay
        and overlay["kind"] != base.get("kind")
    )


def load_scenario(
    path: str | Path,
    params: str | Path | typing.Sequence[str | Path] | None = None,
    overrides: dict | None = None,
    overrides_name: str = "",
) -> Scenario:
    """Read, merge (``--params``, then ``overrides``) and validate a scenario (model.md §11).

    ``path`` and ``params`` are paths or, when no such file exists, names of bundled files;
    ``params`` may be several, merged in order (a key set by two: the later wins). An error
    names the file that set the key: ``overrides_name`` (the CLI: ``--set``) if given, else the
    last ``--params`` file that set it, else the scenario file.
    """
    path = resolve_file(path, "scenario")
    raw = read_toml(path, "scenario")
    origins = {"origin": file_origin(path)}
    ctx = Context(file=str(path), overrides_name=overrides_name)
    if params is None:
        params = []
    elif isinstance(params, (str, Path)):
        params = [params]
    fragments = []
    for name in params:
        file = resolve_file(name, "parameter")
        fragment = read_toml(file, "parameter")
        fragments.append(file_origin(file))
        raw, touched = merge_tables(raw, fragment)
        ctx.from_params.append((str(file), touched))
    if fragments:
        origins["params_origin"] = fragments[-1]
        origins["params_origins"] = tuple(fragments)
    if overrides:
        raw, ctx.from_overrides = merge_tables(raw, overrides)
    scenario = parse_scenario(raw, ctx)
    check_feasible(scenario, ctx)
    names = {
        "source": origins["origin"].name,
        "params_source": ", ".join(origin.name for origin in fragments),
    }
    return dataclasses.replace(scenario, **origins, **names)


def unused_params(scenario: Scenario, methods: typing.Collection[str]) -> list[str]:
    """A warning for each ``--params`` file that sets nothing a run of ``methods`` uses: only
    ``[controllers.NAME]`` tables of other methods (e.g. crh3.tuned with --methods smar)."""
    lines = []
    for origin in scenario.params_origins:
        fragment = read_toml(Path(origin.path), "parameter")
        tables = fragment.get("controllers")
        if set(fragment) != {"controllers"} or not isinstance(tables, dict) or not tables:
            continue
        if not set(tables) & set(methods):
            lines.append(
                f"--params {origin.name} sets only [controllers.{'], ['.join(tables)}], which "
                f"this run ({', '.join(methods)}) does not use: it changes nothing"
            )
    return lines
