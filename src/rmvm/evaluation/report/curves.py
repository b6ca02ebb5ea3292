"""Precision-recall curves of model-as-query rankings (numpy only, no matplotlib).

Each ranking (:class:`~rmvm.evaluation.report.records.QueryRecord`) gives precision and
recall at every distinct score threshold (tied scores form one threshold, as in
:func:`rmvm.evaluation.metrics.average_precision`). The *interpolated* precision at recall
level ``r`` is the largest precision at any threshold whose recall is at least ``r``
(:func:`interpolated_precision`); :func:`precision_recall_curves` averages it over the queries
of each repeat, then over repeats.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rmvm._json import jsonable
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.report.records import QueryRecord

__all__ = [
    "STANDARD_RECALL_LEVELS",
    "PrecisionRecallCurve",
    "interpolated_precision",
    "precision_recall_curves",
]

#: The 11 standard recall levels 0, 0.1, ..., 1.
STANDARD_RECALL_LEVELS: np.ndarray = np.linspace(0.0, 1.0, 11)
STANDARD_RECALL_LEVELS.setflags(write=False)

_RECALL_EPS = 1e-12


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
