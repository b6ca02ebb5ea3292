"""Partiality: why the eigenvalue model fails on cut meshes, and measured attempts at fixing it.

``rmvm evaluate DATASET --transform partiality:K`` trains on the clean meshes of each fold
and tests on copies of the test meshes with one geodesic ball of 5/10/20/30/40 % of the
area cut off (strength K = 1..5, :func:`rmvm.transforms.partiality`). On
faust_5k at K = 4 every method is at chance (mAP 32 / accuracy 13). This script

1. **Diagnoses** it: per eigenvalue index k, the median ``|log lambda_k(partial) - log
   lambda_k(clean)|`` of a mesh and its own cut copy (``--seed``, as the CLI makes them),
   against the pooled within-class standard deviation of ``log lambda_k`` (pose variation)
   and the standard deviation of the class means (between-class spread); the same after
   removing each mesh's mean log-eigenvalue (unknown scale) and after the index stretch
   of partial functional maps (``lambda_part(k) ~ a lambda_full(k / a)`` on unit-area
   meshes, ``a`` the kept area fraction, Rodola et al. 2017), for strength 1 and
   ``--strength``.
2. **Measures variants** of the eigenvalue model with the 10-fold protocol of
   :mod:`rmvm.evaluation.protocol` (same folds, seed ``--seed``): the model is fitted on
   the training folds (plus, for the ``aug-*`` variants, cut copies of the training meshes
   made with other seeds) and tested on the clean and on the cut copies of the test folds.
   mAP (class model as query) and accuracy, as ``rmvm evaluate`` reports them. The loop
   is reimplemented on eigenvalue arrays (no matching) to be fast; ``--verify`` first runs
   the library's own :func:`rmvm.evaluation.protocol.compare_test_sets` on the same
   spectra (``rmvm-eigenvalues``; add ``rmvm`` for the full model, a few minutes) so that
   the ``default`` row can be checked against it.

Variants (``--methods``, comma-separated; default: all):

==================  ===================================================================
``default``         the library's pooled log-normal (``rmvm.stats.fit_pooled_lognormal``,
                    Ledoit-Wolf; density of lambda, Jacobian included): rmvm-eigenvalues
``logspace``        the same Gaussian as a density of ``log lambda`` (no Jacobian term,
                    which adds a mesh-dependent, class-independent offset to the ranking)
``first-M``         ``logspace`` on the first M eigenvalues only (e.g. ``first-5``)
``student-NU``      independent per-index Student-t (NU degrees of freedom) on the pooled
                    per-index z-scores: a few strongly perturbed indices cannot dominate
``trim-R``          per-index z-scores with the R largest ``z^2`` dropped
``centred``         ``logspace`` on ``log lambda - mean_k log lambda`` of every mesh
``shift``           unknown scale: the Gaussian of the best per-class additive shift of
                    ``log lambda`` (generalised least squares under the pooled covariance)
``stretch``         Rodola-style: for each class and a kept-area grid ``a`` in [0.5, 1],
                    compare ``log lambda_k`` to ``log a + mu_c(k / a)`` (interpolated,
                    ``k / a <= p``) and keep the best ``a`` (mean z^2 over the compared k)
``augN``            training-time augmentation: N cut copies per training mesh (seeds
                    ``seed + 1 .. seed + N``, strengths drawn uniformly in 1..5, seeded)
                    added to its class; pooled Gaussian in log space
``augSN``           augmentation at the test strength only (an oracle on the strength)
``augAN``           N seeds x all five strengths (nested cuts around one centre per seed)
``kdeN``, ...       augmentation as a non-parametric class density: a mixture of Gaussians
                    centred on every (clean and cut) training spectrum of the class, each
                    with the pooled clean within-class (pose) covariance; ``kdeSN`` and
                    ``kdeAN`` as for ``aug``
``...-shift``       (``aug``/``kde``) with the best additive shift of ``log lambda``
``...-hH``          (``kde``) kernel covariance ``H^2`` times the pose covariance
``...-post``        (any variant) rank by the log-posterior (scores minus their
                    log-sum-exp over classes, uniform priors) instead of the log-density;
                    accuracy is unchanged, only the model-as-query rankings (mAP) move
==================  ===================================================================

Cut copies are computed once with :func:`rmvm.batch.compute_spectra` and kept in
``--cache`` (a separate folder from the clean spectra, which use the default cache);
``--workers 1`` by default.

    .venv/bin/python experiments/partiality.py --dataset ../shared/data/faust_5k/labels.csv \\
        --strength 4 --verify rmvm-eigenvalues,rmvm

(cut copies: ~0.3-0.4 s per eigensolve, ~0.12 s per cache hit, which still loads and cuts
the mesh; the default variants need seeds 1..16, about 3000 copies: ~20 min cold, ~7 min
warm on a loaded 2-core machine.)

Decision it supports: the options for partial test meshes, ``--eigen-model mixture``
(:func:`rmvm.stats.fit_mixture_lognormal`), ``--augment-copies N`` (cut copies of the
training meshes, drawn by :func:`rmvm.evaluation.augment.augmentation_plan`, the draw this
script uses too, so its ``kde16`` row and the library agree) and ``--scores posterior``;
and leaving the default eigenvalue model as it is (no robust, rescaled or stretched
variant escapes chance). Figures: ``experiments/RESULTS.md``, section "Partial meshes" (and
the partiality rows of "Issue 5 targets (default preset)"). Rerun, from the repository
root, with the command above.
"""

