"""A Dask cluster: spectra, class fits and scoring as tasks on ``dask.distributed``
workers, with the same results as a serial run, bit for bit.

    pip install 'rmvm[distributed]'
    python examples/dask_cluster.py

A local cluster of two single-threaded worker processes stands in for a real one; with a
cluster of your own, pass ``distributed.Client("tcp://HOST:8786")`` to ``DaskBackend``
(the meshes and the cache folder must then be on a file system every worker sees).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from distributed import Client, LocalCluster

import rmvm
from rmvm.parallel import DaskBackend
from rmvm.synthetic import write_collection


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ds = rmvm.load_dataset(write_collection(Path(tmp) / "meshes", n_classes=2, n_poses=3,
                                                n_vertices=(300, 400)))
        params = {"n_eigs": 8, "matching": "sampled", "n_samples": 80,
                  "eigen_model": "pooled"}
        settings = rmvm.RMVMClassifier(**params).spectrum_settings()
        cache = rmvm.SpectrumCache(Path(tmp) / "cache")  # shared by every worker here

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            backend = DaskBackend(client)  # the client stays yours: not closed by rmvm
            batch = rmvm.compute_spectra(ds.paths, settings, cache=cache, backend=backend)
            clf = rmvm.RMVMClassifier(**params, backend=backend)
            clf.fit([batch.spectra[i] for i in batch.ok], [ds.labels[i] for i in batch.ok])
            on_cluster = clf.predict_proba([batch.spectra[i] for i in batch.ok])
            print(f"{len(batch.ok)} spectra on {backend.workers} Dask workers "
                  f"({batch.n_cached} from the cache)")

        serial = rmvm.RMVMClassifier(**params).fit(
            [batch.spectra[i] for i in batch.ok], [ds.labels[i] for i in batch.ok])
        same = np.array_equal(serial.predict_proba([batch.spectra[i] for i in batch.ok]),
                              on_cluster)
        print("same posteriors as a serial run:", same)


if __name__ == "__main__":
    main()
