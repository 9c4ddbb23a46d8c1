"""Run directories hstrain owns: checked before a run, locked while it runs, written atomically.

``--out`` names a directory hstrain owns (model.md §12). Before any simulation, :func:`claimed`

- refuses the current directory or a parent of it (an empty path is the current directory), an
  unexpanded ``~``, a symlink, something that is not a directory, and a path it cannot create;
- creates the directory if needed and takes an OS-level lock on it (``fcntl.flock`` on the
  directory itself, released by the kernel when the process ends, so no lock file is left and a
  killed run never leaves a stale lock); a second run into the same directory fails at once;
- refuses a directory holding anything hstrain did not write, or a run of another command;
  an earlier run of the same command is replaced only with ``--force``, which removes only the
  files the run's manifest lists and the report hstrain wrote (report.md and report.html by
  their title, ``figures/`` by its record of names and hashes): a directory that also holds
  files of the user is refused, never emptied.

:func:`staged_run` (simulate, compare) writes into a hidden staging directory beside ``--out``
and renames it over the (then empty) ``--out`` in one ``rename``; staging directories (and the
part files of atomic writes) carry a mark (atomic.py), by which the next run into the same
``--out`` recognises and removes what a killed run left. Tune and sweep directories are filled
in place (they are checkpoints) under the same lock; :func:`locked` locks a directory that
``hstrain report`` adds its files to.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Collection, Iterator
from pathlib import Path

from hstrain_cli.atomic import STAGING_MARK, current_umask, is_staging, staging_dir
from hstrain_cli.errors import HstrainError

__all__ = [
    "FIGURES_RECORD",
    "OWN_FILES",
    "REPORT_TITLE",
    "claimed",
    "figure_record",
    "locked",
    "read_json",
    "recorded_command",
    "remove_run",
    "reserved",
    "sha256_of",
    "staged_run",
    "write_error",
]

REPORT_FILES = ("report.md", "report.html", "figures")
"""What ``hstrain report`` adds to a directory; hstrain's own by their content (REPORT_TITLE,
FIGURES_RECORD), not by their names."""
REPORT_TITLE = "hstrain report"
"""The start of every report's title: a report.md/report.html without it is not hstrain's."""
FIGURES_RECORD = ".hstrain-figures.json"
"""In ``figures/``: the name and sha256 of every PNG ``hstrain report`` wrote there."""
OWN_FILES = {
    "simulate": (
        "manifest.json",
        "timeseries.csv",
        "cars.csv",
        "table4.csv",
        "run.rrd",
        "speed.png",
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
    ),
    "sweep": ("manifest.json", "results.csv", "summary.csv", "paired.csv", "cells"),
}
OWN_FILES["compare"] = OWN_FILES["simulate"]
"""The files each command may write into its directory (beside REPORT_FILES); what a run wrote
is listed in its manifest (``files``), and ``--force`` removes only those."""
STAGING_PREFIX = ".{name}.hstrain-"
"""Staging directories of a run beside its --out (marked, atomic.STAGING_MARK)."""


def read_json(file: Path) -> dict | None:
    """A JSON object from ``file``, or None if it is missing or not one."""
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return data if isinstance(data, dict) else None


def recorded_command(directory: Path) -> str | None:
    """The command the manifest in ``directory`` records, or None if there is none."""
    data = read_json(directory / "manifest.json")
    command = None if data is None else data.get("command")
    return command if isinstance(command, str) else None


def sha256_of(file: Path) -> str:
    """The SHA-256 of a file's bytes."""
    return hashlib.sha256(file.read_bytes()).hexdigest()


def is_report_page(file: Path) -> bool:
    """Whether ``file`` is a report.md or report.html that ``hstrain report`` wrote."""
    if file.is_symlink() or not file.is_file():
        return False
    with file.open(encoding="utf-8", errors="replace") as fh:
        return REPORT_TITLE in fh.read(4000)


def figure_record(directory: Path) -> dict[str, str | None]:
    """Name -> sha256 of the figures ``hstrain report`` wrote into ``directory/figures``
    (plain ``*.png`` names only).

    Without a record (a report of an earlier hstrain), the PNGs that hstrain's report.md shows
    count as its own (sha256 None: not known)."""
    figures = directory / "figures"
    data = read_json(figures / FIGURES_RECORD)
    if data is not None:
        files = data.get("files")
        listed = files.items() if isinstance(files, dict) else ()
        return {
            name: digest
            for name, digest in listed
            if Path(name).name == name and name.endswith(".png") and isinstance(digest, str)
        }
    page = directory / "report.md"
    if not (figures.is_dir() and is_report_page(page)):
        return {}
    text = page.read_text(encoding="utf-8", errors="replace")
    return {p.name: None for p in figures.glob("*.png") if f"figures/{p.name}" in text}


