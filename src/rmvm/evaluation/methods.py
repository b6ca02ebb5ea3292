"""The methods an evaluation compares: a common interface and a registry by name.

Every method is a supervised classifier over spectra (:class:`rmvm.spectrum.Spectrum`):
``fit(spectra, labels)`` then ``decision_function(spectra)`` giving one score per class,
higher meaning more likely, comparable across classes (a log-posterior up to a constant,
or a negative distance). Methods built on a global descriptor also expose
``descriptors(spectra)`` and ``descriptor_distance`` for mesh-as-query retrieval.

Adding a method: subclass :class:`Method` in a module of its own (importing only
:class:`Method` from here) and add a factory to :data:`rmvm.evaluation.registry.METHODS`,
which imports the built-in method modules.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rmvm.classifier import RMVMClassifier, log_posteriors, posteriors
from rmvm.spectrum import Spectrum


class Method(ABC):
    """A supervised shape method the protocols can run.

    Attributes
    ----------
    name : str
        Registry name (``"rmvm"``, ``"shapedna"``...).
    classes_ : numpy.ndarray of str, shape (n_classes,)
        Set by :meth:`fit`, sorted.
    """

    name: str = "method"
    classes_: np.ndarray

    @abstractmethod
    def fit(self, spectra: Sequence[Spectrum], labels: Sequence[str]) -> Method:
        """Learn from labelled spectra; returns ``self``."""

    @abstractmethod
    def decision_function(self, spectra: Sequence[Spectrum]) -> np.ndarray:
        """Per-class scores, shape (n_meshes, n_classes), higher is more likely."""

    def probabilities(self, scores: np.ndarray) -> np.ndarray | None:
        """Class posteriors, shape (n_meshes, n_classes), from :meth:`decision_function`
        scores; ``None`` when the scores are not log-probabilities (distances): then no
        calibration is measured."""
        return None

    def descriptors(self, spectra: Sequence[Spectrum]) -> np.ndarray | None:
        """Global descriptors, shape (n_meshes, n_features), or ``None`` if the method has
        none (then mesh-as-query retrieval uses out-of-fold class scores)."""
        return None

    def descriptor_distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Distances between descriptor rows, shape (len(a), len(b)); Euclidean by default."""
        diff = a[:, None, :] - b[None, :, :]
        return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))

    def clone(self) -> Method:
        """An unfitted copy with the same parameters."""
        return type(self)(**self.get_params())

    def get_params(self) -> dict:
        """Constructor parameters (subclasses store them as attributes of the same name)."""
        return {}


class RMVMMethod(Method):
    """The RMVM classifier (:class:`rmvm.classifier.RMVMClassifier`) as an evaluated method.

    Scores are ``log p(M | S_c) + log prior_c`` (``scores="density"``), or the
    log-posteriors ``log p(S_c | M)`` (``scores="posterior"``: the same argmax, but a
    class model ranks test meshes by how much more likely they are under it than under
    the other classes).

    Scoring is exhaustive (every test mesh matched against every class): the classifier is
    made with ``cascade=None`` whatever ``params`` say, because the retrieval figures
    (class-as-query and mesh-as-query) use every class's score, which the cascade
    (:meth:`rmvm.classifier.RMVMClassifier.cascade_scores`) replaces by a bound for the
    classes it does not match. An evaluation's figures therefore do not depend on
    ``cascade``.

    Parameters
    ----------
    augment : mapping of str to sequence of Spectrum, optional
        Eigenvalue-only copies of training meshes, by the ``source`` of the mesh's
        spectrum (e.g. cut copies for partial test meshes): whenever that mesh is in a
        training set, its copies are passed to ``fit`` as ``extra_X`` of its class (needs
        ``eigen_model="mixture"``).
    scores : {"density", "posterior"}
    damage : mapping of str to numpy.ndarray, optional
        Damage profiles of the meshes (:func:`rmvm.damage.damage_profiles`), by the
        ``source`` of the mesh's spectrum: passed to ``fit`` for the training meshes
        (``eigen_model="damage"``, the default).
    **params
        :class:`~rmvm.classifier.RMVMClassifier` parameters.
    """

    # ``params`` are forwarded unchanged to RMVMClassifier, whose constructor states and
    # checks their types: Any here rather than a second copy of that signature.
    def __init__(self, *, augment: Mapping[str, Sequence[Spectrum]] | None = None,
                 scores: str = "posterior",
                 damage: Mapping[str, np.ndarray] | None = None, **params: Any) -> None:
        if scores not in ("density", "posterior"):
            raise ValueError(f"scores must be 'density' or 'posterior', got {scores!r}")
        self.params = dict(params)
        self.augment = augment
        self.scores = scores
        self.damage = damage
        self.name = {"both": "rmvm", "eigenvalues": "rmvm-eigenvalues",
                     "eigenvectors": "rmvm-eigenvectors"}[str(params.get("terms", "both"))]

    def get_params(self) -> dict:
        return {**self.params, "augment": self.augment, "scores": self.scores,
                "damage": self.damage}

    def fit(self, spectra: Sequence[Spectrum], labels: Sequence[str]) -> RMVMMethod:
        extra = augmented_fit_params(self.augment, spectra, labels)
        if self.damage is not None:
            extra["damage"] = [self.damage.get(str(s.source)) for s in spectra]
        self.classifier_ = RMVMClassifier(**{**self.params, "cascade": None}).fit(
            spectra, labels, **extra)
        self.classes_ = self.classifier_.classes_
        return self

    @property
    def vector_weight_(self) -> float | None:
        """The fitted classifier's weight of the eigenvector term (``None`` when it scores
        with one term)."""
        clf = self.classifier_
        return float(clf.vector_weight_) if clf.terms == "both" else None

    def probabilities(self, scores: np.ndarray) -> np.ndarray:
        """The classifier's posteriors: both kinds of scores are log-posteriors up to a
        per-mesh constant."""
        return posteriors(scores, np.zeros(scores.shape[1]))

    def decision_function(self, spectra: Sequence[Spectrum]) -> np.ndarray:
        scores = self.classifier_.decision_function(spectra)
        if self.scores == "posterior":
            return log_posteriors(scores, self.classifier_.log_prior_)
        return scores + self.classifier_.log_prior_


def augmented_fit_params(augment: Mapping[str, Sequence[Spectrum]] | None,
                         spectra: Sequence[Spectrum], labels: Sequence[str]) -> dict:
    """``extra_X`` / ``extra_y`` for :meth:`RMVMClassifier.fit` from copies of training meshes.

    Parameters
    ----------
    augment : mapping of str to sequence of Spectrum, optional
        Copies of meshes, by the ``source`` of the mesh's spectrum.
    spectra, labels : sequences, length n_meshes
        The training set; each mesh's copies get its label.

    Returns
    -------
    dict
        Empty when no training mesh has copies.
    """
    pairs = [(copy, lab) for s, lab in zip(spectra, labels, strict=True)
             for copy in (augment or {}).get(str(s.source), ())]
    if not pairs:
        return {}
    return {"extra_X": [c for c, _ in pairs], "extra_y": [lab for _, lab in pairs]}

