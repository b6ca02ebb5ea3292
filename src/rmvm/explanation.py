"""Where a mesh departs from its class: the aligned eigenvector residual per vertex, and the
eigenvalues that weigh most in its score (``rmvm explain``).

The function is :func:`rmvm.explain` at the package root; the module is named
``explanation`` so that importing it does not hide that function behind the module.

:func:`explain` takes a mesh (or its spectrum) and a fitted
:class:`~rmvm.classifier.RMVMClassifier` and, for the predicted class (or a given one),
returns an :class:`Explanation`:

1. **Scores.** The classifier's own :meth:`~rmvm.classifier.RMVMClassifier.decision_function`
   (exhaustive: every class matched, whatever its ``cascade``) and posteriors for every
   class, and the two terms of the explained class's score (docs/method.md §4.7):
   ``log p(M | c) = eigenvalue_term + vector_weight * eigenvector_term``.
2. **Alignment.** The mesh's spectral embedding is aligned to the class centroid exactly as
   the score aligns it: by the classifier's matcher on the two views
   (:meth:`rmvm.matching.Matcher.match`, giving the rotation ``R`` and the ``d^2`` of the
   eigenvector term), or row by row when the mesh shares the triangulation of a centroid
   learnt in vertex correspondence (:func:`rmvm.matching.align_identity`).
3. **Residual per vertex.** Every vertex ``i`` of the mesh is carried into the centroid's
   frame, ``y_i = f_i T R`` (``f_i``: its eigenvector values; ``T``: the linear map from
   values to the matcher's view basis, the identity for ``refined`` and ``exact``, the
   re-orthonormalisation ``G^{-1/2}`` for ``sampled``).

   - **Matching** (the usual case): the residual is the distance to the nearest centroid
     point, ``r_i = min_j ||y_i - c_j||`` (``c_j``: the rows of the centroid's view, in
     the same value units). It is computed *in the embedding* for every vertex, not only
     for the matcher's sample vertices, so no extension along the surface is needed; the
     matched sample vertices (:attr:`Explanation.samples`) get the value any vertex would.
     Each view row weighs ``1/n_view`` in ``d^2``, and closest points never pair worse
     than the matcher's own pairs, so the mean of ``r^2`` over the view rows is at most
     the ``d^2`` of a bijective matching (``sampled``, ``exact``).
   - **Correspondence** (the mesh shares the triangulation of a centroid learnt in vertex
     correspondence): ``d^2 = ||X_* R - X_0||_F^2`` is a sum over vertices, and ``r_i``
     is vertex ``i``'s share per unit of its area, ``r_i = ||x_i R - x0_i|| / sqrt(a_i)``
     (``x = sqrt(a) f``, Stiefel rows), so ``sum_i a_i r_i^2 = d^2`` exactly. It holds the
     change of area too (``r_i = ||f_i R - sqrt(a0_i / a_i) c_i||``), which is why it
     localises a deformation far better than the matching's closest points (measured in
     ``tests/test_explanation.py``; docs/guide/python.md, "Explaining a score").

   Units: eigenvector values on the unit-area mesh (``sum_i a_i ||f_i||^2 = p``). When
   the classifier works at a reduced resolution (``max_vertices``), the residual is
   computed on the decimated mesh and each vertex of the mesh given takes the value of its
   nearest decimated vertex (Euclidean, in 3D).
4. **Eigenvalue contributions.** The eigenvalue model of a class is a Gaussian in ``log
   lambda`` or a mixture of Gaussians (docs/method.md §3.7). :func:`eigenvalue_terms`
   takes the component that dominates the mixture for this mesh (the largest weighted
   density: the one Gaussian of ``lognormal`` and ``pooled``, the clean part or the
   nearest damaged kernel of ``damage``, the nearest centre of ``mixture``) and splits its
   exponent ``-1/2 d^T C^{-1} d`` (``d = log lambda - m``) over the indices:
   ``contribution_k = -1/2 d_k (C^{-1} d)_k``. They sum to ``-1/2`` the squared
   Mahalanobis distance to that component; for the independent log-normals they are
   ``-1/2 z_k^2``. A contribution is usually negative (it lowers the score); with
   correlated eigenvalues one can be positive (an index whose deviation explains
   another's). The normalising constants and the Jacobian ``-sum_k log lambda_k``, which
   do not depend on which eigenvalue deviates, are left out. The standardised residual
   ``z_k = d_k / sqrt(C_kk)`` is reported with its sign: ``z_k > 0`` when the mesh's
   ``lambda_k`` is above the component's ``exp(m_k)``.

Conventions
-----------
- Eigenvalue indices are 1-based in reports (``lambda_1`` is the first non-trivial
  eigenvalue, ``lambda_0 = 0`` is dropped, docs/method.md §2.1) and 0-based in arrays.
- Colours (:func:`residual_colours`, :func:`write_ply`, :func:`plot_explanation`): the
  ColorBrewer ``YlOrRd`` map (pale yellow to dark red) of ``r / vmax`` clipped to
  ``[0, 1]``, ``vmax`` the 99th percentile of the mesh's residuals unless given (a scale
  of *where* on this mesh; give one ``vmax`` to compare meshes).
"""

