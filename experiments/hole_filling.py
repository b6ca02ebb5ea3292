"""Hole filling: how far damage moves a spectrum, with the boundary loops open or closed.

Supports the default ``SpectrumSettings(fill_holes=True)`` (docs/method.md §2.8). For every
10th mesh of a collection, each damaged copy (:mod:`rmvm.transforms`, seed 0, as
``rmvm evaluate --transform`` makes them) is compared with its clean mesh: the rms over the
``p`` indices of the log-eigenvalue displacement, in units of the within-class standard
deviation of the clean collection (each index's own), with the holes kept open
(``fill_holes=False``) and closed (the default).

    python experiments/hole_filling.py --dataset ../shared/data/faust_5k/labels.csv \\
        --tests holes:2,holes:4,partiality:2,partiality:4,scan:3,topology:3
"""

from __future__ import annotations

import argparse

import numpy as np

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.datasets import load_dataset
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import SpectrumSettings, compute_spectrum
from rmvm.transforms import apply_transform


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--tests", default="holes:2,holes:4,partiality:2,partiality:4,scan:3,"
                                       "topology:3")
    ap.add_argument("--every", type=int, default=10, help="every K-th mesh is damaged")
    ap.add_argument("--cache", default=None)
    args = ap.parse_args()
    ds = load_dataset(args.dataset)
    paths, y = list(ds.paths), np.asarray(ds.labels)
    cache = SpectrumCache(args.cache) if args.cache else SpectrumCache()
    batch = compute_spectra(paths, SpectrumSettings(), cache=cache, n_jobs=2)
    clean = np.log(np.stack([s.eigenvalues for s in batch.spectra]))
    resid = np.concatenate([clean[y == c] - clean[y == c].mean(0) for c in np.unique(y)])
    sigma = resid.std(axis=0)
    print(f"{len(paths[::args.every])} meshes of {args.dataset}; rms displacement of log "
          "lambda in within-class standard deviations\n")
    print("| test set | holes open | holes filled |\n|---|---|---|")
    for spec in args.tests.split(","):
        rms = {True: [], False: []}
        for i in range(0, len(paths), args.every):
            damaged = apply_transform(load_mesh(paths[i]), spec, seed=0)
            for fill in (False, True):
                lam = compute_spectrum(damaged, fill_holes=fill).eigenvalues
                rms[fill].append(np.sqrt(np.mean(((np.log(lam) - clean[i]) / sigma) ** 2)))
        print(f"| {spec} | {np.mean(rms[False]):.2f} | {np.mean(rms[True]):.2f} |", flush=True)


if __name__ == "__main__":
    main()
