"""``rmvm evaluate`` and ``rmvm demo``: the protocols, side by side, with an optional report."""

from __future__ import annotations

import argparse
import functools
import importlib.util
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rmvm._text import plural
from rmvm.cli._common import (
    AUGMENT_NEEDS_MIXTURE,
    EXIT_ERROR,
    UsageError,
    augment_args,
    augment_usage_error,
    backend_of,
    check_augment,
    check_output,
    check_spectra,
    classifier_from_args,
    confusion_table,
    exit_code_for,
    help_values,
    int_at_least,
    model_args,
    non_negative_int,
    out,
    out_json,
    output_args,
    positive_int,
    protocol_args,
    protocol_defaults,
    settings_from_args,
    show_progress,
    spectrum_args,
    spectrum_cache,
)
from rmvm.datasets import Dataset, load_dataset
from rmvm.evaluation.augment import Augmentation
from rmvm.evaluation.errors import AugmentationError
from rmvm.spectrum import SpectrumSettings
from rmvm.transforms import transform_specs

# The methods, runs, reports and model files import the classifier (and scikit-learn): they
# are imported in the functions that use them, so that other commands start fast.
if TYPE_CHECKING:
    from rmvm.evaluation.methods import Method
    from rmvm.evaluation.run import EvaluationRun


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommands of this module."""
    p = sub.add_parser(
        "evaluate", help="the paper's protocol for one or more methods: mAP, accuracy, "
        "mesh-as-query measures, transformations, cross-collection, report")
    p.add_argument("dataset", nargs="?",
                   help="labels.csv manifest or folder with one subfolder per class")
    p.add_argument("--train", help="cross-collection: train on this dataset (needs --test)")
    p.add_argument("--test", help="cross-collection: test on this dataset (needs --train)")
    help_values(p.add_argument("--methods", default=None,
                               help="comma-separated methods (default: rmvm with --terms); "
                               "available: %(available)s"),
                available=lambda: ", ".join(_available_methods()))
    p.add_argument("--transform", action="append", default=[], metavar="NAME[:K]",
                   help="also test on transformed copies (e.g. partiality:3, noise:1-5, "
                   "comma-separated or repeated); training stays on the clean meshes")
    p.add_argument("--report", type=Path,
                   help="write results.json, summary.md, figures and index.html here")
    help_values(p.add_argument(
        "--correspondence-pairs", type=non_negative_int, default=None, metavar="N",
        help="with --report, on a collection with ground-truth .vts files "
        "(faust_5k, tosca_5k): correspondence curves of the matching on N seeded "
        "same-class pairs (default %(pairs)s; 0: none)"), pairs=_correspondence_pairs)
    augment_args(p)
    p.add_argument("--scores", choices=("density", "posterior"), default=None,
                   help="what a class model ranks test meshes by for mAP (RMVM methods): "
                   "the log-posterior (default) or the class log-density")
    p.add_argument("--train-per-class", type=positive_int, metavar="K",
                   help="few-shot protocol: each repeat trains on K random meshes per class "
                   "and tests the others (instead of --folds)")
    spectrum_args(p)
    model_args(p)
    protocol_args(p)
    output_args(p)
    p.set_defaults(func=cmd_evaluate, validate=validate_evaluate)

    p = sub.add_parser("demo", help="run the whole pipeline on the embedded synthetic collection")
    p.add_argument("--classes", type=int_at_least(2), default=5,
                   help="number of classes, at least 2 (default 5)")
    p.add_argument("--poses", type=int_at_least(2), default=6,
                   help="poses per class, at least 2 (default 6)")
    p.add_argument("--keep", type=Path, help="write the collection and model here and keep them")
    spectrum_args(p)
    model_args(p)
    protocol_args(p, demo=True)
    output_args(p)
    p.set_defaults(func=cmd_demo, validate=validate_demo, methods=None, transform=[],
                   report=None, train_per_class=None)


def _available_methods() -> list[str]:
    from rmvm.evaluation.registry import available_methods

    return available_methods()


def _correspondence_pairs() -> int:
    from rmvm.evaluation.correspondence import CORRESPONDENCE_PAIRS

    return CORRESPONDENCE_PAIRS


# -- checking the options (before any file is read) --------------------------------------
#: Options of the k-fold and few-shot protocols, which a cross-collection run does not take.
_NOT_CROSS = (("--folds", "folds"), ("--train-per-class", "train_per_class"),
              ("--repeats", "repeats"), ("--seed", "seed"), ("--transform", "transform"),
              ("--augment", "augment"), ("--correspondence-pairs", "correspondence_pairs"))


def validate_evaluate(args: argparse.Namespace) -> None:
    """The combinations of ``rmvm evaluate``: DATASET or ``--train A --test B``, the options
    each protocol takes, ``--methods``, ``--transform`` and ``--augment`` names; fills the
    protocol defaults.

    Raises
    ------
    UsageError
    """
    if args.train is not None or args.test is not None:
        if args.train is None or args.test is None or args.dataset:
            raise UsageError("cross-collection evaluation takes --train A --test B and no "
                             "DATASET")
        given = [flag for flag, name in _NOT_CROSS if getattr(args, name) not in (None, [])]
        if args.augment_copies > 0:
            given.insert(0, "--augment-copies")
        if given:
            raise UsageError(f"{given[0]} does not apply to a cross-collection evaluation "
                             "(--train/--test)")
    else:
        if not args.dataset:
            raise UsageError("give a DATASET, or --train A --test B")
        if args.train_per_class is not None and args.folds is not None:
            raise UsageError("--train-per-class replaces --folds: give one of them")
        protocol_defaults(args)
        check_augment(args)
    if args.correspondence_pairs is not None and args.report is None:
        raise UsageError("--correspondence-pairs needs --report")
    if args.report is not None and importlib.util.find_spec("matplotlib") is None:
        # before any work: the report's figures come after the whole evaluation
        raise UsageError("--report needs matplotlib: pip install 'rmvm[report]'")
    check_output("--report", args.report, folder=True)
    if args.correspondence_pairs is None:
        args.correspondence_pairs = _correspondence_pairs()
    _method_names(args)
    try:
        transform_specs(args.transform)
    except ValueError as exc:
        raise UsageError(f"--transform: {exc}") from None


def validate_demo(args: argparse.Namespace) -> None:
    """Fill the protocol defaults of ``rmvm demo`` (``--folds``: from ``--poses`` later);
    ``--keep`` must be a folder that can be written."""
    protocol_defaults(args, folds=None)
    check_output("--keep", args.keep, folder=True)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from rmvm.evaluation.run import run_cross_collection
    from rmvm.evaluation.run_report import write_run_report

    start = time.perf_counter()
    methods = methods_from_args(args)
    settings = settings_from_args(args)
    common = _run_args(args, settings)
    if args.train is not None:  # with --test: validate_evaluate
        run = run_cross_collection(args.train, args.test, methods=methods, **common)
    else:
        run = _kfold(args, methods, common, args.dataset, args.folds)
    seconds = time.perf_counter() - start
    report_results(args, run, seconds)
    if args.report is not None:
        path = write_run_report(run, args.report, classifier=classifier_from_args(args),
                                correspondence_pairs=args.correspondence_pairs,
                                protocol={"folds": args.folds, "repeats": args.repeats,
                                          "seed": args.seed},  # None for cross-collection
                                progress=show_progress(args))
        if not args.json:
            out(f"report written to {path} (open {path.parent / 'index.html'})\n")
    return max(exit_code_for(b) for b in run.batches)


def cmd_demo(args: argparse.Namespace) -> int:
    from rmvm.damage import damage_profiles
    from rmvm.persistence import load_model, save_model
    from rmvm.synthetic import write_collection

    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="rmvm-demo-") as tmp:
        root = args.keep if args.keep is not None else Path(tmp)
        manifest = write_collection(root / "collection", n_classes=args.classes,
                                    n_poses=args.poses, seed=args.seed)
        dataset = load_dataset(manifest)
        if args.cache is None and not args.no_cache:
            args.cache = root / "cache"  # keep the demo self-contained
        common = _run_args(args, settings_from_args(args))
        methods = methods_from_args(args)
        run = _kfold(args, methods, common, dataset, args.folds or min(10, args.poses),
                     name="synthetic demo")
        batch = run.batches[0]
        # The saved-model round trip: fit on everything, save, load, predict.
        spectra = run.spectra
        clf = classifier_from_args(args)
        # the evaluation cached them: read back, not recomputed
        damage = damage_profiles(run.paths, clf.spectrum_settings(), clf.damage_settings(),
                                 cache=spectrum_cache(args), backend=backend_of(args)) \
            if clf.eigen_model == "damage" else None
        clf = clf.fit(spectra, run.labels, damage=damage)
        reloaded = load_model(save_model(clf, root / "demo-model.rmvm"))
        agree = bool(np.array_equal(reloaded.predict(spectra), clf.predict(spectra)))
        if not args.json:
            sizes = [s.n_vertices for s in spectra]
            out(f"synthetic collection: {len(dataset)} meshes, {args.classes} classes x "
                f"{args.poses} poses, {min(sizes)}-{max(sizes)} vertices, not in "
                "correspondence\n")
            out(f"model saved and reloaded: predictions {'identical' if agree else 'DIFFER'}\n")
        report_results(args, run, time.perf_counter() - start,
                       extra={"reload_identical": agree})
        if args.keep is not None and not args.json:
            out(f"collection, cache and model kept in {args.keep}\n")
    return exit_code_for(batch) if agree else EXIT_ERROR


# -- running ------------------------------------------------------------------------------
def _method_names(args: argparse.Namespace) -> list[str]:
    """The names of ``--methods`` (default: RMVM with ``--terms``), each registered.

    Raises
    ------
    UsageError
        For an empty list or an unknown name.
    """
    if args.methods is None:
        return [{"both": "rmvm", "eigenvalues": "rmvm-eigenvalues",
                 "eigenvectors": "rmvm-eigenvectors"}[args.terms]]
    names = [n.strip() for n in args.methods.split(",") if n.strip()]
    if not names:
        raise UsageError("--methods is empty")
    unknown = [n for n in names if n not in _available_methods()]
    if unknown:
        raise UsageError(f"--methods: unknown method {unknown[0]!r}; choose from "
                         f"{', '.join(_available_methods())}")
    return names


def methods_from_args(args: argparse.Namespace) -> dict[str, Method]:
    """The methods to compare: ``--methods``, or RMVM with ``--terms``."""
    from rmvm.evaluation.registry import make_methods

    params = classifier_from_args(args).get_params()
    try:
        return make_methods(_method_names(args), **params)
    except ValueError as exc:
        raise UsageError(f"--methods: {exc}") from None


def _run_args(args: argparse.Namespace, settings: SpectrumSettings) -> dict:
    """The keywords of :func:`rmvm.evaluation.run_evaluation` that every run shares: the
    spectra as :func:`~rmvm.cli._common.load_spectra` computes them, ``--scores``."""
    return {"settings": settings, "cache": spectrum_cache(args), "backend": backend_of(args),
            "progress": show_progress(args), "scores": getattr(args, "scores", None),
            "check": functools.partial(check_spectra, args)}


def _kfold(args: argparse.Namespace, methods: dict[str, Method], common: dict,
           dataset: Dataset | str, folds: int, name: str | None = None) -> EvaluationRun:
    """The k-fold run of ``evaluate DATASET`` and ``demo``; augmentation errors as
    ``--augment`` usage errors."""
    from rmvm.evaluation.methods import RMVMMethod
    from rmvm.evaluation.run import run_evaluation

    n_copies = getattr(args, "augment_copies", 0)
    augment = Augmentation(n_copies, args.augment) if n_copies > 0 else None
    if augment is not None and args.eigen_model != "mixture" and not any(
            isinstance(m, RMVMMethod) for m in methods.values()):
        raise UsageError(AUGMENT_NEEDS_MIXTURE)  # no RMVM method for the library to check
    try:
        return run_evaluation(dataset, methods=methods, transforms=args.transform,
                              folds=folds, repeats=args.repeats, seed=args.seed,
                              train_per_class=args.train_per_class, augment=augment,
                              name=name, **common)
    except AugmentationError as exc:
        raise augment_usage_error(exc) from None


# -- output -------------------------------------------------------------------------------
def report_results(args: argparse.Namespace, run: EvaluationRun, seconds: float,
                   extra: dict | None = None) -> None:
    """Print the results table (or JSON): one row per test set and method."""
    from rmvm.evaluation.run import CLEAN

    rows = run.rows()
    name = run.name
    first = rows[0]
    n_meshes = run.n_meshes
    summary = {  # the top-level figures are the first row's: say whose
        "dataset": name, "method": first["method"], "test_set": first.get("test_set"),
        "map": first["map"], "map_std": first["map_std"],
        "accuracy": first["accuracy"], "accuracy_std": first["accuracy_std"],
        "confusion": first["confusion"], "classes": first["classes"],
        "results": rows, "wall_seconds": seconds, "n_meshes": n_meshes,
        "n_cached": run.n_cached, "damage_profiles": run.damage,
        "protocol": {"n_folds": first["n_folds"], "n_repeats": first["n_repeats"],
                     "seed": first["seed"],
                     "train_per_class": getattr(args, "train_per_class", None)},
        "settings": {"laplacian": args.laplacian, "n_eigs": args.n_eigs,
                     "matching": args.matching, "n_samples": args.n_samples,
                     "terms": args.terms},
        "failures": run.failures, **(extra or {}),
    }
    if args.json:
        out_json(summary)
        return
    out(f"dataset: {name}  ({n_meshes} meshes, {len(first['classes'])} classes)\n")
    few = getattr(args, "train_per_class", None)
    scheme = f"{few} training meshes per class" if few else f"{first['n_folds']}-fold"
    points = "" if args.matching == "exact" else f" on {args.n_samples} points"
    out(f"protocol: {scheme} x {first['n_repeats']} repeat(s), seed {first['seed']}; "
        f"laplacian {args.laplacian}, p = {args.n_eigs}, matching {args.matching}{points}\n")
    header = (f"{'method':<18} {'test set':<13} {'mAP':>13} {'accuracy':>13}   mesh-as-query:"
              f" {'NN':>5} {'FT':>5} {'ST':>5} {'DCG':>5} {'mAP':>5}   {'ECE':>5}\n")
    out(header)
    for r in rows:
        q = r["retrieval"]
        qtxt = " ".join(f"{q[k]:5.1f}" if k in q else "    -" for k in
                        ("nn", "ft", "st", "dcg", "map"))
        ece = "    -" if r.get("ece") is None else f"{r['ece']:5.1f}"
        out(f"{r['method']:<18} {r['test_set']:<13} {r['map']:6.2f} ± {r['map_std']:4.2f} "
            f"{r['accuracy']:6.2f} ± {r['accuracy_std']:4.2f}   {'':14} {qtxt}   {ece}\n")
    for r in rows:
        if r["test_set"] == CLEAN and r.get("vector_weights"):
            out(f"{r['method']}: weight of the eigenvector term per fit: "
                f"{_weights_text(r['vector_weights'])}\n")
    out(f"confusion of {first['method']} ({first['test_set']}):\n")
    out(confusion_table(first["classes"], np.asarray(first["confusion"])))
    fit_s = sum(r["fit_seconds"] for r in rows if r["test_set"] == CLEAN)
    score_s = sum(r["score_seconds"] for r in rows)
    damage = (f", damage profiles of {run.damage['n_meshes']} meshes "
              f"{run.damage['seconds']:.1f} s" if run.damage else "")
    out(f"wall time: {seconds:.1f} s (fit {fit_s:.1f} s, score {score_s:.1f} s{damage}, "
        f"{summary['n_cached']} spectra from cache)\n")


def _weights_text(weights: list[float]) -> str:
    """``"0.5 (3 fits), 1 (7 fits)"``: each weight once, ascending, with its count."""
    values, counts = np.unique(np.asarray(weights, dtype=np.float64), return_counts=True)
    return ", ".join(f"{v:g} ({plural(int(c), 'fit')})" for v, c in zip(values, counts,
                                                                       strict=True))
