"""Where experiment tasks run: in this process, on a local process pool, or on a Dask cluster.

Every experiment (``run_trials``, the paper reproduction, random layouts, sweeps) submits
picklable module-level tasks through ``open_executor`` and gathers them with ``gather``. The
choice of executor never changes a number: trial t of seed S draws from
``SeedSequence([S, t])`` wherever it runs, and ``gather`` returns results in task order.

Dask (``pip install '.[cluster]'``) is imported only when a scheduler address is given; its
``Client.get_executor()`` is a ``concurrent.futures.Executor``, so the two paths share the code.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class ExecutorError(RuntimeError):
    """The cluster cannot be reached or used; the message says which address and why."""


class InlineExecutor(Executor):
    """Runs each task at submission, in this process (``jobs = 1``: no pickling, easy debugging)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to the caller by future.result()
            future.set_exception(exc)
        return future


@dataclass(frozen=True)
class Workers:
    """An open executor and how many tasks it runs at once (to size the chunks of trials)."""

    executor: Executor
    slots: int
    where: str
    """For messages: "this process", "2 local processes", "Dask at tcp://...: 4 threads"."""


@contextmanager
def open_executor(jobs: int = 1, scheduler: str | None = None, timeout_s: float = 10.0) -> Iterator[Workers]:
    """A Dask client when ``scheduler`` is given, else ``jobs`` local processes (1: inline)."""
    if scheduler is not None:
        with _dask(scheduler, timeout_s) as workers:
            yield workers
    elif jobs <= 1:
        yield Workers(InlineExecutor(), 1, "this process")
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            yield Workers(pool, jobs, f"{jobs} local processes")


@contextmanager
def _dask(scheduler: str, timeout_s: float) -> Iterator[Workers]:
    try:
        from distributed import Client
    except ImportError:
        raise ExecutorError(
            f"--scheduler {scheduler}: Dask is not installed (pip install '.[cluster]')"
        ) from None
    try:
        _reachable(scheduler, timeout_s)
        client = Client(scheduler, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ExecutorError(
            f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})"
        ) from None
    try:
        slots = sum(client.nthreads().values())
        if slots == 0:
            raise ExecutorError(f"--scheduler {scheduler}: the Dask cluster has no workers")
        yield Workers(client.get_executor(pure=False), slots, f"Dask at {scheduler}: {slots} threads")
    finally:
        client.close()


def _reachable(scheduler: str, timeout_s: float) -> None:
    """Fail fast on a bad address or a closed port, before a Client exists.

    A Client that failed to connect still tries to close itself when collected, at exit, and
    prints a traceback; a plain socket check first keeps the error to one line.
    """
    from distributed.comm import get_address_host_port

    host, port = get_address_host_port(scheduler)
    socket.create_connection((host, port), timeout=timeout_s).close()


def gather(
    workers: Workers,
    fn: Callable[[T], R],
    tasks: Sequence[T],
    done: Callable[[int, R], None] | None = None,
) -> list[R]:
    """``[fn(t) for t in tasks]`` on the executor; ``done(i, result)`` as each task finishes."""
    futures = {workers.executor.submit(fn, task): i for i, task in enumerate(tasks)}
    results: list[Any] = [None] * len(tasks)
    for future in as_completed(futures):
        i = futures[future]
        results[i] = future.result()
        if done is not None:
            done(i, results[i])
    return results
