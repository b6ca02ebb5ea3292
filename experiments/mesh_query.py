"""Mesh-as-query for RMVM: out-of-fold posteriors, with and without a log-eigenvalue term.

RMVM has no descriptor, so mesh-as-query compares out-of-fold class posteriors
(:func:`rmvm.evaluation.retrieval.posterior_distance`). Every mesh of the predicted class is
then at distance about 0, so the nearest neighbour is no better than the classification.
This prints NN / FT / mAP of that distance plus ``w`` times the Euclidean distance of the
log-eigenvalues (over its median, no label used), for each ``--weights`` value, on the
clean and on each ``--transform`` test set (queries transformed, items clean).

    python benchmarks/categories.py --spread -o /tmp/spread/labels.csv
    python experiments/mesh_query.py --dataset /tmp/spread/labels.csv --method rmvm
    python experiments/mesh_query.py --dataset ../shared/data/faust_5k/labels.csv \\
        --method rmvm-eigenvalues --transform partiality:4,holes:4,noise:5,topology:3
"""

from __future__ import annotations

import argparse

import numpy as np

from rmvm.cache import SpectrumCache
from rmvm.evaluation.retrieval import posterior_distance, retrieval_measures
from rmvm.evaluation.run import CLEAN, run_evaluation


def log_eigenvalue_distance(queries: list, items: list) -> np.ndarray:
    """``|| log lambda(query) - log lambda(item) ||`` over the common eigenvalues."""
    p = min(s.n_eigs for s in (*queries, *items))
    a = np.log(np.stack([s.eigenvalues[:p] for s in queries]))
    b = np.log(np.stack([s.eigenvalues[:p] for s in items]))
    return np.sqrt(np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2 * a @ b.T, 0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--method", default="rmvm")
    ap.add_argument("--transform", default="")
    ap.add_argument("--weights", default="0,0.5,1,2")
    ap.add_argument("--cache", default=None)
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",")]
    run = run_evaluation(args.dataset, methods=(args.method,),
                         transforms=[t for t in args.transform.split(",") if t],
                         cache=SpectrumCache(args.cache) if args.cache else SpectrumCache())
    clean = run.results[CLEAN][args.method]
    print("| test set | " + " | ".join(f"w = {w:g}: NN / FT / mAP" for w in weights)
          + " |\n|---|" + "---|" * len(weights))
    # run.batches: the clean batch, then one per transformed set, in the results' order.
    for (name, by_method), batch in zip(run.results.items(), run.batches, strict=True):
        tested = run.spectra if name == CLEAN else batch.spectra
        keep = np.array([i for i, t in enumerate(tested) if t is not None])
        queries = [tested[i] for i in keep]
        items = [run.spectra[i] for i in keep]
        post = posterior_distance(by_method[args.method].oof_scores[0][keep],
                                  clean.oof_scores[0][keep])
        spec = log_eigenvalue_distance(queries, items)
        scale = np.median(spec[~np.eye(len(keep), dtype=bool)])
        labels = np.asarray(run.labels)[keep]
        cells = []
        for w in weights:
            r = retrieval_measures(post + w * spec / scale, labels)
            cells.append(f"{r['nn']:.1f} / {r['ft']:.1f} / {r['map']:.1f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
