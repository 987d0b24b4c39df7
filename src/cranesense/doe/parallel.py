"""Where chunks run: this process, a pool of local processes, or a Dask distributed cluster.

Each executor maps :func:`~cranesense.doe.runner.run_chunk` over tasks and yields results as
they finish (in any order); leaving the ``with`` block early cancels what has not started.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from cranesense.doe.space import DesignError


class ExecutionError(RuntimeError):
    """The machinery failed (a worker died, the cluster went away); the runs done are kept."""


class Executor(Protocol):
    """Runs chunk tasks somewhere; use as a context manager."""

    slots: int
    label: str
    shares_disk: bool
    """Whether workers write the dataset folder themselves (else they send results back)."""

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[Any]: ...


def cpu_count() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class InProcess:
    """Run tasks one after the other in this process (``--workers 1``)."""

    slots = 1
    label = "1 process"
    shares_disk = True

    def __enter__(self) -> InProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[Any]:
        for task in tasks:
            yield fn(task)


class LocalPool:
    """A pool of ``workers`` local processes.

    The processes come from a fork server that has imported the simulation once, so they
    start fast without inheriting this process's threads (the progress bar's, for one).
    """

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise DesignError(f"--workers {workers}: need at least one worker")
        self.slots = workers
        self.label = f"{workers} local processes"
        self.shares_disk = True
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalPool:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["cranesense.doe.runner"])
        self._pool = ProcessPoolExecutor(max_workers=self.slots, mp_context=ctx)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def warm_up(self, fn: Callable[[Any], Any], task: Any) -> None:
        """Run ``task`` once in every worker (imports, compiled kernels) before timing."""
        assert self._pool is not None, "use LocalPool as a context manager"
        futures = [self._pool.submit(fn, task) for _ in range(self.slots)]
        for f in futures:
            f.result()

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[Any]:
        assert self._pool is not None, "use LocalPool as a context manager"
        pending: set[Future] = set()
        queue = list(reversed(tasks))
        try:
            # a bounded window keeps results from piling up in memory ahead of the writer
            while queue or pending:
                while queue and len(pending) < 2 * self.slots:
                    pending.add(self._pool.submit(fn, queue.pop()))
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield _result(f)
        finally:
            for f in pending:
                f.cancel()


def _result(future: Future) -> Any:
    try:
        return future.result()
    except Exception as exc:
        # run_chunk reports a failing run itself: what reaches here is the machinery
        raise ExecutionError(f"a worker process failed: {type(exc).__name__}: {exc}") from exc


class DaskCluster:
    """A Dask distributed cluster at ``address`` (``tcp://host:port``).

    Workers need cranesense installed; they send results back, so they need not share this
    machine's disk.
    """

    def __init__(self, address: str, timeout: float = 10.0) -> None:
        self.address = address
        self.timeout = timeout
        self.slots = 1
        self.label = f"Dask cluster at {address}"
        self.shares_disk = False
        self._client: Any = None

    def __enter__(self) -> DaskCluster:
        from distributed import Client

        try:
            self._client = Client(self.address, timeout=f"{self.timeout}s", set_as_default=False)
        except Exception as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise DesignError(
                f"--scheduler {self.address}: cannot reach the Dask scheduler ({reason})"
            ) from None
        try:
            self._client.wait_for_workers(1, timeout=self.timeout)
        except Exception:
            self._client.close()
            self._client = None
            raise DesignError(
                f"--scheduler {self.address}: the Dask cluster has no workers"
            ) from None
        threads = sum(self._client.nthreads().values())
        self.slots = max(1, int(threads))
        self.label = f"Dask cluster at {self.address} ({self.slots} worker threads)"
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[Any]:
        from distributed import as_completed

        assert self._client is not None, "use DaskCluster as a context manager"
        futures = [self._client.submit(fn, t, pure=False) for t in tasks]
        try:
            for f in as_completed(futures, loop=self._client.loop):
                try:
                    result = f.result()
                except Exception as exc:
                    raise ExecutionError(
                        f"a Dask task failed: {type(exc).__name__}: {exc}"
                    ) from exc
                f.release()
                yield result
        finally:
            self._client.cancel([f for f in futures if not f.done()])


def _check_scheduler(address: str) -> None:
    """Refuse an address Dask cannot dial, before its client tries (and hangs on closing)."""
    from distributed.comm.addressing import parse_address, parse_host_port

    hint = "give an address like tcp://host:8786"
    if not address.strip():
        raise DesignError(f"--scheduler: {hint}")
    try:
        scheme, location = parse_address(address)
        host, port = parse_host_port(location)
    except ValueError:
        raise DesignError(f"--scheduler {address}: {hint}") from None
    if scheme not in ("tcp", "tls") or not host or not 0 < port < 65536:
        raise DesignError(f"--scheduler {address}: {hint}")


def make_executor(
    workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0
) -> Executor:
    """The executor for ``--workers`` / ``--scheduler`` (``workers`` default: all cores)."""
    if scheduler is not None:
        _check_scheduler(scheduler)
        return DaskCluster(scheduler, timeout)
    n = cpu_count() if workers is None else workers
    if n < 1:
        raise DesignError(f"--workers {n}: need at least one worker")
    return InProcess() if n == 1 else LocalPool(n)
