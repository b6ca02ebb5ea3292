"""Mesh-as-query for RMVM: out-of-fold posteriors, with and without a log-eigenvalue term.

RMVM has no descriptor, so mesh-as-query compares out-of-fold class posteriors
(:func:`rmvm.evaluation.retrieval.posterior_distance`). Every mesh of the predicted class is
then at distance about 0, so the nearest neighbour is no better than the classification.
This prints NN / FT / mAP of that distance plus ``w`` times a tie-break distance (over its
median, no label used), for each ``--weights`` value, on the clean and on each
``--transform`` test set (queries transformed, items clean). ``--tie-break`` chooses it:

- ``logeig``: the Euclidean distance of the log-eigenvalues;
- ``profile``: of the out-of-fold class scores, each row less its mean (two meshes that
  every class model scores alike are near);
- ``clipped``: of the out-of-fold log-posteriors, floored at -30;
- ``rank``: one minus the correlation of the ranks of the classes in the two rows;
- ``mahalanobis``: the squared Mahalanobis distance of the log-eigenvalues under the
  clean covariance of the eigenvalue model of the query's fold (fitted without the query,
  as its posteriors are; the mean of the classes' covariances);
- ``damage``: ``-log p(log lambda_query | item)`` under that fold's damage-aware model
  centred on the item's ``log lambda`` (its clean kernel and the same kernel moved by every
  damage displacement, ``h`` times wider: :class:`rmvm.stats.DamageMixtureFit` with the
  item as the class mean), less the same at the query itself, so that a damaged query is
  near the clean items it is a damaged copy of.

    python benchmarks/categories.py --spread -o /tmp/spread/labels.csv
    python experiments/mesh_query.py --dataset /tmp/spread/labels.csv --method rmvm
    python experiments/mesh_query.py --dataset /tmp/spread/labels.csv --tie-break profile \\
        --weights 0,0.1,0.5,1 --jobs 2
    python experiments/mesh_query.py --dataset ../shared/data/faust_5k/labels.csv \\
        --method rmvm-eigenvalues --transform partiality:4,holes:4,noise:5,topology:3
    python experiments/mesh_query.py --dataset /tmp/spread/labels.csv --tie-break damage \\
        --weights 0,0.1,0.5,1,2 --jobs 2 --cache DIR
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.special import logsumexp
from scipy.stats import rankdata

from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier
from rmvm.damage import damage_profiles
from rmvm.evaluation.methods import RMVMMethod
from rmvm.evaluation.protocol import kfold_splits
from rmvm.evaluation.retrieval import posterior_distance, retrieval_measures
from rmvm.evaluation.run import CLEAN, run_evaluation
from rmvm.parallel import make_backend
from rmvm.spectrum import SpectrumSettings
from rmvm.stats import (
    DamageMixtureFit,
    PooledLogNormalFit,
    clean_mahalanobis2,
    damage_mixture,
)


def euclidean(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances between the rows of ``a`` and of ``b``."""
    return np.sqrt(np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2 * a @ b.T, 0))


def log_eigenvalue_distance(queries: list, items: list) -> np.ndarray:
    """``|| log lambda(query) - log lambda(item) ||`` over the common eigenvalues."""
    p = min(s.n_eigs for s in (*queries, *items))
    return euclidean(np.log(np.stack([s.eigenvalues[:p] for s in queries])),
                     np.log(np.stack([s.eigenvalues[:p] for s in items])))


