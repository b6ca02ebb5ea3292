"""Damaged test meshes: which eigenvalue model and augmentation survive every damage.

Trains on the clean meshes of each fold (10 folds, seeded as ``rmvm evaluate``) and tests on
damaged copies of the test meshes (:mod:`rmvm.transforms`, seed ``--seed``, as
``rmvm evaluate --transform`` makes them). Eigenvalues only (the eigenvalue term decides
the default preset's ranking on damaged meshes, ``experiments/RESULTS.md``), so a variant
takes seconds once the spectra are cached.

Variants (``--variants``): ``pooled`` (the previous default's eigenvalue model),
``kdeN`` (a mixture centred on every clean training spectrum and on ``N`` damaged copies of
each, the kernel the pooled pose covariance; copies of mixed damage, see
:func:`rmvm.evaluation.augment.damage_plan`), suffix ``-post``: ranked by posterior.

    python experiments/damage.py --dataset ../shared/data/faust_5k/labels.csv \
        --tests partiality:4,holes:4,noise:5,topology:3 --variants pooled,kde16-post
"""

from __future__ import annotations

import argparse
import functools
import re
import time
from pathlib import Path

import numpy as np
from scipy.special import logsumexp

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.datasets import load_dataset
from rmvm.evaluation.augment import damage_plan
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import few_shot_split, kfold_splits
from rmvm.mesh import Mesh, mesh_from_arrays
from rmvm.spectrum import SpectrumSettings
from rmvm.stats import _kernel_logpdf, fit_mixture_lognormal, fit_pooled_lognormal
from rmvm.transforms import apply_transform


def decimated(mesh: Mesh, n_vertices: int) -> Mesh:
    """``mesh`` brought down to about ``n_vertices`` by quadric decimation."""
    import fast_simplification

    if n_vertices <= 0 or len(mesh.vertices) <= n_vertices:
        return mesh
    v, f = fast_simplification.simplify(mesh.vertices.astype(np.float32),
                                        mesh.faces.astype(np.int32),
                                        target_reduction=1 - n_vertices / len(mesh.vertices))
    return mesh_from_arrays(v.astype(np.float64), f.astype(np.int64), source=mesh.source)


def _hook(mesh: Mesh, spec: str | None, seed: int, low: int) -> Mesh:
    mesh = decimated(mesh, low)
    return mesh if spec is None else apply_transform(mesh, spec, seed=seed)


