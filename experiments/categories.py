"""Class statistics for categories: pooled, per-class and RDA covariances of the eigenvalues.

Eigenvalues only (the eigenvalue term decides most rankings and a variant takes seconds once
the spectra are cached), 10 folds seeded as ``rmvm evaluate``, ranking by posterior
(uniform priors). Prints model-as-query mAP / accuracy per variant and collection, and the
pooling weight the RDA variant chose in each fold.

=================  ======================================================================
``pooled``         class means, one pooled shrunk covariance (``fit_pooled_lognormal``)
``lognormal``      the paper's per-class independent log-normals (``fit_lognormal``)
``rda``            :func:`rmvm.pooling.fit_rda_lognormal`, pooling weight by leave-one-out
``rda:A``          the same at pooling weight ``A``
``damage``         the default's damage mixture on the pooled fits
``rda-damage``     the damage mixture on the RDA fits
=================  ======================================================================

    python benchmarks/categories.py -o /tmp/categories/labels.csv
    python experiments/categories.py --datasets /tmp/categories/labels.csv,\\
        ../shared/data/faust_5k/labels.csv,../shared/data/tosca_5k/labels.csv
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.special import logsumexp

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.damage import DamageSettings, damage_profiles
from rmvm.datasets import load_dataset
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import few_shot_split, kfold_splits
from rmvm.pooling import fit_rda_lognormal
from rmvm.spectrum import SpectrumSettings
from rmvm.stats import damage_mixture, fit_lognormal, fit_pooled_lognormal


def fits_of(variant: str, groups: list[np.ndarray], d: np.ndarray) -> list:
    kind, _, arg = variant.partition(":")
    if kind == "pooled":
        return list(fit_pooled_lognormal(groups))
    if kind == "lognormal":
        return [fit_lognormal(g) for g in groups]
    if kind == "rda":
        return list(fit_rda_lognormal(groups, pooling=float(arg) if arg else None))
    if kind == "damage":
        return list(damage_mixture(fit_pooled_lognormal(groups), d))
    if kind == "rda-damage":
        return list(damage_mixture(fit_rda_lognormal(groups), d))
    raise SystemExit(f"unknown variant {variant!r}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", required=True)
    ap.add_argument("--variants", default="pooled,lognormal,rda,damage,rda-damage")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--train-per-class", type=int, default=0,
                    help="few-shot protocol (10 seeded repeats) instead of 10 folds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=None)
    args = ap.parse_args()
    settings = SpectrumSettings()
    cache = SpectrumCache(args.cache) if args.cache else SpectrumCache()
    variants = args.variants.split(",")
    print("| collection | " + " | ".join(variants) + " |\n|---|" + "---|" * len(variants))
    for manifest in args.datasets.split(","):
        ds = load_dataset(manifest)
        paths, y = list(ds.paths), np.asarray(ds.labels)
        t0 = time.perf_counter()
        batch = compute_spectra(paths, settings, cache=cache, n_jobs=args.workers)
        lam = np.stack([s.eigenvalues for s in batch.spectra])
        prof = np.full((len(paths), 8, settings.n_eigs), np.nan)
        if any("damage" in v for v in variants):
            profiles = damage_profiles(paths, settings, DamageSettings(), cache=cache,
                                       n_jobs=args.workers)
            prof = np.stack([np.full((8, settings.n_eigs), np.nan) if p is None else p
                             for p in profiles])
        classes = np.unique(y)
        rng = np.random.default_rng(args.seed)
        splits = [few_shot_split(y, args.train_per_class, rng) for _ in range(10)] \
            if args.train_per_class else kfold_splits(y, 10, rng)
        row, chosen = [], []
        for variant in variants:
            aps, correct, total = [], 0, 0
            for train, test in splits:
                groups = [lam[train][y[train] == c] for c in classes]
                d = prof[train].reshape(-1, settings.n_eigs)
                d = d[np.isfinite(d).all(axis=1)]
                fits = fits_of(variant, groups, d)
                if variant == "rda":
                    chosen.append(fits[0].pooling)
                s = np.stack([f.logpdf(lam[test]) for f in fits], axis=1)
                s = s - logsumexp(s, axis=1, keepdims=True)
                truth = y[test]
                correct += int(np.sum(classes[s.argmax(axis=1)] == truth))
                total += len(test)
                aps += [average_precision(truth == c, s[:, j])
                        for j, c in enumerate(classes) if np.any(truth == c)]
            row.append(f"{100 * np.mean(aps):.1f} / {100 * correct / total:.0f}")
        name = manifest.rstrip("/").split("/")[-2]
        print(f"| {name} | " + " | ".join(row) + " |", flush=True)
        if chosen:
            print(f"<!-- {name}: rda pooling per fold {chosen}, "
                  f"{time.perf_counter() - t0:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
