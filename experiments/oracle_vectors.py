"""Eigenvectors-only RMVM with oracle correspondences: is the matching or the signal weak?

On ``faust_5k`` every mesh is remeshed on its own, so the eigenvector term needs the
correspondence-free matching (``sampled``), and the eigenvectors-only ablation scores far
below the eigenvalues. This benchmark separates the two causes by giving the eigenvector
model the ground-truth correspondence (``vtx_5k/corres/<name>.vts``: row ``i`` of every
file is the same point of the FAUST template, across subjects too). Each mesh's *oracle
spectrum* keeps only its eigenvectors at those rows (5000 x p), with weights = its vertex
masses there, renormalised to sum 1, re-orthonormalised in that weighting
(:func:`rmvm.matching.orthonormalize`) and one shared ``faces_digest``, so
:class:`rmvm.classifier.RMVMClassifier` learns centroids and scores by identity alignment
(rotation-only Procrustes, ``rmvm.model._centroid_in_correspondence`` and
:func:`rmvm.matching.align_identity`) instead of matching. Nothing else changes: same
eigenvalues, same classifier defaults, same folds.

Configurations (model-as-query mAP and accuracy, as ``rmvm evaluate`` reports them), for
the paper's 10-fold protocol (seed 0, ``--kfold-repeats`` repeats) and the few-shot
protocol (``--train-per-class`` meshes per class, ``--repeats`` seeded repeats):

- eigenvectors only, default sampled (correspondence-free) matching;
- eigenvectors only, oracle correspondence, with the weights above ("mass weights");
- the same with equal weights ``1/5000`` for every row of every mesh ("uniform
  weights"). With mass weights the rows' weights differ between meshes (independent
  remeshings), and the library measures a test mesh with the normaliser
  ``sum sqrt(w_* w_0)`` of :func:`rmvm.matching.matched_distance` (below 1 then) but the
  training distances of ``_centroid_in_correspondence`` without it, so test distances
  came out smaller than training ones; with uniform weights the two agree (fixed in the
  library since this benchmark found it: :func:`rmvm.matching.align_identity` now uses no
  normaliser, so both weightings measure the same distance; the mass-weight figures in
  ``experiments/RESULTS.md`` predate the fix and are not quoted there);
- eigenvectors only scored by ``-d^2`` (nearest centroid) instead of the Gamma
  log-density, which is not monotone in ``d^2`` (``--nearest``: for the oracle
  collections by default);
- eigenvalues only (reference; the eigenvalues of the oracle spectra are the same);
- full model with oracle correspondence (and, with ``--full-sampled``, the default one).

Diagnostic: the squared distance ``d^2`` of every pair of meshes after oracle alignment
(and after sampled matching on a seeded balanced subset of pairs), its median for
same-subject and different-subject pairs, and the AUC of ``-d^2`` separating the two; on
FAUST also split by pose (file ``tr_reg_XXX``: subject ``XXX // 10``, pose ``XXX % 10``;
the ten poses are the same for every subject), which shows whether eigenvectors follow
the subject or the pose.

Spectra come from the cached pipeline (:func:`rmvm.batch.compute_spectra`, default
settings and cache); ``p = 50`` needs spectra of 50 eigenpairs, computed once and cached.
One process, one BLAS thread. Command (from the repository root)::

    .venv/bin/python experiments/oracle_vectors.py --dataset ../shared/data/faust_5k \\
        --p 20 50 --repeats 10

Decision it supports: keeping the correspondence-free matching (``sampled``/``refined``)
for the eigenvector term, and not chasing the eigenvectors-only ablation further: with
ground-truth correspondence it scores no better at ``p = 20`` (the first eigenvectors carry
little identity), so the matching is not what limits it. It also found the
correspondence-mode distance bug fixed in :func:`rmvm.matching.align_identity`. Figures:
``experiments/RESULTS.md``, section "Eigenvectors with oracle correspondence" (and the
eigenvectors-only rows of "Issue 5 targets (default preset)").
"""

from __future__ import annotations

