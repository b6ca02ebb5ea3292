"""Where Dask's extra time in an evaluation goes: the same class-fit tasks in local processes
and in Dask workers, with per-task CPU counters.

Runs the fit task of every faust_5k class (``rmvm.classifier._fit_task`` on 9 training
spectra, default parameters) on two workers of each kind, after one warm-up task per
worker, and prints per kind the map's wall time and the tasks' summed thread CPU time
(user, system) and minor page faults (``getrusage(RUSAGE_THREAD)`` inside the task), plus
the pickled size of the tasks' arguments:

=====================  ===============================================================
``processes``          ``rmvm.parallel.ProcessBackend(2)`` (``--jobs 2``)
``dask``               ``rmvm.parallel.DaskBackend(local_workers=2)`` (``--dask-local 2``
                       now: the workers start without ``MALLOC_TRIM_THRESHOLD_``)
``dask-default``       a ``distributed.LocalCluster`` of 2 single-threaded workers with
                       Dask's default settings (its nanny sets ``MALLOC_TRIM_THRESHOLD_=
                       65536`` in the workers' environment): what ``--dask-local 2`` ran
                       on before
=====================  ===============================================================

    python experiments/dask_workers.py [--manifest ../shared/data/faust_5k/labels.csv]
                                       [--cache DIR] [--classes 4]

Decision it supports: ``DaskBackend`` starts its local workers without
``MALLOC_TRIM_THRESHOLD_`` and warns about external workers that have it (issue 16, "Dask
that ships data once"); the payload through the scheduler was the smaller cost. Figures:
``experiments/RESULTS.md``, section "Dask workers: where the time went".
"""

from __future__ import annotations

import argparse
import logging
import os
import pickle
import resource
import sys
import time
from pathlib import Path

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier, _fit_task
from rmvm.parallel import Backend, DaskBackend, ProcessBackend

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT.parent / "shared" / "data" / "faust_5k" / "labels.csv"


def _timed(fn, *args):
    """Task wrapper: ``fn(*args)`` and its thread's (wall, user, system, minor faults)."""
    before = resource.getrusage(resource.RUSAGE_THREAD)
    start = time.perf_counter()
    fn(*args)
    after = resource.getrusage(resource.RUSAGE_THREAD)
    return (time.perf_counter() - start, after.ru_utime - before.ru_utime,
            after.ru_stime - before.ru_stime, after.ru_minflt - before.ru_minflt,
            os.environ.get("MALLOC_TRIM_THRESHOLD_"))


class _DefaultDask(DaskBackend):
    """A Dask backend on a LocalCluster with Dask's default worker settings."""

    def __init__(self, n: int) -> None:
        import distributed

        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0",
                                           silence_logs=logging.ERROR)
        super().__init__(distributed.Client(cluster))
        self._cluster, self._owns_client = cluster, True


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--manifest", type=Path, default=MANIFEST)
    ap.add_argument("--cache", type=Path, default=None,
                    help="spectra cache (default $RMVM_CACHE_DIR)")
    ap.add_argument("--classes", type=int, default=4)
    args = ap.parse_args()
    rows = [r.split(",") for r in args.manifest.read_text().splitlines()[1:]]
    paths = [str(args.manifest.parent / r[0]) for r in rows]
    labels = [r[1] for r in rows]
    cache = SpectrumCache(args.cache) if args.cache else SpectrumCache()
    spectra = compute_spectra(paths, cache=cache).spectra
    params = RMVMClassifier()._matcher_params()
    classes = sorted(set(labels))[:args.classes]
    tasks = [(_fit_task, [s for s, lab in zip(spectra, labels, strict=True) if lab == c][:9],
              c, params, True, 20, 1e-2, "both") for c in classes]
    size = sum(len(pickle.dumps(t[1:])) for t in tasks) / len(tasks) / 1e6
    print(f"{len(tasks)} fit tasks of 9 spectra, {size:.1f} MB of arguments each (pickled)")
    print("| workers | map wall (s) | task CPU user (s) | system (s) | minor faults | "
          "MALLOC_TRIM_THRESHOLD_ |")
    print("|---|---:|---:|---:|---:|---|")
    # dask-default last: its nanny puts MALLOC_TRIM_THRESHOLD_ into this process's
    # environment, which every worker started afterwards inherits
    makers = {"processes": lambda: ProcessBackend(2), "dask": lambda: DaskBackend(local_workers=2),
              "dask-default": lambda: _DefaultDask(2)}
    for name, make in makers.items():
        backend: Backend = make()
        with backend:
            backend.map(_timed, tasks[:2])  # warm-up: imports, first allocations
            start = time.perf_counter()
            out = backend.map(_timed, tasks)
            wall = time.perf_counter() - start
        print(f"| {name} | {wall:.1f} | {sum(o[1] for o in out):.1f} | "
              f"{sum(o[2] for o in out):.1f} | {sum(o[3] for o in out)} | {out[0][4]} |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
