"""Where independent work units run: in this process, in local processes, or on Dask.

rmvm's heavy work is embarrassingly parallel: one eigensolve per mesh
(:func:`rmvm.batch.compute_spectra`), one model per class and one matching per
(mesh, class) pair (:class:`rmvm.classifier.RMVMClassifier`). Each of those takes a
``backend`` and hands it a list of tasks ``fn(*args)``; the backend returns the results in
task order. Three implementations:

- :class:`SerialBackend`: in this process, in order (the reference).
- :class:`ProcessBackend`: a :class:`concurrent.futures.ProcessPoolExecutor` of ``n_jobs``
  local processes (``--jobs N``).
- :class:`DaskBackend`: a ``dask.distributed`` cluster (``--scheduler tcp://host:port``,
  ``--dask-local N`` for a :class:`distributed.LocalCluster`, or an existing ``Client``);
  needs ``pip install 'rmvm[distributed]'``.

**Identical results.** A task computes exactly what the serial loop computes, with one BLAS
thread (matching is run under ``threadpool_limits(1)`` everywhere), so every backend gives
bit-identical spectra, models and scores (tested). Tasks must be picklable top-level
functions with picklable arguments.

**Failures.** Tasks that may fail on bad input (a mesh) return the failure as a value, so
it is reported per item and never retried; an exception raised by a task is a bug and is
re-raised here. On Dask, a task whose worker dies is rescheduled on another worker by the
scheduler (``distributed.scheduler.allowed-failures``, default 3).
"""

from __future__ import annotations

import logging
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any

from tqdm.auto import tqdm

from rmvm._imports import import_optional

logger = logging.getLogger(__name__)

__all__ = ["Backend", "DaskBackend", "ProcessBackend", "SerialBackend", "borrowed", "chunks",
           "make_backend", "using"]


class Backend:
    """Runs lists of independent tasks; subclasses say where.

    A backend is a handle on shared resources (a pool, a cluster): it is not copied by
    ``copy.deepcopy`` or :func:`sklearn.base.clone`, and it may be used as a context
    manager that releases them (:meth:`close`).
    """

    name = "serial"

    @property
    def workers(self) -> int:
        """Number of tasks that can run at once."""
        return 1

    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple], *, desc: str = "tasks",
            progress: bool = False, unit: str = "task") -> list[Any]:
        """``[fn(*args) for args in tasks]``, possibly in parallel, in task order.

        Parameters
        ----------
        fn : callable
            A picklable top-level function.
        tasks : sequence of tuple
            Positional arguments of each call.
        desc, unit : str
            Progress bar labels.
        progress : bool
            Show a progress bar on standard error.

        Returns
        -------
        list
            One result per task, in the order of ``tasks``.
        """
        results: list[Any] = [None] * len(tasks)
        with tqdm(total=len(tasks), desc=desc, unit=unit, disable=not progress,
                  leave=False) as bar:
            for i, args in enumerate(tasks):
                results[i] = fn(*args)
                bar.update()
        return results

    def close(self) -> None:
        """Release pools or cluster connections this backend started (idempotent)."""

    def describe(self) -> str:
        """One line for logs and reports."""
        return self.name

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __deepcopy__(self, memo: dict) -> Backend:
        return self

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.describe()!r})"


class SerialBackend(Backend):
    """Every task in this process, in order."""


class _ExecutorBackend(Backend):
    """A backend that submits tasks to a :class:`concurrent.futures.Executor`."""

    def _executor(self) -> Executor:
        raise NotImplementedError

    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple], *, desc: str = "tasks",
            progress: bool = False, unit: str = "task") -> list[Any]:
        if len(tasks) <= 1:
            return Backend.map(self, fn, tasks, desc=desc, progress=progress, unit=unit)
        executor = self._executor()
        results: list[Any] = [None] * len(tasks)
        futures: dict[Future, int] = {executor.submit(fn, *args): i
                                      for i, args in enumerate(tasks)}
        try:
            with tqdm(total=len(tasks), desc=desc, unit=unit, disable=not progress,
                      leave=False) as bar:
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        return results


class ProcessBackend(_ExecutorBackend):
    """``n_jobs`` local worker processes (a :class:`~concurrent.futures.ProcessPoolExecutor`).

    The pool starts on first use and lives until :meth:`close` (or the end of a ``with``
    block), so that many small maps (one per fold) do not pay for process start-up.

    Parameters
    ----------
    n_jobs : int
        Worker processes, at least 1.
    """

    name = "processes"

    def __init__(self, n_jobs: int) -> None:
        if int(n_jobs) < 1:
            raise ValueError(f"n_jobs must be at least 1, got {n_jobs}")
        self.n_jobs = int(n_jobs)
        self._pool: ProcessPoolExecutor | None = None

    @property
    def workers(self) -> int:
        return self.n_jobs

    def _executor(self) -> Executor:
        if self._pool is None:
            # Workers ignore Ctrl-C (a terminal sends it to the whole process group): the
            # parent raises KeyboardInterrupt, cancels what has not started, and the
            # workers finish their current task instead of dying mid-write.
            self._pool = ProcessPoolExecutor(max_workers=self.n_jobs, initializer=signal.signal,
                                             initargs=(signal.SIGINT, signal.SIG_IGN))
        return self._pool

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def describe(self) -> str:
        return f"{self.n_jobs} local processes"