import argparse
import itertools
import re
import time
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score
from threadpoolctl import threadpool_limits

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache, default_cache_dir
from rmvm.classifier import RMVMClassifier
from rmvm.datasets import load_dataset
from rmvm.evaluation.correspondence import load_ground_truth
from rmvm.evaluation.methods import RMVMMethod
from rmvm.evaluation.protocol import EvaluationResult, compare, kfold_splits
from rmvm.matching import align_identity, make_matcher, orthonormalize
from rmvm.mesh_io import load_mesh
from rmvm.model import embedding_of
from rmvm.spectrum import Spectrum, first_eigenpairs

#: ``faces_digest`` shared by all oracle spectra: it puts the classifier in correspondence mode.
ORACLE_DIGEST = "oracle-correspondence-vts"
#: Weightings of the oracle rows (see the module docstring).
WEIGHTINGS = ("mass", "uniform")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default="../shared/data/faust_5k",
                    help="labels.csv or its folder; meshes need corres/<stem>.vts beside them")
    ap.add_argument("--p", type=int, nargs="+", default=[20], help="eigenpairs (one or more)")
    ap.add_argument("--repeats", type=int, default=10, help="few-shot repeats (seeded)")
    ap.add_argument("--train-per-class", type=int, default=3, help="few-shot training size")
    ap.add_argument("--kfold-repeats", type=int, default=1,
                    help="10-fold repeats (1: as the `rmvm evaluate` default)")
    ap.add_argument("--folds", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pairs", type=int, default=150,
                    help="same-subject and as many different-subject pairs (seeded) for the "
                    "sampled-matching d2 diagnostic (0: skip it)")
    ap.add_argument("--full-sampled", action="store_true",
                    help="also run the full model with the default sampled matching")
    ap.add_argument("--nearest", choices=("none", "oracle", "all"), default="oracle",
                    help="eigenvectors-only scored by -d2 (nearest centroid) too: for the "
                    "oracle collections (default), for all (adds sampled matchings), or none")
    ap.add_argument("--no-few-shot", action="store_true", help="skip the few-shot protocol")
    ap.add_argument("--cache", default=None, help=f"spectrum cache (default {default_cache_dir()})")
    return ap.parse_args(argv)


# -- oracle spectra ---------------------------------------------------------------------------
def ground_truth_rows(paths: list[Path], spectra: list[Spectrum]) -> np.ndarray:
    """Vertex of each mesh at each ground-truth row, shape (n_meshes, n_rows); only rows
    present (not removed by mesh repairs) in every mesh are kept."""
    rows = []
    for path, spec in zip(paths, spectra, strict=True):
        mesh = load_mesh(path, min_vertices=spec.n_eigs + 2)
        if mesh.n_vertices != spec.n_vertices:
            raise RuntimeError(f"{path}: mesh has {mesh.n_vertices} vertices, spectrum "
                               f"{spec.n_vertices}")
        rows.append(load_ground_truth(path, mesh).rows)
    rows = np.stack(rows)
    keep = np.all(rows >= 0, axis=0)
    return rows[:, keep]


def oracle_spectrum(spec: Spectrum, rows: np.ndarray, weighting: str = "mass") -> Spectrum:
    """The spectrum restricted to ground-truth ``rows`` (see the module docstring).

    ``weighting``: ``"mass"`` (the mesh's vertex masses at the rows, renormalised) or
    ``"uniform"`` (``1 / len(rows)``). ``sample`` is the mesh's farthest-point order
    restricted to the kept vertices (used only by the sampled view, which correspondence
    mode computes but does not use).
    """
    if weighting == "mass":
        weights = spec.mass[rows] / spec.mass[rows].sum()
    elif weighting == "uniform":
        weights = np.full(rows.size, 1.0 / rows.size)
    else:
        raise ValueError(f"unknown weighting {weighting!r}")
    values = orthonormalize(spec.eigenvectors[rows], weights)
    position = np.full(spec.n_vertices, -1, dtype=np.int64)
    position[rows] = np.arange(rows.size)
    sample = position[spec.order]
    return Spectrum(spec.eigenvalues.copy(), np.ascontiguousarray(values), weights,
                    sample[sample >= 0], dict(spec.settings), ORACLE_DIGEST, spec.source,
                    dict(spec.info))