from __future__ import annotations

import copy
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
from sklearn.utils.validation import check_is_fitted
from threadpoolctl import threadpool_limits

from rmvm._imports import import_optional
from rmvm.classifier import RMVMClassifier, log_posteriors
from rmvm.matching import Embedding, Matcher, MatchResult, align_identity, point_map
from rmvm.mesh import Mesh, limit_vertices
from rmvm.mesh_io import MeshLike, as_mesh
from rmvm.model import ClassModel, embedding_of
from rmvm.spectrum import Spectrum, SpectrumSettings, compute_spectrum, first_eigenpairs
from rmvm.stats import (
    DamageMixtureFit,
    EigenFit,
    LogNormalFit,
    MixtureLogNormalFit,
    PooledLogNormalFit,
)

__all__ = ["COLOUR_MAP", "EigenvalueTerms", "Explanation", "eigenvalue_terms", "explain",
           "plot_explanation", "residual_colours", "write_ply"]

logger = logging.getLogger(__name__)

#: Name of the colour map of the residuals (ColorBrewer's 9-class YlOrRd, as matplotlib's).
COLOUR_MAP = "YlOrRd"
#: Its anchors, equally spaced from 0 to 1 and interpolated linearly (RGB, 0-255).
_YLORRD = np.array([[255, 255, 204], [255, 237, 160], [254, 217, 118], [254, 178, 76],
                    [253, 141, 60], [252, 78, 42], [227, 26, 28], [189, 0, 38],
                    [128, 0, 38]], dtype=np.float64)
#: Percentile of the residuals that ends the colour scale when no ``vmax`` is given.
VMAX_PERCENTILE = 99.0
#: The matplotlib extra (``pip install 'rmvm[report]'``).
_EXTRA = "report"


@dataclass(frozen=True, eq=False)
class EigenvalueTerms:
    """The eigenvalues of one mesh against one class's eigenvalue model, index by index.

    See the module docstring (item 4) for the choice of component and the sign convention.

    Attributes
    ----------
    eigenvalues : numpy.ndarray, shape (p,)
        The mesh's ``lambda_1 .. lambda_p``.
    expected : numpy.ndarray, shape (p,)
        ``exp(m)``, the eigenvalues at the centre ``m`` of the dominant component.
    log_ratio : numpy.ndarray, shape (p,)
        ``d = log lambda - m``; ``exp(d) - 1`` is the relative deviation.
    z : numpy.ndarray, shape (p,)
        ``d_k / sqrt(C_kk)``: positive when ``lambda_k`` is above ``expected``.
    contribution : numpy.ndarray, shape (p,)
        ``-1/2 d_k (C^{-1} d)_k``; sums to ``-1/2 d^T C^{-1} d``.
    component : str
        ``"lognormal"`` or ``"pooled"`` (one Gaussian), ``"clean"`` or ``"damaged"`` (the
        parts of ``eigen_model="damage"``), ``"centre"`` (``eigen_model="mixture"``).
    component_index : int
        The damage displacement or the mixture centre of the component; -1 for the one
        Gaussian and the clean part.
    responsibility : float
        Posterior weight of that component in the class's eigenvalue density, in [0, 1].
    log_density : float
        The class's ``log p(lambda | c)``, the eigenvalue term of the score.
    """

    eigenvalues: np.ndarray
    expected: np.ndarray
    log_ratio: np.ndarray
    z: np.ndarray
    contribution: np.ndarray
    component: str
    component_index: int
    responsibility: float
    log_density: float

    def top(self, k: int) -> np.ndarray:
        """0-based indices of the ``k`` eigenvalues of largest ``|contribution|``, largest
        first (ties in index order), shape ``(min(k, p),)``."""
        order = np.argsort(-np.abs(self.contribution), kind="stable")
        return order[: max(0, int(k))].astype(np.int64)