from __future__ import annotations

import argparse
import functools
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy.special import logsumexp

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.datasets import load_dataset
from rmvm.evaluation.augment import AUGMENT_LEVELS, augmentation_plan
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import compare_test_sets, kfold_splits
from rmvm.evaluation.registry import make_method
from rmvm.stats import fit_pooled_lognormal
from rmvm.transforms import PARTIALITY_FRACTIONS, apply_transform

DEFAULT_METHODS = ("default,default-post,logspace,first-5,first-10,student-3,trim-5,centred,"
                   "shift,stretch,aug2,aug8,aug8-shift,augS8,kde2,kde4,kde8,kde8-post,"
                   "kde16,kde16-post,kdeS2,kdeS8,kdeS8-post,kdeS16,kdeS16-post")


# -- data ---------------------------------------------------------------------------------
class Data:
    """Spectra of the collection: clean, the test copies, and augmentation copies on demand."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.dataset = load_dataset(args.dataset)
        self.paths = list(self.dataset.paths)
        self.labels = np.asarray(self.dataset.labels)
        self.n_eigs = args.n_eigs
        self.seed = args.seed
        self.workers = args.workers
        self.cut_cache = SpectrumCache(args.cache)
        clean = compute_spectra(self.paths, n_eigs=self.n_eigs, cache=SpectrumCache(),
                                n_jobs=self.workers)
        if clean.failures:
            raise SystemExit(f"clean spectra failed: {clean.failures}")
        self.clean = clean.spectra
        self._eigs: dict[tuple[int, int], dict[int, np.ndarray]] = {}
        self._spectra: dict[tuple[int, int], list] = {}

    def _hook(self, seed: int, strength: int) -> Callable:
        return functools.partial(apply_transform, spec_or_name=f"partiality:{strength}",
                                 seed=seed)

    def cut_spectra(self, seed: int, strength: int) -> list:
        """Spectra of every mesh cut at ``strength`` with ``seed``."""
        key = (seed, strength)
        if key not in self._spectra:
            batch = compute_spectra(self.paths, n_eigs=self.n_eigs, cache=self.cut_cache,
                                    n_jobs=self.workers, mesh_hook=self._hook(seed, strength))
            if batch.failures:
                raise SystemExit(f"cut spectra failed: {batch.failures}")
            self._spectra[key] = batch.spectra
            self._eigs[key] = {i: sp.eigenvalues for i, sp in enumerate(batch.spectra)}
        return self._spectra[key]

    def log_cut(self, seed: int, strength: int, rows: np.ndarray | None = None) -> np.ndarray:
        """``log lambda`` of meshes ``rows`` (default: all) cut at ``strength`` with ``seed``
        (only the eigenvalues are kept; the cut meshes are made and looked up once)."""
        rows = np.arange(len(self.paths)) if rows is None else np.asarray(rows)
        have = self._eigs.setdefault((seed, strength), {})
        todo = [int(i) for i in rows if int(i) not in have]
        if todo:
            batch = compute_spectra([self.paths[i] for i in todo], n_eigs=self.n_eigs,
                                    cache=self.cut_cache, n_jobs=self.workers,
                                    mesh_hook=self._hook(seed, strength))
            if batch.failures:
                raise SystemExit(f"cut spectra failed: {batch.failures}")
            have.update({i: sp.eigenvalues for i, sp in zip(todo, batch.spectra, strict=True)})
        return np.log(np.stack([have[int(i)] for i in rows]))

    def log_clean(self) -> np.ndarray:
        return np.log(np.stack([s.eigenvalues for s in self.clean]))

    def log_augmented(self, n_seeds: int, mode: str, strength: int) -> np.ndarray:
        """``(n_copies, n_meshes, p)`` log-eigenvalues of cut copies of every mesh.

        Copy ``c`` of mesh ``i`` is cut with seed ``seed + 1 + c`` (``c < n_seeds``) at a
        seeded uniform draw in 1..5 (``mode="random"``: ``n_seeds`` copies), at
        ``strength`` (``"test"``: ``n_seeds`` copies), or at each of the strengths 1..5
        (``"all"``: ``5 n_seeds`` nested copies, one centre per seed).
        """
        n = len(self.paths)
        if mode == "all":
            return np.concatenate([self.log_augmented(n_seeds, "test", k)
                                   for k in range(1, AUGMENT_LEVELS + 1)])
        out = np.empty((n_seeds, n, self.n_eigs))
        plan = augmentation_plan(n, n_seeds, self.seed,
                                 strength=strength if mode == "test" else None)
        for group in plan:  # the library's draw: rmvm evaluate --augment-copies
            out[group.copy, group.rows] = self.log_cut(group.seed, group.strength, group.rows)
        return out


# -- diagnostic ---------------------------------------------------------------------------
def within_between(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pooled within-class std (divisor N - C) and std of the class means (ddof 1)."""
    classes = np.unique(y)
    means = np.stack([x[y == c].mean(axis=0) for c in classes])
    resid = np.concatenate([x[y == c] - means[i] for i, c in enumerate(classes)])
    within = np.sqrt((resid**2).sum(axis=0) / (len(x) - len(classes)))
    return within, means.std(axis=0, ddof=1)