class NearestCentroid(RMVMMethod):
    """Eigenvectors-only RMVM scored by ``-d^2`` to each class centroid (no Gamma)."""

    def __init__(self, **params: object) -> None:
        super().__init__(**{**params, "terms": "eigenvectors"})
        self.name = "rmvm-eigenvectors-nearest"

    def decision_function(self, spectra: list[Spectrum]) -> np.ndarray:
        clf = self.classifier_
        matcher = clf.matcher()
        out = np.empty((len(spectra), len(clf.models_)))
        for i, spec in enumerate(spectra):
            spec = first_eigenpairs(spec, clf.n_eigs, f"item {i}")
            view = matcher.view(embedding_of(spec))
            for j, model in enumerate(clf.models_):
                out[i, j] = -model.distance(spec, matcher, view,
                                            correspondence=clf.correspondence)
        return out


# -- diagnostic ---------------------------------------------------------------------------------
def faust_poses(paths: list[Path]) -> np.ndarray | None:
    """Pose index of ``tr_reg_XXX`` files (``XXX % 10``), or None for other names."""
    found = [re.fullmatch(r"tr_reg_(\d+)", p.stem) for p in paths]
    if not all(found):
        return None
    return np.array([int(m.group(1)) % 10 for m in found])


def pair_summary(d2: np.ndarray, same: np.ndarray, same_pose: np.ndarray | None) -> dict:
    out = {"n": int(d2.size), "same": float(np.median(d2[same])),
           "diff": float(np.median(d2[~same])),
           "auc": float(roc_auc_score(same, -d2))}
    if same_pose is not None:
        groups = {"same subject, other pose": same & ~same_pose,
                  "other subject, same pose": ~same & same_pose,
                  "other subject, other pose": ~same & ~same_pose}
        out["groups"] = {k: (float(np.median(d2[m])), int(m.sum()))
                         for k, m in groups.items() if m.any()}
        if (~same & same_pose).any() and (same & ~same_pose).any():
            # Does a same-subject pair (other pose) look closer than a same-pose pair
            # (other subject)? 1: subject dominates; 0: pose dominates.
            m = (same & ~same_pose) | (~same & same_pose)
            out["subject_vs_pose_auc"] = float(roc_auc_score(same[m], -d2[m]))
    return out


def diagnostics(spectra: list[Spectrum], oracles: dict[str, list[Spectrum]],
                labels: np.ndarray, poses: np.ndarray | None, n_pairs: int, seed: int) -> dict:
    pairs = np.array(list(itertools.combinations(range(len(labels)), 2)))
    same = labels[pairs[:, 0]] == labels[pairs[:, 1]]
    same_pose = None if poses is None else poses[pairs[:, 0]] == poses[pairs[:, 1]]
    out, d2s_oracle = {}, {}
    for weighting, oracle in oracles.items():
        emb = [embedding_of(s) for s in oracle]
        d2 = np.array([align_identity(emb[i], emb[j]).d2 for i, j in pairs])
        d2s_oracle[weighting] = d2
        out[f"oracle ({weighting} weights), all pairs"] = pair_summary(d2, same, same_pose)
    if n_pairs > 0:
        rng = np.random.default_rng(seed)
        k = min(n_pairs, int(same.sum()), int((~same).sum()))
        subset = np.sort(np.concatenate([rng.choice(np.flatnonzero(same), k, replace=False),
                                         rng.choice(np.flatnonzero(~same), k, replace=False)]))
        matcher = make_matcher("sampled", n_samples=300, max_iter=5)  # classifier defaults
        views = [matcher.view(embedding_of(s)) for s in spectra]
        t0 = time.perf_counter()
        d2s = np.array([matcher.match(views[i], views[j]).d2 for i, j in pairs[subset]])
        sp = None if same_pose is None else same_pose[subset]
        for weighting, d2 in d2s_oracle.items():
            out[f"oracle ({weighting} weights), same {2 * k} pairs"] = pair_summary(
                d2[subset], same[subset], sp)
        out[f"sampled matching, {2 * k} pairs"] = pair_summary(d2s, same[subset], sp)
        out["_sampled_seconds"] = time.perf_counter() - t0
    return out


