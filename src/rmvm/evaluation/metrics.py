"""Retrieval and classification metrics.

Average precision
-----------------
``AP = sum_k (R_k - R_{k-1}) P_k`` over the distinct score thresholds ``k`` in decreasing
order, with ``P_k``, ``R_k`` the precision and recall of the items scoring at least the
``k``-th threshold (scikit-learn's ``average_precision_score``). Tied scores therefore form
one threshold: a positive tied with negatives gets the precision of the whole tied group,
neither the optimistic nor the pessimistic order. With no ties it is the usual mean of the
precisions at the ranks of the positives. The query (a class model) is never one of the
ranked items, so no self-exclusion is needed in the model-as-query protocol.

Calibration
-----------
A classifier is calibrated when, of the meshes it classifies with top-class posterior
``c``, a share ``c`` is right. With the top-class posteriors ``c_i`` put in ``M`` bins of
equal width, ``B_m = ((m - 1) / M, m / M]`` (``c = 0`` in the first), the expected
calibration error is (Guo et al., "On Calibration of Modern Neural Networks", ICML 2017)::

    ECE = sum_m |B_m| / n * |acc(B_m) - conf(B_m)|

with ``acc`` the share of right predictions in the bin and ``conf`` its mean top-class
posterior: 0 for a calibrated classifier, and the share of wrong predictions for one that
is always certain (``c = 1``). :func:`reliability_diagram` gives the per-bin values the
reliability diagram plots (accuracy against confidence), and that ECE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.metrics import average_precision_score

__all__ = ["Reliability", "average_precision", "expected_calibration_error",
           "reliability_diagram", "top_class"]

#: Bins of the expected calibration error (Guo et al. 2017 use 15; 10 is as common).
CALIBRATION_BINS = 10


def average_precision(relevant: np.ndarray, scores: np.ndarray) -> float:
    """Average precision of a ranking by decreasing ``scores``.

    Parameters
    ----------
    relevant : array_like of bool, shape (n_items,)
        At least one true.
    scores : array_like, shape (n_items,)
        Higher is more relevant.

    Returns
    -------
    float
        In ``[0, 1]``.
    """
    relevant = np.asarray(relevant, dtype=bool)
    if not relevant.any():
        raise ValueError("average precision needs at least one relevant item")
    return float(average_precision_score(relevant, np.asarray(scores, dtype=np.float64)))


@dataclass(frozen=True)
class Reliability:
    """The reliability diagram of a set of predictions (see the module docstring).

    Attributes
    ----------
    edges : numpy.ndarray, shape (n_bins + 1,)
        Bin edges, ``0, 1/M, ..., 1``.
    counts : numpy.ndarray of int64, shape (n_bins,)
        Predictions per bin.
    confidence, accuracy : numpy.ndarray, shape (n_bins,)
        Mean top-class posterior and share of right predictions of each bin (NaN where
        the bin is empty).
    ece : float
        Expected calibration error, in ``[0, 1]`` (NaN for no prediction).
    """

    edges: np.ndarray
    counts: np.ndarray
    confidence: np.ndarray
    accuracy: np.ndarray
    ece: float

    def to_dict(self) -> dict:
        """JSON-ready: lists, with ``None`` for the empty bins' values."""
        def plain(a: np.ndarray) -> list:
            return [None if np.isnan(v) else float(v) for v in a]
        return {"edges": [float(e) for e in self.edges], "counts": self.counts.tolist(),
                "confidence": plain(self.confidence), "accuracy": plain(self.accuracy),
                "ece": None if np.isnan(self.ece) else float(self.ece)}


def reliability_diagram(confidence: np.ndarray, correct: np.ndarray,
                        n_bins: int = CALIBRATION_BINS) -> Reliability:
    """Per-bin confidence and accuracy of predictions, and their expected calibration error.

    Parameters
    ----------
    confidence : array_like, shape (n,)
        Top-class posterior of each prediction, in ``[0, 1]``.
    correct : array_like of bool, shape (n,)
        Whether each prediction is right.
    n_bins : int
        Equal-width bins over ``[0, 1]``.

    Returns
    -------
    Reliability
    """
    conf = np.asarray(confidence, dtype=np.float64).ravel()
    right = np.asarray(correct, dtype=bool).ravel()
    if conf.shape != right.shape:
        raise ValueError(f"{conf.size} confidences but {right.size} outcomes")
    if n_bins < 1:
        raise ValueError(f"n_bins must be at least 1, got {n_bins}")
    if conf.size and not (np.all(np.isfinite(conf)) and conf.min() >= 0.0
                          and conf.max() <= 1.0):
        raise ValueError("confidences must be finite and in [0, 1]")
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    # Bin m holds (edges[m], edges[m + 1]]; 0 goes to the first bin.
    which = np.clip(np.searchsorted(edges, conf, side="left") - 1, 0, n_bins - 1)
    counts = np.bincount(which, minlength=n_bins).astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.bincount(which, weights=conf, minlength=n_bins) / counts
        accuracy = np.bincount(which, weights=right.astype(np.float64),
                               minlength=n_bins) / counts
    filled = counts > 0
    ece = (float(np.sum(counts[filled] * np.abs(accuracy[filled] - mean_conf[filled]))
                 / conf.size) if conf.size else float("nan"))
    return Reliability(edges, counts, mean_conf, accuracy, ece)


def expected_calibration_error(confidence: np.ndarray, correct: np.ndarray,
                               n_bins: int = CALIBRATION_BINS) -> float:
    """Expected calibration error of predictions (the module docstring), in ``[0, 1]``.

    Parameters are those of :func:`reliability_diagram`.
    """
    return reliability_diagram(confidence, correct, n_bins).ece


def top_class(posteriors: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Top-class posterior of each row, and whether that class is the true one.

    Parameters
    ----------
    posteriors : array_like, shape (n, n_classes)
        Rows sum to 1.
    truth : array_like of int, shape (n,)
        Column of each row's true class.

    Returns
    -------
    (confidence, correct) : numpy.ndarray (n,) float64 and bool
    """
    p = np.asarray(posteriors, dtype=np.float64)
    best = np.argmax(p, axis=1)
    return p[np.arange(len(p)), best], best == np.asarray(truth)
