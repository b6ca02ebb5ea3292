"""Evaluation reports: figures (PNG), numbers (JSON) and a Markdown summary.

:func:`write_report` fills a folder with

``results.json``
    Every number: the settings, each method's summary (mAP, accuracy, per-class AP,
    confusion matrix, mesh-as-query retrieval measures, per-repeat values) and the averaged
    precision-recall curves. Plain JSON (NaN written as ``null``).
``summary.md``
    A title, the settings, one table row per method, the figures with captions, and any
    extra Markdown sections given by the caller.
PNG figures
    ``pr_curves.png``, ``per_class_ap.png``, ``confusion_<method>.png``, ``densities.png``,
    ``correspondence.png``, ``correspondence_curves.png`` (correspondence quality against
    ground truth, :mod:`rmvm.evaluation.correspondence`), made by the ``plot_*`` functions
    below (also usable alone).

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never
through :mod:`matplotlib.pyplot`, so nothing depends on a display or on global state and
reports can be written from threads or worker processes. matplotlib is an optional
dependency (``pip install 'rmvm[report]'``), imported only when a figure is drawn:
importing this module, and :func:`interpolated_precision`, work without it.

Precision-recall curves
-----------------------
Each model-as-query ranking (:class:`QueryRecord`) gives precision and recall at every
distinct score threshold (tied scores form one threshold, as in
:func:`rmvm.evaluation.metrics.average_precision`). The *interpolated* precision at recall
level ``r`` is the largest precision at any threshold whose recall is at least ``r``
(:func:`interpolated_precision`). For each method these are averaged over the queries of each
repeat, then the mean and the (population) standard deviation over repeats are plotted
(:func:`precision_recall_curves`).
"""

from __future__ import annotations

import json
import logging
import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rmvm._imports import import_optional
from rmvm._json import jsonable
from rmvm.evaluation.metrics import average_precision

__all__ = [
    "CorrespondenceExample",
    "DensityExample",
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
    "write_report",
]

logger = logging.getLogger(__name__)

#: The 11 standard recall levels 0, 0.1, ..., 1.
STANDARD_RECALL_LEVELS: np.ndarray = np.linspace(0.0, 1.0, 11)
STANDARD_RECALL_LEVELS.setflags(write=False)

_DPI = 120
_EXTRA = "report"
_RECALL_EPS = 1e-12


# --------------------------------------------------------------------------------------------
# input records
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class QueryRecord:
    """One model-as-query ranking: the class model ``query`` ranks a fold's test meshes.

    Attributes
    ----------
    method : str
        Name of the method that produced the scores.
    repeat : int
        Index of the repeat (seed) of the protocol.
    query : str
        Class label of the querying model.
    scores : numpy.ndarray, shape (n_items,), float
        Score of each ranked mesh; higher ranks first.
    relevant : numpy.ndarray, shape (n_items,), bool
        Whether each ranked mesh belongs to class ``query``.
    """

    method: str
    repeat: int
    query: str
    scores: np.ndarray
    relevant: np.ndarray

    @classmethod
    def from_outcomes(cls, method: str, outcomes: Sequence[Any]) -> list[QueryRecord]:
        """Records from objects with ``repeat``, ``query``, ``scores`` and ``relevant``.

        Parameters
        ----------
        method : str
        outcomes : sequence
            E.g. ``EvaluationResult.queries`` of :mod:`rmvm.evaluation.protocol`.

        Returns
        -------
        list of QueryRecord
        """
        return [
            cls(method, int(o.repeat), str(o.query), np.asarray(o.scores, dtype=np.float64),
                np.asarray(o.relevant, dtype=bool))
            for o in outcomes
        ]


@dataclass(frozen=True, eq=False)
class MethodSummary:
    """The evaluation numbers of one method. Percentages are in ``[0, 100]``.

    Attributes
    ----------
    method : str
    map, map_std : float
        Model-as-query mean average precision and its standard deviation over repeats.
    accuracy, accuracy_std : float
        Classification accuracy and its standard deviation over repeats.
    classes : list of str, length C
    confusion : numpy.ndarray, shape (C, C), int
        Counts summed over repeats; rows are true classes, columns predicted ones.
    ap_per_class : numpy.ndarray, shape (C,), float
        Mean AP (percent) of each class model as query (NaN if never queried).
    ap_per_class_std : numpy.ndarray, shape (C,), float
        Standard deviation of ``ap_per_class`` over repeats.
    retrieval : dict or None
        Mesh-as-query measures as :func:`rmvm.evaluation.retrieval.retrieval_measures`
        returns them (``nn``, ``ft``, ``st``, ``dcg``, ``map``; any other keys are
        kept in ``results.json``).
    per_repeat : list of dict
        Optional per-repeat values, e.g. ``{"seed", "map", "accuracy"}``.
    """

    method: str
    map: float
    map_std: float
    accuracy: float
    accuracy_std: float
    classes: list[str]
    confusion: np.ndarray
    ap_per_class: np.ndarray
    ap_per_class_std: np.ndarray
    retrieval: dict | None = None
    per_repeat: list[dict] = field(default_factory=list)

    @classmethod
    def from_result(cls, result: Any, *, method: str | None = None,
                    retrieval: dict | None = None) -> MethodSummary:
        """Summary of an ``EvaluationResult`` (:mod:`rmvm.evaluation.protocol`).

        Parameters
        ----------
        result : EvaluationResult
            Anything with its attributes (``map``, ``map_std``, ``accuracy``,
            ``accuracy_std``, ``classes``, ``confusion``, ``ap_per_class``, optionally
            ``ap_per_class_std``, ``per_repeat``, ``method``).
        method : str, optional
            Name shown in the report; default ``result.method``.
        retrieval : dict, optional
            Mesh-as-query measures.

        Returns
        -------
        MethodSummary
        """
        ap = np.asarray(result.ap_per_class, dtype=np.float64)
        std = getattr(result, "ap_per_class_std", None)
        return cls(
            method=str(method if method is not None else getattr(result, "method", "method")),
            map=float(result.map), map_std=float(result.map_std),
            accuracy=float(result.accuracy), accuracy_std=float(result.accuracy_std),
            classes=[str(c) for c in result.classes],
            confusion=np.asarray(result.confusion, dtype=np.int64),
            ap_per_class=ap,
            ap_per_class_std=np.zeros_like(ap) if std is None else np.asarray(std, float),
            retrieval=None if retrieval is None else dict(retrieval),
            per_repeat=[dict(d) for d in getattr(result, "per_repeat", []) or []],
        )

    def to_dict(self) -> dict:
        """JSON-plain form (lists and floats; per-class values keyed by class)."""
        std = np.asarray(self.ap_per_class_std, dtype=np.float64)
        return jsonable({
            "method": self.method,
            "map": self.map, "map_std": self.map_std,
            "accuracy": self.accuracy, "accuracy_std": self.accuracy_std,
            "classes": list(self.classes),
            "confusion": np.asarray(self.confusion).tolist(),
            "ap_per_class": dict(zip(self.classes, np.asarray(self.ap_per_class, float),
                                     strict=True)),
            "ap_per_class_std": dict(zip(self.classes, std, strict=True)),
            "retrieval": self.retrieval,
            "per_repeat": self.per_repeat,
        })


