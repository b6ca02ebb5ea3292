"""How much should the eigenvector (Gamma) term weigh against the eigenvalue term?

For each split of the evaluation protocol (same seeds and splits as ``rmvm evaluate``), one
RMVM classifier is fitted and both score terms are computed separately for the test meshes:
``E[i, c] = log p(lambda_i | c)`` and ``V[i, c] = log Gamma(d2_ic | c)``. The score for a
weight ``w`` is ``E + w V`` (``w = 1``: the paper's plain sum; ``w = 0``: eigenvalues only),
so every weight is evaluated on the same fits and matchings. Printed: mAP (class model as
query, as the protocol computes it) and accuracy per weight, mean ± std over repeats.

    python experiments/weights.py --dataset ../shared/data/faust_5k/labels.csv \\
        --train-per-class 3 --repeats 10 --eigen-model pooled

Use it to choose a default; it is not a test set result (the weight is chosen on the
same meshes it is reported on).

Decision it supports: the default preset's ``vector_weight = 0.5`` with the pooled Gamma
(``gamma_model="pooled"``, :data:`rmvm.presets.PRESETS`): weights 0.25-0.5 scored best with
3 training meshes per class, and a per-class Gamma at weight 1 cost up to 9 mAP. Figures:
``experiments/RESULTS.md``, section "Weight of the eigenvector (Gamma) term" (and the
"weights.py, w = 0" cell of "Issue 5 targets (default preset)"). Rerun, from the repository
root, with the command above (``--gamma-model pooled`` and ``class``; ``--repeats 2``
without ``--train-per-class`` for the 10-fold column).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier
from rmvm.datasets import load_dataset
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import few_shot_split, kfold_splits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--train-per-class", type=int, default=None)
    parser.add_argument("--folds", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--weights", default="0,0.1,0.25,0.5,1,2")
    parser.add_argument("--eigen-model", default="lognormal")
    parser.add_argument("--gamma-model", default="class")
    parser.add_argument("--laplacian", default="cotangent")
    parser.add_argument("--n-eigs", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--cache", type=Path, default=None)
    args = parser.parse_args()

    dataset = load_dataset(args.dataset)
    cache = SpectrumCache(args.cache or Path(tempfile.mkdtemp(prefix="rmvm-weights-")))
    batch = compute_spectra(dataset.paths, laplacian=args.laplacian, n_eigs=args.n_eigs,
                            cache=cache, n_jobs=args.jobs)
    ok = batch.ok
    spectra = [batch.spectra[i] for i in ok]
    labels = np.asarray([dataset.labels[i] for i in ok])
    weights = [float(w) for w in args.weights.split(",")]
    maps: dict[float, list[float]] = {w: [] for w in weights}
    accs: dict[float, list[float]] = {w: [] for w in weights}
    for r in range(args.repeats):
        rng = np.random.default_rng(args.seed + r)
        splits = (kfold_splits(labels, args.folds, rng) if args.train_per_class is None
                  else [few_shot_split(labels, args.train_per_class, rng)])
        aps = {w: [] for w in weights}
        correct = {w: 0 for w in weights}
        tested = 0
        for train, test in splits:
            if test.size == 0:
                continue
            clf = RMVMClassifier(laplacian=args.laplacian, n_eigs=args.n_eigs,
                                 eigen_model=args.eigen_model, gamma_model=args.gamma_model,
                                 n_jobs=args.jobs)
            clf.fit([spectra[i] for i in train], labels[train])
            probe = [spectra[i] for i in test]
            e = clf.set_params(terms="eigenvalues").decision_function(probe)
            v = clf.set_params(terms="eigenvectors").decision_function(probe)
            truth = labels[test]
            tested += test.size
            for w in weights:
                s = e + w * v
                correct[w] += int(np.sum(clf.classes_[np.argmax(s, axis=1)] == truth))
                for c, label in enumerate(clf.classes_):
                    positive = truth == label
                    if positive.any():
                        aps[w].append(average_precision(positive, s[:, c]))
        for w in weights:
            maps[w].append(100.0 * float(np.mean(aps[w])))
            accs[w].append(100.0 * correct[w] / tested)
        print(f"repeat {r}: " + "  ".join(f"w={w:g} {maps[w][-1]:.2f}/{accs[w][-1]:.1f}"
                                         for w in weights), flush=True)
    print(f"# python {' '.join(sys.argv)}")
    print("| weight of the Gamma term | mAP | accuracy |")
    print("|---|---|---|")
    for w in weights:
        print(f"| {w:g} | {np.mean(maps[w]):.2f} ± {np.std(maps[w]):.2f} | "
              f"{np.mean(accs[w]):.2f} ± {np.std(accs[w]):.2f} |")


if __name__ == "__main__":
    main()