def eigenvalue_terms(fit: EigenFit, eigenvalues: np.ndarray) -> EigenvalueTerms:
    """Split the eigenvalue log-density of one mesh under one class model over the indices.

    Parameters
    ----------
    fit : LogNormalFit, PooledLogNormalFit, MixtureLogNormalFit or DamageMixtureFit
        A class's eigenvalue model (:attr:`rmvm.model.ClassModel.eigen`).
    eigenvalues : array_like, shape (p,) or longer
        Positive eigenvalues of the mesh; the first ``p`` of the model are used.

    Returns
    -------
    EigenvalueTerms
    """
    p = int(fit.mu.shape[0])
    lam = np.asarray(eigenvalues, dtype=np.float64)[:p]
    if lam.shape != (p,):
        raise ValueError(f"got {lam.shape[0]} eigenvalues, the model has {p}")
    x = np.log(np.maximum(lam, np.finfo(float).tiny))
    # Components: (name, log weight per centre (m,), centres (m, p), covariance).
    parts: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = []
    if isinstance(fit, LogNormalFit):
        parts.append(("lognormal", np.zeros(1), fit.mu[None, :], np.diag(fit.sigma**2)))
    elif isinstance(fit, PooledLogNormalFit):
        parts.append(("pooled", np.zeros(1), fit.mu[None, :], fit.cov))
    elif isinstance(fit, MixtureLogNormalFit):
        n = len(fit.centres)
        parts.append(("centre", np.full(n, -np.log(n)), fit.centres, fit.cov))
    elif isinstance(fit, DamageMixtureFit):
        w = float(fit.weight)
        if w < 1:
            parts.append(("clean", np.full(1, np.log1p(-w)), fit.mu[None, :], fit.cov))
        if w > 0 and len(fit.displacements):
            n = len(fit.displacements)
            parts.append(("damaged", np.full(n, np.log(w) - np.log(n)),
                          fit.mu[None, :] + fit.displacements, fit.bandwidth**2 * fit.cov))
    else:
        raise TypeError(f"unknown eigenvalue model {type(fit).__name__}")
    scored = []
    for name, log_w, centres, cov in parts:
        chol = np.linalg.cholesky(cov)
        white = scipy.linalg.solve_triangular(chol, (x[None, :] - centres).T, lower=True)
        log_n = (-0.5 * np.einsum("ij,ij->j", white, white) - np.log(np.diag(chol)).sum()
                 - 0.5 * p * np.log(2 * np.pi))
        scored.append((name, log_w + log_n, centres, cov))
    total = np.logaddexp.reduce(np.concatenate([s[1] for s in scored]))
    name, joint, centres, cov = max(scored, key=lambda s: float(s[1].max()))
    j = int(np.argmax(joint))
    single = name in ("lognormal", "pooled", "clean")
    d = x - centres[j]
    cinv_d = scipy.linalg.cho_solve((np.linalg.cholesky(cov), True), d)
    return EigenvalueTerms(
        eigenvalues=lam, expected=np.exp(centres[j]), log_ratio=d,
        z=d / np.sqrt(np.diag(cov)), contribution=-0.5 * d * cinv_d, component=name,
        component_index=-1 if single else j,
        responsibility=float(np.exp(joint[j] - total)),
        log_density=float(fit.logpdf(lam)))


