"""Where the runs of a sweep (or the logs of a report) execute: in this process, on a local
process pool, or on a Dask distributed cluster; the same driver over all three.

The driver (:func:`run_all`) keeps a few tasks per worker in flight and hands each outcome to
a callback as soon as it is known, in completion order (the caller orders the results).
A task that raises, or whose worker dies, is retried once after the main pass, one at a time
(so a run that kills its worker cannot take another run down with it), and then reported
as failed; it never stops the others.
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
import queue
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as cf_wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol

from ..errors import BBSError
from ..stop import SIGNALS as STOP_SIGNALS

CONNECT_TIMEOUT_S = 10.0  # how long to try reaching a Dask scheduler

# Imported once by the fork server, so each worker starts with them loaded.
PRELOAD = ["bbs_replay.fleet.worker", "bbs_replay.sim", "analyzers.report", "recorders.recorder"]


def describe_error(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__


class Executor(Protocol):
    """Runs ``fn(arg)`` somewhere; ``workers`` is how many run at once."""

    label: str
    workers: int

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Any: ...

    def wait(self, handles: Sequence[Any]) -> list[Any]:
        """Block until at least one handle is done; return the done ones."""
        ...

    def result(self, handle: Any) -> tuple[bool, Any]:
        """``(True, value)`` or ``(False, "ErrorType: message")``."""
        ...

    def close(self, cancel: bool = False) -> None: ...


# --------------------------------------------------------------------------- in process


@dataclass(eq=False)  # a handle: hashed by identity
class _Done:
    ok: bool
    value: Any


class InProcess:
    """Runs each task at once, in this process (``--workers 0``; tests and debugging)."""

    label = "this process"
    workers = 1

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> _Done:
        try:
            return _Done(True, fn(arg))
        except Exception as err:
            return _Done(False, describe_error(err))

    def wait(self, handles: Sequence[Any]) -> list[Any]:
        return list(handles)

    def result(self, handle: Any) -> tuple[bool, Any]:
        return handle.ok, handle.value

    def close(self, cancel: bool = False) -> None:
        pass


# --------------------------------------------------------------------------- local pool


def _ignore_sigint() -> None:
    # Ctrl-C, SIGTERM and SIGHUP are the driver's to handle (a terminal or a supervisor
    # signals the whole process group): it keeps the finished rows and stops the pool.
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def _context() -> Any:
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        return ctx
    return multiprocessing.get_context("spawn")


class LocalPool:
    """A local process pool (fork server where there is one: each worker starts from a
    process that already imported the simulation; never a plain fork of this process,
    whose polars and Dask threads would not survive it)."""

    def __init__(self, workers: int | None = None) -> None:
        n = workers if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise BBSError(f"--workers must be >= 1 (or 0: in this process), got {n}")
        self.workers = n
        self.label = f"a local pool of {n} worker process{'es' if n > 1 else ''}"
        self._generation = 0
        self._pool: ProcessPoolExecutor | None = None  # started at the first task
        self._gen_of: dict[int, int] = {}

    def _started(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=_context(), initializer=_ignore_sigint
            )
        return self._pool

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Future[Any]:
        try:
            fut = self._started().submit(fn, arg)
        except BrokenProcessPool:
            # a worker died and none of its pool's tasks has been collected yet (they will
            # tell, as an older generation's): this task goes to a new pool
            self._restart()
            fut = self._started().submit(fn, arg)
        self._gen_of[id(fut)] = self._generation
        return fut

    def _restart(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._generation += 1
        self._pool = None

    def wait(self, handles: Sequence[Any]) -> list[Any]:
        done, _ = cf_wait(handles, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, handle: Any) -> tuple[bool, Any]:
        gen = self._gen_of.pop(id(handle), self._generation)
        try:
            return True, handle.result()
        except BrokenProcessPool:
            if gen == self._generation and self._pool is not None:
                self._restart()  # the first task of its pool to tell: the next, a new pool
            return False, "worker died (its process ended during the run)"
        except Exception as err:
            return False, describe_error(err)

    def close(self, cancel: bool = False) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=cancel)
            self._pool = None


# --------------------------------------------------------------------------- dask


class DaskPool:
    """The workers of a Dask distributed scheduler (``--scheduler tcp://HOST:8786``).

    Each worker needs this package installed at the same version (a run checks it);
    ``--keep-logs`` writes each log on the worker that ran it, so give a shared folder."""

    def __init__(self, address: str, timeout_s: float | None = None) -> None:
        try:
            self._dist: Any = importlib.import_module("distributed")  # untyped: used as Any
        except ImportError:
            raise BBSError(
                "--scheduler needs Dask's distributed package: pip install 'bbs-replay[dask]'"
            ) from None
        try:
            self.client = self._dist.Client(
                address,
                timeout=CONNECT_TIMEOUT_S if timeout_s is None else timeout_s,
                set_as_default=False,
            )
        except (OSError, TimeoutError, ValueError) as err:
            raise BBSError(
                f"--scheduler {address}: cannot reach a Dask scheduler: {describe_error(err)}"
            ) from None
        self._done: queue.Queue[Any] = queue.Queue()  # futures, as they finish
        self._ready: set[Any] = set()  # finished, not yet asked for
        threads = self.client.nthreads()
        self.workers = max(1, sum(threads.values()))
        self.label = f"the Dask scheduler at {address} ({len(threads)} workers)"

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Any:
        fut = self.client.submit(fn, arg, pure=False)
        fut.add_done_callback(self._done.put)
        return fut

    def wait(self, handles: Sequence[Any]) -> list[Any]:
        wanted = set(handles)
        done = [h for h in self._ready if h in wanted]
        while not done:
            h = self._done.get()
            if h in wanted:
                done.append(h)
            else:
                self._ready.add(h)
        while True:  # and whatever else is done by now
            try:
                h = self._done.get_nowait()
            except queue.Empty:
                break
            (done.append if h in wanted else self._ready.add)(h)
        self._ready.difference_update(done)
        return done

    def result(self, handle: Any) -> tuple[bool, Any]:
        try:
            return True, handle.result()
        except Exception as err:  # the run's own error, or KilledWorker
            return False, describe_error(err)
        finally:
            handle.release()

    def close(self, cancel: bool = False) -> None:
        self.client.close()


def make_executor(workers: int | None, scheduler: str | None) -> Executor:
    """``--scheduler`` wins; else ``--workers`` (default: all cores; 0: in this process)."""
    if scheduler is not None:
        return DaskPool(scheduler)
    if workers == 0:
        return InProcess()
    return LocalPool(workers)


# --------------------------------------------------------------------------- the driver


@dataclass(frozen=True)
class Outcome:
    """How task ``index`` ended: its value, or an error message; after how many tries."""

    index: int
    ok: bool
    value: Any
    attempts: int
    wall_s: float


def run_all(
    executor: Executor,
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    on_outcome: Callable[[Outcome], None],
    *,
    retries: int = 1,
) -> None:
    """Run ``fn`` over ``items`` on ``executor``; ``on_outcome`` sees each final outcome."""
    limit = max(1, 2 * executor.workers)
    pending: dict[Any, tuple[int, float]] = {}
    failed: list[int] = []
    nxt = 0

    def fill() -> None:
        nonlocal nxt
        while len(pending) < limit and nxt < len(items):
            pending[executor.submit(fn, items[nxt])] = (nxt, time.perf_counter())
            nxt += 1

    fill()
    while pending:
        for h in executor.wait(list(pending)):
            i, t0 = pending.pop(h)
            ok, value = executor.result(h)
            if ok:
                on_outcome(Outcome(i, True, value, 1, time.perf_counter() - t0))
            elif retries:
                failed.append(i)
            else:
                on_outcome(Outcome(i, False, value, 1, time.perf_counter() - t0))
        fill()
    for i in sorted(failed):
        t0 = time.perf_counter()
        for attempt in range(2, retries + 2):
            h = executor.submit(fn, items[i])
            executor.wait([h])
            ok, value = executor.result(h)
            if ok or attempt == retries + 1:
                on_outcome(Outcome(i, ok, value, attempt, time.perf_counter() - t0))
                break