class DaskBackend(_ExecutorBackend):
    """Tasks on a ``dask.distributed`` cluster.

    Parameters
    ----------
    client : distributed.Client, optional
        An existing client (the caller keeps ownership: :meth:`close` leaves it open).
    scheduler : str, optional
        Scheduler address, e.g. ``"tcp://10.0.0.5:8786"``.
    local_workers : int, optional
        Start a :class:`distributed.LocalCluster` with this many single-threaded worker
        processes (closed by :meth:`close`).

    Exactly one of the three must be given. Workers must be able to import rmvm (same
    version) and, when tasks take file paths, read those paths (a shared file system);
    the spectra cache folder, when used, must be shared too or each worker keeps its own.

    Raises
    ------
    ImportError
        When ``distributed`` is not installed (``pip install 'rmvm[distributed]'``).
    """

    name = "dask"

    def __init__(self, client: Any = None, *, scheduler: str | None = None,
                 local_workers: int | None = None) -> None:
        given = [client is not None, scheduler is not None, local_workers is not None]
        if sum(given) != 1:
            raise ValueError("give exactly one of client, scheduler or local_workers")
        distributed = import_optional("distributed", "distributed")
        self._cluster = None
        self._owns_client = client is None
        if client is None:
            if local_workers is not None:
                if int(local_workers) < 1:
                    raise ValueError(f"local_workers must be at least 1, got {local_workers}")
                self._cluster = distributed.LocalCluster(
                    n_workers=int(local_workers), threads_per_worker=1, processes=True,
                    dashboard_address=":0", silence_logs=logging.ERROR,
                )
                client = distributed.Client(self._cluster)
            else:
                client = distributed.Client(scheduler)
        self.client = client
        self._pool = client.get_executor(pure=False)
        link = getattr(client, "dashboard_link", None)
        logger.warning("dask: %s%s", self.describe(),
                       f", dashboard {link}" if link else "")

    @property
    def workers(self) -> int:
        info = self.client.scheduler_info()
        return max(1, len(info.get("workers", {})))

    def _executor(self) -> Executor:
        return self._pool

    def close(self) -> None:
        if self._owns_client and self.client is not None:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()
            self.client = None
            self._cluster = None

    def describe(self) -> str:
        if self.client is None:
            return "closed dask client"
        return f"dask scheduler {self.client.scheduler.address}"


class _Borrowed(Backend):
    """Someone else's backend, used in a ``with`` block without closing it."""

    def __init__(self, inner: Backend) -> None:
        self.inner = inner
        self.name = inner.name

    @property
    def workers(self) -> int:
        return self.inner.workers

    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple], *, desc: str = "tasks",
            progress: bool = False, unit: str = "task") -> list[Any]:
        return self.inner.map(fn, tasks, desc=desc, progress=progress, unit=unit)

    def describe(self) -> str:
        return self.inner.describe()


def borrowed(backend: Backend) -> Backend:
    """``backend`` wrapped so that leaving a ``with`` block does not close it."""
    return _Borrowed(backend)


def using(backend: Backend | None, n_jobs: int = 1) -> Backend:
    """What a library call runs on: the caller's ``backend`` (left open at the end of a
    ``with`` block), or a fresh one of ``n_jobs`` local processes (closed at the end)."""
    return borrowed(backend) if backend is not None else make_backend(max(1, int(n_jobs)))


def make_backend(n_jobs: int = 1, *, scheduler: str | None = None,
                 dask_local: int | None = None, client: Any = None) -> Backend:
    """The backend that CLI-style options describe.

    Parameters
    ----------
    n_jobs : int
        Local processes when no Dask option is given (``1``: serial; ``0`` or negative:
        one per CPU core).
    scheduler : str, optional
        Dask scheduler address.
    dask_local : int, optional
        Workers of a local Dask cluster.
    client : distributed.Client, optional
        An existing Dask client.

    Returns
    -------
    Backend
    """
    if client is not None or scheduler is not None or dask_local is not None:
        return DaskBackend(client, scheduler=scheduler, local_workers=dask_local)
    n_jobs = int(n_jobs)
    if n_jobs <= 0:
        n_jobs = os.cpu_count() or 1
    return SerialBackend() if n_jobs == 1 else ProcessBackend(n_jobs)


def chunks(n: int, n_chunks: int) -> list[range]:
    """Split ``range(n)`` into at most ``n_chunks`` contiguous, nearly equal, non-empty parts."""
    n_chunks = max(1, min(int(n_chunks), n))
    bounds = [round(i * n / n_chunks) for i in range(n_chunks + 1)]
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