@dataclass(frozen=True, eq=False)
class Explanation:
    """Where a mesh departs from one class model (see the module docstring).

    Attributes
    ----------
    label : str
        The class explained (the predicted one unless another was asked for).
    predicted : str
        The classifier's prediction (largest posterior).
    classes : numpy.ndarray of str, shape (n_classes,)
    scores : numpy.ndarray, shape (n_classes,)
        ``log p(M | c)`` of every class (:meth:`RMVMClassifier.decision_function`).
    posteriors : numpy.ndarray, shape (n_classes,)
        ``p(c | M)``, summing to 1.
    probability : float
        The posterior of ``label``.
    terms : str
        The classifier's ``terms``: which of the two terms below its score adds.
    eigenvalue_term : float
        ``log p(lambda | label)``.
    eigenvector_term : float
        ``log Gamma(d^2; k, theta)`` of ``label`` (before the weight).
    vector_weight : float
        The weight of the eigenvector term in the score (with ``terms="both"``):
        ``scores[label] = eigenvalue_term + vector_weight * eigenvector_term``.
    d2 : float
        The squared distance of the aligned eigenvectors to the centroid (the score's).
    alignment : str
        ``"matching"`` (the classifier's matcher) or ``"correspondence"`` (row by row).
    rotation : numpy.ndarray, shape (p, p)
        ``R``, in the matcher's convention ``W = X_* R X_0^T``.
    residual : numpy.ndarray, shape (n_vertices,)
        ``r_i`` for every vertex of the mesh (of the spectrum, when a spectrum was given).
    spectrum_residual : numpy.ndarray, shape (n_spectrum_vertices,)
        ``r_i`` for every vertex of the spectrum's mesh: :attr:`residual` itself unless the
        classifier decimated the mesh.
    nearest : numpy.ndarray, shape (n_spectrum_vertices,), int64
        For every vertex of the spectrum's mesh, the centroid row nearest to it (the row
        itself in correspondence); :attr:`centroid_vertices` names the reference mesh's
        vertex of each row.
    centroid_vertices : numpy.ndarray, shape (n_centroid,), int64
        Vertex of the class's reference mesh behind each centroid row.
    samples : numpy.ndarray, shape (n_samples,), int64
        The vertices of the spectrum's mesh that took part in the alignment (the matcher's
        view; every vertex in correspondence).
    vertex_map : numpy.ndarray or None, shape (n_vertices,), int64
        When the classifier decimated the mesh (``max_vertices``): the decimated vertex
        whose residual each vertex of the mesh took; ``None`` otherwise.
    eigen : EigenvalueTerms
        The eigenvalues against ``label``'s eigenvalue model.
    spectrum : Spectrum
        The spectrum the classifier scored (of the decimated mesh with ``max_vertices``).
    mesh : Mesh or None
        The mesh given (``None`` when only a spectrum was).
    seconds : float
        Wall time of :func:`explain`.
    """

    label: str
    predicted: str
    classes: np.ndarray
    scores: np.ndarray
    posteriors: np.ndarray
    probability: float
    terms: str
    eigenvalue_term: float
    eigenvector_term: float
    vector_weight: float
    d2: float
    alignment: str
    rotation: np.ndarray
    residual: np.ndarray
    spectrum_residual: np.ndarray
    nearest: np.ndarray
    centroid_vertices: np.ndarray
    samples: np.ndarray
    vertex_map: np.ndarray | None
    eigen: EigenvalueTerms
    spectrum: Spectrum
    mesh: Mesh | None
    seconds: float

    def hot_vertices(self, k: int) -> np.ndarray:
        """The ``k`` vertices of largest residual, largest first (ties in index order)."""
        return np.argsort(-self.residual, kind="stable")[: max(0, int(k))].astype(np.int64)

    def vmax(self) -> float:
        """The default top of the colour scale: the 99th percentile of :attr:`residual`."""
        return _default_vmax(self.residual)

    def summary(self, top: int = 5) -> dict:
        """Plain numbers (JSON-ready): the scores, the residual's statistics and the ``top``
        eigenvalues of largest ``|contribution|``.

        Returns
        -------
        dict
            ``label``, ``predicted``, ``probability``, ``posteriors`` and ``scores`` (class
            to value), ``terms``, ``eigenvalue_term``, ``eigenvector_term``,
            ``vector_weight``, ``d2``, ``alignment``, ``n_vertices``, ``residual``
            (``mean``, ``median``, ``p95``, ``max``, ``mean_squared``: area-weighted mean
            of ``r^2`` over the spectrum's vertices), ``hot_vertices`` (the 10 of largest
            residual), ``eigen_component`` (``name``, ``index``, ``responsibility``),
            ``top_eigenvalues`` (per index: ``k``, 1-based, ``eigenvalue``, ``expected``,
            ``relative`` = ``lambda_k / expected - 1``, ``z``, ``contribution``),
            ``contribution_total`` (sum over all ``p`` indices) and ``seconds``.
        """
        e = self.eigen
        r, mass = self.residual, self.spectrum.mass
        rows = [{"k": int(i) + 1, "eigenvalue": float(e.eigenvalues[i]),
                 "expected": float(e.expected[i]), "relative": float(np.expm1(e.log_ratio[i])),
                 "z": float(e.z[i]), "contribution": float(e.contribution[i])}
                for i in e.top(top)]
        return {
            "label": self.label, "predicted": self.predicted,
            "probability": float(self.probability),
            "posteriors": dict(zip(map(str, self.classes), map(float, self.posteriors),
                                   strict=True)),
            "scores": dict(zip(map(str, self.classes), map(float, self.scores), strict=True)),
            "terms": self.terms, "eigenvalue_term": float(self.eigenvalue_term),
            "eigenvector_term": float(self.eigenvector_term),
            "vector_weight": float(self.vector_weight), "d2": float(self.d2),
            "alignment": self.alignment, "n_vertices": int(r.shape[0]),
            "residual": {"mean": float(r.mean()), "median": float(np.median(r)),
                         "p95": float(np.percentile(r, 95)), "max": float(r.max()),
                         "mean_squared": float(mass @ self.spectrum_residual**2
                                               / mass.sum())},
            "hot_vertices": [int(v) for v in self.hot_vertices(10)],
            "eigen_component": {"name": e.component, "index": e.component_index,
                                "responsibility": e.responsibility},
            "top_eigenvalues": rows,
            "contribution_total": float(e.contribution.sum()),
            "seconds": float(self.seconds),
        }


