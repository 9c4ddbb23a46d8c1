"""Executors: map a pure function over inputs inline, on a local process pool, or on Dask.

Experiments are pure functions of their inputs (model.md §12), so where they run does not change
their numbers: ``executor.map(fn, items)`` returns ``[fn(item) for item in items]`` whichever
executor runs it. Three are offered:

- ``InlineExecutor``: in this process, one item after the other (``--workers 1``);
- ``ThreadExecutor``: ``workers`` threads of this process; the compiled kernels release the GIL,
  so items that spend their time in a kernel (a tune's parts of a batch) run side by side
  without a process's start-up;
- ``PoolExecutor``: a pool of ``workers`` local processes (spawned, so no state is inherited);
- ``DaskExecutor``: the workers of a running Dask distributed scheduler (``--scheduler ADDRESS``);
  ``dask[distributed]`` is imported only here, and only when such an executor is made.

``fn`` and the items must be picklable (a module-level function or a ``functools.partial`` of
one) for the pool and Dask. An executor is a context manager; it keeps its pool (or client) from
the first ``map`` until it is closed, so repeated calls (one per tuning iteration) pay the start-up
once.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import logging
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from hstrain_cli.errors import HstrainError, RunError
from hstrain_cli.interrupts import is_interrupt, plain_interrupts, sigint_ignored

__all__ = [
    "DASK_INSTALL_HINT",
    "DaskExecutor",
    "Executor",
    "Failure",
    "InlineExecutor",
    "PoolExecutor",
    "ThreadExecutor",
    "make_executor",
]

DASK_INSTALL_HINT = "--scheduler needs Dask: pip install 'hstrain[dask]'"

OnDone = Callable[[int, Any], None]


@dataclass(frozen=True)
class Failure:
    """The result of an item whose function raised (with ``capture=True``).

    ``reason`` is one line (exception type and first line of its message); ``details`` is the
    formatted traceback, including a worker's remote one.
    """

    reason: str
    details: str = ""

    @classmethod
    def of(cls, exc: BaseException) -> Failure:
        """The Failure describing ``exc``."""
        message = str(exc).strip().splitlines()
        reason = type(exc).__name__ + (f": {message[0]}" if message else "")
        return cls(reason, "".join(traceback.format_exception(exc)))


class Executor:
    """Maps a function over items; subclasses say where the calls run."""

    name = "executor"

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Sequence[Any],
        *,
        on_done: OnDone | None = None,
        capture: bool = False,
    ) -> list:
        """``[fn(item) for item in items]``, in item order, whatever order the calls finish in.

        Parameters
        ----------
        fn : a pure function of one item.
        items : the inputs.
        on_done : called in this process as ``on_done(index, result)`` when item ``index``
            finishes (in completion order); an exception it raises, KeyboardInterrupt included,
            stops the map and cancels the items not yet finished.
        capture : if True, an item whose call raised gets a ``Failure`` in its place (and
            ``on_done`` receives it) and the other items go on; if False, the first exception is
            raised here after the rest are cancelled.
        """
        results: list = [None] * len(items)
        with contextlib.closing(self.as_completed(fn, items, capture=capture)) as outcomes:
            for index, outcome in outcomes:
                results[index] = outcome
                if on_done is not None:
                    on_done(index, outcome)
        return results

    def as_completed(
        self, fn: Callable[[Any], Any], items: Sequence[Any], *, capture: bool = False
    ) -> Iterator[tuple[int, Any]]:
        """(index, ``fn(items[index])``) as the calls finish, holding no result once yielded.

        For results too big to keep together (a sweep's cells). ``capture`` is as for ``map``;
        closing the iterator early (``contextlib.closing``) cancels the items not yet finished.
        """
        if not items:
            return (outcome for outcome in ())
        return self.run(fn, items, capture)

    def run(self, fn, items: Sequence[Any], capture: bool) -> Iterator[tuple[int, Any]]:
        """(index, result or Failure) in completion order, for at least one item."""
        raise NotImplementedError

    @property
    def slots(self) -> int:
        """How many calls run at once (1 inline)."""
        return 1

    def close(self) -> None:
        """Release workers (nothing to release by default)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def outcome_of(get: Callable[[], Any], capture: bool) -> Any:
    """``get()``, or its exception as a Failure when capturing (never Ctrl-C's)."""
    with plain_interrupts():
        if not capture:
            return get()
        try:
            return get()
        except Exception as exc:
            if is_interrupt(exc):
                raise
            return Failure.of(exc)


class InlineExecutor(Executor):
    """Every call in this process, in item order."""

    name = "inline"

    def run(self, fn, items, capture):
        for index, item in enumerate(items):
            yield index, outcome_of(lambda item=item: fn(item), capture)


def check_workers(workers: int) -> int:
    """``workers``, or HstrainError when it is below 1."""
    if workers < 1:
        raise HstrainError(f"--workers: must be an integer >= 1, got {workers}")
    return workers


class ThreadExecutor(Executor):
    """``workers`` threads of this process (never more than there are items).

    A thread cannot be stopped from outside: on Ctrl-C or an error the queued items are
    cancelled, and the running ones finish their item before the process can exit (a part of
    a tune's batch: about a second at the default swarm, longer for parts of hundreds of loops).
    """

    name = "threads"

    def __init__(self, workers: int):
        self.workers = check_workers(workers)

    @property
    def slots(self) -> int:
        return self.workers

    def run(self, fn, items, capture):
        from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

        pool = ThreadPoolExecutor(min(self.workers, len(items)), thread_name_prefix="hstrain")
        pending = {
            pool.submit(outcome_of, functools.partial(fn, item), capture): i
            for i, item in enumerate(items)
        }
        try:
            while pending:
                done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=pending.get):
                    yield pending.pop(future), future.result()
        finally:
            pool.shutdown(wait=not pending, cancel_futures=True)