def log_eigs(paths, settings, cache, workers, spec=None, seed=0, low=0):
    hook = None if spec is None and not low else functools.partial(_hook, spec=spec, seed=seed,
                                                                   low=low)
    batch = compute_spectra(paths, settings, cache=cache, n_jobs=workers, mesh_hook=hook)
    out = np.full((len(paths), settings.n_eigs), np.nan)
    for i, s in enumerate(batch.spectra):
        if s is not None:
            out[i] = np.log(s.eigenvalues)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--tests", default="partiality:4,holes:4,noise:5,topology:3")
    ap.add_argument("--variants", default="pooled,kde16-post")
    ap.add_argument("--kinds", default="partiality,holes,noise,topology")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--train-per-class", type=int, default=0)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--low", type=int, default=0, help="copies made on meshes decimated to "
                    "about this many vertices (0: full resolution)")
    ap.add_argument("--store", default=None, help="npz of the test sets' log-eigenvalues")
    args = ap.parse_args()
    ds = load_dataset(args.dataset)
    paths = list(ds.paths)
    y = np.asarray(ds.labels)
    settings = SpectrumSettings()
    cache = SpectrumCache(args.cache) if args.cache else SpectrumCache()
    t0 = time.perf_counter()
    clean = log_eigs(paths, settings, cache, args.workers)
    tests = {"clean": clean}
    stored = dict(np.load(args.store)) if args.store and Path(args.store).exists() else {}
    for spec in filter(None, args.tests.split(",")):
        if spec not in stored:
            stored[spec] = log_eigs(paths, settings, cache, args.workers, spec, args.seed)
        tests[spec] = stored[spec]
    if args.store:
        np.savez(args.store, **stored)
    copy_settings = settings.replace(sample_size=1)
    base = clean if not args.low else log_eigs(paths, copy_settings, cache, args.workers,
                                               low=args.low)
    print(f"# test sets ready in {time.perf_counter() - t0:.0f} s", flush=True)
    kinds = args.kinds.split(",")
    n = len(paths)
    copies_cache: dict[int, np.ndarray] = {}

    def copies(n_copies: int) -> np.ndarray:
        if n_copies not in copies_cache:
            out = np.full((n_copies, n, settings.n_eigs), np.nan)
            t = time.perf_counter()
            for g in damage_plan(n, n_copies, args.seed, kinds=kinds):
                out[g.copy, g.rows] = log_eigs([paths[i] for i in g.rows], copy_settings,
                                               cache, args.workers, g.spec, g.seed, args.low)
            print(f"# {n_copies} copies in {time.perf_counter() - t:.0f} s", flush=True)
            copies_cache[n_copies] = out
        return copies_cache[n_copies]

    classes = np.unique(y)
    rng = np.random.default_rng(args.seed)
    if args.train_per_class:
        splits = [few_shot_split(y, args.train_per_class, rng) for _ in range(10)]
    else:
        splits = kfold_splits(y, 10, rng)
    print("| variant | " + " | ".join(tests) + " |")
    for variant in args.variants.split(","):
        m = re.fullmatch(r"(pooled|kde(\d+)|dev(\d+)|devg(\d+))(?:-h(?P<h>[\d.]+))?"
                         r"(?P<post>-post)?", variant)
        assert m, variant
        n_copies = int(m.group(2) or m.group(3) or m.group(4) or 0)
        extra_all = copies(n_copies) if n_copies else None
        row = []
        t_v = time.perf_counter()
        for tx in tests.values():
            aps, correct, total = [], 0, 0
            for train, test in splits:
                groups = [np.exp(clean[train][y[train] == c]) for c in classes]
                if m.group(1) == "pooled":
                    fits = fit_pooled_lognormal(groups)
                elif m.group(2):
                    extra = []
                    for c in classes:
                        e = extra_all[:, train][:, y[train] == c].reshape(-1, clean.shape[1])
                        extra.append(np.exp(e[np.isfinite(e).all(axis=1)]))
                    fits = fit_mixture_lognormal(groups, extra)
                else:  # damage deviations of the copies, moved onto every clean centre
                    dev = extra_all - base[None]
                    pool_all = dev[:, train].reshape(-1, clean.shape[1])
                    pool_all = pool_all[np.isfinite(pool_all).all(axis=1)]
                    extra = []
                    for c in classes:
                        own = clean[train][y[train] == c]
                        if m.group(3):
                            d = dev[:, train][:, y[train] == c].reshape(-1, clean.shape[1])
                            d = d[np.isfinite(d).all(axis=1)]
                        else:
                            d = pool_all
                        extra.append(np.exp((own[:, None, :] + d[None]).reshape(-1, own.shape[1])))
                    fits = fit_mixture_lognormal(groups, extra)
                ok = test[np.isfinite(tx[test]).all(axis=1)]
                lam = np.exp(tx[ok])
                if m.group("h") and m.group(1) != "pooled":
                    h2 = float(m.group("h")) ** 2
                    scores = np.stack([np.logaddexp(
                        _kernel_logpdf(lam, np.log(g), f.cov),
                        _kernel_logpdf(lam, np.log(e), h2 * f.cov)) - np.log(2)
                        for f, g, e in zip(fits, groups, extra, strict=True)], axis=1)
                else:
                    scores = np.stack([f.logpdf(lam) for f in fits], axis=1)
                if m.group("post"):
                    scores = scores - logsumexp(scores, axis=1, keepdims=True)
                truth = y[ok]
                correct += int(np.sum(classes[scores.argmax(axis=1)] == truth))
                total += len(ok)
                aps += [average_precision(truth == c, scores[:, j])
                        for j, c in enumerate(classes) if np.any(truth == c)]
            row.append(f"{100 * np.mean(aps):.1f} / {100 * correct / total:.0f}")
        print(f"| {variant} | " + " | ".join(row) + f" | {time.perf_counter() - t_v:.0f} s",
              flush=True)


if __name__ == "__main__":
    main()