def stretched(loglam: np.ndarray, a: float) -> np.ndarray:
    """``log a + log lambda(k / a)`` at k = 1..p (linear in k, NaN where k / a > p)."""
    p = loglam.shape[-1]
    k = np.arange(1, p + 1) / a
    out = np.full(loglam.shape, np.nan)
    ok = k <= p
    for i, row in enumerate(np.atleast_2d(loglam)):
        out[i, ok] = np.log(a) + np.interp(k[ok], np.arange(1, p + 1), row)
    return out


def diagnostic(data: Data, strengths: list[int]) -> str:
    x = data.log_clean()
    y = data.labels
    xc = x - x.mean(axis=1, keepdims=True)
    w, b = within_between(x, y)
    wc, bc = within_between(xc, y)
    lines = []
    summary = []
    for s in strengths:
        z = data.log_cut(data.seed, s)
        zc = z - z.mean(axis=1, keepdims=True)
        a = 1.0 - PARTIALITY_FRACTIONS[s - 1]
        d = np.median(np.abs(z - x), axis=0)
        dc = np.median(np.abs(zc - xc), axis=0)
        gap = np.abs(z - stretched(x, a))
        ds = np.full(x.shape[1], np.nan)
        valid = ~np.isnan(gap).all(axis=0)  # k / a <= p
        ds[valid] = np.nanmedian(gap[:, valid], axis=0)
        lines.append(f"\n**partiality:{s}** ({100 * (1 - a):.0f} % of the area cut; "
                     f"{len(x)} meshes, seed {data.seed})\n")
        lines.append("| k | within std | between std | med abs dlog | /within | /between | "
                     "centred: med abs d | /within_c | /between_c | "
                     f"stretch a={a:.2f}: med abs d |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|")
        for k in range(x.shape[1]):
            lines.append(f"| {k + 1} | {w[k]:.4f} | {b[k]:.4f} | {d[k]:.4f} | "
                         f"{d[k] / w[k]:.1f} | {d[k] / b[k]:.1f} | {dc[k]:.4f} | "
                         f"{dc[k] / wc[k]:.1f} | {dc[k] / bc[k]:.1f} | "
                         + ("-" if np.isnan(ds[k]) else f"{ds[k]:.4f}") + " |")
        # nearest class mean (Euclidean on the per-index z of the pooled within std) as a
        # one-number summary: where does the cut copy land?
        classes = np.unique(y)
        means = np.stack([x[y == c].mean(axis=0) for c in classes])
        dist = (((z[:, None, :] - means[None]) / w) ** 2).sum(axis=2)
        own = dist[np.arange(len(y)), np.searchsorted(classes, y)]
        pair = np.sqrt((((means[:, None] - means[None]) / w) ** 2).sum(axis=2))
        summary.append(
            f"| {s} | {np.median(d / w):.1f} | {np.median(d / b):.1f} | "
            f"{np.median(dc / wc):.1f} | {np.median(dc / bc):.1f} | "
            f"{np.median(np.sqrt(own)):.1f} | "
            f"{np.median(np.sqrt(np.sort(dist, axis=1)[:, 0])):.1f} | "
            f"{100 * np.mean(dist.argmin(axis=1) == np.searchsorted(classes, y)):.0f} | "
            f"{np.median(pair[np.triu_indices(len(classes), 1)]):.1f} |")
    head = ["| strength | median over k of med abs dlog / within | ... / between | centred: "
            "/ within | centred: / between | median z-distance to own class mean | "
            "... to nearest class mean | nearest class mean is own (%) | median distance "
            "between two class means |",
            "|---|---|---|---|---|---|---|---|---|"]
    return "\n".join(head + summary + lines)


