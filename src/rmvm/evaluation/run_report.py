"""The report of an :class:`~rmvm.evaluation.run.EvaluationRun` (``rmvm evaluate --report``).

:func:`write_run_report` adds to the run's results the report's illustrations, drawn from
its first class: the class model's densities (the paper's Fig. 2), one correspondence
(Fig. 1) and the explain view of one test mesh, and, on a collection with ground-truth
correspondence files, the correspondence curves of the matching;
:func:`rmvm.evaluation.report.write_report` writes the files.

The explained mesh is the one whose fold model the run kept
(:class:`~rmvm.evaluation.run.ExampleModel`: in k-fold, the first mesh of the first class,
mesh A of the correspondence figure). It is explained against its own class by that
model, which was fitted without it: one :func:`rmvm.explain` call, no other fit.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rmvm._errors import RMVMError
from rmvm._progress import progress_bar
from rmvm.classifier import RMVMClassifier
from rmvm.correspondence import correspond
from rmvm.datasets import Dataset
from rmvm.evaluation.correspondence import (
    CORRESPONDENCE_PAIRS,
    evaluate_correspondence,
    has_ground_truth,
    same_class_pairs,
)
from rmvm.evaluation.run import CLEAN, EvaluationRun, example_members
from rmvm.explanation import explain
from rmvm.matching import point_map
from rmvm.mesh_io import load_mesh
from rmvm.model import embedding_of
from rmvm.spectrum import Spectrum

if TYPE_CHECKING:
    from rmvm.evaluation.report import ExplainExample

__all__ = ["CORRESPONDENCE_PAIRS", "correspondence_curves", "explain_example",
           "report_examples", "write_run_report"]

logger = logging.getLogger(__name__)


def write_run_report(run: EvaluationRun, directory: str | Path, *,
                     classifier: RMVMClassifier,
                     correspondence_pairs: int = CORRESPONDENCE_PAIRS,
                     protocol: Mapping[str, object] | None = None,
                     progress: bool = False) -> Path:
    """Write ``results.json``, ``summary.md`` and the figures of a run.

    Parameters
    ----------
    run : EvaluationRun
    directory : path-like
    classifier : RMVMClassifier
        Unfitted template of the illustrations and curves (its matching strategy, ``p``...);
        its ``laplacian``, ``n_eigs``, ``matching`` and ``n_samples`` head the report.
    correspondence_pairs : int
        Pairs of the correspondence curves (0: none); only for a k-fold run whose meshes
        all have a ground-truth file.
    protocol : mapping, optional
        ``folds``, ``repeats`` and ``seed`` shown in the report (default: the run's).
    progress : bool
        A progress bar on standard error (``"report"``): one step per correspondence pair
        and matching run, then one each for the illustrations, the explain view and the
        files and figures; the bar names the stage it is in.

    Returns
    -------
    Path
        What :func:`rmvm.evaluation.report.write_report` returns.
    """
    shown_protocol = {"folds": run.folds, "repeats": run.repeats, "seed": run.seed,
                      **(protocol or {})}
    steps = 3 + (_curve_steps(run.dataset, classifier, correspondence_pairs, run.seed or 0)
                 if run.dataset is not None else 0)
    with progress_bar(total=steps, desc="report", unit="step", enabled=progress) as bar:
        return _write(run, directory, classifier, correspondence_pairs, shown_protocol, bar)


def _write(run: EvaluationRun, directory: str | Path, classifier: RMVMClassifier,
           correspondence_pairs: int, shown_protocol: Mapping[str, object], bar: Any) -> Path:
    """:func:`write_run_report`, advancing ``bar``."""
    from rmvm.evaluation.report import MethodSummary, QueryRecord, write_report

    bar.set_postfix_str("correspondence curves")
    curves = (correspondence_curves(run.dataset, run.spectra, classifier,
                                    n_pairs=correspondence_pairs, seed=run.seed or 0,
                                    on_pair=lambda _: bar.update())
              if run.dataset is not None else None)
    summaries, records = [], []
    for t, by_method in run.results.items():
        for m, res in by_method.items():
            shown = m if t == CLEAN else f"{m} [{t}]"
            summaries.append(MethodSummary.from_result(res, method=shown,
                                                       retrieval=run.retrieval[t].get(m)))
            if t == CLEAN:
                records.extend(QueryRecord.from_outcomes(shown, res.queries))
    bar.set_postfix_str("illustrations")
    density, corr = report_examples(run.spectra, run.labels, run.paths, classifier)
    bar.update()
    bar.set_postfix_str("explain view")
    explained = explain_example(run)
    bar.update()
    bar.set_postfix_str("figures and files")
    settings = {"dataset": run.name, "laplacian": classifier.laplacian,
                "n_eigs": classifier.n_eigs, "matching": classifier.matching,
                "n_samples": classifier.n_samples, "folds": shown_protocol["folds"],
                "repeats": shown_protocol["repeats"], "seed": shown_protocol["seed"],
                "methods": run.methods, "transforms": [t for t in run.results if t != CLEAN]}
    path = write_report(directory, summaries, records, title=f"rmvm evaluation: {run.name}",
                        settings=settings, density=density, correspondence=corr,
                        correspondence_curves=curves, explanation=explained)
    bar.update()
    return path


def _curve_steps(dataset: Dataset, classifier: RMVMClassifier, n_pairs: int, seed: int) -> int:
    """Pair measurements :func:`correspondence_curves` will make (for the progress bar)."""
    if n_pairs <= 0 or not has_ground_truth(dataset.paths):
        return 0
    runs = 1 if _copy(classifier).matcher().full_resolution else 2
    return runs * len(same_class_pairs([item.label for item in dataset], n_pairs, seed))


def _copy(classifier: RMVMClassifier) -> RMVMClassifier:
    return RMVMClassifier(**classifier.get_params())


def correspondence_curves(dataset: Dataset, spectra: Sequence[Spectrum],
                          classifier: RMVMClassifier, *, n_pairs: int = CORRESPONDENCE_PAIRS,
                          seed: int = 0,
                          on_pair: Callable[[Any], None] | None = None) -> list | None:
    """The report's correspondence curves, when every mesh has a ground-truth file.

    The classifier's matching strategy on ``n_pairs`` seeded same-class pairs: its own
    pairs, and the full-resolution map at its rotation (``+dense``), both on the same query
    vertices (:data:`rmvm.evaluation.correspondence.DENSE_POINTS`); the ``exact``
    strategy's own pairs are already at full resolution (and take minutes per pair), so it
    gets no second run. ``None`` when ``n_pairs <= 0`` or a mesh has no ground truth.
    ``on_pair`` is called after each pair of each run (see
    :func:`rmvm.evaluation.correspondence.evaluate_correspondence`).
    """
    if n_pairs <= 0 or not has_ground_truth(dataset.paths):
        return None
    clf = _copy(classifier)
    matcher = clf.matcher()
    spectra = [s.truncated(clf.n_eigs) for s in spectra]
    t0 = time.perf_counter()
    curves = [evaluate_correspondence(dataset, matcher, n_pairs=n_pairs, seed=seed,
                                      n_eigs=clf.n_eigs, spectra=spectra,
                                      references=("random",), dense=dense,
                                      on_pair=on_pair)
              for dense in ((False,) if matcher.full_resolution else (False, True))]
    logger.info("correspondence curves: %d pairs in %.1f s", len(curves[0].pairs),
                time.perf_counter() - t0)
    return curves


def explain_example(run: EvaluationRun) -> ExplainExample | None:
    """The report's explain view: the run's example mesh explained against its own class
    by the fold model that tested it (:attr:`EvaluationRun.example_model`).

    Parameters
    ----------
    run : EvaluationRun

    Returns
    -------
    ExplainExample or None
        ``None`` when the run kept no model (cross-collection, no RMVM method with an
        eigenvector term) or the mesh cannot be explained (logged as a warning).
    """
    from rmvm.evaluation.report import ExplainExample

    kept = run.example_model
    if kept is None:
        return None
    i = kept.index
    name = Path(run.paths[i]).name
    try:
        explanation = explain(load_mesh(run.paths[i]), kept.classifier, run.labels[i],
                              spectrum=run.spectra[i])
    except (RMVMError, ValueError) as exc:
        logger.warning("report: the explain view of %s is left out: %s", name, exc)
        return None
    where = (f"fold {kept.fold + 1} of {kept.n_folds}" if kept.n_folds
             else "the few-shot split") + f" of repeat {kept.repeat + 1}"
    context = (f"{name} (class {run.labels[i]}) was tested in {where}; it is explained "
               f"against its own class by the {kept.method} model of that fold, fitted "
               "without it (no other fit).")
    return ExplainExample(explanation, name, context)


def report_examples(spectra: Sequence[Spectrum], labels: Sequence[str], paths: Sequence[Path],
                    classifier: RMVMClassifier):
    """The report's two illustrations, from the first class of the collection.

    Density: that class's model fitted on all its meshes (the paper's Fig. 2).
    Correspondence (the paper's Fig. 1): its first two meshes; every vertex of the second
    takes the value of its match on the first under :func:`rmvm.correspondence.correspond`
    (dense, orientation-preserving: not the mirror image). Meshes too small for its 60
    eigenpairs fall back to the map the classifier's matching induces (each vertex's
    nearest neighbour in the aligned spectral embedding).

    Returns
    -------
    (DensityExample, CorrespondenceExample or None)
        ``None`` when the first class has one mesh.
    """
    from rmvm.evaluation.report import CorrespondenceExample, DensityExample

    members = [int(i) for i in example_members(labels)]
    first = str(labels[members[0]])
    clf = _copy(classifier)
    # the density figure is the clean Gaussian, which is the damage mixture's clean part:
    # fit it as such (no damage profiles are at hand here, and none are needed)
    clean = {"eigen_model": "pooled"} if clf.eigen_model == "damage" else {}
    clf.set_params(terms="both", **clean)._fit(
        [spectra[i] for i in members], [first] * len(members), extra_X=None, extra_y=None,
        damage=None, min_classes=1)
    model = clf.models_[0]
    density = DensityExample(
        label=first, gamma_shape=model.gamma.shape, gamma_scale=model.gamma.scale,
        train_distances=model.train_distances, mu=model.eigen.mu, sigma=model.eigen.sigma,
        train_eigenvalues=np.stack([spectra[i].eigenvalues[: clf.n_eigs] for i in members]))
    if len(members) < 2:
        return density, None
    a, b = (spectra[i].truncated(clf.n_eigs) for i in members[:2])
    mesh_a, mesh_b = (load_mesh(paths[i]) for i in members[:2])
    k = min(1, clf.n_eigs - 1)
    name_a, name_b = (Path(paths[i]).name for i in members[:2])
    try:  # the dense, orientation-preserving map (issue 15) ...
        nearest = correspond(mesh_b, mesh_a).map
        how = "rmvm.correspond (orientation-preserving dense map)"
    except (RMVMError, ValueError) as exc:  # ... unless the meshes are too small for it
        logger.info("report: correspond(%s, %s) failed (%s); the figure shows the "
                    "classification matching's map", name_b, name_a, exc)
        matcher = clf.matcher()
        rot = matcher.match(matcher.view(embedding_of(b)),
                            matcher.view(embedding_of(a))).rotation
        nearest = point_map(b.eigenvectors @ rot, a.eigenvectors)
        how = f"the {matcher.name} matching"
    corr = CorrespondenceExample(
        vertices_a=mesh_a.vertices, faces_a=mesh_a.faces, values_a=a.eigenvectors[:, k],
        vertices_b=mesh_b.vertices, faces_b=mesh_b.faces,
        values_b=a.eigenvectors[nearest, k], matches_b=nearest,
        title=f"eigenvector {k + 1} of {name_a} and its transfer to {name_b} through {how}",
        label_a=f"A ({name_a}): eigenvector {k + 1}",
        label_b=f"B ({name_b}): transferred through the correspondence")
    return density, corr
