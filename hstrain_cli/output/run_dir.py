"""Run directories hstrain owns: checked before a run, locked while it runs, written atomically.

``--out`` names a directory hstrain owns (model.md §12). Before any simulation, :func:`claimed`

- refuses the current directory or a parent of it (an empty path is the current directory), a
  symlink, something that is not a directory, and a path it cannot create;
- creates the directory if needed and takes an OS-level lock on it (``fcntl.flock`` on the
  directory itself, released by the kernel when the process ends, so no lock file is left and a
  killed run never leaves a stale lock); a second run into the same directory fails at once;
- refuses a directory holding anything hstrain did not write, or a run of another command;
  an earlier run of the same command is replaced only with ``--force``, which removes only
  hstrain's own files: a directory that also holds files of the user is refused, never emptied.

:func:`staged_run` (simulate, compare) writes into a hidden staging directory beside ``--out``
and renames it over the (then empty) ``--out`` in one ``rename``; staging directories left by
a killed run are removed by the next run into the same ``--out``. Tune directories are filled in
place (they are checkpoints) under the same lock.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from hstrain_cli.errors import HstrainError

__all__ = [
    "OWN_FILES",
    "claimed",
    "recorded_command",
    "remove_own_files",
    "staged_run",
    "write_error",
]

REPORT_FILES = ("report.md", "report.html", "figures")
"""What ``hstrain report`` adds to a run directory."""
OWN_FILES = {
    "simulate": (
        "manifest.json",
        "timeseries.csv",
        "table4.csv",
        "run.rrd",
        "speed.png",
        *REPORT_FILES,
    ),
    "tune": (
        "manifest.json",
        "history.csv",
        "checkpoint.npz",
        "tuned.toml",
        "table3.csv",
        "validation.csv",
        "tune.rrd",
        "swarm.npz",
        *REPORT_FILES,
    ),
}
OWN_FILES["compare"] = OWN_FILES["simulate"]
OWN_FILES["sweep"] = (
    "manifest.json",
    "results.csv",
    "summary.csv",
    "paired.csv",
    "cells",
    *REPORT_FILES,
)
"""The files each command writes into its directory; ``--force`` removes only these."""
STAGING_MARK = ".hstrain-staging"
"""File inside a staging directory that marks it as hstrain's own."""


def recorded_command(directory: Path) -> str | None:
    """The command the manifest in ``directory`` records, or None if there is none."""
    try:
        return str(json.loads((directory / "manifest.json").read_text())["command"])
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
        return None


def check_path(out: Path) -> Path:
    """The absolute target of ``--out``; refuses paths no run may be written to."""
    if str(out) in ("", "."):
        raise HstrainError(
            f"--out {str(out)!r}: the current directory cannot hold a run; name a new "
            "directory, e.g. --out runs/NAME"
        )
    if out.is_symlink():
        raise HstrainError(f"--out {out}: is a symlink; give the real directory")
    target = out.resolve()
    cwd = Path.cwd().resolve()
    if target == cwd or target in cwd.parents:
        where = "the current directory" if target == cwd else "a parent of the current directory"
        raise HstrainError(f"--out {out}: is {where}; name a new directory, e.g. --out runs/NAME")
    if target.exists() and not target.is_dir():
        raise HstrainError(f"--out {out}: exists and is not a directory")
    return target


def create(out: Path, target: Path) -> bool:
    """Create ``target`` (and its parents); True if this call created it."""
    try:
        target.mkdir(parents=True)
        os.chmod(target, 0o777 & ~current_umask())
        return True
    except FileExistsError:
        if not target.is_dir():
            raise HstrainError(f"--out {out}: exists and is not a directory") from None
        return False
    except OSError as exc:
        raise HstrainError(f"--out {out}: cannot create it ({exc.strerror})") from None


