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
same meshes it is reported on). ``--preset default --auto`` also reports the weight that
``rmvm.weighting.choose_vector_weight`` (``vector_weight="auto"``) picks on
each split's training meshes: ``experiments/RESULTS.md``, "Categories: the weight of the
eigenvector term".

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
from rmvm.classifier import RMVMClassifier, log_posteriors
from rmvm.damage import damage_profiles
from rmvm.datasets import load_dataset
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import few_shot_split, kfold_splits
from rmvm.stats import clean_mahalanobis2
from rmvm.weighting import choose_vector_weight

#: The row of the weight chosen per split (``--auto``).
AUTO = float("nan")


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
    parser.add_argument("--dump", type=Path, default=None,
                        help="save every split's terms here (.npz: E, V, the test meshes' "
                             "class indices, the squared Mahalanobis distance of each test "
                             "mesh to each class under the clean covariance)")
    parser.add_argument("--transform", default=None,
                        help="with --dump: also score transformed copies of the test meshes "
                             "(comma-separated specs, as rmvm evaluate --transform; seed "
                             "--seed; '' for none) and dump, per split and test set, E, "
                             "the squared distances D2, the Gamma's shape and scale and the "
                             "training distances (keys E_SET, D2_SET, ...; SET 'clean' or "
                             "the spec)")
    parser.add_argument("--auto", action="store_true",
                        help="also the weight rmvm.weighting.choose_vector_weight picks on "
                             "each split's training meshes (row 'auto')")
    parser.add_argument("--preset", choices=("default",), default=None,
                        help="the default classifier with its damage profiles (every option "
                             "above but --dataset, --train-per-class, --folds, --repeats, "
                             "--seed, --weights, --jobs and --cache is then ignored); mAP "
                             "ranks by log-posterior, as rmvm evaluate does")
    args = parser.parse_args()
    if args.transform is not None and args.dump is None:
        parser.error("--transform needs --dump (its terms are only saved, not printed)")

    dataset = load_dataset(args.dataset)
    cache = SpectrumCache(args.cache or Path(tempfile.mkdtemp(prefix="rmvm-weights-")))
    # The weight changes neither term; a number skips the fit's own choice of it.
    if args.preset:
        make = lambda: RMVMClassifier(n_jobs=args.jobs, vector_weight=0.5)  # noqa: E731
        settings = make().spectrum_settings()
        batch = compute_spectra(dataset.paths, settings, cache=cache, n_jobs=args.jobs)
    else:
        make = lambda: RMVMClassifier(  # noqa: E731
            laplacian=args.laplacian, n_eigs=args.n_eigs, eigen_model=args.eigen_model,
            gamma_model=args.gamma_model, n_jobs=args.jobs, vector_weight=0.5)
        batch = compute_spectra(dataset.paths, laplacian=args.laplacian, n_eigs=args.n_eigs,
                                cache=cache, n_jobs=args.jobs)
    ok = batch.ok
    spectra = [batch.spectra[i] for i in ok]
    labels = np.asarray([dataset.labels[i] for i in ok])
    profiles: list = [None] * len(spectra)
    if args.preset:
        profiles = damage_profiles([dataset.paths[i] for i in ok], settings,
                                   make().damage_settings(), cache=cache, n_jobs=args.jobs)
    sets: dict[str, list] = {"clean": spectra}
    if args.transform is not None:
        from rmvm.evaluation.testsets import transformed_test_sets
        from rmvm.transforms import canonical_spec
        specs = [canonical_spec(s) for s in args.transform.split(",") if s]
        for spec, tb in transformed_test_sets(
                [dataset.paths[i] for i in ok], specs, seed=args.seed,
                compute=lambda ps, hook: compute_spectra(
                    ps, make().spectrum_settings(), cache=cache, n_jobs=args.jobs,
                    mesh_hook=hook)):
            sets[spec] = list(tb.spectra)  # None where the copy failed
    weights = [float(w) for w in args.weights.split(",")]
    if args.auto:
        weights.append(AUTO)
    chosen: list[float] = []
    dumped: list[dict] = []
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
            clf = make()
            fit_args = {"damage": [profiles[i] for i in train]} if args.preset else {}
            clf.fit([spectra[i] for i in train], labels[train], **fit_args)
            probe = [spectra[i] for i in test]
            truth = labels[test]
            if args.dump and args.transform is not None:
                dumped.append(_terms(clf, sets, test, truth, r))
                e = dumped[-1]["E_clean"]
                v = np.stack([m.gamma.logpdf(dumped[-1]["D2_clean"][:, j])
                              for j, m in enumerate(clf.models_)], axis=1)
            else:
                e = clf.set_params(terms="eigenvalues").decision_function(probe)
                v = clf.set_params(terms="eigenvectors").decision_function(probe)
            tested += test.size
            if args.dump and args.transform is None:
                lam = np.stack([s.eigenvalues for s in probe])
                dumped.append({"E": e, "V": v, "truth": np.searchsorted(clf.classes_, truth),
                               "test": test, "repeat": r,
                               "M2": np.stack([clean_mahalanobis2(m.eigen, lam)
                                               for m in clf.models_], axis=1)})
            if args.auto:
                members = [[spectra[i] for i in train if labels[i] == c] for c in clf.classes_]
                dist = _distances(clf)
                for power in (1.0, 0.5):
                    choice = choose_vector_weight(clf.models_, members, dist, clf.log_prior_,
                                                  loo_power=power)
                    print(f"  auto (loo_power {power:g}): {choice.weight:g} "
                          f"({choice.n_matched} matchings; "
                          f"{np.array2string(choice.objective, precision=3)})", flush=True)
                choice = choose_vector_weight(clf.models_, members, dist, clf.log_prior_)
                chosen.append(choice.weight)
            for w in weights:
                s = e + (chosen[-1] if w is AUTO else w) * v
                if args.preset:
                    s = log_posteriors(s, clf.log_prior_)
                correct[w] += int(np.sum(clf.classes_[np.argmax(s, axis=1)] == truth))
                for c, label in enumerate(clf.classes_):
                    positive = truth == label
                    if positive.any():
                        aps[w].append(average_precision(positive, s[:, c]))
        for w in weights:
            maps[w].append(100.0 * float(np.mean(aps[w])))
            accs[w].append(100.0 * correct[w] / tested)
        print(f"repeat {r}: " + "  ".join(f"w={_name(w)} {maps[w][-1]:.2f}/{accs[w][-1]:.1f}"
                                         for w in weights), flush=True)
    if args.dump:
        np.savez(args.dump, classes=np.unique(labels), n_splits=len(dumped),
                 **{f"{k}{j}": d[k] for j, d in enumerate(dumped) for k in d})
    print(f"# python {' '.join(sys.argv)}")
    print("| weight of the Gamma term | mAP | accuracy |")
    print("|---|---|---|")
    if chosen:
        print(f"# auto: weights chosen {sorted(chosen)}")
    for w in weights:
        print(f"| {_name(w)} | {np.mean(maps[w]):.2f} ± {np.std(maps[w]):.2f} | "
              f"{np.mean(accs[w]):.2f} ± {np.std(accs[w]):.2f} |")


