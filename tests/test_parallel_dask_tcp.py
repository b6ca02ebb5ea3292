"""The Dask backend on a real cluster: a ``dask scheduler`` and two ``dask worker`` processes
(one single-threaded worker each) on 127.0.0.1 over TCP, started by a fixture.

Checks that ``--scheduler tcp://...`` gives the serial results, that shared spectra and
models are shipped to the workers once (``DaskBackend.share``) and released when dropped,
and that a failing mesh or task is reported as on every other backend.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import json
import logging
import operator
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from helpers import evaluate_json as _evaluate

from rmvm.batch import compute_spectra
from rmvm.classifier import RMVMClassifier
from rmvm.parallel import DaskBackend, SerialBackend

if not os.environ.get("CI"):  # CI installs the extra; it must not skip there
    pytest.importorskip("distributed")

#: Seconds the cluster has to start (on a loaded machine, imports alone take a few).
START_TIMEOUT = 120.0
#: Seconds each process has to end after SIGTERM before it is killed.
STOP_TIMEOUT = 15.0


def _spawn(args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen:
    """A ``python -m distributed.cli...`` process in its own process group (a worker's
    nanny starts a child: the group ends both)."""
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", *args], stdout=out,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    """SIGTERM to each process group, then SIGKILL to what is left after the timeout."""
    for proc in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + STOP_TIMEOUT
    for proc in procs:
        try:
            proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # the group: a nanny's orphaned worker too
        proc.wait(5.0)


def _logs(folder: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-2000:]}"
                     for p in sorted(folder.glob("*.log")))


@pytest.fixture(scope="module")
def scheduler_address(tmp_path_factory) -> Iterator[str]:
    """Address of a running ``dask scheduler`` with two ``dask worker`` processes
    (``--nworkers 1 --nthreads 1`` each), on random ports of 127.0.0.1."""
    from distributed import Client

    folder = tmp_path_factory.mktemp("dask-tcp")
    env = {**os.environ,
           # as docs/guide/parallel.md recommends for rmvm: no MALLOC_TRIM_THRESHOLD_
           "DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON": "{'MALLOC_TRIM_THRESHOLD_': None}"}
    info = folder / "scheduler.json"
    procs = [_spawn(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard", "--scheduler-file", str(info)],
                    folder / "scheduler.log", env)]
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while not info.exists() or not info.read_text().strip():
            if procs[0].poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the dask scheduler did not start\n{_logs(folder)}")
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        for i in range(2):
            procs.append(_spawn(
                ["distributed.cli.dask_worker", address, "--nworkers", "1", "--nthreads", "1",
                 "--host", "127.0.0.1", "--no-dashboard", "--death-timeout", "60",
                 "--local-directory", str(folder / f"worker-{i}")],
                folder / f"worker-{i}.log", env))
        with Client(address, timeout=START_TIMEOUT) as client:
            try:
                client.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
            except TimeoutError:
                pytest.fail(f"the dask workers did not start\n{_logs(folder)}")
        yield address
    finally:
        _stop(procs)


@pytest.fixture
def backend(scheduler_address) -> Iterator[DaskBackend]:
    with DaskBackend(scheduler=scheduler_address) as b:
        yield b


def _keys_on_cluster(backend: DaskBackend) -> set[str]:
    return {str(k) for k in backend.client.run_on_scheduler(
        lambda dask_scheduler: list(dask_scheduler.tasks))}


def _wait_until(condition, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


# Tasks the scheduler and workers can import (they do not see this test module): the first
# item of a list (a list of handles, resolved on the worker), and a failing look-up.
_first = operator.itemgetter(0)
_fails = operator.itemgetter(5)


def test_cluster_has_two_single_threaded_workers(backend):
    info = backend.client.scheduler_info()["workers"]
    assert len(info) == 2 and all(w["nthreads"] == 1 for w in info.values())
    assert backend.workers == 2
    assert backend.describe().startswith("dask scheduler tcp://127.0.0.1:")
    # the guide's setting for `dask worker` reached the workers
    assert set(backend.client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_").values()) == {None}


def test_workers_with_the_malloc_setting_are_reported(backend, monkeypatch, caplog):
    monkeypatch.setattr(backend.client, "run",
                        lambda fn, *args: {"tcp://a": "65536", "tcp://b": None})
    with caplog.at_level(logging.WARNING, logger="rmvm.parallel"):
        backend._check_workers()
    assert "1 of 2 workers run with MALLOC_TRIM_THRESHOLD_=65536" in caplog.text
    assert "PRE_SPAWN_ENVIRON" in caplog.text


def test_evaluate_through_scheduler_equals_serial(synthetic_manifest, scheduler_address,
                                                  tmp_path):
    common = ["evaluate", str(synthetic_manifest), "--folds", "2", "--n-eigs", "12",
              "--methods", "rmvm,rmvm-eigenvectors", "--n-samples", "100"]
    serial = _evaluate([*common, "--cache", str(tmp_path / "c1")])
    dask = _evaluate([*common, "--cache", str(tmp_path / "c2"),
                      "--scheduler", scheduler_address])
    assert len(serial["results"]) == 2
    for a, b in zip(serial["results"], dask["results"], strict=True):
        assert a["method"] == b["method"]
        for key in ("map", "accuracy", "confusion", "ap_per_class", "retrieval"):
            assert a[key] == b[key]
    assert dask["n_meshes"] == serial["n_meshes"] == 12 and dask["n_cached"] == 0
    # the workers wrote the same cache entries as the serial run
    names = lambda d: sorted(p.name for p in (tmp_path / d).rglob("*.npz"))  # noqa: E731
    assert names("c1") == names("c2") and names("c1")


def test_classifier_ships_each_spectrum_and_model_once(synthetic_spectra, backend,
                                                       monkeypatch):
    spectra, labels = synthetic_spectra
    scattered: list[int] = []
    scatter = backend.client.scatter

    def counting(data, **kwargs):
        scattered.append(len(data))
        assert kwargs.get("broadcast") is True
        return scatter(data, **kwargs)

    monkeypatch.setattr(backend.client, "scatter", counting)
    params = {"n_eigs": 12, "n_samples": 100, "eigen_model": "pooled", "vector_weight": "auto"}
    serial = RMVMClassifier(**params).fit(spectra, labels)
    expected = serial.decision_function(spectra)
    clf = RMVMClassifier(**params, backend=backend).fit(spectra, labels)
    # the training spectra, once, and the models, once: the weight of the eigenvector
    # term is chosen by matching training meshes to the models
    assert sum(scattered) == len(spectra) + len(clf.models_)
    assert clf.vector_weight_ == serial.vector_weight_
    got = clf.decision_function(spectra)
    np.testing.assert_array_equal(expected, got)
    assert sum(scattered) == len(spectra) + len(clf.models_)  # not again
    np.testing.assert_array_equal(expected, clf.decision_function(spectra))  # again
    assert sum(scattered) == len(spectra) + len(clf.models_)  # nothing shipped again
    for a, b in zip(serial.models_, clf.models_, strict=True):
        np.testing.assert_array_equal(a.centroid.stiefel(), b.centroid.stiefel())
        np.testing.assert_array_equal(a.train_distances, b.train_distances)


def test_shared_objects_are_released_when_dropped(synthetic_spectra, backend):
    spectra, _ = synthetic_spectra
    # a copy this test owns (the session fixture's spectra live on)
    mine = [dataclasses.replace(s) for s in spectra[:3]]
    handles = backend.share(mine)
    assert [h.key for h in backend.share(mine)] == [h.key for h in handles]  # same futures
    assert backend.share([1, "a"]) == [1, "a"]  # not weakly referable: as they are
    got = backend.map(_first, [([h],) for h in handles])  # resolved inside a list
    for a, b in zip(mine, got, strict=True):
        np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)
    # a single task with a shared object runs on the cluster (here it would see a future)
    [one] = backend.map(_first, [(handles[:1],)])
    np.testing.assert_array_equal(one.eigenvalues, mine[0].eigenvalues)
    keys = {str(h.key) for h in handles}
    assert keys <= _keys_on_cluster(backend)
    del handles, got, mine, a, b  # the loop's names hold the last pair too
    gc.collect()
    assert _wait_until(lambda: not keys & _keys_on_cluster(backend))


def test_failures_are_reported_as_on_other_backends(synthetic_manifest, backend, tmp_path):
    paths = [line.split(",")[0] for line in synthetic_manifest.read_text().splitlines()[1:]]
    paths = [str(synthetic_manifest.parent / p) for p in paths[:3]]
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n")  # truncated
    files = [paths[0], str(bad), *paths[1:]]
    serial = compute_spectra(files, n_eigs=8, backend=SerialBackend())
    got = compute_spectra(files, n_eigs=8, backend=backend)
    assert list(got.failures) == list(serial.failures) == [1]  # one bad mesh, the rest kept
    for a, b in zip(serial.spectra, got.spectra, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)
    # an exception raised by a task is a bug: re-raised here, the backend stays usable
    handles = backend.share(serial.spectra[:1])
    with pytest.raises(IndexError):
        backend.map(_fails, [(handles,), (handles,)])
    [one] = backend.map(_first, [(handles,)])
    np.testing.assert_array_equal(one.eigenvalues, serial.spectra[0].eigenvalues)
