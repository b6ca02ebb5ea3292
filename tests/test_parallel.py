"""Execution backends: every backend gives the serial results bit for bit."""

import copy
import multiprocessing
import os
import signal
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone

from rmvm.classifier import RMVMClassifier
from rmvm.parallel import (
    ProcessBackend,
    SerialBackend,
    available_cores,
    borrowed,
    chunks,
    make_backend,
)


def _square(x: int) -> int:
    return x * x


def _fails(x: int) -> int:
    raise RuntimeError(f"task {x} failed")


def _hold(folder: str, i: int) -> int:
    """Task: mark itself started, then hold a temporary file for a minute (removed on the
    way out, as a cache write removes its temporary file)."""
    tmp = Path(folder) / f"task-{i}.tmp"
    tmp.write_text("partial")
    try:
        time.sleep(60.0)
    finally:
        tmp.unlink()
    return i


def test_available_cores():
    n = available_cores()
    assert 1 <= n <= (os.cpu_count() or 1)
    if hasattr(os, "sched_getaffinity") and not hasattr(os, "process_cpu_count"):
        assert n == len(os.sched_getaffinity(0))
    assert make_backend(0).workers == n


def test_ctrl_c_ends_the_workers_without_waiting_for_their_tasks(tmp_path):
    # Each task would run a minute; Ctrl-C once both have started must end them (their
    # finally blocks run: no temporary file is left) and leave a usable backend.
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("needs the main thread for SIGINT")
    backend = ProcessBackend(2)

    def interrupt() -> None:
        while len(list(tmp_path.glob("*.tmp"))) < 2:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    # SIGINT raises KeyboardInterrupt even where it was ignored (pytest started as `... &`)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            backend.map(_hold, [(str(tmp_path), i) for i in range(4)])
    finally:
        signal.signal(signal.SIGINT, previous)
    assert backend._pool is None
    assert multiprocessing.active_children() == []  # ended and reaped
    assert list(tmp_path.glob("*.tmp")) == []
    with backend:
        assert backend.map(_square, [(2,), (3,)]) == [4, 9]


def test_abort_ends_a_pool_thread_stuck_on_half_a_result():
    # A worker ended while sending a large result leaves half a message in the results
    # pipe; the pool's thread then waits for the rest, and the interpreter joins that
    # thread at exit: Ctrl-C with --jobs 2 hung (seen in 3 runs of 10). Half a message
    # (a header announcing 1 MiB, then 7 bytes) is written here, as such a worker leaves it.
    backend = ProcessBackend(2)
    assert backend.map(_square, [(2,), (3,)]) == [4, 9]
    pool = backend._pool
    thread, writer = pool._executor_manager_thread, pool._result_queue._writer
    os.write(writer.fileno(), struct.pack("!i", 1 << 20) + b"partial")
    try:
        backend.abort()
        thread.join(30.0)  # a safety net on a loaded machine, not a timing
        assert not thread.is_alive(), "the pool's thread still waits for the message"
    finally:
        if thread.is_alive():  # the old behaviour: unblock it, or this process never exits
            writer.close()
    assert backend._pool is None
    assert multiprocessing.active_children() == []
    with backend:
        assert backend.map(_square, [(2,), (3,)]) == [4, 9]


def test_chunks_cover_range_in_order():
    for n in (0, 1, 5, 17):
        for k in (1, 3, 8, 40):
            parts = chunks(n, k)
            assert [i for part in parts for i in part] == list(range(n))
            assert all(len(part) > 0 for part in parts)
            assert len(parts) == min(k, n)
            if parts:
                sizes = [len(part) for part in parts]
                assert max(sizes) - min(sizes) <= 1


def test_make_backend_kinds():
    assert isinstance(make_backend(1), SerialBackend)
    with make_backend(2) as backend:
        assert isinstance(backend, ProcessBackend) and backend.workers == 2
    assert make_backend(0).workers >= 1
    with pytest.raises(ValueError, match="at least 1"):
        ProcessBackend(0)


def test_process_map_keeps_task_order_and_raises_task_errors():
    with ProcessBackend(2) as backend:
        assert backend.map(_square, [(i,) for i in range(23)]) == [i * i for i in range(23)]
        with pytest.raises(RuntimeError, match="task 1 failed"):
            backend.map(_fails, [(1,), (1,)])
        # the pool survives a failed map
        assert backend.map(_square, [(3,), (4,)]) == [9, 16]


def test_backend_is_shared_not_copied():
    backend = ProcessBackend(2)
    assert copy.deepcopy(backend) is backend
    clf = RMVMClassifier(backend=backend)
    assert clone(clf).backend is backend
    wrapped = borrowed(backend)
    with wrapped:
        wrapped.map(_square, [(1,), (2,)])
    assert backend._pool is not None  # a borrowed backend is not closed
    backend.close()
    assert backend._pool is None


def _total(items: list, extra: dict) -> int:
    return sum(items) + extra["k"]


def test_share_gives_the_objects_themselves_here():
    objects = [[1, 2], np.arange(3), "a"]
    for backend in (SerialBackend(), ProcessBackend(2)):
        with backend:
            shared = backend.share(objects)
            assert all(a is b for a, b in zip(shared, objects, strict=True))
            assert borrowed(backend).share(objects)[1] is objects[1]  # delegated
            # handles inside lists and dicts of the arguments, as the classifier passes them
            assert backend.map(_total, [([3, 4], {"k": 1}), ([5], {"k": 0})]) == [8, 5]


@pytest.mark.parametrize("matching", ["sampled", "exact"])
def test_parallel_fit_and_scores_equal_serial(synthetic_spectra, matching):
    spectra, labels = synthetic_spectra
    train = [i for i in range(len(labels)) if i % 3 != 0]
    test = [i for i in range(len(labels)) if i % 3 == 0]
    params = dict(n_eigs=8, matching=matching, n_samples=80)
    serial = RMVMClassifier(**params).fit([spectra[i] for i in train],
                                          [labels[i] for i in train])
    with ProcessBackend(2) as backend:
        par = RMVMClassifier(**params, backend=backend).fit([spectra[i] for i in train],
                                                           [labels[i] for i in train])
        scores = par.decision_function([spectra[i] for i in test])
        order, ranked = par.rank([spectra[i] for i in test], par.classes_[1])
    for a, b in zip(serial.models_, par.models_, strict=True):
        assert a.label == b.label
        np.testing.assert_array_equal(a.centroid.values, b.centroid.values)
        np.testing.assert_array_equal(a.train_distances, b.train_distances)
        assert (a.gamma.shape, a.gamma.scale) == (b.gamma.shape, b.gamma.scale)
    expected = serial.decision_function([spectra[i] for i in test])
    np.testing.assert_array_equal(scores, expected)
    # rank scores its class in full: the exhaustive column (the cascade's holds bounds)
    full = serial.set_params(cascade=None).decision_function([spectra[i] for i in test])
    serial.set_params(cascade=RMVMClassifier().cascade)
    np.testing.assert_array_equal(ranked, full[:, 1])
    # n_jobs makes its own pool, with the same result
    again = RMVMClassifier(**params, n_jobs=2).fit([spectra[i] for i in train],
                                                   [labels[i] for i in train])
    np.testing.assert_array_equal(again.decision_function([spectra[i] for i in test]),
                                  expected)
