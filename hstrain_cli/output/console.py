"""What hstrain tells the terminal besides its results: progress bars, warnings and interrupts.

One format for each: ``hstrain: warning: ...`` and ``hstrain: interrupted: ...`` on stderr (the
CLI's errors are ``hstrain: error: ...``), and one kind of bar (rich) for runs, tunes and sweeps.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator

__all__ = ["Update", "interrupted", "progress_bar", "warn"]

Update = Callable[..., None]
"""``update(completed, **fields)``: move a bar to ``completed`` and set its fields (and
``description`` or ``total``)."""
PERCENT = "{task.percentage:>3.0f}%"
COUNT = "{task.completed}/{task.total}"


def say(kind: str, line: str) -> None:
    """``hstrain: KIND: LINE`` on stderr."""
    print(f"hstrain: {kind}: {line}", file=sys.stderr, flush=True)


def warn(line: str) -> None:
    """One warning line on stderr."""
    say("warning", line)


def interrupted(line: str) -> None:
    """The one line that Ctrl-C ends a command with (what was kept, how to go on)."""
    say("interrupted", line)


@contextlib.contextmanager
def progress_bar(
    quiet: bool,
    label: str,
    total: float,
    *,
    counts: str = PERCENT,
    detail: str = "",
    after_s: float = 0.0,
    transient: bool = False,
) -> Iterator[Update | None]:
    """A bar of ``completed`` out of ``total`` with the time left, shown from the first
    update at least ``after_s`` after the start; None if ``quiet``.

    ``counts`` and ``detail`` are rich column templates (``detail`` may use the fields an
    update sets, e.g. ``"best {task.fields[best]:.6g}"``); an update may also change the
    ``description`` (``label`` at first) and the ``total``, e.g. for the stage after the main
    work (writing the files), so that the bar never stands still unexplained.
    """
    if quiet:
        yield None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    columns = [TextColumn("{task.description}"), BarColumn(), TextColumn(counts)]
    columns += [TextColumn(detail)] if detail else []
    bar = Progress(*columns, TimeRemainingColumn(), transient=transient)
    start = time.monotonic()
    task = None

    def update(completed: float, **fields) -> None:
        nonlocal task
        if task is None:
            if time.monotonic() - start < after_s:
                return
            own = {k: v for k, v in fields.items() if k not in ("description", "total")}
            task = bar.add_task(label, total=total, **own)  # the fields before it is drawn
            bar.start()
        bar.update(task, completed=completed, **fields)

    try:
        yield update
    finally:
        if task is not None:
            bar.stop()
