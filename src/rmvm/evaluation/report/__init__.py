"""Evaluation reports: figures (PNG), numbers (JSON) and a Markdown summary.

:func:`write_report` fills a folder with

``results.json``
    Every number: the settings, each method's summary (mAP, accuracy, per-class AP,
    confusion matrix, mesh-as-query retrieval measures, per-repeat values) and the averaged
    precision-recall curves. Plain JSON (NaN written as ``null``).
``summary.md``
    A title, the settings, one table row per method, the figures with captions, and any
    extra Markdown sections given by the caller.
``index.html``
    The same as one self-contained page (:mod:`.html`): the tables, per test set and per
    class results, the confusion matrices, every figure embedded, the explain view of one
    mesh, and a small interactive 3D viewer of the example meshes coloured by the
    correspondence and by the explain residual (inline JavaScript, no network).
PNG figures
    ``pr_curves.png``, ``per_class_ap.png``, ``confusion_<method>.png``, ``densities.png``,
    ``correspondence.png``, ``correspondence_curves.png`` (correspondence quality against
    ground truth, :mod:`rmvm.evaluation.correspondence`), made by the ``plot_*`` functions
    of :mod:`.figures` and :mod:`.mesh_views` (also usable alone), and ``explain.png``
    (:func:`rmvm.explanation.plot_explanation`).

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never
through :mod:`matplotlib.pyplot`, so nothing depends on a display or on global state and
reports can be written from threads or worker processes. matplotlib is an optional
dependency (``pip install 'rmvm[report]'``), imported only when a figure is drawn:
importing this package, and :func:`interpolated_precision`, work without it.

Precision-recall curves
-----------------------
Each model-as-query ranking (:class:`QueryRecord`) gives precision and recall at every
distinct score threshold (tied scores form one threshold, as in
:func:`rmvm.evaluation.metrics.average_precision`). The *interpolated* precision at recall
level ``r`` is the largest precision at any threshold whose recall is at least ``r``
(:func:`interpolated_precision`). For each method these are averaged over the queries of each
repeat, then the mean and the (population) standard deviation over repeats are plotted
(:func:`precision_recall_curves`).

Modules
-------
:mod:`.records`
    The inputs: :class:`QueryRecord`, :class:`MethodSummary`, :class:`DensityExample`,
    :class:`CorrespondenceExample`, :class:`ExplainExample`.
:mod:`.curves`
    Precision-recall curves (numpy only).
:mod:`.figures`, :mod:`.mesh_views`
    The figures (matplotlib, imported when drawing).
:mod:`.summary`
    The Markdown tables, ``summary.md`` and ``results.json``.
:mod:`.html`
    ``index.html``.
"""

from __future__ import annotations

import functools
import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rmvm._json import jsonable
from rmvm.evaluation.report._plotting import _mpl, _palette
from rmvm.evaluation.report.curves import (
    STANDARD_RECALL_LEVELS,
    PrecisionRecallCurve,
    interpolated_precision,
    precision_recall_curves,
)
from rmvm.evaluation.report.figures import (
    plot_confusion,
    plot_correspondence_curves,
    plot_densities,
    plot_per_class_ap,
    plot_precision_recall,
)
from rmvm.evaluation.report.html import write_html
from rmvm.evaluation.report.mesh_views import plot_correspondence
from rmvm.evaluation.report.records import (
    CorrespondenceExample,
    DensityExample,
    ExplainExample,
    MethodSummary,
    QueryRecord,
)
from rmvm.evaluation.report.summary import (
    _slug,
    best_summary,
    correspondence_table,
    explain_caption,
    results_json,
    results_table,
    summary_markdown,
)

__all__ = [
    "CorrespondenceExample",
    "DensityExample",
    "ExplainExample",
    "MethodSummary",
    "PrecisionRecallCurve",
    "QueryRecord",
    "STANDARD_RECALL_LEVELS",
    "interpolated_precision",
    "plot_confusion",
    "correspondence_table",
    "plot_correspondence",
    "plot_correspondence_curves",
    "plot_densities",
    "plot_per_class_ap",
    "plot_precision_recall",
    "precision_recall_curves",
    "results_table",
    "write_html",
    "write_report",
]