def explain(mesh_or_spectrum: MeshLike | Spectrum, classifier: RMVMClassifier,
            label: str | None = None, *, spectrum: Spectrum | None = None) -> Explanation:
    """Where a mesh departs from a class of a fitted classifier (see the module docstring).

    Parameters
    ----------
    mesh_or_spectrum : Mesh, trimesh.Trimesh, meshio.Mesh, (vertices, faces) or Spectrum
        The mesh (validated and repaired by :func:`rmvm.mesh_io.as_mesh`), or its spectrum
        alone (then :attr:`Explanation.mesh` is ``None`` and the residual is per vertex of
        the spectrum; nothing can be drawn).
    classifier : RMVMClassifier
        Fitted, with an eigenvector term (``terms`` ``"both"`` or ``"eigenvectors"``).
    label : str, optional
        The class to explain against; default: the predicted class.
    spectrum : Spectrum, optional
        The mesh's spectrum with the classifier's settings (e.g. from a cache), when
        ``mesh_or_spectrum`` is a mesh; computed when omitted.

    Returns
    -------
    Explanation

    Raises
    ------
    ValueError
        For an unknown ``label``, a classifier fitted with ``terms="eigenvalues"`` (no
        centroid to align to), or a spectrum of other settings than the classifier's or of
        another vertex count than the mesh.
    sklearn.exceptions.NotFittedError
        For a classifier that is not fitted.
    rmvm.MeshError, rmvm.SpectrumError
        For a mesh that cannot be read, repaired or solved.
    """
    t0 = time.perf_counter()
    check_is_fitted(classifier, "models_")
    if classifier.terms == "eigenvalues":
        raise ValueError("the classifier was fitted with terms='eigenvalues': it has no "
                         "eigenvector centroid to align a mesh to")
    mesh: Mesh | None = None
    vertex_map: np.ndarray | None = None
    if isinstance(mesh_or_spectrum, Spectrum):
        if spectrum is not None:
            raise ValueError("give a spectrum either as the first argument or as spectrum=")
        spec = mesh_or_spectrum
    else:
        mesh = as_mesh(mesh_or_spectrum)
        settings = SpectrumSettings.from_dict(classifier.spectrum_settings_)
        working = limit_vertices(mesh, settings.max_vertices)
        if spectrum is None:
            spec = compute_spectrum(working, settings)
        else:
            spec = spectrum
            if spec.n_vertices != working.n_vertices:
                raise ValueError(f"{mesh.source or 'mesh'}: the spectrum has "
                                 f"{spec.n_vertices} vertices, the mesh (at the "
                                 f"classifier's resolution) {working.n_vertices}")
        if working is not mesh:
            vertex_map = _nearest_vertices(np.asarray(mesh.vertices),
                                           np.asarray(working.vertices))
    spec = first_eigenpairs(spec, classifier.n_eigs, spec.source or "spectrum")
    # every class's full score (no cascade bounds: the explained class may be any one);
    # a shallow copy shares the fitted models. Refuses other spectrum settings.
    exhaustive = copy.copy(classifier).set_params(cascade=None)
    scores = exhaustive.decision_function([spec])[0]
    classes = np.asarray(classifier.classes_)
    post = np.exp(log_posteriors(scores[None, :], classifier.log_prior_)[0])
    predicted = str(classes[int(np.argmax(scores + classifier.log_prior_))])
    label = predicted if label is None else str(label)
    matches = np.flatnonzero(classes == label)
    if matches.size == 0:
        raise ValueError(f"unknown class {label!r}; known: {list(map(str, classes))}")
    j = int(matches[0])
    model = classifier.models_[j]
    with threadpool_limits(limits=1, user_api="blas"):  # as the score: the same last bits
        result, values, target, samples, alignment = _align(
            spec, model, classifier.matcher(), bool(classifier.correspondence))
        moved = values @ result.rotation
        if alignment == "correspondence":
            nearest = np.arange(spec.n_vertices, dtype=np.int64)
        else:
            nearest = point_map(moved, target.values)
    if alignment == "correspondence":
        # Vertex i's share of d^2 = ||X_* R - X_0||_F^2 (Stiefel rows), per unit of its area.
        gap = np.sqrt(spec.mass)[:, None] * moved - target.stiefel()
        residual = np.linalg.norm(gap, axis=1) / np.sqrt(spec.mass)
    else:
        residual = np.linalg.norm(moved - target.values[nearest], axis=1)
    full = residual if vertex_map is None else residual[vertex_map]
    eigen = eigenvalue_terms(model.eigen, spec.eigenvalues)
    seconds = time.perf_counter() - t0
    logger.info("explain %s against %r: d2 %.4g, median residual %.3g, %.2f s",
                spec.source or "mesh", label, result.d2, float(np.median(full)), seconds)
    return Explanation(
        label=label, predicted=predicted, classes=classes, scores=scores, posteriors=post,
        probability=float(post[j]), terms=classifier.terms,
        eigenvalue_term=eigen.log_density,
        eigenvector_term=float(model.gamma.logpdf(result.d2)),
        vector_weight=float(classifier.mesh_weights([spec])[0]),
        d2=float(result.d2), alignment=alignment, rotation=result.rotation, residual=full,
        spectrum_residual=residual, nearest=nearest,
        centroid_vertices=np.asarray(target.vertices, dtype=np.int64),
        samples=samples, vertex_map=vertex_map, eigen=eigen, spectrum=spec, mesh=mesh,
        seconds=seconds)