def current_umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def lock(out: Path, target: Path) -> int:
    """An open descriptor of ``target`` holding an exclusive flock; fails at once if taken."""
    fd = os.open(target, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise HstrainError(
            f"--out {out}: another hstrain run is writing there; wait for it or choose another"
        ) from None
    return fd


def is_leftover(name: str, command: str) -> bool:
    """A part file (``.NAME.part``, ``checkpoint.npz.part``) or a report's staging directory
    (``.report-*``) that only a killed run leaves behind."""
    own = OWN_FILES[command]
    parts = {f".{n}.part" for n in own} | {f"{n}.part" for n in own}
    return name in parts or name.startswith(".report-")


def is_own(name: str, command: str) -> bool:
    """Whether ``command`` writes ``name`` (or leaves it when killed)."""
    return name in OWN_FILES[command] or is_leftover(name, command)


def foreign_files(target: Path, command: str) -> list[str]:
    """Names in ``target`` that ``command`` did not write."""
    return sorted(p.name for p in target.iterdir() if not is_own(p.name, command))


def check_contents(out: Path, target: Path, command: str, force: bool, resume: bool) -> None:
    """Refuse a directory that holds user files, another command's run, or (without --force)
    an earlier run of ``command``."""
    if not any(target.iterdir()):
        if resume:
            raise HstrainError(f"--resume {out}: the directory is empty; nothing to resume")
        return
    previous = recorded_command(target)
    if previous is None:
        names = ", ".join(sorted(p.name for p in target.iterdir())[:3])
        raise HstrainError(
            f"--out {out}: holds files hstrain did not write ({names}); choose another directory"
        )
    if previous != command:
        raise HstrainError(f"--out {out}: holds a {previous} run; {command} will not replace it")
    foreign = foreign_files(target, command)
    if foreign:
        raise HstrainError(
            f"--out {out}: holds files hstrain did not write ({', '.join(foreign[:3])}) beside "
            f"a {command} run; move them out or choose another directory"
        )
    if not (force or resume):
        hint = "; add --force to replace it" + (
            f", or --resume {out} to continue it" if command == "tune" else ""
        )
        raise HstrainError(f"--out {out}: holds an earlier {command} run{hint}")


def remove_own_files(target: Path, command: str, only_leftovers: bool = False) -> None:
    """Delete the files ``command`` writes (or just its leftovers), and nothing else."""
    for path in target.iterdir():
        if not (is_leftover if only_leftovers else is_own)(path.name, command):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def staging_dirs(target: Path) -> list[Path]:
    """Hidden staging directories of ``target`` that hstrain made (they carry STAGING_MARK)."""
    return [
        p
        for p in target.parent.glob(f".{target.name}.hstrain-*")
        if p.is_dir() and not p.is_symlink() and (p / STAGING_MARK).is_file()
    ]


def write_error(out: Path, exc: OSError, what: str) -> HstrainError:
    """One line for a failed write (disk full, permissions) naming the directory."""
    reason = exc.strerror or type(exc).__name__
    return HstrainError(f"--out {out}: cannot write ({reason}); {what}")


@contextlib.contextmanager
def claimed(
    out: Path, command: str, *, force: bool = False, resume: bool = False
) -> Iterator[Path]:
    """Check, create and lock ``out`` for ``command``; yields its absolute path.

    On an error (or Ctrl-C) inside the block, a directory this call created is removed again
    if nothing was left in it.
    """
    target = check_path(out)
    if resume and not target.is_dir():
        raise HstrainError(f"--resume {out}: no such directory")
    made = create(out, target)
    fd = lock(out, target)  # a run that holds the lock owns the directory, even one made here
    try:
        check_contents(out, target, command, force, resume)
        remove_own_files(target, command, only_leftovers=True)  # ours, and we hold the lock
        for stale in staging_dirs(target):
            shutil.rmtree(stale, ignore_errors=True)
        yield target
    except BaseException:
        if made:
            with contextlib.suppress(OSError):
                target.rmdir()
        raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def staged_run(out: Path, command: str, *, force: bool = False) -> Iterator[Path]:
    """Claim ``out`` and yield an empty staging directory; on success it becomes ``out``.

    The staging directory is made before the block runs (so an uncreatable place fails before
    the simulation). At the end the old run's own files are removed and the staging directory is
    renamed over the empty ``out``: readers see the old run or the new one, never half of one.
    A failed write (disk full, permissions) removes the staging directory and is one line.
    """
    with claimed(out, command, force=force) as target:
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.hstrain-", dir=target.parent))
        except OSError as exc:
            raise write_error(out, exc, "nothing was written") from None
        try:
            (tmp / STAGING_MARK).write_text(f"{os.getpid()}\n")
            os.chmod(tmp, 0o777 & ~current_umask())
            yield tmp
            (tmp / STAGING_MARK).unlink()
            remove_own_files(target, command)
            os.rename(tmp, target)
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise write_error(out, exc, "nothing was written") from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