def own_figures(directory: Path) -> list[Path]:
    """The files in ``directory/figures`` that ``hstrain report`` wrote and nobody changed."""
    figures = directory / "figures"
    own = []
    for name, digest in figure_record(directory).items():
        file = figures / name
        if file.is_file() and not file.is_symlink() and digest in (None, sha256_of(file)):
            own.append(file)
    return own


def foreign_report_files(directory: Path) -> list[str]:
    """Entries named like the report's that ``hstrain report`` did not write (or that were
    changed since), e.g. a report.md of the user's or ``figures/notes.txt``."""
    foreign = [
        name
        for name in ("report.md", "report.html")
        if (directory / name).exists() or (directory / name).is_symlink()
        if not is_report_page(directory / name)
    ]
    figures = directory / "figures"
    if figures.is_symlink() or (figures.exists() and not figures.is_dir()):
        return [*foreign, "figures"]
    if figures.is_dir():
        own = {p.name for p in own_figures(directory)} | {FIGURES_RECORD}
        foreign += [f"figures/{p.name}" for p in sorted(figures.iterdir()) if p.name not in own]
    return foreign


def remove_report(directory: Path) -> None:
    """Delete what ``hstrain report`` wrote into ``directory``, and nothing else."""
    for name in ("report.md", "report.html"):
        if is_report_page(directory / name):
            (directory / name).unlink()
    figures = directory / "figures"
    for file in own_figures(directory):
        file.unlink()
    (figures / FIGURES_RECORD).unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        figures.rmdir()  # only if nothing of the user's is left in it


def check_path(out: Path, option: str = "--out") -> Path:
    """The absolute target of ``--out``; refuses paths no run may be written to."""
    if str(out) in ("", "."):
        raise HstrainError(
            f"{option} {str(out)!r}: the current directory cannot hold a run; name a new "
            "directory, e.g. --out runs/NAME"
        )
    if str(out).startswith("~"):
        raise HstrainError(
            f"{option} {out}: '~' was not expanded (it was quoted); write the path out, "
            "e.g. $HOME/runs/NAME"
        )
    if out.is_symlink():
        raise HstrainError(f"{option} {out}: is a symlink; give the real directory")
    target = out.resolve()
    cwd = Path.cwd().resolve()
    if target == cwd or target in cwd.parents:
        where = "the current directory" if target == cwd else "a parent of the current directory"
        raise HstrainError(
            f"{option} {out}: is {where}; name a new directory, e.g. --out runs/NAME"
        )
    if target.exists() and not target.is_dir():
        raise HstrainError(f"{option} {out}: exists and is not a directory")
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


