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

**Shared objects.** Objects that many tasks receive (the spectra of a collection, the class
models) are passed through :meth:`Backend.share` first: the serial and process backends
return them as they are, the Dask backend ships each object to the workers once
(``Client.scatter``) and returns futures, which the tasks receive in their place (Dask
resolves them on the worker). A task then carries only references, not its own copy of
the data through the scheduler.

**Identical results.** A task computes exactly what the serial loop computes, with one BLAS
thread (matching is run under ``threadpool_limits(1)`` everywhere), so every backend gives
bit-identical spectra, models and scores (tested). Tasks must be picklable top-level
functions with picklable arguments.

**Interrupts.** Ctrl-C (``KeyboardInterrupt`` in this process) during a map of local
processes cancels the tasks that have not started and ends the workers at once (their
current task is abandoned: the cache writes are atomic, so nothing half-written is left),
and the pool's management thread with them (the interpreter waits for it at exit); the
pool is started afresh by the next map.

**Failures.** Tasks that may fail on bad input (a mesh) return the failure as a value, so
it is reported per item and never retried; an exception raised by a task is a bug and is
re-raised here. On Dask, a task whose worker dies is rescheduled on another worker by the
scheduler (``distributed.scheduler.allowed-failures``, default 3).
"""

from __future__ import annotations

import functools
import logging
import os
import signal
import time
import weakref
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any

from rmvm._imports import import_optional
from rmvm._progress import bars_by_default, progress_bar

logger = logging.getLogger(__name__)

__all__ = ["Backend", "DaskBackend", "ProcessBackend", "SerialBackend", "available_cores",
           "borrowed", "chunks", "make_backend", "using"]


def available_cores() -> int:
    """CPU cores this process may run on (at least 1).

    :func:`os.process_cpu_count` (Python 3.13), else the CPU affinity mask
    (:func:`os.sched_getaffinity`, where the platform has it), else :func:`os.cpu_count`.
    """
    counter = getattr(os, "process_cpu_count", None)
    if counter is not None:
        return max(1, int(counter() or 1))
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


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
            progress: bool | None = None, unit: str = "task") -> list[Any]:
        """``[fn(*args) for args in tasks]``, possibly in parallel, in task order.

        Parameters
        ----------
        fn : callable
            A picklable top-level function.
        tasks : sequence of tuple
            Positional arguments of each call.
        desc, unit : str
            Progress bar labels.
        progress : bool, optional
            Show a progress bar on standard error (:func:`rmvm._progress.progress_bar`);
            ``None``: as :func:`rmvm._progress.progress_bars` set it (off by default).

        Returns
        -------
        list
            One result per task, in the order of ``tasks``.
        """
        results: list[Any] = [None] * len(tasks)
        with _bar(tasks, desc, unit, progress) as bar:
            for i, args in enumerate(tasks):
                results[i] = fn(*args)
                bar.update()
        return results

    def share(self, objects: Sequence[Any]) -> list[Any]:
        """Handles on objects that tasks of :meth:`map` will receive, shipped once.

        A task may receive a handle (anywhere in its arguments, also inside a list, tuple
        or dict) in place of the object; it then sees the object. Here (and for local
        processes) the handles are the objects themselves; :class:`DaskBackend` sends each
        object to the workers once and returns futures. Sharing the same object again
        returns the same handle, as long as the object lives. Shared objects must not be
        changed afterwards (rmvm's spectra and models are frozen).

        Parameters
        ----------
        objects : sequence
            Any picklable objects.

        Returns
        -------
        list
            One handle per object, in order.
        """
        return list(objects)

    def close(self) -> None:
        """Release pools or cluster connections this backend started (idempotent)."""

    def abort(self) -> None:
        """Like :meth:`close`, but without waiting for tasks still running (after Ctrl-C):
        local worker processes are ended at once. The default is :meth:`close`."""
        self.close()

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
            progress: bool | None = None, unit: str = "task") -> list[Any]:
        if len(tasks) <= 1 and self._may_run_here(tasks):
            return Backend.map(self, fn, tasks, desc=desc, progress=progress, unit=unit)
        executor = self._executor()
        results: list[Any] = [None] * len(tasks)
        futures: dict[Future, int] = {}
        try:
            for i, args in enumerate(tasks):
                futures[self._submit(executor, fn, args)] = i
            with _bar(tasks, desc, unit, progress) as bar:
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update()
        except BaseException as exc:
            if isinstance(exc, Exception):
                for fut in futures:
                    fut.cancel()
            else:  # Ctrl-C, SystemExit: do not wait for the tasks
                self._interrupted(futures)
            raise
        return results

    def _may_run_here(self, tasks: Sequence[tuple]) -> bool:
        """Whether a map of at most one task may run in this process instead (no start-up
        or transfer for a single task)."""
        return True

    def _submit(self, executor: Executor, fn: Callable[..., Any], args: tuple) -> Future:
        return executor.submit(fn, *args)

    def _interrupted(self, futures: dict[Future, int]) -> None:
        """A map was interrupted (Ctrl-C): cancel its tasks and :meth:`abort`."""
        for fut in futures:
            fut.cancel()
        self.abort()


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
        self._remains: list[_PoolRemains] = []  # pools aborted, not yet fully ended

    @property
    def workers(self) -> int:
        return self.n_jobs

    def _executor(self) -> Executor:
        if self._pool is None:
            # Workers ignore Ctrl-C (a terminal sends it to the whole process group, and a
            # worker's KeyboardInterrupt would break the pool with tracebacks): the parent
            # raises KeyboardInterrupt and ends them itself (:meth:`abort`).
            self._pool = ProcessPoolExecutor(max_workers=self.n_jobs,
                                             initializer=_worker_init)
        return self._pool

    def _submit(self, executor: Executor, fn: Callable[..., Any], args: tuple) -> Future:
        return executor.submit(_in_worker, fn, args)

    def _interrupted(self, futures: dict[Future, int]) -> None:
        # The futures are not cancelled here: the pool's thread cancels the ones not started
        # (shutdown(cancel_futures=True) in abort) and fails the running ones when it sees
        # the workers end; a future cancelled behind its back makes it raise
        # InvalidStateError (a traceback on standard error) instead.
        self.abort()

    def abort(self) -> None:
        """End the workers now (SIGTERM, then SIGKILL after :data:`_GRACE` seconds) and the
        pool's management thread with them.

        A worker that is running a task unwinds it (``finally`` blocks run: a cache write
        removes its temporary file) and exits; an idle one exits at once. The next map
        starts a new pool. Returns within about ``_GRACE + 1`` seconds; a second Ctrl-C
        during it leaves the rest to the next call (the CLI makes one).
        """
        pool, self._pool = self._pool, None
        if pool is not None:
            remains = _PoolRemains(pool)  # before shutdown, which drops these references
            self._remains.append(remains)
            pool.shutdown(wait=False, cancel_futures=True)
            remains.wait_for_shutdown_seen(pool)
        while self._remains:
            self._remains[0].end()
            del self._remains[0]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def describe(self) -> str:
        return f"{self.n_jobs} local processes"


class DaskBackend(_ExecutorBackend):
    """Tasks on a ``dask.distributed`` cluster.

    Objects given to :meth:`share` are scattered to the workers once
    (``Client.scatter(..., broadcast=True)``: a copy on every worker at the time) and
    released when the caller drops them (or at :meth:`close`); tasks that hold their
    futures carry references only, so the scheduler does not relay (and pickle again) the
    same spectra and models for every task.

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
        # id(object) -> (weak reference to it, its future): what share() has scattered
        self._shared: dict[int, tuple[weakref.ref, Any]] = {}
        if client is None:
            if local_workers is not None:
                if int(local_workers) < 1:
                    raise ValueError(f"local_workers must be at least 1, got {local_workers}")
                dask = import_optional("dask", "distributed")
                # Dask starts workers with MALLOC_TRIM_THRESHOLD_ set (a fixed 128 kB mmap
                # threshold for glibc malloc): every array allocation of the matching then
                # maps fresh pages, and the tasks take up to 1.8x the CPU time (issue 16;
                # _WORKER_ENVIRON). Our own workers start without it, and with fewer
                # housekeeping wake-ups (_LOCAL_SETTINGS).
                with dask.config.set({_WORKER_ENVIRON: None, **_LOCAL_SETTINGS}):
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
        logger.info("dask: %s%s", self.describe(),
                       f", dashboard {link}" if link else "")
        self._check_workers()

    def _check_workers(self) -> None:
        """Warn when the cluster's workers run with ``MALLOC_TRIM_THRESHOLD_`` set."""
        try:
            found = self.client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_")
        except Exception as exc:  # a diagnosis only: never fail the run for it
            logger.debug("dask: could not read the workers' environment: %s", exc)
            return
        values = sorted({v for v in found.values() if v is not None})
        if values:
            logger.warning(
                "dask: %d of %d workers run with MALLOC_TRIM_THRESHOLD_=%s (Dask's nanny "
                "sets it by default, also in the environment of the process that starts a "
                "local cluster), which makes rmvm's tasks up to 1.8x slower; start them "
                "with %s (docs/guide/parallel.md)",
                sum(v is not None for v in found.values()), len(found), ",".join(values),
                _WORKER_SETTING)

    @property
    def workers(self) -> int:
        """Worker threads of the cluster (at least 1)."""
        info = self.client.scheduler_info()
        threads = sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values())
        return max(1, threads)

    def _executor(self) -> Executor:
        return self._pool

    def _may_run_here(self, tasks: Sequence[tuple]) -> bool:
        # a task that holds futures of shared objects needs the cluster to resolve them
        future = import_optional("distributed", "distributed").Future
        return not any(_holds(args, future) for args in tasks)

    def share(self, objects: Sequence[Any]) -> list[Any]:
        """Futures of ``objects`` on the cluster: each object is scattered once (to every
        worker), and again only after it was garbage-collected here. Objects that cannot
        be referenced weakly (numbers, strings, tuples) are returned as they are (they
        travel with each task).
        """
        out = list(objects)
        todo: dict[int, Any] = {}
        for i, obj in enumerate(out):
            entry = self._shared.get(id(obj))
            if entry is not None and entry[0]() is obj:
                out[i] = entry[1]
            elif _weakly_referable(obj):
                todo.setdefault(id(obj), obj)
        if todo:
            start = time.perf_counter()
            futures = self.client.scatter(list(todo.values()), broadcast=True, hash=False)
            for obj, fut in zip(todo.values(), futures, strict=True):
                key = id(obj)
                self._shared[key] = (weakref.ref(obj, functools.partial(self._forget, key)),
                                     fut)
            logger.debug("dask: %d objects scattered in %.2f s", len(todo),
                         time.perf_counter() - start)
            for i, obj in enumerate(out):
                if id(obj) in todo:
                    out[i] = self._shared[id(obj)][1]
        return out

    def _forget(self, key: int, ref: weakref.ref) -> None:
        """A shared object was garbage-collected: drop its future (releasing the data)."""
        entry = self._shared.get(key)
        if entry is not None and entry[0] is ref:
            self._shared.pop(key, None)

    def close(self) -> None:
        self._shared.clear()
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


