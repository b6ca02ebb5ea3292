"""``rmvm evaluate`` and ``rmvm demo``: the protocols, side by side, with an optional report."""

from __future__ import annotations

import argparse
import functools
import logging
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rmvm.batch import BatchResult
from rmvm.cli._common import (
    EXIT_ERROR,
    CommandError,
    UsageError,
    augment_args,
    augment_copies,
    classifier_from_args,
    confusion_table,
    exit_code_for,
    failure_rows,
    load_spectra,
    model_args,
    out,
    out_json,
    output_args,
    protocol_args,
    settings_from_args,
    show_progress,
    spectrum_args,
)
from rmvm.datasets import Dataset, load_dataset
from rmvm.evaluation.methods import Method, RMVMMethod, available_methods, make_method
from rmvm.evaluation.protocol import EvaluationResult, compare_test_sets, evaluate_split
from rmvm.evaluation.retrieval import (
    cross_collection_retrieval,
    has_descriptors,
    mesh_as_query,
)
from rmvm.evaluation.transforms import apply_transform, parse_transform
from rmvm.matching import point_map
from rmvm.mesh_io import load_mesh
from rmvm.model import embedding_of
from rmvm.persistence import load_model, save_model
from rmvm.spectrum import Spectrum

logger = logging.getLogger(__name__)

