"""The inputs of a report: rankings, method summaries, and the examples drawn as figures."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rmvm._json import jsonable

if TYPE_CHECKING:  # the classifier and scikit-learn are imported only where one explains
    from rmvm.explanation import Explanation

__all__ = ["CorrespondenceExample", "DensityExample", "ExplainExample", "MethodSummary",
           "QueryRecord"]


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
    ece : float or None
        Expected calibration error of the top-class posteriors, percent
        (:func:`rmvm.evaluation.metrics.expected_calibration_error`); ``None`` for a method
        without posteriors.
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
    ece: float | None = None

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
            ece=getattr(result, "ece", None),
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
            "ece": self.ece,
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
    matches_b : numpy.ndarray, shape (k,), int, optional
        The recovered map: index of the vertex of A matched to each vertex of B. With it
        the 3D viewer of ``index.html`` also colours B by the positions of its matches on A.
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
    matches_b: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class ExplainExample:
    """One mesh explained against a class model (:func:`rmvm.explain`): the report's
    explain view.

    Attributes
    ----------
    explanation : rmvm.explanation.Explanation
        Of a mesh (its :attr:`~rmvm.explanation.Explanation.mesh` is drawn), not of a
        spectrum alone.
    name : str
        The mesh as the report names it (its file name).
    context : str
        Which model explains it and why that one, one sentence (e.g. the fold that tested
        the mesh).
    top : int
        Eigenvalues of largest ``|contribution|`` in the figure and the table.
    """

    explanation: Explanation
    name: str
    context: str = ""
    top: int = 10

    def to_dict(self) -> dict:
        """JSON-plain: ``mesh``, ``context`` and
        :meth:`rmvm.explanation.Explanation.summary` with ``top`` eigenvalues."""
        return jsonable({"mesh": self.name, "context": self.context,
                         **self.explanation.summary(top=self.top)})