#: The Dask setting (and the environment variable that sets it) of the environment variable
#: ``MALLOC_TRIM_THRESHOLD_`` that a nanny gives the workers it starts (65536 by default).
#: Set, it also fixes glibc's mmap threshold at 128 kB, so that every larger array is a
#: fresh mapping: the matching's many mid-sized temporaries then cost page faults, 1.4x to
#: 1.8x the CPU time of a fit task (issue 16, experiments/dask_workers.py). ``None`` leaves
#: the variable unset. A nanny started with the default also puts the variable into its own
#: process's environment, which later workers inherit: :meth:`DaskBackend._check_workers`
#: says so.
_WORKER_ENVIRON = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
#: Settings of the cluster that ``DaskBackend(local_workers=N)`` starts: no statistical
#: profiler in the workers (it samples the running task's stack every 10 ms on the
#: worker's event loop), and the memory and system monitors and the event-loop health
#: check at longer intervals (100 ms, 500 ms and 20 ms by default). On a machine with as
#: many cores as workers these wake-ups took about a tenth of the cores from the tasks
#: (experiments/RESULTS.md, "Dask: what the housekeeping costs").
_LOCAL_SETTINGS = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "200ms",
}
#: The same for ``dask worker`` processes, in the environment of the command (Dask reads
#: ``DASK_*`` variables as settings; the value is a dict so that the variable's name keeps
#: its case, which a ``DASK_..._MALLOC_TRIM_THRESHOLD_`` variable would not).
_WORKER_SETTING = ("DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON="
                   "\"{'MALLOC_TRIM_THRESHOLD_': None}\"")