CLEAN = "clean"
#: Default ``--correspondence-pairs`` of a report on a collection with ground truth.
CORRESPONDENCE_PAIRS = 5


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommands of this module."""
    p = sub.add_parser(
        "evaluate", help="the paper's protocol for one or more methods: mAP, accuracy, "
        "mesh-as-query measures, transformations, cross-collection, report")
    p.add_argument("dataset", nargs="?",
                   help="labels.csv manifest or folder with one subfolder per class")
    p.add_argument("--train", help="cross-collection: train on this dataset (needs --test)")
    p.add_argument("--test", help="cross-collection: test on this dataset (needs --train)")
    p.add_argument("--methods", default=None,
                   help="comma-separated methods (default: rmvm with --components); "
                   "available: " + ", ".join(available_methods()))
    p.add_argument("--transform", action="append", default=[], metavar="NAME[:K]",
                   help="also test on transformed copies (e.g. partiality:3, noise:1-5, "
                   "comma-separated or repeated); training stays on the clean meshes")
    p.add_argument("--report", type=Path, help="write results.json, summary.md and figures here")
    p.add_argument("--correspondence-pairs", type=int, default=CORRESPONDENCE_PAIRS,
                   metavar="N",
                   help="with --report, on a collection with ground-truth .vts files "
                   "(faust_5k, tosca_5k): correspondence curves of the matching on N seeded "
                   f"same-class pairs (default {CORRESPONDENCE_PAIRS}; 0: none)")
    augment_args(p)
    p.add_argument("--scores", choices=("density", "posterior"), default="density",
                   help="what a class model ranks test meshes by for mAP: the class "
                   "log-density (default) or the log-posterior (RMVM methods)")
    p.add_argument("--train-per-class", type=int, metavar="K",
                   help="few-shot protocol: each repeat trains on K random meshes per class "
                   "and tests the others (instead of --folds)")
    spectrum_args(p)
    model_args(p)
    protocol_args(p)
    output_args(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("demo", help="run the whole pipeline on the embedded synthetic collection")
    p.add_argument("--classes", type=int, default=5, help="number of classes (default 5)")
    p.add_argument("--poses", type=int, default=6, help="poses per class (default 6)")
    p.add_argument("--keep", type=Path, help="write the collection and model here and keep them")
    spectrum_args(p)
    model_args(p)
    protocol_args(p, folds=None)
    output_args(p)
    p.set_defaults(func=cmd_demo, methods=None, transform=[], report=None,
                   train_per_class=None)


def cmd_evaluate(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    methods = methods_from_args(args)
    settings = settings_from_args(args)
    if args.train or args.test:
        if not (args.train and args.test) or args.dataset:
            raise UsageError("cross-collection evaluation takes --train A --test B and no "
                             "DATASET")
        if args.transform:
            raise UsageError("--transform is not combined with --train/--test")
        train_ds, test_ds = load_dataset(args.train), load_dataset(args.test)
        train_b = load_spectra(args, train_ds.paths, settings)
        test_b = load_spectra(args, test_ds.paths, settings)
        train, train_labels = _usable(train_b, train_ds)
        test, test_labels = _usable(test_b, test_ds)
        results = {CLEAN: evaluate_split(train, train_labels, test, test_labels, methods)}
        retrieval = {CLEAN: cross_collection_retrieval(results[CLEAN], methods, train,
                                                       train_labels, test, test_labels)}
        name = f"train {args.train} / test {args.test}"
        batches = [train_b, test_b]
        failures = failure_rows(train_b, train_ds.paths) + failure_rows(test_b, test_ds.paths)
        primary = (train, train_labels, [train_ds.paths[i] for i in train_b.ok])
    else:
        if not args.dataset:
            raise UsageError("give a DATASET, or --train A --test B")
        dataset = load_dataset(args.dataset)
        batch = load_spectra(args, dataset.paths, settings)
        results, retrieval, transformed = _kfold(args, methods, dataset, batch, args.folds)
        name, batches = str(args.dataset), [batch, *(tb for _, tb in transformed)]
        ok_paths = [dataset.paths[i] for i in batch.ok]
        failures = failure_rows(batch, dataset.paths) + [
            {**row, "transform": spec} for spec, tb in transformed
            for row in failure_rows(tb, ok_paths)]
        primary = (*_usable(batch, dataset), [dataset.paths[i] for i in batch.ok])
    seconds = time.perf_counter() - start
    report_results(args, results, retrieval, batches, failures, seconds, name)
    if args.report is not None:
        curves = (_correspondence_curves(args, dataset.subset(batch.ok), primary[0])
                  if not args.train else None)
        _write_report(args, results, retrieval, name, *primary, curves=curves)
    return max(exit_code_for(b) for b in batches)


def _usable(batch: BatchResult, dataset: Dataset) -> tuple[list[Spectrum], list[str]]:
    """Spectra and labels of the meshes that did not fail."""
    return [batch.spectra[i] for i in batch.ok], [dataset.labels[i] for i in batch.ok]


def cmd_demo(args: argparse.Namespace) -> int:
    from rmvm.synthetic import write_collection

    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="rmvm-demo-") as tmp:
        root = args.keep if args.keep is not None else Path(tmp)
        manifest = write_collection(root / "collection", n_classes=args.classes,
                                    n_poses=args.poses, seed=args.seed)
        dataset = load_dataset(manifest)
        if args.cache is None and not args.no_cache:
            args.cache = root / "cache"  # keep the demo self-contained
        batch = load_spectra(args, dataset.paths, settings_from_args(args))
        methods = methods_from_args(args)
        results, retrieval, _ = _kfold(args, methods, dataset, batch, args.folds
                                       or min(10, args.poses))
        # The saved-model round trip: fit on everything, save, load, predict.
        spectra = [batch.spectra[i] for i in batch.ok]
        clf = classifier_from_args(args).fit(spectra, [dataset.labels[i] for i in batch.ok])
        reloaded = load_model(save_model(clf, root / "demo-model.rmvm"))
        agree = bool(np.array_equal(reloaded.predict(spectra), clf.predict(spectra)))
        if not args.json:
            sizes = [s.n_vertices for s in spectra]
            out(f"synthetic collection: {len(dataset)} meshes, {args.classes} classes x "
                f"{args.poses} poses, {min(sizes)}-{max(sizes)} vertices, not in "
                "correspondence\n")
            out(f"model saved and reloaded: predictions {'identical' if agree else 'DIFFER'}\n")
        report_results(args, results, retrieval, [batch], failure_rows(batch, dataset.paths),
                       time.perf_counter() - start, "synthetic demo",
                       extra={"reload_identical": agree})
        if args.keep is not None and not args.json:
            out(f"collection, cache and model kept in {args.keep}\n")
    return exit_code_for(batch) if agree else EXIT_ERROR


# -- running ------------------------------------------------------------------------------
def methods_from_args(args: argparse.Namespace) -> dict[str, Method]:
    """The methods to compare: ``--methods``, or RMVM with ``--components``."""
    params = classifier_from_args(args).get_params()
    if args.methods is None:
        names = [{"both": "rmvm", "eigenvalues": "rmvm-eigenvalues",
                  "eigenvectors": "rmvm-eigenvectors"}[args.components]]
    else:
        names = [n.strip() for n in args.methods.split(",") if n.strip()]
        if not names:
            raise CommandError("--methods is empty")
    try:
        methods = {n: make_method(n, **{k: v for k, v in params.items() if k != "components"})
                   for n in dict.fromkeys(names)}
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    for m in methods.values():
        if isinstance(m, RMVMMethod):
            m.scores = getattr(args, "scores", "density")
    return methods


def transform_specs(items: Sequence[str]) -> list[str]:
    """``["noise:1-3,partiality:2"]`` -> ``["noise:1", "noise:2", "noise:3", "partiality:2"]``."""
    specs: list[str] = []
    for item in items:
        for part in filter(None, (s.strip() for s in item.split(","))):
            name, _, level = part.partition(":")
            lo, dash, hi = level.partition("-")
            levels = range(int(lo), int(hi) + 1) if dash and lo.isdigit() and hi.isdigit() \
                else [None]
            for k in levels:
                spec = part if k is None else f"{name}:{k}"
                try:
                    key, strength = parse_transform(spec)
                except ValueError as exc:
                    raise CommandError(str(exc)) from None
                specs.append(f"{key}:{strength}")
    return list(dict.fromkeys(specs))


def _kfold(args: argparse.Namespace, methods: dict[str, Method], dataset: Dataset,
           batch: BatchResult, folds: int
           ) -> tuple[dict[str, dict[str, EvaluationResult]], dict[str, dict[str, dict]],
                      list[tuple[str, BatchResult]]]:
    """Results, mesh-as-query retrieval, and the batch of each transformed test set."""
    ok = batch.ok
    spectra = [batch.spectra[i] for i in ok]
    labels = [dataset.labels[i] for i in ok]
    if getattr(args, "augment_copies", 0) > 0:
        copies = augment_copies(args, dataset, ok)
        for m in methods.values():
            if isinstance(m, RMVMMethod):
                m.augment = copies
    test_sets: dict[str, list[Spectrum | None]] = {CLEAN: spectra}
    transformed: list[tuple[str, BatchResult]] = []
    for spec in transform_specs(args.transform):
        hook = functools.partial(apply_transform, spec_or_name=spec, seed=args.seed)
        tb = load_spectra(args, [dataset.paths[i] for i in ok], settings_from_args(args),
                          mesh_hook=hook, allow_empty=True)
        test_sets[spec] = tb.spectra
        transformed.append((spec, tb))
    try:
        results = compare_test_sets(spectra, labels, methods, test_sets, n_folds=folds,
                                    n_repeats=args.repeats, seed=args.seed,
                                    progress=show_progress(args),
                                    train_per_class=args.train_per_class)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.train_per_class is not None:  # training meshes are never tested: no mesh-as-query
        return results, {t: {} for t in results}, transformed
    fitted = {m: method.clone().fit(spectra, labels) for m, method in methods.items()
              if has_descriptors(method)}  # one fit per descriptor method for all test sets
    retrieval = {
        t: {m: mesh_as_query(methods[m], res, results[CLEAN][m], spectra, test_sets[t], labels,
                             fitted=fitted.get(m))
            for m, res in by_method.items()}
        for t, by_method in results.items()}
    return results, retrieval, transformed


# -- output -------------------------------------------------------------------------------
def report_results(args: argparse.Namespace, results: dict[str, dict[str, EvaluationResult]],
                   retrieval: dict[str, dict[str, dict]], batches: Sequence[BatchResult],
                   failures: list[dict], seconds: float, name: str,
                   extra: dict | None = None) -> None:
    """Print the results table (or JSON): one row per test set and method."""
    rows = []
    for t, by_method in results.items():
        for m, res in by_method.items():
            rows.append({"test_set": t, **res.to_dict(), "retrieval": retrieval[t].get(m, {})})
    first = rows[0]
    n_meshes = sum(len(b.ok) for b in batches)
    summary = {
        "dataset": name, "map": first["map"], "map_std": first["map_std"],
        "accuracy": first["accuracy"], "accuracy_std": first["accuracy_std"],
        "confusion": first["confusion"], "classes": first["classes"],
        "results": rows, "wall_seconds": seconds, "n_meshes": n_meshes,
        "n_cached": sum(b.n_cached for b in batches),
        "protocol": {"n_folds": first["n_folds"], "n_repeats": first["n_repeats"],
                     "seed": first["seed"],
                     "train_per_class": getattr(args, "train_per_class", None)},
        "settings": {"laplacian": args.laplacian, "n_eigs": args.n_eigs,
                     "matching": args.matching, "n_samples": args.n_samples,
                     "components": args.components},
        "failures": failures, **(extra or {}),
    }
    if args.json:
        out_json(summary)
        return
    out(f"dataset: {name}  ({n_meshes} meshes, {len(first['classes'])} classes)\n")
    few = getattr(args, "train_per_class", None)
    scheme = f"{few} training meshes per class" if few else f"{first['n_folds']}-fold"
    out(f"protocol: {scheme} x {first['n_repeats']} repeat(s), seed "
        f"{first['seed']}; laplacian={args.laplacian} p={args.n_eigs} matching={args.matching}"
        f" n_samples={args.n_samples}\n")
    header = (f"{'method':<18} {'test set':<13} {'mAP':>13} {'accuracy':>13}   mesh-as-query:"
              f" {'NN':>5} {'FT':>5} {'ST':>5} {'DCG':>5} {'mAP':>5}\n")
    out(header)
    for r in rows:
        q = r["retrieval"]
        qtxt = " ".join(f"{q[k]:5.1f}" if k in q else "    -" for k in
                        ("nn", "ft", "st", "dcg", "map"))
        out(f"{r['method']:<18} {r['test_set']:<13} {r['map']:6.2f} ± {r['map_std']:4.2f} "
            f"{r['accuracy']:6.2f} ± {r['accuracy_std']:4.2f}   {'':14} {qtxt}\n")
    out(f"confusion of {first['method']} ({first['test_set']}):\n")
    out(confusion_table(first["classes"], np.asarray(first["confusion"])))
    fit_s = sum(r["fit_seconds"] for r in rows if r["test_set"] == CLEAN)
    score_s = sum(r["score_seconds"] for r in rows)
    out(f"wall time: {seconds:.1f} s (fit {fit_s:.1f} s, score {score_s:.1f} s, "
        f"{summary['n_cached']} spectra from cache)\n")


def _write_report(args: argparse.Namespace, results: dict[str, dict[str, EvaluationResult]],
                  retrieval: dict[str, dict[str, dict]], name: str, spectra: list[Spectrum],
                  labels: list[str], paths: list[Path], curves: list | None = None) -> None:
    from rmvm.evaluation.report import MethodSummary, QueryRecord, write_report

    summaries, records = [], []
    for t, by_method in results.items():
        for m, res in by_method.items():
            shown = m if t == CLEAN else f"{m} [{t}]"
            summaries.append(MethodSummary.from_result(res, method=shown,
                                                       retrieval=retrieval[t].get(m)))
            if t == CLEAN:
                records.extend(QueryRecord.from_outcomes(shown, res.queries))
    density, corr = _examples(args, spectra, labels, paths)
    settings = {"dataset": name, "laplacian": args.laplacian, "n_eigs": args.n_eigs,
                "matching": args.matching, "n_samples": args.n_samples,
                "folds": args.folds, "repeats": args.repeats, "seed": args.seed,
                "methods": list(next(iter(results.values()))),
                "transforms": [t for t in results if t != CLEAN]}
    path = write_report(args.report, summaries, records, title=f"rmvm evaluation: {name}",
                        settings=settings, density=density, correspondence=corr,
                        correspondence_curves=curves)
    if not args.json:
        out(f"report written to {path}\n")


def _correspondence_curves(args: argparse.Namespace, dataset: Dataset,
                           spectra: list[Spectrum]) -> list | None:
    """The report's correspondence curves, when every mesh has a ground-truth file.

    The classifier's matching strategy on ``--correspondence-pairs`` seeded same-class
    pairs: its own pairs, and the full-resolution map at its rotation (``+dense``), both on
    the same query vertices (:data:`rmvm.evaluation.correspondence.DENSE_POINTS`); the
    ``exact`` strategy's own pairs are already at full resolution (and take minutes per
    pair), so it gets no second run.
    """
    from rmvm.evaluation.correspondence import evaluate_correspondence, has_ground_truth

    if args.correspondence_pairs <= 0 or not has_ground_truth(dataset.paths):
        return None
    clf = classifier_from_args(args)
    matcher = clf.matcher()
    spectra = [s.truncated(clf.n_eigs) for s in spectra]
    t0 = time.perf_counter()
    curves = [evaluate_correspondence(dataset, matcher, n_pairs=args.correspondence_pairs,
                                      seed=args.seed, n_eigs=clf.n_eigs, spectra=spectra,
                                      references=("random",), dense=dense)
              for dense in ((False,) if matcher.full_resolution else (False, True))]
    logger.info("correspondence curves: %d pairs in %.1f s", len(curves[0].pairs),
                time.perf_counter() - t0)
    return curves


def _examples(args: argparse.Namespace, spectra: list[Spectrum], labels: list[str],
              paths: list[Path]):
    """The report's two illustrations, from the first class of the collection.

    Density: that class's model fitted on all its meshes (the paper's Fig. 2).
    Correspondence: its first two meshes; the second is aligned to the first by the
    classifier's matching strategy, and every vertex of it takes the value of its nearest
    neighbour in the aligned spectral embedding (the pointwise map that the recovered
    rotation induces; the paper's Fig. 1).
    """
    from rmvm.evaluation.report import CorrespondenceExample, DensityExample

    first = sorted(set(labels))[0]
    members = [i for i, lab in enumerate(labels) if lab == first]
    clf = classifier_from_args(args)
    clf.set_params(components="both").fit([spectra[i] for i in members], [first] * len(members))
    model = clf.models_[0]
    density = DensityExample(
        label=first, gamma_shape=model.gamma.shape, gamma_scale=model.gamma.scale,
        train_distances=model.train_distances, mu=model.eigen.mu, sigma=model.eigen.sigma,
        train_eigenvalues=np.stack([spectra[i].eigenvalues[: clf.n_eigs] for i in members]))
    if len(members) < 2:
        return density, None
    a, b = (spectra[i].truncated(clf.n_eigs) for i in members[:2])
    mesh_a, mesh_b = (load_mesh(paths[i]) for i in members[:2])
    matcher = clf.matcher()
    rot = matcher.match(matcher.view(embedding_of(b)), matcher.view(embedding_of(a))).rotation
    nearest = point_map(b.eigenvectors @ rot, a.eigenvectors)
    k = min(1, clf.n_eigs - 1)
    corr = CorrespondenceExample(
        vertices_a=mesh_a.vertices, faces_a=mesh_a.faces, values_a=a.eigenvectors[:, k],
        vertices_b=mesh_b.vertices, faces_b=mesh_b.faces,
        values_b=a.eigenvectors[nearest, k],
        title=f"eigenvector {k + 1} of {Path(paths[members[0]]).name} and its transfer to "
              f"{Path(paths[members[1]]).name} through the {matcher.name} matching")
    return density, corr
