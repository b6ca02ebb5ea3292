"""Damaged test meshes: which eigenvalue model survives holes, cuts, noise and glued parts.

Trains on the clean meshes of each fold (10 folds, or ``--train-per-class K`` with 10
repeats, seeded as ``rmvm evaluate``) and tests on damaged copies of the test meshes
(:mod:`rmvm.transforms`, seed ``--seed``, as ``rmvm evaluate --transform`` makes them).
Eigenvalues only: the eigenvalue term decides the ranking of damaged meshes, and a variant
then takes seconds once the spectra and the damage profiles (:mod:`rmvm.damage`, the
library's, cached) are there. Every variant ranks by posterior (uniform priors), as
``rmvm evaluate`` does by default, except ``pooled-density`` (the previous default).

Variants (``--variants``, comma-separated):

=====================  ==============================================================
``pooled-density``     the previous default: pooled log-normal, ranked by density
``pooled``             the same, ranked by posterior
``nuis:K``             pooled, plus damaged components ``N(mu_c + m_k, Sigma + C_k)`` with
                       ``(m_k, C_k)`` the mean and covariance of K k-means clusters of the
                       pooled damage displacements (a parametric nuisance model)
``devg:H``             mixture on every clean training spectrum of the class, plus each of
                       them moved by every pooled displacement, kernel ``H^2 Sigma``
``pdev:H``             **the library's ``eigen_model="damage"``**: pooled, plus the class
                       mean moved by every pooled displacement, kernel ``H^2 Sigma``
                       (:func:`rmvm.stats.fit_damage_mixture`)
``pdev2:H1/H2``        the same with the damaged part split evenly between kernels
                       ``H1^2 Sigma`` and ``H2^2 Sigma``
=====================  ==============================================================

    python experiments/damage.py --dataset ../shared/data/faust_5k/labels.csv \\
        --tests partiality:4,holes:4,noise:5,topology:3 --copies 8 \\
        --variants pooled-density,pooled,nuis:16,devg:4,pdev:4,pdev:6
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.special import logsumexp

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.damage import DamageSettings, _draws, damage_profiles
from rmvm.datasets import load_dataset
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import few_shot_split, kfold_splits
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import SpectrumSettings
from rmvm.stats import _kernel_logpdf, fit_damage_mixture, fit_pooled_lognormal
from rmvm.transforms import TransformHook


def log_eigs(paths, settings, cache, workers, spec=None, seed=0) -> np.ndarray:
    """``(n, p)`` log-eigenvalues of the meshes (transformed by ``spec``); NaN rows where a
    mesh or copy failed."""
    hook = None if spec is None else TransformHook(spec, seed)
    batch = compute_spectra(paths, settings, cache=cache, n_jobs=workers, mesh_hook=hook)
    out = np.full((len(paths), settings.n_eigs), np.nan)
    for i, s in enumerate(batch.spectra):
        if s is not None:
            out[i] = np.log(s.eigenvalues)
    return out


def _gauss(x, mu, cov):
    """Log-density of ``log lambda`` (no Jacobian: it is the same for every class)."""
    return _kernel_logpdf(np.exp(x), np.atleast_2d(mu), cov) + x.sum(axis=1)


def _shrunk(c: np.ndarray, a: float) -> np.ndarray:
    return (1 - a) * c + a * np.diag(np.diag(c))


def scorer(name: str):
    """``score(fits, own, d, x) -> (n_test, n_classes)`` log-densities of a variant."""
    kind, _, arg = name.partition(":")
    if kind in ("pooled", "pooled-density"):  # the library's density (Jacobian included)
        return lambda fits, own, d, x, dk=None: np.stack([f.logpdf(np.exp(x)) for f in fits], 1)
    if kind == "pdev":
        h = float(arg)

        def pdev(fits, own, d, x, dk=None):
            groups = [np.exp(o) for o in own]
            return np.stack([f.logpdf(np.exp(x)) + x.sum(axis=1) for f in
                             fit_damage_mixture(groups, d, bandwidth=h)], 1)
        return pdev
    if kind == "pdev2":  # the damaged part split between two kernel widths
        h1, h2 = (float(v) for v in arg.split("/"))

        def pdev2(fits, own, d, x, dk=None):
            groups = [np.exp(o) for o in own]
            out = []
            for f1, f2 in zip(fit_damage_mixture(groups, d, bandwidth=h1),
                              fit_damage_mixture(groups, d, bandwidth=h2), strict=True):
                clean, narrow = f1.parts(np.exp(x))
                _, wide = f2.parts(np.exp(x))
                out.append(np.logaddexp(clean, np.logaddexp(narrow, wide) + np.log(0.5))
                           + x.sum(axis=1))
            return np.stack(out, 1)
        return pdev2
    if kind == "pkind":  # a kernel width per kind: partiality copies, every other copy
        h1, h2 = (float(v) for v in arg.split("/"))

        def pkind(fits, own, d, x, dk):
            groups = [np.exp(o) for o in own]
            cut = np.char.startswith(dk, "partiality")
            w1 = np.log(cut.mean())
            w2 = np.log1p(-cut.mean())
            out = []
            for f1, f2 in zip(fit_damage_mixture(groups, d[cut], bandwidth=h1),
                              fit_damage_mixture(groups, d[~cut], bandwidth=h2), strict=True):
                clean, narrow = f1.parts(np.exp(x))
                _, wide = f2.parts(np.exp(x))
                out.append(np.logaddexp(clean, np.logaddexp(narrow + w1, wide + w2))
                           + x.sum(axis=1))
            return np.stack(out, 1)
        return pkind
    if kind == "grp":  # partiality copies as kernels, every other (kind, strength) a Gaussian
        h, _, shrink = arg.partition("/")
        h, a = float(h), float(shrink or 0.1)

        def grp(fits, own, d, x, dk):
            cut = np.char.startswith(dk, "partiality")
            stats = []
            for g in np.unique(dk[~cut]):
                dg = d[dk == g]
                c = np.cov(dg.T) if len(dg) > 2 else np.zeros((d.shape[1], d.shape[1]))
                stats.append((np.log(len(dg) / len(d)), dg.mean(0), _shrunk(c, a)))
            out = []
            for f in fits:
                terms = [np.log(0.5) + _gauss(x, f.mu, f.cov)]
                if cut.any():
                    terms.append(np.log(0.5 * cut.mean()) + _gauss(x, f.mu + d[cut], h * h * f.cov))
                terms += [np.log(0.5) + lw + _gauss(x, f.mu + m, f.cov + c) for lw, m, c in stats]
                out.append(logsumexp(np.stack(terms), axis=0))
            return np.stack(out, 1)
        return grp
    if kind == "devg":
        h = float(arg)

        def devg(fits, own, d, x, dk=None):
            out = []
            for f, o in zip(fits, own, strict=True):
                moved = (o[:, None, :] + d[None]).reshape(-1, o.shape[1])
                out.append(np.logaddexp(_gauss(x, o, f.cov), _gauss(x, moved, h * h * f.cov)))
            return np.stack(out, 1)
        return devg
    if kind == "nuis":
        k = int(arg)

        def nuis(fits, own, d, x, dk=None):
            _, lab = kmeans2(d, k, seed=0, minit="++")
            comps = [(np.mean(lab == j), d[lab == j].mean(0),
                      _shrunk(np.cov(d[lab == j].T) + 1e-6 * np.eye(d.shape[1]), 0.2))
                     for j in range(k) if np.sum(lab == j) >= 5]
            out = []
            for f in fits:
                terms = [_gauss(x, f.mu, f.cov) + np.log(0.5)]
                terms += [_gauss(x, f.mu + m, f.cov + c) + np.log(0.5 * w) for w, m, c in comps]
                out.append(logsumexp(np.stack(terms), axis=0))
            return np.stack(out, 1)
        return nuis
    raise SystemExit(f"unknown variant {name!r}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--tests", default="partiality:4,holes:4,noise:5,topology:3")
    ap.add_argument("--variants", default="pooled-density,pooled,pdev:6")
    ap.add_argument("--copies", type=int, default=8, help="damage copies per mesh")
    ap.add_argument("--kinds", default=None,
                    help="damage the profiles draw from, comma-separated (default: the "
                    "library's, rmvm.damage.DAMAGE_KINDS)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile-vertices", type=int, default=DamageSettings().n_vertices,
                    help="DamageSettings.n_vertices (0: full resolution)")
    ap.add_argument("--profile-seed", type=int, default=0, help="DamageSettings.seed")
    ap.add_argument("-p", "--n-eigs", type=int, default=SpectrumSettings().n_eigs,
                    help="eigenpairs of the spectra and the profiles")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--train-per-class", type=int, default=0)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--keep-holes", action="store_true",
                    help="spectra of the meshes as they are (the default fills holes first)")
    args = ap.parse_args()
    ds = load_dataset(args.dataset)
    paths, y = list(ds.paths), np.asarray(ds.labels)
    settings = SpectrumSettings(fill_holes=not args.keep_holes, n_eigs=args.n_eigs)
    cache = SpectrumCache(args.cache) if args.cache else SpectrumCache()
    t0 = time.perf_counter()
    clean = log_eigs(paths, settings, cache, args.workers)
    tests = {"clean": clean}
    for spec in filter(None, args.tests.split(",")):
        tests[spec] = log_eigs(paths, settings, cache, args.workers, spec, args.seed)
    t1 = time.perf_counter()
    kinds = {"kinds": tuple(args.kinds.split(","))} if args.kinds else {}
    dmg = DamageSettings(n_copies=args.copies, seed=args.profile_seed,
                         n_vertices=args.profile_vertices, **kinds)
    profiles = damage_profiles(paths, settings, dmg,
                               cache=cache, n_jobs=args.workers)
    prof = np.stack([np.full((args.copies, settings.n_eigs), np.nan) if p is None else p
                     for p in profiles])
    # the spec ("kind:strength") of every copy, for the variants that treat kinds apart
    by_kind = any(v.startswith(("pkind", "grp")) for v in args.variants.split(","))
    kind_of = (np.array([_draws(load_mesh(path), dmg) for path in paths]) if by_kind
               else np.full(prof.shape[:2], ""))
    print(f"# test sets {t1 - t0:.0f} s, damage profiles {time.perf_counter() - t1:.0f} s "
          f"({args.copies} copies per mesh)", flush=True)
    classes = np.unique(y)
    rng = np.random.default_rng(args.seed)
    splits = [few_shot_split(y, args.train_per_class, rng) for _ in range(10)] \
        if args.train_per_class else kfold_splits(y, 10, rng)
    print("| variant | " + " | ".join(tests) + " |\n|---|" + "---|" * len(tests))
    for variant in args.variants.split(","):
        score = scorer(variant)
        row = []
        for tx in tests.values():
            aps, correct, total = [], 0, 0
            for train, test in splits:
                own = [clean[train][y[train] == c] for c in classes]
                fits = fit_pooled_lognormal([np.exp(o) for o in own])
                d = prof[train].reshape(-1, settings.n_eigs)
                dk = kind_of[train].reshape(-1)
                finite = np.isfinite(d).all(axis=1)
                d, dk = d[finite], dk[finite]
                ok = test[np.isfinite(tx[test]).all(axis=1)]
                s = score(fits, own, d, tx[ok], dk)
                if variant != "pooled-density":
                    s = s - logsumexp(s, axis=1, keepdims=True)
                truth = y[ok]
                correct += int(np.sum(classes[s.argmax(axis=1)] == truth))
                total += len(ok)
                aps += [average_precision(truth == c, s[:, j])
                        for j, c in enumerate(classes) if np.any(truth == c)]
            row.append(f"{100 * np.mean(aps):.1f} / {100 * correct / total:.0f}")
        print(f"| {variant} | " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
