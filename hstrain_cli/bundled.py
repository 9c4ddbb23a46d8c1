"""Bundled scenario and parameter files, found by name (model.md §11, §12).

The files are the repository's top-level ``scenarios/`` folder. ``hstrain_cli/scenarios`` is a
symbolic link to it and ``pyproject.toml`` declares ``scenarios/**/*.toml`` package data, so an
editable install (and a source checkout) reads the folder in place and a wheel carries the same
files; ``importlib.resources`` finds them either way. ``--scenario`` and ``--params`` take a path
first: only a path that does not exist is looked up here, with or without ``.toml``.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path, PurePosixPath

from hstrain_cli.errors import ScenarioError

__all__ = [
    "DEFAULT_SCENARIO",
    "Bundled",
    "FileOrigin",
    "bundled_file",
    "bundled_files",
    "bundled_root",
    "file_origin",
    "resolve_file",
]

DEFAULT_SCENARIO = "crh3.toml"
"""The bundled scenario of ``simulate``, ``compare``, ``tune`` and ``sweep`` without --scenario."""


@dataclass(frozen=True)
class Bundled:
    """One bundled file: its name under ``scenarios/`` (e.g. ``tuned/crh3/pid.toml``)."""

    name: str
    path: Path
    kind: str
    """``scenario`` (a whole scenario: it has a top-level ``name``) or ``parameter``."""
    description: str
    """The file's first comment sentence."""


@dataclass(frozen=True)
class FileOrigin:
    """Where a scenario or parameter file came from, for manifests: a bundled name or a path."""

    path: str
    """The file's absolute path."""
    bundled: str | None
    sha256: str
    given: str = ""
    """The path as given (a bundled file's: the path it was found at)."""

    @property
    def label(self) -> str:
        """The bundled name, or the absolute path."""
        return self.bundled or self.path

    @property
    def name(self) -> str:
        """The bundled name, or the path as given: what records and messages show (never the
        installed package's path)."""
        return self.bundled or self.given or self.path

    def record(self) -> dict[str, str]:
        """``{"bundled": name, "sha256": ...}`` or ``{"path": path, "sha256": ...}``."""
        return {"bundled" if self.bundled else "path": self.label, "sha256": self.sha256}


def bundled_root() -> Path:
    """The folder of bundled files inside the installed package."""
    return Path(str(resources.files("hstrain_cli").joinpath("scenarios")))


def first_comment(text: str) -> str:
    """The file's first comment sentence: from the first ``#`` line to the first that ends
    with a full stop (or the end of the comment), joined into one line."""
    lines: list[str] = []
    for line in text.splitlines():
        if line.startswith("#"):
            lines.append(line.lstrip("#").strip())
            if lines[-1].endswith("."):
                break
        elif lines:
            break
    return " ".join(lines)


def bundled_files() -> tuple[Bundled, ...]:
    """Every bundled TOML file, sorted by name."""
    root = bundled_root()
    found = []
    for path in sorted(root.rglob("*.toml")):
        text = path.read_text(encoding="utf-8")
        kind = "scenario" if "name" in tomllib.loads(text) else "parameter"
        name = path.relative_to(root).as_posix()
        about = first_comment(text)
        if path.is_symlink():  # crh3.tuned.toml: a short name for a file of tuned/
            about = f"alias of {path.resolve().relative_to(root.resolve()).as_posix()}: {about}"
        found.append(Bundled(name, path, kind, about))
    return tuple(found)


def lookup(name: str) -> Path | None:
    """The bundled file ``name`` (``.toml`` optional), or None; never outside the folder."""
    pure = PurePosixPath(name.replace("\\", "/"))
    if pure.is_absolute() or ".." in pure.parts or not pure.parts:
        return None
    if pure.suffix != ".toml":
        pure = pure.with_name(pure.name + ".toml")
    path = bundled_root().joinpath(*pure.parts)
    return path if path.is_file() else None


def names_of(kind: str | None = None) -> str:
    """The bundled names (of one kind), for error messages."""
    return ", ".join(b.name for b in bundled_files() if kind in (None, b.kind)) or "none"


def resolve_file(path: str | Path, what: str = "scenario") -> Path:
    """A path that exists, else the bundled file of that name; else one line naming the choices.

    ``what`` is ``scenario`` or ``parameter`` (which names the error lists).
    """
    given = Path(path)
    if given.exists() or given.is_absolute():
        return given
    found = lookup(str(path))
    if found is None:
        near = lookup(given.name) if given.suffix == ".toml" and ".." not in given.parts else None
        if near is not None:  # e.g. scenarios/crh3_sine.toml, the repository's path of it
            name = near.relative_to(bundled_root()).as_posix()
            raise ScenarioError(
                f"{path}: {what} file not found; the bundled {name} has its name: give it "
                f"by name, e.g. {name.removesuffix('.toml')}"
            )
        raise ScenarioError(
            f"{path}: {what} file not found, and no bundled {what} file has that name; "
            f"bundled: {names_of(what)}"
        )
    return found


def bundled_file(name: str) -> Path:
    """The bundled file ``name`` only (no path lookup), e.g. for ``hstrain reproduce``."""
    found = lookup(name)
    if found is None:
        raise ScenarioError(f"{name}: no such bundled file; bundled: {names_of()}")
    return found


def file_origin(path: Path) -> FileOrigin:
    """Name (if bundled) or absolute path, and sha256 of the file's bytes; a link keeps its own
    name (``crh3.tuned.toml``, an alias, is recorded as such)."""
    resolved = path.absolute().parent.resolve() / path.name
    root = bundled_root().resolve()
    bundled = resolved.relative_to(root).as_posix() if resolved.is_relative_to(root) else None
    digest = hashlib.sha256(resolved.read_bytes()).hexdigest()
    return FileOrigin(str(resolved), bundled, digest, str(path))