@dataclass(frozen=True, eq=False)
class DensityExample:
    """A class model's learnt densities, with the training values they were fitted to.

    Attributes
    ----------
    label : str
        Class label.
    gamma_shape, gamma_scale : float
        Gamma density of the squared eigenvector distance ``d^2`` (shape ``k``, scale
        ``theta``: mean ``k * theta``).
    train_distances : numpy.ndarray, shape (N,)
        ``d^2`` of the N training meshes to the class centroid.
    mu, sigma : numpy.ndarray, shape (p,)
        Log-normal parameters per eigenvalue index: ``log(lambda_i) ~ N(mu_i, sigma_i^2)``.
    train_eigenvalues : numpy.ndarray, shape (N, p)
        Eigenvalues of the training meshes (index 0 is ``lambda_1``, the first non-zero one).
    """

    label: str
    gamma_shape: float
    gamma_scale: float
    train_distances: np.ndarray
    mu: np.ndarray
    sigma: np.ndarray
    train_eigenvalues: np.ndarray


@dataclass(frozen=True, eq=False)
class CorrespondenceExample:
    """Two meshes coloured so that a correspondence can be judged by eye.

    Mesh A is coloured by a function (e.g. an eigenvector); mesh B by the same function
    transferred through the recovered correspondence. NaN values are drawn grey.

    Attributes
    ----------
    vertices_a : numpy.ndarray, shape (n, 3)
    faces_a : numpy.ndarray, shape (m, 3), int
    values_a : numpy.ndarray, shape (n,)
    vertices_b : numpy.ndarray, shape (k, 3)
    faces_b : numpy.ndarray, shape (l, 3), int
    values_b : numpy.ndarray, shape (k,)
    title : str
    label_a, label_b : str
        Captions of the two views.
    """

    vertices_a: np.ndarray
    faces_a: np.ndarray
    values_a: np.ndarray
    vertices_b: np.ndarray
    faces_b: np.ndarray
    values_b: np.ndarray
    title: str
    label_a: str = "A: function"
    label_b: str = "B: transferred through the correspondence"


# --------------------------------------------------------------------------------------------
# precision-recall (pure numpy)
# --------------------------------------------------------------------------------------------


def interpolated_precision(
    scores: np.ndarray, relevant: np.ndarray, levels: np.ndarray = STANDARD_RECALL_LEVELS
) -> np.ndarray:
    """Interpolated precision of one ranking at the given recall levels.

    ``P_interp(r) = max { P_k : R_k >= r }`` over the distinct score thresholds ``k`` (items
    ranked by decreasing score; tied items enter together), where ``P_k`` and ``R_k`` are
    the precision and recall of the items scoring at least threshold ``k``.

    Parameters
    ----------
    scores : array_like, shape (n_items,)
        Higher ranks first.
    relevant : array_like of bool, shape (n_items,)
        At least one true.
    levels : array_like, shape (L,)
        Recall levels in ``[0, 1]`` (default: 0, 0.1, ..., 1).

    Returns
    -------
    numpy.ndarray, shape (L,)
        In ``[0, 1]``; non-increasing in the recall level.

    Raises
    ------
    ValueError
        When the shapes differ or no item is relevant.
    """
    levels = np.asarray(levels, dtype=np.float64).ravel()
    precision, recall = _pr_points(scores, relevant)
    # running maximum from the right: best precision at recall >= R_k
    best = np.maximum.accumulate(precision[::-1])[::-1]
    idx = np.searchsorted(recall, levels - _RECALL_EPS, side="left")
    out = np.zeros(levels.shape)
    ok = idx < recall.size
    out[ok] = best[idx[ok]]
    return out


