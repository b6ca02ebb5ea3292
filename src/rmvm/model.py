"""One class of the model: eigenvector centroid, Gamma of distances, log-normal eigenvalues.

Learning follows docs/method.md §3: sign alignment, then alternating updates of the
centroid ``Phi_0 = polar(sum_i P_i^T Phi_i R_i)`` and of each mesh's own rotation ``R_i``
(and, without vertex correspondence, its assignment ``P_i`` to the centroid's points) until
the centroid stops moving; squared distances ``x_i = d^2(Phi_i R_i, Phi_0)`` are then fitted by
a Gamma, and each log-eigenvalue index by a normal.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rmvm._text import plural
from rmvm.matching import Embedding, Matcher, align_identity, polar, procrustes
from rmvm.spectrum import Spectrum
from rmvm.stats import MIN_DISTANCE, EigenFit, GammaFit, fit_gamma, fit_lognormal

logger = logging.getLogger(__name__)

#: Which parts of the score are used: both (the model), or one of them (ablations).
TERMS = ("both", "eigenvalues", "eigenvectors")


@dataclass(frozen=True, eq=False)
class ClassModel:
    """The fitted model of one shape class.

    Attributes
    ----------
    label : str
    centroid : Embedding
        The eigenvector centroid ``Phi_0``: ``centroid.stiefel()`` has orthonormal columns,
        shape (n_points, p); its rows are points of the reference mesh (all vertices, or
        the matcher's sample; ``centroid.vertices`` are their vertex ids).
    faces_digest : str
        Triangulation of the centroid's rows when the class was learnt in vertex
        correspondence (then a test mesh with the same digest is aligned row by row);
        ``""`` otherwise.
    eigen : LogNormalFit, PooledLogNormalFit or MixtureLogNormalFit
        Eigenvalue model (``exp(mu)`` is ``Lambda_0``): per-index log-normals of this
        class (the paper's), or a multivariate log-normal whose covariance is shared by
        all classes (set by the classifier, :func:`rmvm.stats.fit_pooled_lognormal`).
    gamma : GammaFit
        Gamma model of the training meshes' squared distances to the centroid.
    train_distances : numpy.ndarray, shape (n_train,)
    n_iter : int
        Centroid/rotation alternations performed.
    converged : bool
    """

    label: str
    centroid: Embedding
    faces_digest: str
    eigen: EigenFit
    gamma: GammaFit
    train_distances: np.ndarray
    n_iter: int
    converged: bool

    @property
    def n_eigs(self) -> int:
        """``p``."""
        return int(self.eigen.mu.shape[0])

    def distance(self, spectrum: Spectrum, matcher: Matcher, view: Embedding | None = None,
                 *, correspondence: bool = True) -> float:
        """Squared distance ``d^2`` of a mesh's eigenvectors to the centroid.

        Parameters
        ----------
        spectrum : Spectrum
        matcher : Matcher
        view : Embedding, optional
            ``matcher.view(embedding_of(spectrum))``, when the caller already has it.
        correspondence : bool
            Align row by row when the mesh shares the centroid's triangulation.
        """
        if correspondence and self.faces_digest and spectrum.faces_digest == self.faces_digest:
            return align_identity(embedding_of(spectrum), self.centroid).d2
        if view is None:
            view = matcher.view(embedding_of(spectrum))
        return matcher.distance(view, matcher.view(self.centroid))

    def score(self, spectrum: Spectrum, matcher: Matcher, *, terms: str = "both",
              view: Embedding | None = None, correspondence: bool = True,
              vector_weight: float = 1.0) -> float:
        """``log p(M | class)`` (docs/method.md §4.7), or one of its two terms.

        ``terms="both"`` adds ``log Gamma(d^2; k, theta)`` and
        ``sum_i log LogNormal(lambda_i; mu_i, sigma_i)``; ``"eigenvalues"`` /
        ``"eigenvectors"`` keep one term (ablations). ``vector_weight`` multiplies the
        Gamma term of ``"both"`` (1: the paper's plain sum of log-densities).
        """
        _check_terms(terms)
        total = 0.0
        if terms in ("both", "eigenvalues"):
            total += float(self.eigen.logpdf(spectrum.eigenvalues[: self.n_eigs]))
        if terms in ("both", "eigenvectors"):
            d2 = self.distance(spectrum, matcher, view, correspondence=correspondence)
            weight = vector_weight if terms == "both" else 1.0
            total += weight * float(self.gamma.logpdf(d2))
        return total


def embedding_of(spectrum: Spectrum) -> Embedding:
    """The :class:`Embedding` of a spectrum: eigenvector values, vertex areas, sample order.

    Its ``vertices`` are ``arange(n_vertices)`` (every row is its own vertex).
    """
    return Embedding(spectrum.eigenvectors, spectrum.mass, spectrum.order)


def fit_class_model(
    spectra: Sequence[Spectrum],
    label: str,
    matcher: Matcher,
    *,
    correspondence: bool = True,
    max_iter: int = 20,
    tol: float = 1e-6,
    min_sigma: float = 1e-2,
    terms: str = "both",
    warn: bool = True,
) -> ClassModel:
    """Learn one class from the spectra of its meshes.

    Parameters
    ----------
    spectra : sequence of Spectrum
        At least one, all with the same ``p``.
    label : str
    matcher : Matcher
        Used when the meshes are not in vertex correspondence: the centroid is
        ``matcher.fit_centroid`` of the meshes' views
        (:meth:`rmvm.matching.Matcher.fit_centroid`).
    correspondence : bool
        When true and all meshes share one triangulation (same ``faces_digest``), rows are
        used as corresponding points directly (``P_i = I``); else each mesh is matched to
        the current centroid as in inference.
    max_iter, tol : int, float
        Alternation cap, and the change of the centroid (Frobenius norm) that stops it;
        without vertex correspondence also the relative gain of the centroid's objective
        (:func:`rmvm.matching.fit_centroid_by_matching`).
    min_sigma : float
        Floor of the log-normal spreads (see :func:`rmvm.stats.fit_lognormal`).
    terms : {"both", "eigenvalues", "eigenvectors"}
        ``"eigenvalues"`` skips the centroid altogether (an ablation that needs no matching).
    warn : bool
        Log a warning when the centroid did not converge (``False``: an INFO message, and
        the caller warns from :attr:`ClassModel.converged`, as
        :class:`rmvm.classifier.RMVMClassifier` does in the process that called it).

    Returns
    -------
    ClassModel
    """
    _check_terms(terms)
    if len(spectra) == 0:
        raise ValueError(f"class {label!r} has no meshes")
    p = spectra[0].n_eigs
    if any(s.n_eigs != p for s in spectra):
        raise ValueError(f"class {label!r}: spectra have different numbers of eigenpairs")
    lam = np.stack([s.eigenvalues for s in spectra])
    eigen = fit_lognormal(lam, min_sigma=min_sigma)
    ref = reference_mesh(spectra)
    shared = (correspondence and bool(spectra[0].faces_digest)
              and len({s.faces_digest for s in spectra}) == 1)
    if terms == "eigenvalues":
        centroid = matcher.view(embedding_of(spectra[ref]))
        x, n_iter, converged, digest = np.zeros(len(spectra)), 0, True, ""
    elif shared:
        centroid, x, n_iter, converged = _centroid_in_correspondence(spectra, ref, max_iter, tol)
        digest = spectra[0].faces_digest
    else:
        fit = matcher.fit_centroid([matcher.view(embedding_of(s)) for s in spectra], ref,
                                   max_iter=max_iter, tol=tol)
        centroid, x, n_iter, converged = fit.centroid, fit.distances, fit.n_iter, fit.converged
        digest = ""
    if not converged:
        logger.log(logging.WARNING if warn else logging.INFO,
                   "class %r: centroid did not converge in %s", label,
                   plural(max_iter, "iteration"))
    logger.info("class %r: %d meshes, centroid in %s%s", label, len(spectra),
                plural(n_iter, "iteration"), " (vertex correspondence)" if shared else "")
    gamma = fit_gamma(x) if terms != "eigenvalues" else GammaFit(1.0, 1.0, 0, 0)
    return ClassModel(label, centroid, digest, eigen, gamma, x, n_iter, converged)


def reference_mesh(spectra: Sequence[Spectrum]) -> int:
    """The reference mesh of a class: the one whose ``log lambda`` is nearest (Euclidean)
    the class mean, first of equal ones. The centroid starts from its rows and, without
    vertex correspondence, lives on them (:func:`fit_class_model`).

    Parameters
    ----------
    spectra : sequence of Spectrum
        The class's training spectra, at least one, all with the same ``p``.

    Returns
    -------
    int
        Its index in ``spectra``.
    """
    loglam = np.log(np.stack([s.eigenvalues for s in spectra]))
    return int(np.argmin(((loglam - loglam.mean(axis=0)) ** 2).sum(axis=1)))


def shared_gamma(models: Sequence[ClassModel], members: Sequence[Spectrum], matcher: Matcher,
                 *, correspondence: bool = True) -> GammaFit:
    """The Gamma model of squared distances shared by every class (``gamma_model="pooled"``).

    Fitted (:func:`rmvm.stats.fit_gamma`) to the training distances of the classes that
    have at least two meshes; a class of one mesh is its own centroid, at distance 0,
    which says nothing of the spread and is left out.

    When **no class has two meshes**, nothing measures the within-class distances. The
    distance of each class's mesh to the *next* class's centroid (classes in order,
    cyclically) is a within-class distance plus the difference between the classes: an
    upper bound. The fit is then the exponential (shape 1: decreasing, so a nearer
    centroid always scores higher) with their mean as its mean, which keeps the nearest
    class and makes the term cautious rather than certain.

    Parameters
    ----------
    models : sequence of ClassModel
        Fitted with the eigenvector term, at least one.
    members : sequence of Spectrum
        One training spectrum of each class, in the order of ``models`` (used only when
        no class has two meshes).
    matcher : Matcher
    correspondence : bool
        As :meth:`ClassModel.distance`.

    Returns
    -------
    GammaFit
    """
    informative = [m.train_distances for m in models if m.train_distances.size > 1]
    if informative:
        return fit_gamma(np.concatenate(informative))
    if len(models) < 2:  # one class of one mesh: nothing to bound it with
        return fit_gamma(np.concatenate([m.train_distances for m in models]))
    bounds = np.array([models[(i + 1) % len(models)].distance(s, matcher,
                                                               correspondence=correspondence)
                       for i, s in enumerate(members)])
    mean = max(float(bounds.mean()), MIN_DISTANCE)
    logger.info("Gamma term: no class has two meshes; exponential with the mean distance "
                "between classes, %.3g", mean)
    return GammaFit(1.0, mean, int(bounds.size), 0)


def _rotated_sum(phis: Sequence[np.ndarray], rots: Sequence[np.ndarray]) -> np.ndarray:
    """``sum_i phis[i] @ rots[i]`` (built-in ``sum``, from 0, over a non-empty list)."""
    total = sum(phi @ r for phi, r in zip(phis, rots, strict=True))
    assert isinstance(total, np.ndarray), "no meshes to sum"
    return total


def _centroid_in_correspondence(
    spectra: Sequence[Spectrum], ref: int, max_iter: int, tol: float
) -> tuple[Embedding, np.ndarray, int, bool]:
    phis = [s.stiefel() for s in spectra]
    # Sign alignment to the reference (docs/method.md §3.3), then R_i start at I.
    phis = [phi * np.where(np.einsum("ij,ij->j", phi, phis[ref]) < 0, -1.0, 1.0)
            for phi in phis]
    p = phis[0].shape[1]
    rots = [np.eye(p) for _ in phis]
    phi0 = polar(_rotated_sum(phis, rots))
    converged, n_iter = False, 0
    for n_iter in range(1, max_iter + 1):
        rots = [procrustes(phi.T @ phi0) for phi in phis]
        new = polar(_rotated_sum(phis, rots))
        change = float(np.linalg.norm(new - phi0))
        phi0 = new
        if change < tol:
            converged = True
            break
    x = np.array([max(0.0, 2 * p - 2 * float(np.einsum("ij,ij->", phi @ r, phi0)))
                  for phi, r in zip(phis, rots, strict=True)])
    weights = np.mean([s.mass for s in spectra], axis=0)
    centroid = Embedding(phi0 / np.sqrt(weights)[:, None], weights, spectra[ref].order)
    return centroid, x, n_iter, converged


def _check_terms(terms: str) -> None:
    if terms not in TERMS:
        raise ValueError(f"terms must be one of {TERMS}, got {terms!r}")