PR_SET_PDEATHSIG = 1
"""prctl(2): the signal a Linux process gets when its parent dies."""


def start_worker(parent_pid: int) -> None:
    """A pool worker leaves Ctrl-C to the main process, which stops it, and never outlives
    that process: on Linux the kernel kills it when its parent dies (even by SIGKILL);
    elsewhere a thread watches the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    else:
        threading.Thread(target=watch_parent, args=(parent_pid,), daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)


def watch_parent(parent_pid: int) -> None:
    """End this process once its parent has gone."""
    while os.getppid() == parent_pid:
        time.sleep(0.5)
    os._exit(1)


class PoolExecutor(Executor):
    """A pool of ``workers`` spawned local processes (never more than there are items)."""

    name = "pool"

    def __init__(self, workers: int):
        self.workers = check_workers(workers)
        self.pool = None

    @property
    def slots(self) -> int:
        return self.workers

    def ensure_pool(self, n_items: int):
        """The pool, started on first use with min(workers, n_items) processes."""
        if self.pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(
                min(self.workers, n_items),
                mp_context=multiprocessing.get_context("spawn"),
                initializer=start_worker,
                initargs=(os.getpid(),),
            )
        return self.pool

    def run(self, fn, items, capture):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        pool = self.ensure_pool(len(items))
        with sigint_ignored():  # the workers it starts ignore Ctrl-C from their first instant
            pending = {pool.submit(fn, item): i for i, item in enumerate(items)}
        broken = False
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=pending.get):
                    broken |= isinstance(future.exception(), BrokenProcessPool)
                    yield pending.pop(future), outcome_of(future.result, capture)
        except BaseException:
            self.stop()
            raise
        if broken:
            self.stop()  # a worker died (killed, out of memory): the next map starts afresh

    def stop(self) -> None:
        """Cancel what is queued and end the worker processes before returning (Ctrl-C, an error).

        ProcessPoolExecutor (Python 3.11) cannot cancel a running task, so its workers are
        terminated; the shutdown then waits for the pool's own thread, which reaps them: polling
        them from here while that thread reaps them could see a dead worker as alive.
        """
        if self.pool is None:
            return
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = None

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True)
            self.pool = None


def check_address(address: str) -> None:
    """A malformed address fails here: distributed.Client would leave a half-made client behind
    that times out noisily when garbage-collected."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(location)
    except ValueError as exc:
        raise HstrainError(
            f"--scheduler {address}: not a scheduler address like tcp://host:8786 ({exc})"
        ) from None


def quiet_dask_logs() -> None:
    """Dask logs a lost scheduler as tracebacks; hstrain says it in one line (``run``)."""
    for name in ["distributed", *logging.root.manager.loggerDict]:
        if name.split(".")[0] == "distributed":
            logging.getLogger(name).setLevel(logging.CRITICAL)


class DaskExecutor(Executor):
    """The workers of the Dask distributed scheduler at ``address`` (e.g. tcp://host:8786)."""

    name = "dask"

    def __init__(self, address: str, timeout_s: float = 10.0):
        try:
            import distributed
        except ImportError:
            raise HstrainError(DASK_INSTALL_HINT) from None
        check_address(address)
        quiet_dask_logs()
        try:
            self.client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise HstrainError(
                f"--scheduler {address}: cannot connect to a Dask scheduler ({reason})"
            ) from None
        self.address = address

    @property
    def slots(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def run(self, fn, items, capture):
        from distributed import as_completed

        futures = self.client.map(fn, list(items), pure=False, key=getattr(fn, "__name__", "fn"))
        index = {future.key: i for i, future in enumerate(futures)}
        try:
            for future in as_completed(futures, loop=self.client.loop):
                i = index[future.key]
                outcome = outcome_of(future.result, capture)
                if isinstance(outcome, Failure) and self.client.status != "running":
                    raise RunError(
                        f"--scheduler {self.address}: lost the connection to the Dask scheduler; "
                        "what finished is kept: run the same command again once it is back"
                    )
                futures[i] = None  # the last reference: the cluster may forget the result
                yield i, outcome
        except BaseException:
            self.client.cancel([f for f in futures if f is not None])
            raise

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()


def make_executor(
    workers: int | None = None, scheduler: str | None = None, *, threads: bool = False
) -> Executor:
    """The executor the ``--workers`` / ``--scheduler`` options ask for.

    A Dask cluster has its own workers, so giving both is an error. Without either, one worker
    per core; ``workers = 1`` runs inline. Workers are ``threads`` of this process (for items
    that spend their time in the kernels) or spawned processes.
    """
    if scheduler is not None:
        if workers is not None:
            raise HstrainError("give --workers or --scheduler, not both (Dask has its own workers)")
        return DaskExecutor(scheduler)
    if workers is None:
        workers = os.cpu_count() or 1
    if workers == 1:
        return InlineExecutor()
    return ThreadExecutor(workers) if threads else PoolExecutor(workers)
