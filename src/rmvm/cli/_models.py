"""``rmvm fit``, ``rmvm predict`` and ``rmvm retrieve``: saved models."""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from rmvm._text import plural
from rmvm.cli._common import (
    CommandError,
    augment_args,
    augment_copies,
    backend_of,
    cascade_args,
    check_augment,
    check_output,
    classifier_from_args,
    exit_code_for,
    failure_rows,
    load_spectra,
    model_args,
    non_negative_int,
    out,
    out_json,
    output_args,
    resolve_inputs,
    settings_from_args,
    show_progress,
    spectrum_args,
    spectrum_cache,
)
from rmvm.damage import damage_profiles
from rmvm.datasets import load_dataset
from rmvm.spectrum import Spectrum, SpectrumSettings

if TYPE_CHECKING:
    from rmvm.classifier import RMVMClassifier

# The classifier, its methods and model files import scikit-learn: imported in the command
# functions, so that other commands start fast.


class _ClassRow(TypedDict):
    """One learnt class model as ``rmvm fit`` reports it."""

    label: str
    n_meshes: int
    iterations: int
    converged: bool
    gamma_shape: float
    gamma_scale: float


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommands of this module."""
    p = sub.add_parser("fit", help="learn one model per class from a labelled dataset")
    p.add_argument("dataset", help="labels.csv manifest or folder with one subfolder per class")
    p.add_argument("-o", "--output", type=Path, required=True, help="model file to write")
    augment_args(p)
    spectrum_args(p)
    model_args(p)
    output_args(p)
    p.set_defaults(func=cmd_fit, validate=_validate_fit)

    p = sub.add_parser("predict", help="classify meshes with a saved model")
    p.add_argument("model", type=Path)
    p.add_argument("inputs", nargs="+", help="mesh files, or a dataset (then accuracy is shown)")
    cascade_args(p)
    spectrum_args(p, operator=False)
    output_args(p)
    p.set_defaults(func=cmd_predict)

    p = sub.add_parser("retrieve", help="rank meshes for a class (the class model as query)")
    p.add_argument("model", type=Path)
    p.add_argument("inputs", nargs="+", help="mesh files or a dataset")
    p.add_argument("--label", required=True, help="the query class")
    p.add_argument("--top", type=non_negative_int, default=0, metavar="K",
                   help="show only the best K (default 0: all)")
    spectrum_args(p, operator=False)
    output_args(p)
    p.set_defaults(func=cmd_retrieve)


def _validate_fit(args: argparse.Namespace) -> None:
    check_augment(args)
    check_output("-o/--output", args.output, folder=False)


def cmd_fit(args: argparse.Namespace) -> int:
    from rmvm.evaluation.methods import augmented_fit_params
    from rmvm.persistence import save_model

    dataset = load_dataset(args.dataset)
    _two_classes(args.dataset, dataset.labels)  # before any spectrum is computed
    batch = load_spectra(args, dataset.paths, settings_from_args(args))
    ok = batch.ok
    labels = [dataset.labels[i] for i in ok]
    if len(set(labels)) < 1:
        raise CommandError(f"{args.dataset}: no mesh could be used")
    _two_classes(args.dataset, labels, " usable")
    spectra = [s for i in ok if (s := batch.spectra[i]) is not None]  # all of them
    copies = augment_copies(args, dataset, ok) if args.augment_copies > 0 else None
    extra = augmented_fit_params(copies, spectra, labels)
    clf = classifier_from_args(args)
    if clf.eigen_model == "damage":
        extra["damage"] = damage_profiles(
            [dataset.paths[i] for i in ok], clf.spectrum_settings(), clf.damage_settings(),
            cache=spectrum_cache(args), backend=backend_of(args), progress=show_progress(args))
    t0 = time.perf_counter()
    clf = clf.fit(spectra, labels, **extra)
    seconds = time.perf_counter() - t0
    save_model(clf, args.output)
    classes: list[_ClassRow] = [
        {"label": m.label, "n_meshes": labels.count(m.label),
         "iterations": m.n_iter, "converged": m.converged,
         "gamma_shape": m.gamma.shape, "gamma_scale": m.gamma.scale}
        for m in clf.models_]
    summary = {"model": str(args.output), "classes": classes, "fit_seconds": seconds,
               "failures": failure_rows(batch, dataset.paths)}
    if args.json:
        out_json(summary)
    else:
        for c in classes:
            out(f"class {c['label']:>12}: {c['n_meshes']:3d} meshes, centroid in "
                   f"{plural(c['iterations'], 'iteration')}"
                   f"{'' if c['converged'] else ' (not converged)'}"
                   f", Gamma k={c['gamma_shape']:.3g} theta={c['gamma_scale']:.3g}\n")
        out(f"model of {len(clf.classes_)} classes written to {args.output} "
               f"({seconds:.1f} s)\n")
    return exit_code_for(batch)


def _two_classes(dataset: str, labels: Sequence[str], which: str = "") -> None:
    """Refuse a dataset whose (usable) meshes are all of one class."""
    classes = sorted(set(labels))
    if len(classes) == 1:
        raise CommandError(f"{dataset}: all{which} meshes are of class {classes[0]!r}; a model "
                           "needs at least 2 classes (with one, every mesh gets posterior 1)")


def cmd_predict(args: argparse.Namespace) -> int:
    from rmvm.persistence import load_model

    clf = load_model(args.model).set_params(backend=backend_of(args))
    if args.no_cascade:
        clf.set_params(cascade=None)
    elif args.cascade_tol is not None:
        clf.set_params(cascade=args.cascade_tol)
    paths, labels = resolve_inputs(args.inputs)
    batch = load_spectra(args, paths, SpectrumSettings.from_dict(clf.spectrum_settings_))
    ok = batch.ok
    spectra = [batch.spectra[i] for i in ok]
    n_classes = len(clf.classes_)
    if spectra:
        details = clf.cascade_scores(spectra)
        scores, matched = details.scores, details.matched
    else:
        scores, matched = np.zeros((0, n_classes)), np.zeros((0, n_classes), dtype=bool)
    verdicts = model_verdicts(clf, spectra, scores)
    rows = [{"path": str(paths[i]), **v,
             "scores": dict(zip(map(str, clf.classes_), map(float, scores[k]), strict=True)),
             "bounded": [str(c) for c in clf.classes_[~matched[k]]]}
            for k, (i, v) in enumerate(zip(ok, verdicts, strict=True))]
    result: dict = {"predictions": rows, "failures": failure_rows(batch, paths)}
    if labels is not None and rows:
        truth = [labels[i] for i in ok]
        for r, t in zip(rows, truth, strict=True):
            r["label"], r["correct"] = t, r["predicted"] == t
        result["accuracy"] = 100.0 * float(np.mean([r["predicted"] == t
                                                 for r, t in zip(rows, truth, strict=True)]))
    if args.json:
        out_json(result)
    else:
        for r in rows:
            out(f"{r['path']}  ->  {r['predicted']}  (p={r['probability']:.3f})"
                f"{doubts(r)}\n")
        if "accuracy" in result:
            out(f"accuracy: {result['accuracy']:.1f}% over {len(rows)} meshes\n")
    return exit_code_for(batch)


def model_verdicts(clf: RMVMClassifier, spectra: Sequence[Spectrum | None],
                   scores: np.ndarray | None = None) -> list[dict]:
    """What a fitted model says of each spectrum, and whether to trust it.

    Parameters
    ----------
    clf : RMVMClassifier
        Fitted.
    spectra : sequence of Spectrum
        Computed with the model's settings (none of them ``None``: a batch's ``ok``
        entries).
    scores : numpy.ndarray, shape (n_spectra, n_classes), optional
        Their :meth:`RMVMClassifier.decision_function`, if already computed.

    Returns
    -------
    list of dict
        Per spectrum: ``predicted`` (str), ``probability``, ``low_confidence``,
        ``distance``, ``p_value``, ``damaged`` (:meth:`RMVMClassifier.confidence`).
    """
    if not spectra:
        return []
    usable = [s for s in spectra if s is not None]
    assert len(usable) == len(spectra), "only computed spectra have a verdict"
    conf = clf.confidence(usable, scores=scores)
    return [{"predicted": str(conf["predicted"][k]),
             "probability": float(conf["probability"][k]),
             "low_confidence": bool(conf["low_confidence"][k]),
             "distance": float(conf["distance"][k]), "p_value": float(conf["p_value"][k]),
             "damaged": float(conf["damaged"][k])} for k in range(len(spectra))]


def doubts(row: dict) -> str:
    """``"  low confidence: ..."`` with the reasons of a flagged prediction, else ``""``."""
    from rmvm.classifier import FAR_P_VALUE, LOW_PROBABILITY

    if not row["low_confidence"] and row["damaged"] < 0.5:
        return ""
    why = []
    if row["probability"] < LOW_PROBABILITY:
        why.append("another class is nearly as likely")
    if row["p_value"] < FAR_P_VALUE:
        why.append(f"far from every class (distance {row['distance']:.1f})")
    if row["damaged"] >= 0.5:
        why.append("the spectrum looks like a damaged mesh's (holes, missing parts, noise "
                   "or glued parts)")
    return ("  low confidence: " if row["low_confidence"] else "  note: ") + "; ".join(why)


def cmd_retrieve(args: argparse.Namespace) -> int:
    from rmvm.persistence import load_model

    clf = load_model(args.model).set_params(backend=backend_of(args))
    if str(args.label) not in set(map(str, clf.classes_)):
        raise CommandError(f"unknown class {args.label!r}; the model has "
                           f"{', '.join(map(str, clf.classes_))}")
    paths, labels = resolve_inputs(args.inputs)
    batch = load_spectra(args, paths, SpectrumSettings.from_dict(clf.spectrum_settings_))
    ok = batch.ok
    order, scores = clf.rank([batch.spectra[i] for i in ok], args.label)
    if args.top > 0:
        order = order[: args.top]
    rows = [{"rank": r + 1, "path": str(paths[ok[k]]), "score": float(scores[k]),
             **({"label": labels[ok[k]]} if labels is not None else {})}
            for r, k in enumerate(order)]
    if args.json:
        out_json({"query": args.label, "ranking": rows, "failures": failure_rows(batch, paths)})
    else:
        for r in rows:
            extra = f"  [{r['label']}]" if "label" in r else ""
            out(f"{r['rank']:4d}  {r['score']:12.2f}  {r['path']}{extra}\n")
    return exit_code_for(batch)