# -- scores -------------------------------------------------------------------------------
class Gaussian:
    """Pooled Gaussian of log-eigenvalue vectors (the library's fit, log space)."""

    def __init__(self, groups: list[np.ndarray], min_sigma: float = 1e-2) -> None:
        fits = fit_pooled_lognormal([np.exp(g) for g in groups], min_sigma=min_sigma)
        self.mus = np.stack([f.mu for f in fits])
        self.cov = fits[0].cov
        self.chol = np.linalg.cholesky(self.cov)
        self.sigma = np.sqrt(np.diag(self.cov))
        self.fits = fits

    def whiten(self, v: np.ndarray) -> np.ndarray:
        return scipy.linalg.solve_triangular(self.chol, v.T, lower=True).T

    def maha2(self, x: np.ndarray) -> np.ndarray:
        """``(n, C)`` squared Mahalanobis distances to the class means."""
        return np.stack([(self.whiten(x - m) ** 2).sum(axis=1) for m in self.mus], axis=1)

    def shift_maha2(self, x: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance after the best additive shift of ``x`` per class."""
        one = self.whiten(np.ones((1, x.shape[1])))[0]
        out = []
        for m in self.mus:
            r = self.whiten(x - m)
            t = r @ one / (one @ one)
            out.append(((r - t[:, None] * one) ** 2).sum(axis=1))
        return np.stack(out, axis=1)


def score_fn(name: str) -> tuple[Callable, int, str]:
    """``(score(train_groups, aug_groups, x) -> (n, C), n_seeds, augmentation mode)``."""
    m = re.fullmatch(r"(aug|kde)([SA]?)(\d+)(-shift)?(?:-h([\d.]+))?", name)
    if m:
        kde, mode = m.group(1) == "kde", {"": "random", "S": "test", "A": "all"}[m.group(2)]
        n, shift, h = int(m.group(3)), bool(m.group(4)), float(m.group(5) or 1.0)

        def aug(groups, extra, x, kde=kde, shift=shift, h=h):
            both = [np.concatenate([g, e]) for g, e in zip(groups, extra, strict=True)]
            if not kde:
                g = Gaussian(both)
                return -0.5 * (g.shift_maha2(x) if shift else g.maha2(x))
            pose = Gaussian(groups)  # the kernel: clean within-class (pose) covariance
            one = pose.whiten(np.ones((1, x.shape[1])))[0]
            wx = pose.whiten(x)
            out = []
            for centres in both:
                r = (wx[:, None, :] - pose.whiten(centres)[None]) / h  # (n, m, p)
                if shift:
                    t = r @ one / (one @ one)
                    r = r - t[..., None] * one
                out.append(logsumexp(-0.5 * (r**2).sum(axis=2), axis=1) - np.log(len(centres))
                           - x.shape[1] * np.log(h))
            return np.stack(out, axis=1)

        return aug, n, mode
    if name == "default":
        def default(groups, extra, x):
            fits = fit_pooled_lognormal([np.exp(g) for g in groups])
            return np.stack([f.logpdf(np.exp(x)) for f in fits], axis=1)
        return default, 0, ""
    if name == "logspace":
        return (lambda groups, extra, x: -0.5 * Gaussian(groups).maha2(x)), 0, ""
    if name.startswith("first-"):
        k = int(name.split("-")[1])
        return (lambda groups, extra, x: -0.5 * Gaussian([g[:, :k] for g in groups])
                .maha2(x[:, :k])), 0, ""
    if name.startswith("student-") or name.startswith("trim-"):
        par = int(name.split("-")[1])
        student = name.startswith("student-")

        def robust(groups, extra, x, par=par, student=student):
            g = Gaussian(groups)
            z2 = ((x[:, None, :] - g.mus[None]) / g.sigma) ** 2  # (n, C, p)
            if student:
                return -0.5 * (par + 1) * np.log1p(z2 / par).sum(axis=2)
            return -0.5 * np.sort(z2, axis=2)[:, :, : z2.shape[2] - par].sum(axis=2)
        return robust, 0, ""
    if name == "centred":
        def centred(groups, extra, x):
            c = [g - g.mean(axis=1, keepdims=True) for g in groups]
            return -0.5 * Gaussian(c).maha2(x - x.mean(axis=1, keepdims=True))
        return centred, 0, ""
    if name == "shift":
        return (lambda groups, extra, x: -0.5 * Gaussian(groups).shift_maha2(x)), 0, ""
    if name == "stretch":
        def stretch(groups, extra, x):
            g = Gaussian(groups)
            best = np.full((len(x), len(groups)), -np.inf)
            for a in np.linspace(0.5, 1.0, 26):
                pred = stretched(g.mus, a)  # (C, p), NaN beyond p
                z2 = ((x[:, None, :] - pred[None]) / g.sigma) ** 2
                best = np.maximum(best, -0.5 * np.nanmean(z2, axis=2) * x.shape[1])
            return best
        return stretch, 0, ""
    raise SystemExit(f"unknown variant {name!r}")


# -- protocol -----------------------------------------------------------------------------
def run_variant(name: str, data: Data, test_sets: dict[str, np.ndarray], strength: int,
                n_folds: int) -> dict[str, tuple[float, float]]:
    """``{test set: (mAP, accuracy)}`` of one variant, 10-fold, folds seeded as the CLI."""
    post = name.endswith("-post")
    fn, n_seeds, mode = score_fn(name.removesuffix("-post"))
    x = data.log_clean()
    y = data.labels
    classes = np.unique(y)
    extra_all = data.log_augmented(n_seeds, mode, strength) if n_seeds else None
    res = {}
    folds = kfold_splits(y, n_folds, np.random.default_rng(data.seed))
    for tname, tx in test_sets.items():
        aps, correct = [], 0
        for train, test in folds:
            groups = [x[train][y[train] == c] for c in classes]
            extra = [np.zeros((0, x.shape[1]))] * len(classes) if extra_all is None else \
                [extra_all[:, train][:, y[train] == c].reshape(-1, x.shape[1]) for c in classes]
            scores = fn(groups, extra, tx[test])
            if post:  # rank by log-posterior (uniform priors) instead of log-density
                scores = scores - logsumexp(scores, axis=1, keepdims=True)
            truth = y[test]
            correct += int(np.sum(classes[scores.argmax(axis=1)] == truth))
            aps += [average_precision(truth == c, scores[:, j])
                    for j, c in enumerate(classes) if np.any(truth == c)]
        res[tname] = (100 * float(np.mean(aps)), 100 * correct / len(y))
    return res


def verify(data: Data, strength: int, methods: list[str], n_folds: int) -> str:
    """The library's protocol on the same spectra: the reference for the ``default`` row."""
    tests = {"clean": data.clean, f"partiality:{strength}":
             data.cut_spectra(data.seed, strength)}
    made = {m: make_method(m, n_eigs=data.n_eigs) for m in methods}
    t0 = time.perf_counter()
    out = compare_test_sets(data.clean, data.labels, made, tests, n_folds=n_folds,
                            seed=data.seed)
    return "\n".join(f"| library {m} | " + " | ".join(
        f"{out[t][m].map:.1f} / {out[t][m].accuracy:.1f}" for t in tests)
        + f" | {time.perf_counter() - t0:.0f} (all library rows) |" for m in methods)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True, help="labels.csv manifest")
    parser.add_argument("--strength", type=int, default=4, help="test partiality strength")
    parser.add_argument("--methods", default=DEFAULT_METHODS,
                        help="comma-separated variants (see the module docstring)")
    parser.add_argument("--diagnostic-strengths", default="1",
                        help="strengths diagnosed besides --strength (comma-separated)")
    parser.add_argument("--verify", default="rmvm-eigenvalues",
                        help="library methods run through compare_test_sets first "
                        "(comma-separated; empty: skip)")
    parser.add_argument("--seed", type=int, default=0, help="folds and test cuts (CLI --seed)")
    parser.add_argument("--folds", type=int, default=10)
    parser.add_argument("--n-eigs", type=int, default=20)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/partial-cache"),
                        help="spectra of the cut copies")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    start = time.perf_counter()
    print(f"# python {' '.join(sys.argv)}\n")
    data = Data(args)
    s = args.strength
    strengths = sorted({int(v) for v in args.diagnostic_strengths.split(",") if v} | {s})
    print("## Diagnostic: clean vs cut copy of the same mesh, log-eigenvalues\n")
    print(diagnostic(data, strengths), flush=True)
    print(f"\n({time.perf_counter() - start:.0f} s so far)\n")
    tests = {"clean": data.log_clean(), f"partiality:{s}": data.log_cut(args.seed, s)}
    print(f"## Variants: mAP / accuracy (%), {args.folds}-fold, seed {args.seed}\n")
    print("| variant | " + " | ".join(tests) + " | seconds |")
    print("|---|" + "---|" * (len(tests) + 1))
    lib = [m.strip() for m in args.verify.split(",") if m.strip()]
    if lib:
        print(verify(data, s, lib, args.folds), flush=True)
    for name in [m.strip() for m in args.methods.split(",") if m.strip()]:
        t0 = time.perf_counter()
        res = run_variant(name, data, tests, s, args.folds)
        print(f"| {name} | " + " | ".join(f"{a:.1f} / {b:.1f}" for a, b in res.values())
              + f" | {time.perf_counter() - t0:.0f} |", flush=True)
    print(f"\nwall time: {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
