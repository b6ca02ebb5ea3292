"""The Dask backend: a LocalCluster gives the serial results, even when a worker dies."""

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import evaluate_json as _evaluate

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier
from rmvm.damage import PROFILE_PREFIX
from rmvm.evaluation.protocol import evaluate
from rmvm.parallel import _LOCAL_SETTINGS, DaskBackend

if not os.environ.get("CI"):  # CI installs the extra; it must not skip there
    pytest.importorskip("distributed")


def _subset_manifest(data_dir: Path, tmp_path: Path, classes: int, per_class: int) -> Path:
    """A labels.csv over ``classes`` x ``per_class`` faust_5k meshes (absolute paths)."""
    root = data_dir / "faust_5k"
    lines = (root / "labels.csv").read_text().splitlines()
    header, rows = lines[0], [r.split(",") for r in lines[1:]]
    keep: dict[str, list[list[str]]] = {}
    for row in rows:
        group = keep.setdefault(row[1], [])
        if len(keep) <= classes and len(group) < per_class:
            group.append(row)
    out = tmp_path / "labels.csv"
    body = [",".join([str(root / r[0]), *r[1:]]) for g in keep.values() for r in g]
    out.write_text("\n".join([header, *body]) + "\n")
    return out


def test_evaluate_on_local_cluster_equals_serial(data_dir, tmp_path):
    manifest = _subset_manifest(data_dir, tmp_path, classes=3, per_class=4)
    common = ["evaluate", str(manifest), "--folds", "2", "--methods", "rmvm,rmvm-eigenvectors",
              "--n-samples", "150"]
    serial = _evaluate([*common, "--cache", str(tmp_path / "c1")])
    dask = _evaluate([*common, "--cache", str(tmp_path / "c2"), "--dask-local", "2"])
    assert len(serial["results"]) == 2
    for a, b in zip(serial["results"], dask["results"], strict=True):
        assert a["method"] == b["method"]
        for key in ("map", "accuracy", "confusion", "ap_per_class"):
            assert a[key] == b[key]
    # the cluster wrote the same cache entries as the serial run
    names = lambda d: sorted(p.name for p in (tmp_path / d).rglob("*.npz"))  # noqa: E731
    profiles = [n for n in names("c1") if n.startswith(PROFILE_PREFIX)]
    assert names("c1") == names("c2") and len(names("c1")) == 12 + len(profiles)
    assert len(profiles) == 12  # one damage profile per mesh (the default model)


def test_out_of_fold_scores_bit_for_bit(data_dir, tmp_path):
    manifest = _subset_manifest(data_dir, tmp_path, classes=3, per_class=3)
    paths = [line.split(",")[0] for line in manifest.read_text().splitlines()[1:]]
    labels = [line.split(",")[1] for line in manifest.read_text().splitlines()[1:]]
    spectra = compute_spectra(paths, n_eigs=10).spectra
    template = RMVMClassifier(n_eigs=10, n_samples=100)
    serial = evaluate(spectra, labels, classifier=template, n_folds=3)
    with DaskBackend(local_workers=2) as backend:
        # the workers start without Dask's MALLOC_TRIM_THRESHOLD_ (a 1.7x slower matching)
        assert set(backend.client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_").values()) \
            == {None}
        # and without the profiler, the monitors at longer intervals (_LOCAL_SETTINGS)
        import dask.config
        for key, value in _LOCAL_SETTINGS.items():
            assert set(backend.client.run(dask.config.get, key).values()) == {value}, key
        dask = evaluate(spectra, labels, classifier=template.set_params(backend=backend),
                        n_folds=3)
    np.testing.assert_array_equal(serial.oof_scores, dask.oof_scores)
    assert serial.map == dask.map


def test_killed_worker_does_not_lose_the_run(data_dir, tmp_path):
    manifest = _subset_manifest(data_dir, tmp_path, classes=4, per_class=4)
    paths = [line.split(",")[0] for line in manifest.read_text().splitlines()[1:]]
    expected = compute_spectra(paths, n_eigs=12)
    cache_dir = tmp_path / "cache"
    killed: list[int] = []
    with DaskBackend(local_workers=2) as backend:
        pids = backend.client.run(os.getpid)  # worker address -> pid

        def kill_one_when_work_started() -> None:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                done = len(list(cache_dir.rglob("*.npz"))) if cache_dir.exists() else 0
                if done >= 1:
                    if done < len(paths):
                        pid = next(iter(pids.values()))
                        os.kill(pid, signal.SIGKILL)
                        killed.append(done)
                    return
                time.sleep(0.05)

        killer = threading.Thread(target=kill_one_when_work_started)
        killer.start()
        got = compute_spectra(paths, n_eigs=12, cache=SpectrumCache(cache_dir),
                              backend=backend)
        killer.join()
    assert killed, "the worker was not killed mid-run (the run finished too fast)"
    assert killed[0] < len(paths)
    # a rescheduled task may find the entry its dead worker had already written
    assert not got.failures and got.n_cached <= killed[0] + 2
    for a, b in zip(expected.spectra, got.spectra, strict=True):
        np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
        np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)


def test_dask_backend_needs_exactly_one_target():
    with pytest.raises(ValueError, match="exactly one"):
        DaskBackend()
    with pytest.raises(ValueError, match="exactly one"):
        DaskBackend(scheduler="tcp://127.0.0.1:1", local_workers=2)