def distance_bias(oracle: list[Spectrum], labels: np.ndarray, p: int, seed: int) -> dict:
    """Training distances against test distances to the own class, over the folds of the
    first 10-fold repeat, and the normaliser ``sum sqrt(w_* w_0)`` of the test meshes."""
    train_x, test_d2, norms = [], [], []
    for train, test in kfold_splits(labels, 10, np.random.default_rng(seed)):
        clf = RMVMClassifier(n_eigs=p, terms="eigenvectors").fit(
            [oracle[i] for i in train], labels[train])
        train_x.append(np.concatenate([m.train_distances for m in clf.models_]))
        for i in test:
            model = clf.models_[int(np.flatnonzero(clf.classes_ == labels[i])[0])]
            test_d2.append(model.distance(oracle[i], clf.matcher()))
            norms.append(float(np.sqrt(oracle[i].mass * model.centroid.mass).sum()))
    return {"train": float(np.median(np.concatenate(train_x))),
            "test": float(np.median(test_d2)), "norm": float(np.median(norms))}


# -- protocol -------------------------------------------------------------------------------------
def run_protocols(args: argparse.Namespace, spectra: list[Spectrum],
                  oracles: dict[str, list[Spectrum]], labels: np.ndarray, p: int
                  ) -> list[tuple[str, str, EvaluationResult, float]]:
    """Every configuration under both protocols: (protocol, configuration, result, seconds)."""
    params = RMVMClassifier(n_eigs=p).get_params()  # the defaults, as `rmvm evaluate`

    def method(terms: str) -> RMVMMethod:
        return RMVMMethod(**{**params, "terms": terms})

    regular = {"eigenvectors, sampled matching": method("eigenvectors")}
    if args.nearest == "all":
        regular["eigenvectors, sampled matching, -d2"] = NearestCentroid(**params)
    regular["eigenvalues only"] = method("eigenvalues")
    if args.full_sampled:
        regular["full model, sampled matching"] = method("both")
    collections = [(spectra, regular)]
    for weighting, oracle in oracles.items():
        tag = f"oracle ({weighting} weights)"
        methods = {f"eigenvectors, {tag}": method("eigenvectors")}
        if args.nearest != "none":
            methods[f"eigenvectors, {tag}, -d2"] = NearestCentroid(**params)
        methods[f"full model, {tag}"] = method("both")
        collections.append((oracle, methods))
    protocols = [(f"{args.folds}-fold x {args.kfold_repeats}",
                  {"n_folds": args.folds, "n_repeats": args.kfold_repeats})]
    if not args.no_few_shot:
        protocols.append((f"{args.train_per_class} per class x {args.repeats}",
                          {"train_per_class": args.train_per_class, "n_repeats": args.repeats}))
    rows = []
    for name, kw in protocols:
        for collection, methods in collections:
            for label, m in methods.items():  # one call per method: its own wall time
                t0 = time.perf_counter()
                res = compare(collection, labels, {label: m}, seed=args.seed, **kw)[label]
                rows.append((name, label, res, time.perf_counter() - t0))
                print(f"  [p={p}] {name}: {label}: {res.map:.1f} / {res.accuracy:.1f} "
                      f"({rows[-1][3]:.0f} s)", flush=True)
    return rows