def lock(label: str, target: Path) -> int:
    """An open descriptor of ``target`` holding an exclusive flock; fails at once if taken."""
    fd = os.open(target, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise HstrainError(
            f"{label}: another hstrain run is writing there; wait for it or choose another"
        ) from None
    return fd


def leftovers(target: Path) -> list[Path]:
    """Staging directories inside ``target`` (marked: part files of a killed write)."""
    return [p for p in target.iterdir() if p.name.startswith(".") and is_staging(p)]


def run_files(target: Path, own: Collection[str]) -> list[str]:
    """The files the run in ``target`` wrote: those its manifest lists (``files``) among the
    names its command writes (``own``); all of ``own`` for a manifest of an earlier hstrain,
    which lists none."""
    data = read_json(target / "manifest.json") or {}
    files = data.get("files")
    return [str(n) for n in files if str(n) in own] if isinstance(files, list) else list(own)


def foreign_files(target: Path, own: Collection[str]) -> list[str]:
    """Entries of ``target`` that hstrain did not write: not among the run's files, hstrain's
    report files or marked staging directories."""
    skip = {p.name for p in leftovers(target)} | set(run_files(target, own))
    names = sorted(
        p.name for p in target.iterdir() if p.name not in skip and p.name not in REPORT_FILES
    )
    return names + foreign_report_files(target)


def previous_command(target: Path, command: str, own: Collection[str]) -> str | None:
    """The command whose run ``target`` holds: its manifest's, or, for a folder of runs
    without one (an earlier hstrain's), ``command`` when every entry is one of its own."""
    recorded = recorded_command(target)
    if recorded is not None:
        return recorded
    entries = [p for p in target.iterdir() if p.name not in REPORT_FILES]
    ours = all(p.name in own or is_staging(p) for p in entries)
    if ours and any(recorded_command(p) is not None for p in entries):
        return command
    return None


def check_contents(
    out: Path, target: Path, command: str, own: Collection[str], force: bool, resume: bool
) -> None:
    """Refuse a directory that holds user files, another command's run, or (without --force)
    an earlier run of ``command``."""
    stale = leftovers(target)
    if not [p for p in target.iterdir() if p not in stale]:
        if resume:
            raise HstrainError(f"--resume {out}: the directory is empty; nothing to resume")
        return
    previous = previous_command(target, command, own)
    if previous is None:
        names = ", ".join(sorted(p.name for p in target.iterdir())[:3])
        raise HstrainError(
            f"--out {out}: holds files hstrain did not write ({names}); choose another directory"
        )
    if previous != command:
        raise HstrainError(f"--out {out}: holds a {previous} run; {command} will not replace it")
    foreign = foreign_files(target, own)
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


def remove_run(target: Path, command: str) -> None:
    """Delete the files the run of ``command`` in ``target`` wrote and its report, nothing
    else (``--force``); the manifest goes last."""
    names = run_files(target, OWN_FILES[command])
    for name in sorted(names, key=lambda n: n == "manifest.json"):
        path = target / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
    remove_report(target)


def remove_leftovers(target: Path) -> None:
    """Staging directories a killed run left, inside ``target`` and beside it."""
    pattern = STAGING_PREFIX.format(name=target.name) + "*"
    for stale in [*leftovers(target), *target.parent.glob(pattern)]:
        if is_staging(stale):
            shutil.rmtree(stale, ignore_errors=True)


def write_error(
    out: Path, exc: OSError, what: str, error: type[HstrainError] = HstrainError
) -> HstrainError:
    """One line for a failed write (disk full, permissions) naming the directory; ``error``
    RunError for a run that had started (exit code 1)."""
    reason = exc.strerror or type(exc).__name__
    return error(f"--out {out}: cannot write ({reason}); {what}")


RESERVE_BYTES = 1 << 20
"""Space a run filled in place holds back, to record on a full disk that it failed."""


@contextlib.contextmanager
def reserved(target: Path) -> Iterator[Callable[[], None]]:
    """Hold RESERVE_BYTES in ``target`` (a marked staging directory, so a killed run's is
    removed by the next claim) while the block runs; yields ``release()``, which frees it.
    No room for the reserve is one line: the run has not started."""
    try:
        staging = staging_dir(target, ".reserve.hstrain-")
    except OSError as exc:
        raise write_error(target, exc, "nothing was started") from None

    def release() -> None:
        shutil.rmtree(staging, ignore_errors=True)

    try:
        try:
            with (staging / "reserve").open("wb") as fh:
                os.posix_fallocate(fh.fileno(), 0, RESERVE_BYTES)
        except OSError as exc:
            raise write_error(target, exc, "nothing was started") from None
        yield release
    finally:
        release()


@contextlib.contextmanager
def claimed(
    out: Path,
    command: str,
    *,
    force: bool = False,
    resume: bool = False,
    own: Collection[str] | None = None,
) -> Iterator[Path]:
    """Check, create and lock ``out`` for ``command``; yields its absolute path.

    ``own`` are the names ``command`` writes (default ``OWN_FILES[command]``). On an error (or
    Ctrl-C) inside the block, a directory this call created is removed again if nothing was
    left in it.
    """
    target = check_path(out)
    if resume and not target.is_dir():
        raise HstrainError(f"--resume {out}: no such directory")
    made = create(out, target)
    fd = lock(f"--out {out}", target)  # the lock holder owns the directory, even one made here
    try:
        names = OWN_FILES[command] if own is None else own
        check_contents(out, target, command, names, force, resume)
        remove_leftovers(target)  # ours, and we hold the lock
        yield target
    except BaseException:
        if made:
            with contextlib.suppress(OSError):
                target.rmdir()
        raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def locked(directory: Path, label: str) -> Iterator[Path]:
    """Lock an existing directory that hstrain adds files to (``hstrain report``); yields its
    absolute path. A second hstrain run into it fails at once, as with :func:`claimed`."""
    target = directory.resolve()
    fd = lock(f"{label} {directory}", target)
    try:
        remove_leftovers(target)
        yield target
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
            tmp = staging_dir(target.parent, STAGING_PREFIX.format(name=target.name))
        except OSError as exc:
            raise write_error(out, exc, "nothing was written") from None
        try:
            yield tmp
            os.unlink(tmp / STAGING_MARK)
            remove_run(target, command)
            os.rename(tmp, target)
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise write_error(out, exc, "nothing was written") from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