def _pr_points(scores: np.ndarray, relevant: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Precision and recall at each distinct score threshold, by decreasing score."""
    scores = np.asarray(scores, dtype=np.float64).ravel()
    relevant = np.asarray(relevant, dtype=bool).ravel()
    if scores.shape != relevant.shape:
        raise ValueError(f"scores {scores.shape} and relevant {relevant.shape} differ in shape")
    n_pos = int(relevant.sum())
    if n_pos == 0:
        raise ValueError("interpolated precision needs at least one relevant item")
    order = np.argsort(-scores, kind="stable")
    s, rel = scores[order], relevant[order]
    tp = np.cumsum(rel)
    # last index of each group of tied scores = one threshold
    ends = np.r_[np.flatnonzero(s[1:] != s[:-1]), s.size - 1]
    return tp[ends] / (ends + 1.0), tp[ends] / float(n_pos)


@dataclass(frozen=True, eq=False)
class PrecisionRecallCurve:
    """A method's interpolated precision averaged over queries, then over repeats.

    Attributes
    ----------
    method : str
    levels : numpy.ndarray, shape (L,)
    precision : numpy.ndarray, shape (L,)
        Mean over repeats of the per-repeat mean over queries.
    precision_std : numpy.ndarray, shape (L,)
        Population standard deviation over repeats (zeros with one repeat).
    map : float
        Mean average precision (percent) over all queries.
    n_repeats, n_queries : int
    """

    method: str
    levels: np.ndarray
    precision: np.ndarray
    precision_std: np.ndarray
    map: float
    n_repeats: int
    n_queries: int

    def to_dict(self) -> dict:
        """JSON-plain form."""
        return jsonable({
            "levels": self.levels, "precision": self.precision,
            "precision_std": self.precision_std, "map": self.map,
            "n_repeats": self.n_repeats, "n_queries": self.n_queries,
        })


def precision_recall_curves(
    records: Sequence[QueryRecord], levels: np.ndarray = STANDARD_RECALL_LEVELS
) -> dict[str, PrecisionRecallCurve]:
    """Average interpolated precision per method (queries within a repeat, then repeats).

    Queries without any relevant item are skipped.

    Parameters
    ----------
    records : sequence of QueryRecord
    levels : array_like, shape (L,)

    Returns
    -------
    dict of str to PrecisionRecallCurve
        In order of first appearance of each method in ``records``.
    """
    levels = np.asarray(levels, dtype=np.float64)
    grouped: dict[str, dict[int, list[np.ndarray]]] = {}
    aps: dict[str, list[float]] = {}
    for rec in records:
        rel = np.asarray(rec.relevant, dtype=bool)
        if not rel.any():
            continue
        grouped.setdefault(rec.method, {}).setdefault(int(rec.repeat), []).append(
            interpolated_precision(rec.scores, rel, levels))
        aps.setdefault(rec.method, []).append(average_precision(rel, rec.scores))
    curves = {}
    for method, by_repeat in grouped.items():
        per_repeat = np.array([np.mean(v, axis=0) for _, v in sorted(by_repeat.items())])
        curves[method] = PrecisionRecallCurve(
            method=method, levels=levels.copy(), precision=per_repeat.mean(axis=0),
            precision_std=per_repeat.std(axis=0), map=100.0 * float(np.mean(aps[method])),
            n_repeats=len(by_repeat), n_queries=len(aps[method]),
        )
    return curves


# --------------------------------------------------------------------------------------------
# matplotlib plumbing
# --------------------------------------------------------------------------------------------


def _mpl():
    """``(Figure, FigureCanvasAgg)``, or ImportError with the install hint."""
    figure = import_optional("matplotlib.figure", _EXTRA)
    agg = import_optional("matplotlib.backends.backend_agg", _EXTRA)
    return figure.Figure, agg.FigureCanvasAgg


def _new_figure(figsize: tuple[float, float], layout: str | None = None):
    Figure, FigureCanvasAgg = _mpl()
    fig = Figure(figsize=figsize, dpi=_DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, format="png", facecolor="white")
    return path


def _palette(methods: Sequence[str]) -> dict[str, Any]:
    colors = import_optional("matplotlib", _EXTRA).colormaps["tab10"].colors
    return {m: colors[i % len(colors)] for i, m in enumerate(methods)}


def _tick_labels(ax, axis: str, labels: Sequence[str]) -> None:
    """Class labels on an axis, rotated when they would collide."""
    ticks = np.arange(len(labels))
    longest = max((len(s) for s in labels), default=0)
    if axis == "x":
        ax.set_xticks(ticks)
        if longest > 3 or len(labels) > 15:
            ax.set_xticklabels(labels, rotation=45 if longest > 3 else 90,
                               ha="right" if longest > 3 else "center",
                               rotation_mode="anchor" if longest > 3 else "default")
        else:
            ax.set_xticklabels(labels)
    else:
        ax.set_yticks(ticks)
        ax.set_yticklabels(labels)


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------


def plot_precision_recall(
    path: str | Path,
    records: Sequence[QueryRecord],
    *,
    levels: np.ndarray = STANDARD_RECALL_LEVELS,
    colors: Mapping[str, Any] | None = None,
    title: str = "Precision-recall (class model as query)",
) -> Path:
    """Interpolated precision-recall curves, one per method, with a ±1 std band over repeats.

    Parameters
    ----------
    path : str or Path
        PNG to write (parent folders are created).
    records : sequence of QueryRecord
        All rankings of all methods and repeats.
    levels : array_like
        Recall levels (default 11 standard levels).
    colors : mapping of method to colour, optional
    title : str

    Returns
    -------
    Path
    """
    curves = precision_recall_curves(records, levels)
    if not curves:
        raise ValueError("no query with a relevant item: nothing to plot")
    colors = dict(_palette(list(curves))) | dict(colors or {})
    fig = _new_figure((6.4, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    for method, c in curves.items():
        col = colors[method]
        label = f"{method} (mAP {c.map:.1f}%)"
        if c.n_repeats > 1:
            label = f"{method} (mAP {c.map:.1f}%, {c.n_repeats} repeats)"
            ax.fill_between(c.levels, np.clip(c.precision - c.precision_std, 0, 1),
                            np.clip(c.precision + c.precision_std, 0, 1), color=col,
                            alpha=0.2, linewidth=0)
        ax.plot(c.levels, c.precision, "-o", color=col, markersize=3.5, linewidth=1.8,
                label=label)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall")
    ax.set_ylabel("interpolated precision")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=9, framealpha=0.9)
    fig.tight_layout()
    return _save(fig, path)


def plot_confusion(path: str | Path, summary: MethodSummary) -> Path:
    """Confusion matrix: counts annotated, colours normalised per row (true class).

    Parameters
    ----------
    path : str or Path
    summary : MethodSummary

    Returns
    -------
    Path
    """
    counts = np.asarray(summary.confusion)
    C = counts.shape[0]
    if counts.shape != (C, C) or C != len(summary.classes):
        raise ValueError(f"confusion {counts.shape} does not match {len(summary.classes)} classes")
    rows = counts.sum(axis=1, keepdims=True)
    share = np.divide(counts, rows, out=np.zeros(counts.shape), where=rows > 0)
    cell = 0.42 if C <= 15 else 0.3 if C <= 50 else max(0.12, 15.0 / C)  # inches
    longest = max((len(c) for c in summary.classes), default=0)
    margin = 1.6 + 0.065 * min(longest, 30)  # room for tick labels
    side = max(4.5, cell * C + margin)
    fig = _new_figure((side + 1.1, side + 0.4))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0, interpolation="nearest")
    fs = 10.0 if C <= 15 else 8.0 if C <= 50 else 6.0
    if C <= 50:
        annotate_zeros = C <= 15  # otherwise empty cells stay blank
        for i, j in zip(*np.nonzero(counts if not annotate_zeros else np.ones_like(counts)),
                        strict=True):
            v = int(counts[i, j])
            ax.text(j, i, str(v), ha="center", va="center", fontsize=fs - 1.5,
                    color="white" if share[i, j] > 0.55 else ("#999999" if v == 0 else "black"))
    _tick_labels(ax, "x", summary.classes)
    _tick_labels(ax, "y", summary.classes)
    ax.tick_params(labelsize=fs)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    ax.set_title(f"{summary.method}: confusion matrix\naccuracy "
                 f"{summary.accuracy:.1f} ± {summary.accuracy_std:.1f}%  "
                 f"({int(counts.sum())} tests)")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    cb.set_label("share of the true class's meshes")
    fig.tight_layout()
    return _save(fig, path)


def plot_per_class_ap(
    path: str | Path,
    summaries: Sequence[MethodSummary],
    *,
    colors: Mapping[str, Any] | None = None,
) -> Path:
    """Per-class average precision: grouped bars (one per method) with std error bars.

    Classes are the union over the summaries, in order of first appearance; a class a
    method did not evaluate has no bar for it.

    Parameters
    ----------
    path : str or Path
    summaries : sequence of MethodSummary
    colors : mapping of method to colour, optional

    Returns
    -------
    Path
    """
    if not summaries:
        raise ValueError("no method summary to plot")
    classes: list[str] = []
    for s in summaries:
        classes += [c for c in s.classes if c not in classes]
    C, M = len(classes), len(summaries)
    colors = dict(_palette([s.method for s in summaries])) | dict(colors or {})
    n_rows = -(-C // max(4, 40 // (M + 1)))  # many classes wrap onto several rows
    per_row = -(-C // n_rows)  # balanced rows
    cols = min(C, per_row)
    longest = max((len(c) for c in classes), default=0)
    label_h = 0.3 if longest <= 3 and cols <= 15 else 0.3 + 0.06 * min(longest, 30)
    width = min(max(6.4, 0.18 * cols * M + 0.35 * cols + 2.0), 16.0)
    fig = _new_figure((width, 0.9 + n_rows * (2.9 + label_h)), layout="constrained")
    axes = fig.subplots(n_rows, 1, squeeze=False)[:, 0]
    bar = 0.8 / M
    values = []
    for s in summaries:
        pos = {c: i for i, c in enumerate(s.classes)}
        ap = np.array([s.ap_per_class[pos[c]] if c in pos else np.nan for c in classes], float)
        std = np.array([s.ap_per_class_std[pos[c]] if c in pos else np.nan for c in classes],
                       float)
        values.append((ap, std))
    has_std = any(np.nan_to_num(std).any() for _, std in values)
    for r, ax in enumerate(axes):
        chunk = classes[r * per_row:(r + 1) * per_row]
        sl = slice(r * per_row, r * per_row + len(chunk))
        x = np.arange(len(chunk))
        for k, (s, (ap, std)) in enumerate(zip(summaries, values, strict=True)):
            ax.bar(x + (k - (M - 1) / 2) * bar, ap[sl], bar * 0.92,
                   yerr=np.nan_to_num(std[sl]), capsize=2 if cols * M <= 60 else 0,
                   color=colors[s.method], error_kw={"elinewidth": 0.8, "ecolor": "#333333"},
                   label=f"{s.method} (mAP {s.map:.1f}%)" if r == 0 else None)
        _tick_labels(ax, "x", chunk)
        ax.tick_params(axis="x", labelsize=9 if cols <= 20 else 8)
        ax.set_xlim(-0.6, cols - 0.4)
        ax.set_ylim(0, 105)
        ax.set_ylabel("AP (%)")
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    axes[-1].set_xlabel("class (model as query)")
    axes[0].set_title("Average precision per class" + (" (± std over repeats)" if has_std
                                                        else ""))
    fig.legend(loc="outside lower center", fontsize=9, ncols=min(M, 4), frameon=False)
    return _save(fig, path)


def plot_densities(
    path: str | Path, example: DensityExample, indices: Sequence[int] = (0, 1, 2)
) -> Path:
    """A class model's densities: Gamma of ``d^2`` (left), log-normals of eigenvalues (right).

    Training values are marked as rug ticks on the axis and as points on the curve.

    Parameters
    ----------
    path : str or Path
    example : DensityExample
    indices : sequence of int
        Eigenvalue indices (0-based; index 0 is ``lambda_1``); those beyond ``p`` are
        dropped.

    Returns
    -------
    Path
    """
    from scipy import stats

    mu = np.asarray(example.mu, dtype=np.float64).ravel()
    sigma = np.asarray(example.sigma, dtype=np.float64).ravel()
    lam = np.atleast_2d(np.asarray(example.train_eigenvalues, dtype=np.float64))
    d2 = np.asarray(example.train_distances, dtype=np.float64).ravel()
    idx = [int(i) for i in indices if 0 <= int(i) < mu.size]
    n = 1 + len(idx)
    fig = _new_figure((3.7 * n + 0.4, 3.6))
    axes = fig.subplots(1, n, squeeze=False)[0]
    curve, mark = "#1f4e9a", "#d1495b"

    def draw(ax, dist, xs, train, xlabel, title, cap_at_zero=False):
        ys = dist.pdf(xs)
        ax.plot(xs, ys, color=curve, linewidth=2, label="learnt density")
        ax.fill_between(xs, ys, color=curve, alpha=0.12, linewidth=0)
        train = train[np.isfinite(train)]
        if train.size:
            ax.plot(train, dist.pdf(train), "o", color=mark, markersize=4.5,
                    markeredgecolor="white", markeredgewidth=0.6,
                    label=f"training meshes (N={train.size})", zorder=3)
        top = float(np.nanmax(ys[np.isfinite(ys)])) if np.isfinite(ys).any() else 1.0
        if cap_at_zero:  # Gamma with shape < 1: pdf unbounded at 0
            inner = ys[(xs >= 0.03 * xs[-1]) & np.isfinite(ys)]
            top = float(inner.max()) if inner.size else top
        top = top if top > 0 else 1.0
        ax.set_ylim(-0.09 * top, 1.15 * top)
        if train.size:
            ax.plot(train, np.full(train.size, -0.045 * top), "|", color=mark,
                    markersize=9, markeredgewidth=1.4)
        ax.axhline(0, color="#888888", linewidth=0.6)
        ax.set_xlim(xs[0], xs[-1])
        ax.set_xlabel(xlabel)
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.25)

    # Gamma of d^2
    k, theta = float(example.gamma_shape), float(example.gamma_scale)
    g = stats.gamma(a=k, scale=theta)
    hi = float(g.ppf(0.999))
    if d2.size and np.isfinite(d2).any():
        hi = max(hi, 1.08 * float(np.nanmax(d2)))
    xs = np.linspace(0.0, hi, 400)
    xs[0] = 1e-6 * hi if k < 1 else 0.0
    draw(axes[0], g, xs, d2, r"$d^2$ (squared eigenvector distance)",
         f"Gamma of $d^2$: $k$={k:.3g}, $\\theta$={theta:.3g}", cap_at_zero=k < 1)
    axes[0].set_ylabel("density")
    axes[0].legend(fontsize=8, loc="upper right")

    for ax, i in zip(axes[1:], idx, strict=True):
        ln = stats.lognorm(s=float(sigma[i]), scale=math.exp(float(mu[i])))
        train = lam[:, i] if lam.shape[1] > i else np.array([])
        lo, hi = float(ln.ppf(0.0005)), float(ln.ppf(0.9995))
        if train.size and np.isfinite(train).any():
            span = float(np.nanmax(train) - np.nanmin(train))
            lo = min(lo, float(np.nanmin(train)) - 0.05 * span)
            hi = max(hi, float(np.nanmax(train)) + 0.05 * span)
        xs = np.linspace(max(lo, 0.0), hi, 400)
        draw(ax, ln, xs, train, f"$\\lambda_{{{i + 1}}}$",
             f"log-normal of $\\lambda_{{{i + 1}}}$: $\\mu$={mu[i]:.3g}, "
             f"$\\sigma$={sigma[i]:.2g}")
    fig.suptitle(f"Class {example.label}: learnt densities and training values", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _face_colors(values: np.ndarray, faces: np.ndarray, cmap, norm) -> np.ndarray:
    """RGBA per face from the mean of its vertex values (NaN vertices ignored; all-NaN grey)."""
    vals = np.asarray(values, dtype=np.float64)[faces]
    finite = np.isfinite(vals)
    cnt = finite.sum(axis=1)
    mean = np.divide(np.where(finite, vals, 0.0).sum(axis=1), cnt,
                     out=np.full(len(faces), np.nan), where=cnt > 0)
    rgba = cmap(norm(np.where(np.isfinite(mean), mean, 0.0)))
    rgba[~np.isfinite(mean)] = (0.75, 0.75, 0.75, 1.0)
    return rgba


def _view_direction(elev: float, azim: float) -> np.ndarray:
    """Unit vector from the scene towards the camera of an mplot3d view."""
    e, a = np.radians(elev), np.radians(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _screen_axes(elev: float, azim: float) -> np.ndarray:
    """Rows: the screen's right and up directions of an mplot3d view, shape (2, 3)."""
    e, a = np.radians(elev), np.radians(azim)
    return np.array([[-np.sin(a), np.cos(a), 0.0],
                     [-np.sin(e) * np.cos(a), -np.sin(e) * np.sin(a), np.cos(e)]])


def _to_plot_coords(vertices: np.ndarray, up: str) -> np.ndarray:
    """Rotate so that the mesh's ``up`` axis becomes mplot3d's z (a proper rotation)."""
    v = np.asarray(vertices, dtype=np.float64)
    if up == "z":
        return v
    if up == "y":  # (x, y, z) -> (x, -z, y): +90 degrees about x
        return np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    if up == "x":  # (x, y, z) -> (y, z, x): cyclic
        return np.column_stack([v[:, 1], v[:, 2], v[:, 0]])
    raise ValueError(f"up must be 'x', 'y' or 'z', got {up!r}")


def plot_correspondence(
    path: str | Path,
    example: CorrespondenceExample,
    *,
    up: str = "y",
    elev: float = 10.0,
    azim: float = -90.0,
    cmap: str | None = None,
) -> Path:
    """Two meshes side by side, coloured with one colormap and the same colour limits.

    Faces are coloured by the mean of their vertex values, with a simple two-sided
    Lambertian shading (computed per face, vectorised) so that the surface reads as 3D.
    Orthographic projection, equal aspect, axes off.

    Parameters
    ----------
    path : str or Path
    example : CorrespondenceExample
    up : {"y", "z", "x"}
        The meshes' up axis (FAUST, SHREC: ``"y"``).
    elev, azim : float
        mplot3d view angles after the ``up`` axis is turned to z; the defaults look at the
        ``+z`` side of a y-up mesh (the front of a FAUST body).
    cmap : str, optional
        Default ``"coolwarm"`` with limits symmetric about 0 when the values change sign
        (eigenvectors), otherwise ``"viridis"`` over their range.

    Returns
    -------
    Path
    """
    mpl = import_optional("matplotlib", _EXTRA)
    art3d = import_optional("mpl_toolkits.mplot3d.art3d", _EXTRA)
    import_optional("mpl_toolkits.mplot3d", _EXTRA)  # registers the "3d" projection
    colors_mod = import_optional("matplotlib.colors", _EXTRA)
    cm_mod = import_optional("matplotlib.cm", _EXTRA)

    va, vb = np.asarray(example.values_a, float), np.asarray(example.values_b, float)
    both = np.concatenate([va[np.isfinite(va)], vb[np.isfinite(vb)]])
    if both.size == 0:
        lo, hi = -1.0, 1.0
    else:
        lo, hi = float(np.percentile(both, 1)), float(np.percentile(both, 99))
    signed = lo < 0 < hi
    if signed:
        m = max(-lo, hi)
        lo, hi = -m, m
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    cmap_obj = mpl.colormaps[cmap or ("coolwarm" if signed else "viridis")]
    norm = colors_mod.Normalize(vmin=lo, vmax=hi, clip=True)
    light = _view_direction(elev, azim)
    light = light + np.array([0.0, 0.0, 0.35])  # a little from above
    light /= np.linalg.norm(light)

    side, top_in, bottom_in = 4.2, 0.55, 0.95  # inches: square panels, title, captions
    fig = _new_figure((2 * side, side + top_in + bottom_in))
    height = fig.get_figheight()
    screen = _screen_axes(elev, azim)
    panels = [
        (example.vertices_a, example.faces_a, va, example.label_a),
        (example.vertices_b, example.faces_b, vb, example.label_b),
    ]
    for k, (verts, faces, vals, label) in enumerate(panels):
        if len(vals) != len(verts):
            raise ValueError(f"{label}: {len(vals)} values for {len(verts)} vertices")
        ax = fig.add_axes((0.5 * k, bottom_in / height, 0.5, side / height), projection="3d")
        p = _to_plot_coords(verts, up)
        f = np.asarray(faces, dtype=np.int64)
        tri = p[f]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
        shade = 0.45 + 0.55 * np.abs(normals @ light)
        rgba = _face_colors(vals, f, cmap_obj, norm)
        rgba[:, :3] *= shade[:, None]
        # edges in the face colour hide the hairline seams Agg leaves between polygons
        coll = art3d.Poly3DCollection(tri, facecolors=rgba, edgecolors=rgba,
                                      linewidths=0.15)
        ax.add_collection3d(coll)
        mins, maxs = p.min(axis=0), p.max(axis=0)
        centre = (mins + maxs) / 2
        extent = np.maximum(maxs - mins, 1e-9 * float(np.max(maxs - mins)))
        ax.set_xlim(centre[0] - extent[0] / 2, centre[0] + extent[0] / 2)
        ax.set_ylim(centre[1] - extent[1] / 2, centre[1] + extent[1] / 2)
        ax.set_zlim(centre[2] - extent[2] / 2, centre[2] + extent[2] / 2)
        # equal aspect (box proportional to the data) and a zoom that makes the projected
        # mesh fill ~92% of the square panel: mplot3d scales the box to norm 1 ~ the panel
        onscreen = 2.0 * np.abs((p - centre) @ screen.T).max()
        ax.set_box_aspect(extent, zoom=0.92 * float(np.linalg.norm(extent)) / onscreen)
        ax.set_proj_type("ortho")
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        fig.text(0.25 + 0.5 * k, (bottom_in - 0.08) / height, label, ha="center", va="top",
                 fontsize=10)
    cax = fig.add_axes((0.3, 0.22 / height, 0.4, 0.16 / height))
    sm = cm_mod.ScalarMappable(norm=norm, cmap=cmap_obj)
    cb = fig.colorbar(sm, cax=cax, orientation="horizontal")
    cb.ax.tick_params(labelsize=8)
    fig.suptitle(example.title, fontsize=12, y=1 - 0.12 / height, va="top")
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------------


def plot_correspondence_curves(path: str | Path, results: Sequence[Any], *,
                               title: str | None = None) -> Path:
    """Kim et al. curves of correspondence quality, one line per strategy.

    Parameters
    ----------
    path : str or Path
    results : sequence of rmvm.evaluation.correspondence.CorrespondenceResult
        Each drawn as its mean curve (solid) and, where the mirrored ground truth exists,
        its symmetry-aware curve (dotted, same colour); the first result's random-map
        reference in grey when it was computed.
    title : str, optional
    """
    if not results:
        raise ValueError("no correspondence results to plot")
    fig = _new_figure((6.4, 4.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    colors = _palette([r.strategy for r in results])
    for res in results:
        color = colors[res.strategy]
        ax.plot(res.radii, res.mean_curve(), color=color, lw=1.8,
                label=f"{res.strategy}: AUC {res.auc():.3f} ({len(res.pairs)} pairs)")
        sym = res.mean_curve("symmetric")
        if np.isfinite(sym).any():
            ax.plot(res.radii, sym, color=color, lw=1.0, ls=":",
                    label=f"{res.strategy}, mirror partner counted: AUC "
                          f"{res.auc('symmetric'):.3f}")
    rand = results[0].mean_curve("random")
    if np.isfinite(rand).any():
        ax.plot(results[0].radii, rand, color="0.6", lw=1.0, label="random map")
    ax.set_xlabel("geodesic error r (unit-area target)")
    ax.set_ylabel("fraction of vertices with error ≤ r")
    ax.set_xlim(float(results[0].radii[0]), float(results[0].radii[-1]))
    ax.set_ylim(0.0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    if title:
        ax.set_title(title, fontsize=9)
    return _save(fig, path)


def correspondence_table(results: Sequence[Any],
                         radii: Sequence[float] = (0.02, 0.05, 0.1, 0.25)) -> str:
    """Markdown table of correspondence quality: fraction within ``r`` and AUC per strategy.

    Parameters
    ----------
    results : sequence of rmvm.evaluation.correspondence.CorrespondenceResult
    radii : sequence of float
        Radii shown (the mean curve interpolated there).
    """
    head = ("| strategy | pairs | vertices/pair | " + " | ".join(f"r = {r:g}" for r in radii)
            + " | AUC | AUC, mirror partner counted |")
    lines = [head, "|" + "---|" * (5 + len(radii))]
    for res in results:
        cells = " | ".join(f"{res.at(r):.3f}" for r in radii)
        nv = np.mean([p.n_evaluated for p in res.pairs]) if res.pairs else float("nan")
        lines.append(f"| {_md_escape(res.strategy)} | {len(res.pairs)} | {nv:.0f} | {cells} | "
                     f"{res.auc():.3f} | {_fmt(res.auc('symmetric'))} |")
    return "\n".join(lines) + "\n"


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.")
    return s or "method"


def _fmt(x: Any) -> str:
    """A table cell: '' for missing, 1 decimal for percentages, 3 for fractions."""
    if x is None:
        return ""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return ""
    return f"{v:.1f}" if abs(v) > 1.0 else f"{v:.3f}"


def _pm(mean: float, std: float) -> str:
    if mean is None or not math.isfinite(float(mean)):
        return ""
    if std is None or not math.isfinite(float(std)):
        return f"{mean:.1f}"
    return f"{mean:.1f} ± {std:.1f}"


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


#: Keys of :func:`rmvm.evaluation.retrieval.retrieval_measures` and their column titles.
_RETRIEVAL_COLUMNS = (("nn", "NN"), ("ft", "FT"), ("st", "ST"), ("dcg", "DCG"),
                      ("map", "mesh-as-query mAP"))


def results_table(summaries: Sequence[MethodSummary]) -> str:
    """The Markdown table of :func:`write_report` (one row per method).

    Parameters
    ----------
    summaries : sequence of MethodSummary

    Returns
    -------
    str
        Header, separator and rows, newline-terminated.
    """
    head = ["method", "mAP ± std", "accuracy ± std"] + [t for _, t in _RETRIEVAL_COLUMNS]
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
    for s in summaries:
        r = s.retrieval or {}
        cells = [_md_escape(s.method), _pm(s.map, s.map_std), _pm(s.accuracy, s.accuracy_std)]
        cells += [_fmt(r.get(key)) for key, _ in _RETRIEVAL_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _settings_md(settings: Mapping[str, Any]) -> str:
    if not settings:
        return "_none recorded_\n"
    out = []
    for k, v in settings.items():
        if isinstance(v, Mapping | list | tuple):
            v = json.dumps(jsonable(v), separators=(", ", ": "))
        out.append(f"- **{_md_escape(k)}**: {_md_escape(v)}")
    return "\n".join(out) + "\n"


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
    extra_tables: Mapping[str, str] | None = None,
    max_confusions: int = 3,
) -> Path:
    """Write ``results.json``, the figures and ``summary.md`` into ``directory``.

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
        Adds ``correspondence.png``.
    correspondence_curves : sequence of CorrespondenceResult, optional
        Correspondence quality against ground truth
        (:func:`rmvm.evaluation.correspondence.evaluate_correspondence`): adds
        ``correspondence_curves.png``, a "Correspondence quality" table and the mean curves
        under ``correspondence_curves`` in ``results.json``.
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
    methods = [s.method for s in summaries]
    methods += list(dict.fromkeys(r.method for r in records if r.method not in methods))
    colors = _palette(methods)

    figures: list[tuple[str, str, str]] = []  # (file, alt text, caption)
    errors: dict[str, str] = {}
    seconds: dict[str, float] = {}

    def figure(name: str, alt: str, caption: str, draw) -> None:
        t0 = time.perf_counter()
        try:
            draw(out / name)
        except Exception as err:  # one bad figure should not lose the whole report
            logger.warning("report figure %s not drawn: %s", name, err)
            errors[name] = f"{type(err).__name__}: {err}"
            return
        seconds[name] = round(time.perf_counter() - t0, 3)
        figures.append((name, alt, caption))

    curves = precision_recall_curves(records) if records else {}
    if curves:
        n_rep = max(c.n_repeats for c in curves.values())
        figure("pr_curves.png", "Precision-recall curves",
               "Interpolated precision at 11 recall levels, class model as query: averaged "
               "over the queries of each repeat, then over repeats"
               + (f" (band: ±1 std over {n_rep} repeats)." if n_rep > 1 else "."),
               lambda p: plot_precision_recall(p, records, colors=colors))
    if summaries:
        figure("per_class_ap.png", "Average precision per class",
               "Average precision of each class model as query, per method"
               " (error bars: std over repeats).",
               lambda p: plot_per_class_ap(p, summaries, colors=colors))
        best = max(summaries, key=lambda s: s.map if math.isfinite(s.map) else -math.inf)
        chosen = summaries if len(summaries) <= max_confusions else [best]
        for s in chosen:
            figure(f"confusion_{_slug(s.method)}.png", f"Confusion matrix of {s.method}",
                   f"Confusion matrix of {s.method}"
                   + (" (best mAP)" if s is best and len(summaries) > 1 else "")
                   + ": counts summed over repeats; colour is the share of each true class.",
                   lambda p, s=s: plot_confusion(p, s))
    if density is not None:
        figure("densities.png", f"Learnt densities of class {density.label}",
               f"Class {density.label}: Gamma density of the squared eigenvector distance "
               "d² (left) and log-normal densities of eigenvalues (right); dots and ticks are "
               "the training meshes.", lambda p: plot_densities(p, density))
    if correspondence is not None:
        figure("correspondence.png", "Recovered correspondence",
               f"{correspondence.title}: left coloured by the function, right by the same "
               "function transferred through the correspondence (same colours = matched).",
               lambda p: plot_correspondence(p, correspondence))

    curves_c = list(correspondence_curves or [])
    if curves_c:
        n_pairs = max(len(r.pairs) for r in curves_c)
        figure("correspondence_curves.png", "Correspondence quality",
               f"Fraction of query vertices whose match lies within geodesic radius r of the "
               f"true partner (Kim et al. 2011), {n_pairs} seeded same-class pairs; dotted: "
               "the left/right mirrored partner also counted as correct.",
               lambda p: plot_correspondence_curves(p, curves_c))

    results: dict[str, Any] = {
        "title": title,
        "rmvm_version": _version(),
        "settings": settings,
        "methods": [s.to_dict() for s in summaries],
        "best_method": (max(summaries, key=lambda s: s.map if math.isfinite(s.map)
                            else -math.inf).method if summaries else None),
        "precision_recall": {m: c.to_dict() for m, c in curves.items()},
        "figures": {name: caption for name, _, caption in figures},
        "figure_seconds": seconds,
    }
    if density is not None:
        results["density"] = {
            "label": density.label, "gamma_shape": density.gamma_shape,
            "gamma_scale": density.gamma_scale, "train_distances": density.train_distances,
            "mu": density.mu, "sigma": density.sigma,
        }
    if curves_c:
        results["correspondence_curves"] = {
            r.strategy: {"params": r.params, "pairs": len(r.pairs), "auc": r.auc(),
                         "auc_symmetric": r.auc("symmetric"), "radii": r.radii,
                         "mean_curve": r.mean_curve()} for r in curves_c}
    if errors:
        results["figure_errors"] = errors
    (out / "results.json").write_text(
        json.dumps(jsonable(results), indent=2, allow_nan=False) + "\n", encoding="utf-8")

    md = [f"# {title}", "", "## Settings", "", _settings_md(settings), "## Results", "",
          "mAP and accuracy (percent): class model as query, mean ± std over repeats. "
          "NN, FT, ST, DCG and mesh-as-query mAP: each mesh as query"
          " (blank where not measured).", "", results_table(summaries)]
    if summaries:
        md += [f"Best mAP: **{_md_escape(results['best_method'])}**.", ""]
    if figures:
        md += ["## Figures", ""]
        for name, alt, caption in figures:
            md += [f"![{alt}]({name})", "", f"*{caption}*", ""]
    if errors:
        md += ["Figures not drawn: " + ", ".join(f"`{n}` ({e})" for n, e in errors.items()),
               ""]
    if curves_c:
        md += ["## Correspondence quality", "",
               "Fraction of evaluated query vertices within geodesic radius r (unit-area "
               "target) of a true partner, mean over pairs; AUC over the radii.", "",
               correspondence_table(curves_c).rstrip("\n"), ""]
    for heading, body in (extra_tables or {}).items():
        md += [f"## {heading}", "", body.rstrip("\n"), ""]
    path = out / "summary.md"
    path.write_text("\n".join(md), encoding="utf-8")
    return path


def _version() -> str:
    try:
        from rmvm._version import __version__
    except ImportError:  # pragma: no cover
        return "unknown"
    return str(__version__)