logger = logging.getLogger(__name__)


def write_report(
    directory: str | Path,
    summaries: Sequence[MethodSummary],
    records: Sequence[QueryRecord],
    *,
    title: str,
    settings: Mapping[str, Any],
    density: DensityExample | None = None,
    correspondence: CorrespondenceExample | None = None,
    correspondence_curves: Sequence[Any] | None = None,
    explanation: ExplainExample | None = None,
    extra_tables: Mapping[str, str] | None = None,
    max_confusions: int = 3,
) -> Path:
    """Write ``results.json``, the figures, ``summary.md`` and ``index.html`` into ``directory``.

    Parameters
    ----------
    directory : str or Path
        Created if needed; existing files of the same names are overwritten.
    summaries : sequence of MethodSummary
        One per method, in the order of the table.
    records : sequence of QueryRecord
        Model-as-query rankings for the precision-recall curves (may be empty: no curve).
    title : str
    settings : mapping
        How the evaluation was run (dataset, folds, repeats, seed, laplacian...); written to
        both files.
    density : DensityExample, optional
        Adds ``densities.png``.
    correspondence : CorrespondenceExample, optional
        Adds ``correspondence.png`` and the 3D viewer of ``index.html``.
    correspondence_curves : sequence of CorrespondenceResult, optional
        Correspondence quality against ground truth
        (:func:`rmvm.evaluation.correspondence.evaluate_correspondence`): adds
        ``correspondence_curves.png``, a "Correspondence quality" table and the mean curves
        under ``correspondence_curves`` in ``results.json``.
    explanation : ExplainExample, optional
        Adds ``explain.png``, the explain section and the viewer's ``explain`` colouring
        of ``index.html``, and :meth:`ExplainExample.to_dict` under ``explanation`` in
        ``results.json``.
    extra_tables : mapping of str to str, optional
        Section title to Markdown body, appended verbatim.
    max_confusions : int
        With at most this many methods, one confusion matrix per method; otherwise only the
        best-mAP method's.

    Returns
    -------
    Path
        ``directory / "summary.md"``.

    Notes
    -----
    A figure that cannot be drawn (degenerate input) is left out with a warning on the
    ``rmvm.evaluation.report`` logger and recorded under ``figure_errors`` in
    ``results.json``; a missing matplotlib raises ImportError before anything is written.
    """
    _mpl()  # fail early, with the install hint
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    summaries = list(summaries)
    curves = precision_recall_curves(records) if records else {}
    curves_c = list(correspondence_curves or [])
    drawn = _Figures(out)
    _draw_score_figures(drawn, summaries, records, curves, max_confusions)
    _draw_example_figures(drawn, density, correspondence, curves_c, explanation)
    results = results_json(
        title=title, settings=settings, summaries=summaries, curves=curves,
        figures=drawn.figures, seconds=drawn.seconds, errors=drawn.errors, density=density,
        correspondence_curves=curves_c, explanation=explanation,
    )
    (out / "results.json").write_text(
        json.dumps(jsonable(results), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    path = out / "summary.md"
    path.write_text(summary_markdown(
        title=title, settings=settings, summaries=summaries, figures=drawn.figures,
        errors=drawn.errors, correspondence_curves=curves_c, extra_tables=extra_tables,
    ), encoding="utf-8")
    write_html(out, title=title, settings=settings, summaries=summaries,
               figures=drawn.figures, errors=drawn.errors, correspondence_curves=curves_c,
               extra_tables=extra_tables, correspondence=correspondence,
               explanation=explanation)
    return path


class _Figures:
    """The figures of one report: those drawn (with their times) and those that failed."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.figures: list[tuple[str, str, str]] = []  # (file, alt text, caption)
        self.errors: dict[str, str] = {}
        self.seconds: dict[str, float] = {}

    def draw(self, name: str, alt: str, caption: str, draw: Callable[[Path], Any]) -> None:
        """Draw ``directory / name``; a failure is logged and recorded, never raised."""
        t0 = time.perf_counter()
        try:
            draw(self.directory / name)
        except Exception as err:  # one bad figure should not lose the whole report
            logger.warning("report figure %s not drawn: %s", name, err)
            self.errors[name] = f"{type(err).__name__}: {err}"
            return
        self.seconds[name] = round(time.perf_counter() - t0, 3)
        self.figures.append((name, alt, caption))


def _draw_score_figures(
    drawn: _Figures,
    summaries: list[MethodSummary],
    records: Sequence[QueryRecord],
    curves: Mapping[str, PrecisionRecallCurve],
    max_confusions: int,
) -> None:
    """``pr_curves.png``, ``per_class_ap.png`` and the confusion matrices."""
    methods = [s.method for s in summaries]
    methods += list(dict.fromkeys(r.method for r in records if r.method not in methods))
    colors = _palette(methods)
    if curves:
        n_rep = max(c.n_repeats for c in curves.values())
        drawn.draw("pr_curves.png", "Precision-recall curves",
                   "Interpolated precision at 11 recall levels, class model as query: "
                   "averaged over the queries of each repeat, then over repeats"
                   + (f" (band: ±1 std over {n_rep} repeats)." if n_rep > 1 else "."),
                   lambda p: plot_precision_recall(p, records, colors=colors))
    if not summaries:
        return
    drawn.draw("per_class_ap.png", "Average precision per class",
               "Average precision of each class model as query, per method"
               " (error bars: std over repeats).",
               lambda p: plot_per_class_ap(p, summaries, colors=colors))
    best = best_summary(summaries)
    chosen = summaries if len(summaries) <= max_confusions else [best]
    for s in chosen:
        drawn.draw(f"confusion_{_slug(s.method)}.png", f"Confusion matrix of {s.method}",
                   f"Confusion matrix of {s.method}"
                   + (" (best mAP)" if s is best and len(summaries) > 1 else "")
                   + ": counts summed over repeats; colour is the share of each true class.",
                   functools.partial(plot_confusion, summary=s))


def _draw_example_figures(
    drawn: _Figures,
    density: DensityExample | None,
    correspondence: CorrespondenceExample | None,
    curves_c: Sequence[Any],
    explanation: ExplainExample | None,
) -> None:
    """``densities.png``, ``correspondence.png``, ``correspondence_curves.png`` and
    ``explain.png``."""
    if density is not None:
        drawn.draw("densities.png", f"Learnt densities of class {density.label}",
                   f"Class {density.label}: Gamma density of the squared eigenvector "
                   "distance d² (left) and log-normal densities of eigenvalues (right); dots "
                   "and ticks are the training meshes.", lambda p: plot_densities(p, density))
    if correspondence is not None:
        drawn.draw("correspondence.png", "Recovered correspondence",
                   f"{correspondence.title}: left coloured by the function, right by the same "
                   "function transferred through the correspondence (same colours = matched).",
                   lambda p: plot_correspondence(p, correspondence))
    if curves_c:
        n_pairs = max(len(r.pairs) for r in curves_c)
        drawn.draw("correspondence_curves.png", "Correspondence quality",
                   f"Fraction of query vertices whose match lies within geodesic radius r of "
                   f"the true partner (Kim et al. 2011), {n_pairs} seeded same-class pairs; "
                   "dotted: the left/right mirrored partner also counted as correct.",
                   lambda p: plot_correspondence_curves(p, curves_c))
    if explanation is not None:
        drawn.draw("explain.png", f"Where {explanation.name} departs from its class",
                   explain_caption(explanation),
                   lambda p: _plot_explanation(p, explanation))


def _plot_explanation(path: Path, example: ExplainExample) -> Path:
    from rmvm.explanation import plot_explanation  # the classifier: only when explaining

    return plot_explanation(example.explanation, path, top=example.top)