def _weakly_referable(obj: object) -> bool:
    try:
        weakref.ref(obj)
    except TypeError:
        return False
    return True


def _holds(value: object, kind: type) -> bool:
    """Whether ``value`` is, or holds in lists, tuples or dicts, an instance of ``kind``."""
    if isinstance(value, (list, tuple)):
        return any(_holds(v, kind) for v in value)
    if isinstance(value, dict):
        return any(_holds(v, kind) for v in value.values())
    return isinstance(value, kind)


class _Borrowed(Backend):
    """Someone else's backend, used in a ``with`` block without closing it."""

    def __init__(self, inner: Backend) -> None:
        self.inner = inner
        self.name = inner.name

    @property
    def workers(self) -> int:
        return self.inner.workers

    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple], *, desc: str = "tasks",
            progress: bool | None = None, unit: str = "task") -> list[Any]:
        return self.inner.map(fn, tasks, desc=desc, progress=progress, unit=unit)

    def share(self, objects: Sequence[Any]) -> list[Any]:
        return self.inner.share(objects)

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
        one per core available, :func:`available_cores`).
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
        n_jobs = available_cores()
    return SerialBackend() if n_jobs == 1 else ProcessBackend(n_jobs)


def _bar(tasks: Sequence[tuple], desc: str, unit: str, progress: bool | None) -> Any:
    enabled = bars_by_default() if progress is None else bool(progress)
    return progress_bar(total=len(tasks), desc=desc, unit=unit, enabled=enabled)