def check_oracle_mode(oracle: list[Spectrum], labels: np.ndarray, p: int) -> None:
    """The classifier must learn in correspondence (identity alignment) on oracle spectra."""
    clf = RMVMClassifier(n_eigs=p, terms="eigenvectors").fit(oracle, labels)
    if any(m.faces_digest != ORACLE_DIGEST for m in clf.models_):
        raise RuntimeError("oracle spectra did not trigger correspondence mode")
    self_d2 = clf.models_[0].distance(oracle[0], clf.matcher())
    if not np.isfinite(self_d2):
        raise RuntimeError("bad oracle distance")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    start = time.perf_counter()
    dataset = load_dataset(args.dataset)
    paths = list(dataset.paths)
    labels = np.asarray([str(v) for v in dataset.labels])
    poses = faust_poses(paths)
    cache = SpectrumCache(args.cache) if args.cache else SpectrumCache(default_cache_dir())
    print(f"# Oracle-correspondence eigenvector ablation: {args.dataset}\n")
    print(f"{len(paths)} meshes, {len(np.unique(labels))} classes; seed {args.seed}\n",
          flush=True)
    tables, diags, biases = [], {}, {}
    with threadpool_limits(limits=1, user_api="blas"):
        for p in args.p:
            t0 = time.perf_counter()
            batch = compute_spectra(paths, n_eigs=p, cache=cache)
            if batch.failures:
                raise RuntimeError(f"spectra failed: {batch.failures}")
            spectra = list(batch.spectra)
            rows = ground_truth_rows(paths, spectra)
            oracles = {w: [oracle_spectrum(s, r, w) for s, r in zip(spectra, rows, strict=True)]
                       for w in WEIGHTINGS}
            print(f"p={p}: spectra in {time.perf_counter() - t0:.0f} s "
                  f"({batch.n_cached} cached), {rows.shape[1]} ground-truth rows\n", flush=True)
            for oracle in oracles.values():
                check_oracle_mode(oracle, labels, p)
            t0 = time.perf_counter()
            diags[p] = diagnostics(spectra, oracles, labels, poses, args.pairs, args.seed)
            diags[p]["_seconds"] = time.perf_counter() - t0
            biases[p] = {w: distance_bias(o, labels, p, args.seed) for w, o in oracles.items()}
            tables.append((p, run_protocols(args, spectra, oracles, labels, p)))

    print("\n## mAP / accuracy (%), model as query; mean ± std over repeats\n")
    print("| p | protocol | configuration | mAP | accuracy | wall s |")
    print("|---|---|---|---|---|---|")
    for p, rows in tables:
        for protocol, label, res, secs in rows:
            print(f"| {p} | {protocol} | {label} | {res.map:.1f} ± {res.map_std:.1f} | "
                  f"{res.accuracy:.1f} ± {res.accuracy_std:.1f} | {secs:.0f} |")
    print("\n## Squared distance d2 between meshes (after alignment)\n")
    print("AUC: of -d2 separating same-subject from different-subject pairs.\n")
    print("| p | alignment, pairs | median d2 same subject | median d2 other subject | AUC |")
    print("|---|---|---|---|---|")
    for p, diag in diags.items():
        for name, s in diag.items():
            if not name.startswith("_"):
                print(f"| {p} | {name} | {s['same']:.3f} | {s['diff']:.3f} | {s['auc']:.3f} |")
    if poses is not None:
        print("\nBy pose (median d2, pairs); subject-vs-pose AUC: a same-subject pair (other "
              "pose) closer than an other-subject pair (same pose): 1 subject dominates, "
              "0 pose dominates.\n")
        print("| p | alignment, pairs | same subject, other pose | other subject, same pose "
              "| other subject, other pose | subject-vs-pose AUC |")
        print("|---|---|---|---|---|---|")
        for p, diag in diags.items():
            for name, s in diag.items():
                if name.startswith("_"):
                    continue
                g = s["groups"]
                cells = " | ".join(f"{g[k][0]:.3f} ({g[k][1]})" if k in g else "-" for k in
                                   ("same subject, other pose", "other subject, same pose",
                                    "other subject, other pose"))
                auc = s.get("subject_vs_pose_auc", float("nan"))
                print(f"| {p} | {name} | {cells} | {auc:.3f} |")
    print("\n## Training against test distances (oracle, eigenvectors only, first 10-fold "
          "repeat)\n")
    print("| p | weights | median training x | median test d2 to own class | "
          "median normaliser sum sqrt(w* w0) |")
    print("|---|---|---|---|---|")
    for p, by_w in biases.items():
        for w, b in by_w.items():
            print(f"| {p} | {w} | {b['train']:.3f} | {b['test']:.3f} | {b['norm']:.4f} |")
    for p, diag in diags.items():
        print(f"\np={p}: diagnostic {diag['_seconds']:.0f} s"
              + (f" (sampled matching {diag['_sampled_seconds']:.0f} s)"
                 if "_sampled_seconds" in diag else ""))
    print(f"\nwall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
