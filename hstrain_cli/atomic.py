"""Files and directories replaced in one step, through staging directories hstrain marks.

A reader sees the old file (or run directory) or the new one, never half of one. Everything
half-written lives in a hidden staging directory holding the mark file ``.hstrain-staging``;
a staging directory that a killed run left is recognised by that mark, never by its name alone,
so a user's file or directory of a similar name is never taken for one (:func:`is_staging`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["STAGING_MARK", "atomic_write", "current_umask", "is_staging", "staging_dir"]

STAGING_MARK = ".hstrain-staging"
"""The file inside every staging directory (it names the process that made it)."""


def current_umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def staging_dir(parent: Path, prefix: str) -> Path:
    """A new hidden directory ``parent/PREFIX...`` holding the mark, with the permissions a
    directory made under the umask has (it may become a run directory)."""
    path = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    try:
        (path / STAGING_MARK).write_text(f"hstrain staging directory of pid {os.getpid()}\n")
        os.chmod(path, 0o777 & ~current_umask())
    except BaseException:
        shutil.rmtree(path, ignore_errors=True)
        raise
    return path


def is_staging(path: Path) -> bool:
    """Whether ``path`` is a directory (not a symlink) that hstrain marked as staging."""
    mark = path / STAGING_MARK
    return path.is_dir() and not path.is_symlink() and mark.is_file() and not mark.is_symlink()


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """``write(part)`` to a part file in a staging directory beside ``path``, then rename it
    over ``path``; the staging directory is removed whatever happens.

    A reader (or a resume after Ctrl-C) sees the old file or the new one, never half of one;
    a failed write leaves the old file and re-raises.
    """
    staging = staging_dir(path.parent, f".{path.name}.hstrain-")
    try:
        part = staging / path.name
        write(part)
        os.replace(part, path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