#: Seconds a worker has to unwind its task after SIGTERM before it is killed.
_GRACE = 0.5
#: Seconds :meth:`ProcessBackend.abort` waits for the pool's thread to take in the shutdown.
_SHUTDOWN_SEEN = 0.25
#: Seconds :meth:`ProcessBackend.abort` waits for the pool's thread once the workers ended.
_THREAD_END = 1.0


class _PoolRemains:
    """What an aborted :class:`~concurrent.futures.ProcessPoolExecutor` leaves to end: its
    worker processes and its management thread (private attributes of the executor: there
    is no public way to end them).

    Why the thread needs help: it reads the workers' results from one pipe. A worker ended
    while it was sending a result (a large one fills the pipe and is written in parts)
    leaves half a message there, and the thread waits for the rest forever, since this
    process holds the pipe's write end open too. The interpreter joins that thread at exit
    (``threading._register_atexit`` in :mod:`concurrent.futures.process`, and it is not a
    daemon), so the process never exits. Closing this process's write end once every
    worker is gone ends the read (end of file); the thread then finds the pool broken,
    fails the running futures and exits.
    """

    def __init__(self, pool: ProcessPoolExecutor) -> None:
        self.procs = list((getattr(pool, "_processes", None) or {}).values())
        self.thread = getattr(pool, "_executor_manager_thread", None)
        queue = getattr(pool, "_result_queue", None)
        self.writer = getattr(queue, "_writer", None)

    def wait_for_shutdown_seen(self, pool: ProcessPoolExecutor) -> None:
        """Give the pool's thread a moment to take in ``shutdown(cancel_futures=True)``
        while the workers still live: it then finishes reading a result being sent, and
        drops the cancelled futures (a cancelled future it later fails as broken would
        raise InvalidStateError in it)."""
        deadline = time.monotonic() + _SHUTDOWN_SEEN
        while (getattr(pool, "_cancel_pending_futures", False) and self.thread is not None
               and self.thread.is_alive() and time.monotonic() < deadline):
            time.sleep(0.002)

    def end(self) -> None:
        """End the workers, then the thread (idempotent)."""
        for proc in self.procs:
            if proc.is_alive():
                proc.terminate()
        deadline = time.monotonic() + _GRACE
        for proc in self.procs:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)
        if self.writer is not None and not any(p.is_alive() for p in self.procs):
            self.writer.close()  # no worker can write any more: end of file for the reader
        if self.thread is not None:
            self.thread.join(_THREAD_END)
            if self.thread.is_alive():
                logger.warning("the process pool's thread did not end; exiting may hang")


class _Terminated(BaseException):
    """Raised in a worker's task by SIGTERM (from :meth:`ProcessBackend.abort`)."""


_IN_TASK = False


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)


def _on_sigterm(signum: int, frame: object) -> None:
    if _IN_TASK:
        raise _Terminated  # unwind the task (its finally blocks), then exit in _in_worker
    os._exit(128 + signal.SIGTERM)


def _in_worker(fn: Callable[..., Any], args: tuple) -> Any:
    """Task wrapper of :class:`ProcessBackend`: ``fn(*args)``, ended cleanly by SIGTERM."""
    global _IN_TASK
    _IN_TASK = True
    try:
        return fn(*args)
    except _Terminated:
        os._exit(128 + signal.SIGTERM)
    finally:
        _IN_TASK = False


def chunks(n: int, n_chunks: int) -> list[range]:
    """Split ``range(n)`` into at most ``n_chunks`` contiguous, nearly equal, non-empty parts."""
    n_chunks = max(1, min(int(n_chunks), n))
    bounds = [round(i * n / n_chunks) for i in range(n_chunks + 1)]
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