def score_distance(kind: str, q: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The ``profile``, ``clipped`` or ``rank`` tie-break between out-of-fold score rows."""
    if kind == "profile":
        return euclidean(q - q.mean(1, keepdims=True), c - c.mean(1, keepdims=True))
    if kind == "clipped":
        return euclidean(np.maximum(q - logsumexp(q, axis=1, keepdims=True), -30.0),
                         np.maximum(c - logsumexp(c, axis=1, keepdims=True), -30.0))
    rq, rc = (rankdata(x, axis=1) for x in (q, c))
    rq, rc = (r - r.mean(1, keepdims=True) for r in (rq, rc))
    rq, rc = (r / np.linalg.norm(r, axis=1, keepdims=True) for r in (rq, rc))
    return 1.0 - rq @ rc.T


def fold_models(run, cache: SpectrumCache, params: dict) -> tuple[np.ndarray, list]:
    """Each mesh's fold (repeat 0) and each fold's eigenvalue models, refitted as the
    evaluation fitted them (same splits, the same damage profiles)."""
    clf = RMVMClassifier(**params)
    profiles = damage_profiles(run.paths, SpectrumSettings(), clf.damage_settings(),
                               cache=cache)
    damage = {str(s.source): d for s, d in zip(run.spectra, profiles, strict=True)
              if d is not None}
    labels = np.asarray(run.labels)
    fold_of = np.full(len(labels), -1)
    models = []
    splits = kfold_splits(list(labels), run.folds, np.random.default_rng(run.seed))
    for f, (train, test) in enumerate(splits):
        fold_of[test] = f
        method = RMVMMethod(**{**params, "terms": "eigenvalues"}, damage=damage)
        method.fit([run.spectra[i] for i in train], labels[train])
        models.append([m.eigen for m in method.classifier_.models_])
    return fold_of, models


def model_distance(kind: str, queries: list, items: list, fold_of: np.ndarray,
                   models: list) -> np.ndarray:
    """The ``mahalanobis`` or ``damage`` tie-break (module docstring), query i under the
    models of its fold ``fold_of[i]``: the library's own models (:mod:`rmvm.stats`) with
    the item's ``log lambda`` as the mean and the mean of the fold's class covariances."""
    p = min(s.n_eigs for s in (*queries, *items))
    lam_q = np.stack([s.eigenvalues[:p] for s in queries])
    lam_i = np.stack([s.eigenvalues[:p] for s in items])
    out = np.empty((len(queries), len(items)))
    for f, fits in enumerate(models):
        rows = np.flatnonzero(fold_of == f)
        if not rows.size:
            continue
        cov = np.mean([fit.cov[:p, :p] for fit in fits], axis=0)
        if kind == "mahalanobis":
            for j, lam in enumerate(lam_i):
                centred = PooledLogNormalFit(np.log(lam), cov, 0.0)
                out[rows, j] = clean_mahalanobis2(centred, lam_q[rows])
            continue
        # less the density at the query itself, so that the nearest item is at about 0
        at_self = np.array([float(centred_on(lam_q[i], cov, fits[0]).logpdf(lam_q[i]))
                            for i in rows])
        for j, lam in enumerate(lam_i):
            out[rows, j] = at_self - centred_on(lam, cov, fits[0]).logpdf(lam_q[rows])
    return out


def centred_on(eigenvalues: np.ndarray, cov: np.ndarray, fit: DamageMixtureFit
               ) -> DamageMixtureFit:
    """``fit``'s damage mixture (displacements, bandwidth, weight) with ``log eigenvalues``
    as its mean and ``cov`` as its clean covariance."""
    p = len(eigenvalues)
    clean = PooledLogNormalFit(np.log(eigenvalues), cov, 0.0)
    return damage_mixture([clean], fit.displacements[:, :p], bandwidth=fit.bandwidth,
                          weight=fit.weight)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--method", default="rmvm")
    ap.add_argument("--transform", default="")
    ap.add_argument("--weights", default="0,0.5,1,2")
    ap.add_argument("--tie-break", default="logeig",
                    help="one or more (comma-separated) of logeig, profile, clipped, rank, "
                         "mahalanobis, damage; one table each, from the same evaluation")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",")]
    kinds = args.tie_break.split(",")
    known = ("logeig", "profile", "clipped", "rank", "mahalanobis", "damage")
    if not set(kinds) <= set(known):
        ap.error(f"--tie-break: unknown {sorted(set(kinds) - set(known))}; known: {known}")
    if {"mahalanobis", "damage"} & set(kinds) and not args.cache:
        ap.error("--tie-break mahalanobis or damage needs --cache (the damage profiles)")
    run = run_evaluation(args.dataset, methods=(args.method,),
                         transforms=[t for t in args.transform.split(",") if t],
                         cache=SpectrumCache(args.cache) if args.cache else SpectrumCache(),
                         backend=make_backend(args.jobs))
    fold_of, models = None, None
    if {"mahalanobis", "damage"} & set(kinds):
        fold_of, models = fold_models(run, SpectrumCache(args.cache), {})
    for kind in kinds:
        print(f"\ntie-break {kind}\n")
        table(kind, run, args.method, weights, fold_of, models)


def table(kind: str, run, method: str, weights: list[float], fold_of: np.ndarray | None,
          models: list | None) -> None:
    """Print NN / FT / mAP of the posterior distance plus each weight of one tie-break."""
    clean = run.results[CLEAN][method]
    print("| test set | " + " | ".join(f"w = {w:g}: NN / FT / mAP" for w in weights)
          + " |\n|---|" + "---|" * len(weights))
    # run.batches: the clean batch, then one per transformed set, in the results' order.
    for (name, by_method), batch in zip(run.results.items(), run.batches, strict=True):
        tested = run.spectra if name == CLEAN else batch.spectra
        keep = np.array([i for i, t in enumerate(tested) if t is not None])
        queries = [tested[i] for i in keep]
        items = [run.spectra[i] for i in keep]
        q, c = by_method[method].oof_scores[0][keep], clean.oof_scores[0][keep]
        post = posterior_distance(q, c)
        if kind == "logeig":
            spec = log_eigenvalue_distance(queries, items)
        elif kind in ("mahalanobis", "damage"):
            assert fold_of is not None and models is not None
            spec = model_distance(kind, queries, items, fold_of[keep], models)
        else:
            spec = score_distance(kind, q, c)
        scale = np.median(spec[~np.eye(len(keep), dtype=bool)])
        labels = np.asarray(run.labels)[keep]
        cells = []
        for w in weights:
            r = retrieval_measures(post + w * spec / scale, labels)
            cells.append(f"{r['nn']:.1f} / {r['ft']:.1f} / {r['map']:.1f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
