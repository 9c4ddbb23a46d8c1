"""Ctrl-C as one KeyboardInterrupt, wherever it lands.

A SIGINT that arrives while a compiled (numba) kernel runs surfaces as ``SystemError: ...
returned a result with an exception set`` whose cause is the KeyboardInterrupt;
:func:`plain_interrupts` turns it back into a KeyboardInterrupt, so that the code that records
an interrupted run (a tune's status, a sweep's manifest) sees what the user did.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["is_interrupt", "plain_interrupts", "sigint_ignored"]


def is_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is a KeyboardInterrupt or was raised because of one."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or (None if exc.__suppress_context__ else exc.__context__)
    return False


@contextlib.contextmanager
def plain_interrupts() -> Iterator[None]:
    """Re-raise an exception caused by Ctrl-C as a plain KeyboardInterrupt."""
    try:
        yield
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        if is_interrupt(exc):
            raise KeyboardInterrupt from None
        raise


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ctrl-C is ignored inside the block (in the main thread; elsewhere signals are not
    delivered anyway): processes started here inherit the ignored signal, and a record of an
    interrupted run is written whole."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
