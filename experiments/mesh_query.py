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
- ``rank``: one minus the correlation of the ranks of the classes in the two rows.

    python benchmarks/categories.py --spread -o /tmp/spread/labels.csv
    python experiments/mesh_query.py --dataset /tmp/spread/labels.csv --method rmvm
    python experiments/mesh_query.py --dataset /tmp/spread/labels.csv --tie-break profile \\
        --weights 0,0.1,0.5,1 --jobs 2
    python experiments/mesh_query.py --dataset ../shared/data/faust_5k/labels.csv \\
        --method rmvm-eigenvalues --transform partiality:4,holes:4,noise:5,topology:3
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.special import logsumexp
from scipy.stats import rankdata

from rmvm.cache import SpectrumCache
from rmvm.evaluation.retrieval import posterior_distance, retrieval_measures
from rmvm.evaluation.run import CLEAN, run_evaluation
from rmvm.parallel import make_backend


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--method", default="rmvm")
    ap.add_argument("--transform", default="")
    ap.add_argument("--weights", default="0,0.5,1,2")
    ap.add_argument("--tie-break", default="logeig",
                    choices=("logeig", "profile", "clipped", "rank"))
    ap.add_argument("--cache", default=None)
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",")]
    run = run_evaluation(args.dataset, methods=(args.method,),
                         transforms=[t for t in args.transform.split(",") if t],
                         cache=SpectrumCache(args.cache) if args.cache else SpectrumCache(),
                         backend=make_backend(args.jobs))
    clean = run.results[CLEAN][args.method]
    print("| test set | " + " | ".join(f"w = {w:g}: NN / FT / mAP" for w in weights)
          + " |\n|---|" + "---|" * len(weights))
    # run.batches: the clean batch, then one per transformed set, in the results' order.
    for (name, by_method), batch in zip(run.results.items(), run.batches, strict=True):
        tested = run.spectra if name == CLEAN else batch.spectra
        keep = np.array([i for i, t in enumerate(tested) if t is not None])
        queries = [tested[i] for i in keep]
        items = [run.spectra[i] for i in keep]
        q, c = by_method[args.method].oof_scores[0][keep], clean.oof_scores[0][keep]
        post = posterior_distance(q, c)
        spec = (log_eigenvalue_distance(queries, items) if args.tie_break == "logeig"
                else score_distance(args.tie_break, q, c))
        scale = np.median(spec[~np.eye(len(keep), dtype=bool)])
        labels = np.asarray(run.labels)[keep]
        cells = []
        for w in weights:
            r = retrieval_measures(post + w * spec / scale, labels)
            cells.append(f"{r['nn']:.1f} / {r['ft']:.1f} / {r['map']:.1f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