def _align(spectrum: Spectrum, model: ClassModel, matcher: Matcher, correspondence: bool
           ) -> tuple[MatchResult, np.ndarray, Embedding, np.ndarray, str]:
    """The score's alignment (:meth:`rmvm.model.ClassModel.distance`): the match, every
    vertex's values in the view basis, the centroid's view, the sample vertices and the
    kind of alignment."""
    emb = embedding_of(spectrum)
    if correspondence and model.faces_digest and spectrum.faces_digest == model.faces_digest:
        return (align_identity(emb, model.centroid), emb.values, model.centroid,
                np.arange(spectrum.n_vertices, dtype=np.int64), "correspondence")
    query, target = matcher.view(emb), matcher.view(model.centroid)
    result = matcher.match(query, target)
    # The view's values are a linear map of the mesh's values at its rows (the identity,
    # or the re-orthonormalisation of the sampled strategy): apply it to every vertex.
    rows = emb.values[query.vertices]
    basis = np.linalg.lstsq(rows, query.values, rcond=None)[0]
    if np.allclose(rows, query.values, rtol=0.0, atol=1e-12):
        basis = np.eye(rows.shape[1])
    return result, emb.values @ basis, target, query.vertices, "matching"


def _nearest_vertices(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Index of the nearest row of ``targets`` for every row of ``points`` (3D)."""
    from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import

    return np.asarray(cKDTree(targets).query(points)[1], dtype=np.int64)


# ----------------------------------------------------------------------------- colours


def _default_vmax(residual: np.ndarray) -> float:
    top = float(np.percentile(residual, VMAX_PERCENTILE)) if residual.size else 0.0
    return top if top > 0 else 1.0


def residual_colours(residual: np.ndarray, vmax: float | None = None) -> np.ndarray:
    """RGBA colours of residuals: ``YlOrRd`` of ``residual / vmax`` clipped to [0, 1].

    Parameters
    ----------
    residual : numpy.ndarray, shape (n,)
    vmax : float, optional
        The residual shown darkest red; default the 99th percentile of ``residual``.

    Returns
    -------
    numpy.ndarray, shape (n, 4), uint8
        Alpha 255.
    """
    r = np.asarray(residual, dtype=np.float64)
    top = _default_vmax(r) if vmax is None else float(vmax)
    if not (np.isfinite(top) and top > 0):
        raise ValueError(f"vmax must be a finite number > 0, got {vmax!r}")
    t = np.clip(np.nan_to_num(r / top, nan=0.0), 0.0, 1.0) * (len(_YLORRD) - 1)
    lo = np.minimum(np.floor(t).astype(np.int64), len(_YLORRD) - 2)
    frac = (t - lo)[:, None]
    rgb = (1.0 - frac) * _YLORRD[lo] + frac * _YLORRD[lo + 1]
    out = np.full((r.shape[0], 4), 255, dtype=np.uint8)
    out[:, :3] = np.round(rgb).astype(np.uint8)
    return out


def write_ply(explanation: Explanation, path: str | Path, *, vmax: float | None = None
              ) -> Path:
    """The mesh with vertex colours by residual (:func:`residual_colours`), as PLY.

    Parameters
    ----------
    explanation : Explanation
        Of a mesh (not of a spectrum alone).
    path : str or Path
        The file (parent folders are created).
    vmax : float, optional
        Top of the colour scale; default :meth:`Explanation.vmax`.

    Returns
    -------
    Path
    """
    import trimesh

    mesh = _mesh_of(explanation)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    colours = residual_colours(explanation.residual, vmax)
    trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces),
                    vertex_colors=colours, process=False).export(path)
    return path


def _mesh_of(explanation: Explanation) -> Mesh:
    if explanation.mesh is None:
        raise ValueError("the explanation is of a spectrum alone: pass the mesh to "
                         "rmvm.explain to draw it")
    return explanation.mesh


# ----------------------------------------------------------------------------- figure


def _views(vertices: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Three orthographic views: ``(name, screen right, screen up)``.

    Up is the coordinate axis of largest extent (a standing body stays upright); the views
    look along the axis of smallest extent from both sides, then along the remaining one.
    """
    extent = np.ptp(vertices, axis=0)
    up = int(np.argmax(extent))
    rest = [a for a in range(3) if a != up]
    depth = min(rest, key=lambda a: float(extent[a]))
    side = next(a for a in rest if a != depth)
    e = np.eye(3)
    out = []
    for name, toward in ((f"+{'xyz'[depth]}", e[depth]), (f"-{'xyz'[depth]}", -e[depth]),
                         (f"+{'xyz'[side]}", e[side])):
        out.append((f"view from {name}", np.cross(e[up], toward), e[up]))
    return out


def _draw_mesh(ax: Any, collections: Any, vertices: np.ndarray, faces: np.ndarray,
               rgba: np.ndarray, right: np.ndarray, up: np.ndarray) -> None:
    """Faces projected orthographically, far to near, with two-sided Lambertian shading."""
    toward = np.cross(right, up)
    xy = np.stack([vertices @ right, vertices @ up], axis=1)
    depth = (vertices @ toward)[faces].mean(axis=1)
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    light = toward + 0.4 * up
    light /= np.linalg.norm(light)
    colours = rgba[faces].mean(axis=1) / 255.0
    colours[:, :3] *= (0.4 + 0.6 * np.abs(normal @ light))[:, None]
    order = np.argsort(depth, kind="stable")
    polys = collections.PolyCollection(xy[faces[order]], facecolors=colours[order],
                                       edgecolors=colours[order], linewidths=0.1)
    ax.add_collection(polys)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = 0.03 * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()


def plot_explanation(explanation: Explanation, path: str | Path, *, top: int = 10,
                     vmax: float | None = None) -> Path:
    """A PNG: the mesh coloured by residual from three views, and the ``top`` eigenvalue
    contributions as bars.

    Needs matplotlib (``pip install 'rmvm[report]'``); imported here, without pyplot.

    Parameters
    ----------
    explanation : Explanation
        Of a mesh (not of a spectrum alone).
    path : str or Path
        The file (parent folders are created).
    top : int
        Eigenvalues shown (those of largest ``|contribution|``).
    vmax : float, optional
        Top of the colour scale; default :meth:`Explanation.vmax`.

    Returns
    -------
    Path

    Raises
    ------
    ImportError
        When matplotlib is missing, with the command that installs it.
    """
    figure = import_optional("matplotlib.figure", _EXTRA)
    agg = import_optional("matplotlib.backends.backend_agg", _EXTRA)
    collections = import_optional("matplotlib.collections", _EXTRA)
    colors = import_optional("matplotlib.colors", _EXTRA)
    cm = import_optional("matplotlib.cm", _EXTRA)
    mesh = _mesh_of(explanation)
    top_r = explanation.vmax() if vmax is None else float(vmax)
    rgba = residual_colours(explanation.residual, top_r)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)

    fig = figure.Figure(figsize=(12.0, 8.0), dpi=100)
    agg.FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 4, height_ratios=(2.2, 1.0), width_ratios=(1, 1, 1, 0.06),
                            left=0.05, right=0.95, top=0.9, bottom=0.08, hspace=0.3)
    for i, (name, right, up) in enumerate(_views(v)):
        ax = fig.add_subplot(grid[0, i])
        _draw_mesh(ax, collections, v, f, rgba, right, up)
        ax.set_title(name, fontsize=9)
    cmap = colors.LinearSegmentedColormap.from_list(COLOUR_MAP, _YLORRD / 255.0)
    bar = fig.colorbar(cm.ScalarMappable(colors.Normalize(0.0, top_r), cmap),
                       cax=fig.add_subplot(grid[0, 3]))
    bar.set_label("eigenvector residual (clipped)", fontsize=8)
    bar.ax.tick_params(labelsize=8)

    e = explanation.eigen
    idx = e.top(top)
    ax = fig.add_subplot(grid[1, :3])
    ax.bar(np.arange(idx.size), e.contribution[idx],
           color=["#bd0026" if z > 0 else "#2c7fb8" for z in e.z[idx]])
    ax.set_xticks(np.arange(idx.size))
    ax.set_xticklabels([f"λ{int(k) + 1}\n{np.expm1(e.log_ratio[k]):+.1%}" for k in idx],
                       fontsize=8)
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    ax.set_ylabel("contribution to log p(λ | c)", fontsize=8)
    ax.tick_params(axis="y", labelsize=8)
    ax.set_title(f"eigenvalues that weigh most ({e.component} component, responsibility "
                 f"{e.responsibility:.2f}); red: above the class, blue: below", fontsize=9)
    source = mesh.source or "mesh"
    fig.suptitle(f"{Path(source).name} against class {explanation.label} (predicted "
                 f"{explanation.predicted}, posterior {explanation.probability:.3f}; "
                 f"d² = {explanation.d2:.3g})", fontsize=11)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", facecolor="white")
    return path