def _terms(clf: RMVMClassifier, sets: dict, test: np.ndarray, truth: np.ndarray,
           repeat: int) -> dict:
    """E, D2 of the test meshes of every set; the Gamma and training distances of the fit."""
    out: dict = {"truth": np.searchsorted(clf.classes_, truth), "test": test,
                 "repeat": repeat,
                 "gamma": np.array([[m.gamma.shape, m.gamma.scale] for m in clf.models_]),
                 "train_d2": np.concatenate([m.train_distances for m in clf.models_]),
                 "train_class": np.concatenate([np.full(len(m.train_distances), j)
                                                for j, m in enumerate(clf.models_)])}
    distances = _distances(clf)
    clf.set_params(terms="eigenvalues")  # the eigenvalue term alone; "both" again below
    for name, spectra in sets.items():
        probe = [spectra[i] for i in test]
        keep = np.array([p is not None for p in probe])
        e = np.full((len(probe), len(clf.models_)), np.nan)
        d2 = np.full_like(e, np.nan)
        good = [p for p in probe if p is not None]
        if good:
            e[keep] = clf.decision_function(good)
            d2[keep] = distances([(p, range(len(clf.models_))) for p in good])
        out[f"E_{name}"], out[f"D2_{name}"] = e, d2
    clf.set_params(terms="both")
    return out


def _distances(clf: RMVMClassifier):
    """The distance function of choose_vector_weight, serial."""
    matcher = clf.matcher()
    memo: dict[tuple[int, int], float] = {}

    def one(sp, j):
        key = (id(sp), j)
        if key not in memo:
            memo[key] = clf.models_[j].distance(sp, matcher)
        return memo[key]

    def run(pairs):
        return [[one(sp, j) for j in js] for sp, js in pairs]
    return run


def _name(w: float) -> str:
    return "auto" if w is AUTO else f"{w:g}"


if __name__ == "__main__":
    main()
