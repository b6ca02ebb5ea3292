"""``RMVMClassifier``: the scikit-learn style estimator over spectra, and retrieval.

The estimator works on :class:`rmvm.spectrum.Spectrum` objects. Meshes (``rmvm.mesh.Mesh``,
or a ``trimesh.Trimesh``, a ``meshio.Mesh`` or a ``(vertices, faces)`` pair, validated and
repaired by :func:`rmvm.mesh_io.as_mesh`) are accepted too and turned into spectra with the
estimator's own settings
(:meth:`RMVMClassifier.spectrum_settings`: ``laplacian``, ``laplacian_params``, ``n_eigs``);
for collections, compute spectra once (``rmvm.batch.compute_spectra(paths,
clf.spectrum_settings(), cache=...)``) and pass those.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import numbers
from collections.abc import Sequence

import numpy as np
from scipy.special import logsumexp
from scipy.stats import chi2
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.validation import check_is_fitted
from threadpoolctl import threadpool_limits

from rmvm._text import plural
from rmvm.damage import DamageSettings, damage_profile
from rmvm.matching import MATCHERS, Matcher, make_matcher, matcher_params
from rmvm.mesh import Mesh
from rmvm.mesh_io import MeshLike, as_mesh
from rmvm.model import TERMS, ClassModel, embedding_of, fit_class_model, shared_gamma
from rmvm.parallel import Backend, chunks, using
from rmvm.pooling import fit_rda_lognormal
from rmvm.spectrum import Spectrum, SpectrumSettings, compute_spectrum, first_eigenpairs
from rmvm.stats import (
    EIGEN_MODELS,
    DamageMixtureFit,
    MixtureLogNormalFit,
    PooledLogNormalFit,
    clean_mahalanobis2,
    damage_mixture,
    damage_responsibility,
    fit_mixture_lognormal,
)
from rmvm.weighting import (
    Topology,
    WeightChoice,
    choose_vector_weight,
    mesh_weights,
    roughness_of,
    topology_of,
)

logger = logging.getLogger(__name__)

#: :meth:`RMVMClassifier.confidence`: a prediction whose posterior is below this is flagged.
LOW_PROBABILITY = 0.9
#: :meth:`RMVMClassifier.confidence`: a mesh whose eigenvalues are this unlikely under the
#: nearest class's clean model (chi-square p-value) is flagged as far from every class.
FAR_P_VALUE = 1e-3

#: Parameters that say where and how the scores are computed, not what the model is (not
#: saved with it).
EXECUTION_PARAMS = ("cascade", "n_jobs", "backend")

#: The ``cascade`` parameter's default: the largest posterior mass the classes it leaves
#: unmatched may hold (each posterior :meth:`RMVMClassifier.predict_proba` returns is then
#: within this of the exhaustive one; the top-1 class is the exhaustive one regardless).
DEFAULT_CASCADE = 1e-3

#: Relative margin added to the cascade's upper bounds, so that rounding (of the largest
#: Gamma log-density against the one at the matched distance) cannot make a bound fall
#: below the score it bounds.
_BOUND_MARGIN = 1e-9

# _SMALL_BLAS: matching multiplies many small matrices (a few hundred rows, p columns);
# multithreaded BLAS only adds synchronisation there and is slower on a loaded machine, so
# fitting and scoring run with one BLAS thread (benchmarks/speed-2026-12-13.md, "Summary", BLAS
# threads in matching).


class RMVMClassifier(ClassifierMixin, BaseEstimator):
    """Riemannian Metric Variation Model classifier (Gasparetto & Torsello).

    One statistical model per class (:class:`rmvm.model.ClassModel`); a mesh is scored by
    ``log p(M | S) = log p(lambda | S) + w log Gamma(d^2 | S)`` and assigned to the class of
    largest score (plus log prior). The paper's choices are per-class independent
    log-normal eigenvalues, a per-class Gamma and ``w = 1`` (``rmvm.presets.PRESETS
    ["paper"]``); the defaults are the best measured ones (pooled statistics, ``w = 0.5``).
    They are restated in :data:`rmvm.presets.DEFAULTS` (which the command line reads
    without importing this module): a changed default changes both.

    Parameters
    ----------
    laplacian : {"cotangent", "belkin", "belkin-geodesic"}
        Operator of the spectra: :meth:`fit` refuses spectra computed with another, and
        meshes passed instead of spectra are solved with it.
    n_eigs : int
        ``p``. Spectra with more eigenpairs are truncated; fewer is an error.
    laplacian_params : dict, optional
        Operator parameters of the spectra (``t``, ``rho``, ``distance`` of the Belkin
        operators, as ``rmvm ... --t --rho --kernel-distance`` give them); ``None``: the
        operator's defaults. Checked by :meth:`fit` like ``laplacian``.
    max_vertices : int, optional
        Working resolution of the spectra (:class:`~rmvm.spectrum.SpectrumSettings`
        ``max_vertices``: larger meshes are decimated to at most this many vertices before
        the eigensolve; at least 100); ``None`` (default): full resolution. Checked by
        :meth:`fit` like ``laplacian``, and recorded in the model, so that :meth:`predict`
        of meshes decimates them alike.
    fill_holes : bool
        Close the boundary loops of every mesh before its eigensolve
        (:class:`~rmvm.spectrum.SpectrumSettings` ``fill_holes``; default ``True``: a scan's
        holes then barely move its eigenvalues). Checked by :meth:`fit` like ``laplacian``
        and recorded in the model.
    matching : {"refined", "sampled", "exact"}
        Matching strategy (:data:`rmvm.matching.MATCHERS`), given the parameters below that
        it declares. ``"refined"`` (default) learns each centroid on ``n_refine``
        farthest-point vertices (:meth:`rmvm.matching.RefinedMatcher.fit_centroid`);
        ``"sampled"`` is faster over an evaluation, at the same mAP (benchmarks/speed-2026-12-13.md,
        "Whole evaluation"; experiments/RESULTS.md, "Default matching: refined instead of
        sampled"); ``"exact"`` is the paper's dense assignment, far too slow for 5k-vertex
        meshes (benchmarks/SPEED.md, "Matching").
    n_samples : int
        Points per mesh of the ``sampled`` strategy (and of ``refined``'s start).
    match_iter : int
        Assignment/Procrustes alternations per matching.
    n_refine : int
        Points of the ``refined`` strategy's closest-point refinement (at least
        ``n_samples``).
    refine_iter : int
        Closest-point iterations of the ``refined`` strategy.
    terms : {"both", "eigenvalues", "eigenvectors"}
        Score terms used (``"eigenvalues"`` / ``"eigenvectors"`` for ablations).
    correspondence : bool
        Use vertex correspondence where meshes share a triangulation.
    fit_iter : int
        Centroid/rotation alternations cap when learning a class.
    min_sigma : float
        Floor of the log-normal spreads.
    priors : {"uniform", "empirical"}
        Class priors added to the log-densities in ``predict``/``predict_proba``.
    eigen_model : {"damage", "pooled", "lognormal", "mixture"}
        ``"damage"`` (default): the pooled model below, in a mixture with itself moved
        by every damage displacement of the training meshes (holes, cuts, noise, glued
        parts: :mod:`rmvm.damage`) with a wider kernel
        (:func:`rmvm.stats.damage_mixture`), so that damaged meshes are still
        recognised, while clean ones score almost as under ``"pooled"``; ``"pooled"`` (the
        default before): class means with one covariance of the log-eigenvalues shared
        by all classes, shrunk towards its diagonal
        (:func:`rmvm.stats.fit_pooled_lognormal`), or between that and each class's own
        (``pooling``);
        ``"lognormal"``: independent log-normals per class and index (the paper's);
        ``"mixture"``: the clean mixture, plus centres on the ``extra_X`` given to
        :meth:`fit` (:func:`rmvm.stats.fit_mixture_lognormal`).
    shrinkage : float, optional
        Shrinkage of the pooled covariance, in ``[0, 1]``; ``None``: Ledoit-Wolf.
    pooling : float, optional
        For ``eigen_model`` ``"damage"`` and ``"pooled"``: weight of the pooled covariance
        against each class's own scatter, in ``(0, 1]`` (regularised discriminant analysis:
        :func:`rmvm.pooling.fit_rda_lognormal`); ``1``: one covariance shared by all
        classes; ``None`` (default): chosen on the training set by leave-one-out
        (:func:`rmvm.pooling.choose_pooling`), which keeps ``1`` unless the classes
        spread measurably differently (categories of different objects rather than one
        object in many poses).
    gamma_model : {"pooled", "class"}
        ``"pooled"`` (default): one Gamma fitted to the squared distances of all classes'
        training meshes (each to its own centroid), shared by the classes; ``"class"``: a
        Gamma per class (the paper's), which three training meshes cannot pin down.
    vector_weight : float or "auto"
        Weight (finite, ``>= 0``) of the eigenvector (Gamma) term against the eigenvalue
        term in the score (1: the paper's plain sum; :meth:`rmvm.model.ClassModel.score`).
        ``"auto"`` (default): chosen from the training meshes by calibrating the
        eigenvector term alone (:func:`rmvm.weighting.choose_vector_weight`: small where
        the classes are one object in many poses, large where they are categories of
        different objects), and capped at :data:`rmvm.weighting.DEPARTED_WEIGHT` (0.5)
        for a test mesh whose topology (boundary loops, non-manifold edges, genus) no
        training mesh has, or that is much rougher than every training mesh: on a cut,
        glued or noisy mesh a large weight lets the eigenvector term outweigh the
        damage-aware eigenvalue term (:meth:`mesh_weights`; docs/method.md §4.7). The
        weight chosen is :attr:`vector_weight_`.
    damage_copies : int
        Damaged copies per training mesh of ``eigen_model="damage"``, at least 1 (default
        32; :class:`rmvm.damage.DamageSettings`).
    damage_vertices : int
        Working resolution of those copies (vertices, at least 100); 0 (default): the
        resolution of the spectra, which is what a damaged test mesh is scored at.
    damage_bandwidth : float
        Kernel width of the damaged part, in units of the clean kernel's (at least 1;
        default 4).
    damage_weight : float
        Prior weight of the damaged part of the mixture, in [0, 1].
    cascade : float, optional
        Score with the cascade (:meth:`cascade_scores`): the eigenvalue term of every class
        first (no matching), then the eigenvector term of the classes in decreasing order
        of an upper bound on their score, until neither the top class can change nor can
        the classes left unmatched hold more than ``cascade`` of the posterior mass; in
        ``(0, 1]`` (default :data:`DEFAULT_CASCADE`; 1: only the top class is guaranteed).
        :meth:`decision_function` then gives those classes their upper bound instead of
        their score. ``None``: every mesh is matched against every class (exhaustive).
        The top class (:meth:`predict`) is the exhaustive one either way, and every
        posterior (:meth:`predict_proba`) is within ``cascade`` of the exhaustive one.
        Used with ``terms="both"`` only (``"eigenvalues"`` needs no matching,
        ``"eigenvectors"`` has no cheap term to rank by); :meth:`rank` always scores in
        full. An execution parameter: not saved in model files.
    n_jobs : int
        Local worker processes for fitting (one task per class) and scoring (blocks of
        meshes against every class) when ``backend`` is not given; ``1`` runs in this
        process. Results do not depend on it (bit for bit).
    backend : rmvm.parallel.Backend, optional
        Where tasks run (e.g. :class:`rmvm.parallel.DaskBackend`); overrides ``n_jobs``.

    Attributes
    ----------
    classes_ : numpy.ndarray of str, shape (n_classes,)
    models_ : list of ClassModel
        In the order of ``classes_``.
    spectrum_settings_ : dict
        The settings of the training spectra (:meth:`SpectrumSettings.as_dict
        <rmvm.spectrum.SpectrumSettings.as_dict>` of :meth:`spectrum_settings`);
        ``predict`` refuses other settings.
    log_prior_ : numpy.ndarray, shape (n_classes,)
    vector_weight_ : float
        The weight of the eigenvector term in the score: ``vector_weight``, or the one
        chosen when it is ``"auto"`` (1.0 with ``terms`` other than ``"both"``, which use
        one term).
    weight_choice_ : rmvm.weighting.WeightChoice or None
        How ``"auto"`` chose it (``None`` when ``vector_weight`` is a number; in a loaded
        model, only the chosen weight).
    topologies_ : list of tuple or None
        The training meshes' topologies (:func:`rmvm.weighting.topology_of`), each once,
        in order of first appearance: what :meth:`mesh_weights` compares a test mesh to.
    roughness_ : float or None
        The largest :func:`rmvm.geometry.roughness` of the training meshes (``None`` when
        none records it).
    """

    def __init__(
        self,
        laplacian: str = SpectrumSettings.laplacian,
        n_eigs: int = SpectrumSettings.n_eigs,
        laplacian_params: dict | None = None,
        max_vertices: int | None = None,
        fill_holes: bool = SpectrumSettings.fill_holes,
        matching: str = "refined",
        n_samples: int = 300,
        match_iter: int = 5,
        n_refine: int = 1000,
        refine_iter: int = 10,
        terms: str = "both",
        correspondence: bool = True,
        fit_iter: int = 20,
        min_sigma: float = 1e-2,
        priors: str = "uniform",
        eigen_model: str = "damage",
        shrinkage: float | None = None,
        pooling: float | None = None,
        gamma_model: str = "pooled",
        vector_weight: float | str = "auto",
        damage_copies: int = 32,
        damage_vertices: int = 0,
        damage_bandwidth: float = 4.0,
        damage_weight: float = 0.5,
        cascade: float | None = DEFAULT_CASCADE,
        n_jobs: int = 1,
        backend: Backend | None = None,
    ) -> None:
        self.laplacian = laplacian
        self.n_eigs = n_eigs
        self.laplacian_params = laplacian_params
        self.max_vertices = max_vertices
        self.fill_holes = fill_holes
        self.matching = matching
        self.n_samples = n_samples
        self.match_iter = match_iter
        self.n_refine = n_refine
        self.refine_iter = refine_iter
        self.terms = terms
        self.correspondence = correspondence
        self.fit_iter = fit_iter
        self.min_sigma = min_sigma
        self.priors = priors
        self.eigen_model = eigen_model
        self.shrinkage = shrinkage
        self.pooling = pooling
        self.gamma_model = gamma_model
        self.vector_weight = vector_weight
        self.damage_copies = damage_copies
        self.damage_vertices = damage_vertices
        self.damage_bandwidth = damage_bandwidth
        self.damage_weight = damage_weight
        self.cascade = cascade
        self.n_jobs = n_jobs
        self.backend = backend

    # -- fitting -------------------------------------------------------------------------
    def fit(self, X: Sequence[Spectrum | MeshLike], y: Sequence[str], *,
            extra_X: Sequence[Spectrum | MeshLike] | None = None,
            extra_y: Sequence[str] | None = None,
            damage: Sequence[np.ndarray | None] | None = None) -> RMVMClassifier:
        """Learn one model per class.

        Parameters
        ----------
        X : sequence of Spectrum or Mesh, length n_meshes
            Meshes may also be ``trimesh.Trimesh``, ``meshio.Mesh`` objects or
            ``(vertices, faces)`` pairs (:func:`rmvm.mesh_io.as_mesh`), in every method.
        y : sequence of labels, length n_meshes
            Converted to ``str``.
        damage : sequence of numpy.ndarray (n_copies, >= p) or None, optional
            The damage profile of each training mesh (:func:`rmvm.damage.damage_profiles`
            with :meth:`damage_settings`; rows of NaN are skipped), for
            ``eigen_model="damage"``. When not given, profiles are computed for the
            items of ``X`` that are meshes; spectra have none (a warning says so, and
            the model is then the pooled one).
        extra_X, extra_y : sequences, optional
            Eigenvalue-only training spectra and their labels (e.g. cut copies of the
            training meshes): more centres of their class's ``eigen_model="mixture"``; they
            take no part in the centroids, the Gamma fits or the covariance. Only with
            ``eigen_model="mixture"``.

        Returns
        -------
        self

        Raises
        ------
        ValueError
            For invalid parameters (:meth:`check_params`), training spectra computed with
            another operator, other operator parameters or another normalisation than
            :meth:`spectrum_settings` (the first such spectrum is named), or labels of
            fewer than 2 classes (a one-class model gives every mesh posterior 1).
        """
        return self._fit(X, y, extra_X=extra_X, extra_y=extra_y, damage=damage,
                         min_classes=2)

    def _fit(self, X: Sequence[Spectrum | MeshLike], y: Sequence[str], *,
             extra_X: Sequence[Spectrum | MeshLike] | None, extra_y: Sequence[str] | None,
             damage: Sequence[np.ndarray | None] | None, min_classes: int) -> RMVMClassifier:
        """:meth:`fit`; ``min_classes=1`` lets the report fit the model of one class alone
        (:func:`rmvm.evaluation.run_report.report_examples`), which is no classifier."""
        self.check_params()
        X = [_as_item(item, i) for i, item in enumerate(X)]  # each mesh validated once
        own = self.spectrum_settings()
        displacements = self._displacements(X, damage)
        spectra = self._spectra(X)
        _check_training_settings(spectra, own)
        labels = np.asarray([str(v) for v in y])
        if len(labels) != len(spectra):
            raise ValueError(f"X has {len(spectra)} meshes but y has {len(labels)} labels")
        if len(spectra) == 0:
            raise ValueError("cannot fit on an empty collection")
        classes = np.unique(labels)
        if len(classes) < min_classes:
            raise ValueError(f"fitting needs at least {min_classes} classes, got "
                             f"{len(classes)} ({str(classes[0])!r}): with one class the posterior "
                             "is 1 for every mesh")
        self.spectrum_settings_ = own.as_dict()  # every training spectrum's (checked above)
        self.classes_ = classes
        extra = self._extra_eigenvalues(extra_X, extra_y, _settings_key_of(own.as_dict()))
        params = self._matcher_params()
        with self._backend() as backend:
            shared = backend.share(spectra)  # on Dask: each spectrum shipped once
            tasks = [([s for s, lab in zip(shared, labels, strict=True) if lab == label],
                      str(label), params, self.correspondence, self.fit_iter,
                      self.min_sigma, self.terms) for label in self.classes_]
            self.models_: list[ClassModel] = backend.map(_fit_task, tasks, desc="fit",
                                                         unit="class")
        for model in self.models_:  # here, not in the workers: seen on every backend
            if not model.converged:
                logger.warning("class %r: centroid did not converge in %s",
                               model.label, plural(self.fit_iter, "iteration"))
        if self.eigen_model in ("pooled", "mixture", "damage"):
            groups = [np.stack([s.eigenvalues for s, lab in zip(spectra, labels, strict=True)
                                if lab == label]) for label in self.classes_]
            fits: list[PooledLogNormalFit | MixtureLogNormalFit | DamageMixtureFit]
            if self.eigen_model in ("pooled", "damage"):
                clean = fit_rda_lognormal(groups, pooling=self.pooling,
                                          shrinkage=self.shrinkage, min_sigma=self.min_sigma)
                fits = list(clean) if self.eigen_model == "pooled" else list(damage_mixture(
                    clean, displacements, bandwidth=float(self.damage_bandwidth),
                    weight=float(self.damage_weight)))
            else:
                fits = list(fit_mixture_lognormal(groups, extra, shrinkage=self.shrinkage,
                                                  min_sigma=self.min_sigma))
            self.models_ = [dataclasses.replace(m, eigen=f)
                            for m, f in zip(self.models_, fits, strict=True)]
            logger.info("eigenvalue covariance: shrinkage %.3f, pooling weight %.3g",
                        fits[0].shrinkage, getattr(fits[0], "pooling", 1.0))
        counts = np.array([np.sum(labels == c) for c in self.classes_], dtype=np.float64)
        if counts.max() < 2 and len(self.classes_) > 1:
            self._warn_one_mesh_per_class()
        if self.gamma_model == "pooled" and self.terms != "eigenvalues":
            members = [next(s for s, lab in zip(spectra, labels, strict=True) if lab == c)
                       for c in self.classes_]
            gamma = shared_gamma(self.models_, members, self.matcher(),
                                 correspondence=self.correspondence)
            self.models_ = [dataclasses.replace(m, gamma=gamma) for m in self.models_]
        if self.priors == "empirical":
            self.log_prior_ = np.log(counts / counts.sum())
        else:
            self.log_prior_ = np.full(len(self.classes_), -np.log(len(self.classes_)))
        self.weight_choice_: WeightChoice | None = None
        if self.vector_weight == "auto" and self.terms == "both":
            by_class = [[s for s, lab in zip(spectra, labels, strict=True) if lab == c]
                        for c in self.classes_]
            self.weight_choice_ = choose_vector_weight(self.models_, by_class,
                                                       self._distances, self.log_prior_)
        self.topologies_: list[Topology | None] = list(dict.fromkeys(
            topology_of(s) for s in spectra))
        rough = [r for r in map(roughness_of, spectra) if r is not None]
        self.roughness_: float | None = max(rough) if rough else None
        return self

    @property
    def vector_weight_(self) -> float:
        """The weight of the eigenvector term in the score (see the class docstring).

        ``vector_weight`` when it is a number (also when set after fitting, as ``terms``
        may be); the weight chosen at fitting when it is ``"auto"``; 1.0 with ``terms``
        other than ``"both"``, which use one term.
        """
        if self.terms != "both":
            return 1.0
        if self.vector_weight != "auto":
            return float(self.vector_weight)
        choice = getattr(self, "weight_choice_", None)
        if choice is None:
            raise ValueError("vector_weight='auto' is chosen when fitting with "
                             "terms='both': fit again")
        return float(choice.weight)

    def mesh_weights(self, X: Sequence[Spectrum | MeshLike]) -> np.ndarray:
        """The weight of the eigenvector term in each mesh's score, shape (n_meshes,).

        :attr:`vector_weight_`; with ``vector_weight="auto"``, at most
        :data:`rmvm.weighting.DEPARTED_WEIGHT` for a mesh whose topology (boundary loops,
        non-manifold edges, genus) no training mesh has, or that is rougher than
        :data:`rmvm.weighting.ROUGHNESS_FACTOR` times the roughest training mesh: a cut,
        holed, glued or noisy copy of a training object
        (:func:`rmvm.weighting.mesh_weights`).
        """
        check_is_fitted(self, "models_")
        return self._mesh_weights(self._spectra(X))

    def _mesh_weights(self, spectra: Sequence[Spectrum]) -> np.ndarray:
        weight = self.vector_weight_
        if self.vector_weight != "auto" or self.terms != "both":
            return np.full(len(spectra), weight)
        return mesh_weights(weight, getattr(self, "topologies_", [None]), spectra,
                            getattr(self, "roughness_", None))

    def _distances(self, pairs: list[tuple[Spectrum, list[int]]]) -> list[list[float]]:
        """Squared distances of each spectrum to some class centroids, on the backend
        (the ``distances`` of :func:`rmvm.weighting.choose_vector_weight`)."""
        params = self._matcher_params()
        spectra, targets = [s for s, _ in pairs], [js for _, js in pairs]
        with self._backend() as backend:
            workers = backend.workers
            blocks = chunks(len(pairs), 4 * workers if workers > 1 else 1)
            models = self.models_
            if len(blocks) > 1:  # on Dask: the training spectra were shipped for the fit
                spectra, models = backend.share(spectra), backend.share(models)
            parts = backend.map(
                _distance_task,
                [([spectra[i] for i in block], [targets[i] for i in block], models, params,
                  self.correspondence) for block in blocks],
                desc="weight", unit="block",
            )
        return [d for part in parts for d in part]

    def _warn_one_mesh_per_class(self) -> None:
        """The warning of a fit whose classes all have one training mesh: what bounds the
        spread within a class, or which parameter leaves it unbounded."""
        unbounded = [f"{name}={value!r}" for name, value, used in (
            ("eigen_model", self.eigen_model, self.eigen_model == "lognormal"
             and self.terms != "eigenvectors"),
            ("gamma_model", self.gamma_model, self.gamma_model == "class"
             and self.terms != "eigenvalues")) if used]
        if unbounded:
            logger.warning("every class has one training mesh: the spread within a class "
                           "cannot be measured, and with %s nothing bounds it, so the "
                           "probabilities will be over-confident (the default models bound "
                           "it by the spread between classes)", " and ".join(unbounded))
        else:
            logger.warning("every class has one training mesh: the spread within a class "
                           "cannot be measured, so rmvm bounds it by the spread between the "
                           "classes (cautious probabilities; give two or more meshes of a "
                           "class for calibrated ones)")

    def check_params(self) -> None:
        """Check the model parameters without fitting anything (the first step of :meth:`fit`).

        Callers that do expensive work before fitting (computing spectra) call it first, so
        that a bad value fails before that work. Of the execution parameters, ``cascade``
        is checked here (and again when scoring), ``n_jobs`` and ``backend`` are not.

        Raises
        ------
        ValueError
            Naming the first bad parameter: an unknown ``laplacian``, ``terms``, ``priors``,
            ``gamma_model``, ``eigen_model`` or ``matching``; ``n_eigs < 1``; a parameter
            the matching strategy refuses (``n_samples < 2``, ``n_refine < n_samples``,
            ``refine_iter < 0``); ``shrinkage`` outside ``[0, 1]``, ``pooling`` outside
            ``(0, 1]``; ``vector_weight`` neither ``"auto"`` nor a finite number
            ``>= 0``; ``damage_copies < 1``, ``damage_vertices`` neither 0
            nor at least 100, ``damage_bandwidth < 1``, ``damage_weight`` outside
            ``[0, 1]``; ``cascade`` neither ``None`` nor a number in ``(0, 1]``.
        """
        self.spectrum_settings()  # invalid laplacian / laplacian_params / n_eigs fail here
        if self.terms not in TERMS:
            raise ValueError(f"terms must be one of {TERMS}, got {self.terms!r}")
        if self.priors not in ("uniform", "empirical"):
            raise ValueError(f"priors must be 'uniform' or 'empirical', got {self.priors!r}")
        if self.gamma_model not in ("class", "pooled"):
            raise ValueError(f"gamma_model must be 'class' or 'pooled', got {self.gamma_model!r}")
        if self.eigen_model not in EIGEN_MODELS:
            raise ValueError(f"eigen_model must be one of {EIGEN_MODELS}, "
                             f"got {self.eigen_model!r}")
        if self.matching not in MATCHERS:
            raise ValueError(f"matching must be one of {sorted(MATCHERS)}, "
                             f"got {self.matching!r}")
        self.matcher()  # the strategy checks the parameters it declares
        if self.shrinkage is not None and not _in_unit_interval(self.shrinkage):
            raise ValueError(f"shrinkage must be in [0, 1], got {self.shrinkage!r}")
        if self.pooling is not None and not (_in_unit_interval(self.pooling)
                                             and self.pooling > 0):
            raise ValueError(f"pooling must be in (0, 1], got {self.pooling!r}")
        if self.vector_weight != "auto" and not (
                isinstance(self.vector_weight, numbers.Real)
                and _finite_non_negative(float(self.vector_weight))):
            raise ValueError(f"vector_weight must be 'auto' or a finite number >= 0, "
                             f"got {self.vector_weight!r}")
        try:
            self.damage_settings()
        except ValueError as exc:  # in the classifier's parameter names
            raise ValueError(str(exc).replace("n_copies", "damage_copies")
                             .replace("n_vertices", "damage_vertices")) from None
        if not (_finite_non_negative(self.damage_bandwidth) and self.damage_bandwidth >= 1):
            raise ValueError(f"damage_bandwidth must be a finite number >= 1, "
                             f"got {self.damage_bandwidth!r}")
        if not _in_unit_interval(self.damage_weight):
            raise ValueError(f"damage_weight must be in [0, 1], got {self.damage_weight!r}")
        self._cascade_tol()

    def _cascade_tol(self) -> float | None:
        """``cascade`` as a float, or ``None`` for exhaustive scoring.

        Raises
        ------
        ValueError
            For anything but ``None`` or a number in ``(0, 1]`` (booleans included).
        """
        if self.cascade is None:
            return None
        if isinstance(self.cascade, bool) or not (_in_unit_interval(self.cascade)
                                                  and float(self.cascade) > 0):
            raise ValueError(f"cascade must be None (exhaustive scoring) or a number in "
                             f"(0, 1], got {self.cascade!r}")
        return float(self.cascade)

    # -- inference -----------------------------------------------------------------------
    def decision_function(self, X: Sequence[Spectrum | MeshLike]) -> np.ndarray:
        """Per-class log-densities ``log p(M | S_c)`` (without priors).

        With ``cascade`` set (the default), the classes the cascade left unmatched get an
        upper bound on their log-density instead (:meth:`cascade_scores`, which also says
        which entries are bounds): the largest entry of each row plus log prior is still
        the exhaustive one's, and the posteriors computed from these values are within
        ``cascade`` of the exhaustive ones.

        Returns
        -------
        numpy.ndarray, shape (n_meshes, n_classes)
        """
        return self.cascade_scores(X).scores

    def cascade_scores(self, X: Sequence[Spectrum | MeshLike]) -> CascadeScores:
        """The scores of :meth:`decision_function`, with what the cascade did per mesh.

        Per mesh: the eigenvalue term of every class (no matching); an upper bound ``B_c``
        of each class's joint score ``log p(M | S_c) + log prior_c``: the eigenvalue term
        plus :attr:`vector_weight_` times the largest value the Gamma log-density can take
        (:meth:`rmvm.stats.GammaFit.max_logpdf`), plus a margin of
        ``_BOUND_MARGIN * (1 + |B_c|)`` against rounding; then the full score (matching
        included) of the classes in decreasing ``B_c``, stopping when the next bound is
        below the best joint score found (no unmatched class can be the top one) **and**
        the posterior mass of the unmatched classes, computed with their bounds in place
        of their scores, is at most ``cascade``. That mass bounds their exhaustive
        posterior mass (``x / (a + x)`` grows with ``x``), and every posterior computed
        from the returned scores is within it of the exhaustive posterior. Exhaustive when
        ``cascade`` is ``None`` or ``terms`` is not ``"both"``.

        Parameters
        ----------
        X : sequence of Spectrum or Mesh, length n_meshes

        Returns
        -------
        CascadeScores
        """
        check_is_fitted(self, "models_")
        tol = self._cascade_tol()
        spectra = self._spectra(X, check=True)
        n, c = len(spectra), len(self.models_)
        if tol is None or self.terms != "both":
            return CascadeScores(self._score(spectra, self.models_),
                                 np.ones((n, c), dtype=bool), np.zeros(n))
        params = self._matcher_params()
        models = self.models_
        weights = self._mesh_weights(spectra)
        with self._backend() as backend:
            blocks = chunks(n, 4 * backend.workers if backend.workers > 1 else 1)
            if len(blocks) > 1:  # on Dask: each spectrum and model shipped once
                spectra, models = backend.share(spectra), backend.share(models)
            parts = backend.map(
                _cascade_task,
                [([spectra[i] for i in block], models, params, self.correspondence,
                  weights[block], self.log_prior_, tol) for block in blocks],
                desc="score", unit="block",
            )
        if not parts:
            return CascadeScores(np.empty((0, c)), np.zeros((0, c), dtype=bool), np.zeros(0))
        result = CascadeScores(*(np.concatenate([part[k] for part in parts])
                                 for k in range(3)))
        logger.info("cascade: %.2f of %d classes matched per mesh (%d meshes)",
                    float(result.n_matched.mean()), c, n)
        return result

    def predict_log_proba(self, X: Sequence[Spectrum | MeshLike]) -> np.ndarray:
        """Log posteriors ``log p(S_c | M)``, shape (n_meshes, n_classes)."""
        return log_posteriors(self.decision_function(X), self.log_prior_)

    def predict_proba(self, X: Sequence[Spectrum | MeshLike]) -> np.ndarray:
        """Posteriors ``p(S_c | M)``; rows sum to 1. Shape (n_meshes, n_classes)."""
        return np.exp(self.predict_log_proba(X))

    def predict(self, X: Sequence[Spectrum | MeshLike]) -> np.ndarray:
        """Class of largest posterior, shape (n_meshes,)."""
        joint = self.decision_function(X) + self.log_prior_
        return self.classes_[np.argmax(joint, axis=1)]

    def confidence(self, X: Sequence[Spectrum | MeshLike], *,
                   scores: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """When not to trust a prediction: posterior, distance to the classes, damage.

        Parameters
        ----------
        X : sequence of Spectrum or Mesh, length n_meshes
        scores : numpy.ndarray, shape (n_meshes, n_classes), optional
            :meth:`decision_function` of ``X``, if already computed.

        Returns
        -------
        dict of str to numpy.ndarray, each of length n_meshes
            ``predicted`` (class), ``probability`` (its posterior), ``distance`` (the
            smallest Mahalanobis distance of ``log lambda`` to a class mean under the clean
            pose covariance, :func:`rmvm.stats.clean_mahalanobis2`), ``p_value`` (of that
            distance under the clean model: chi-square, ``p`` degrees of freedom, for the
            nearest class; tiny values mean unlike every clean training mesh), ``damaged``
            (posterior weight of the damaged part of the predicted class's
            ``eigen_model="damage"`` model; 0 for the other models) and
            ``low_confidence`` (``probability < LOW_PROBABILITY`` or ``p_value <
            FAR_P_VALUE``).
        """
        check_is_fitted(self, "models_")
        spectra = self._spectra(X, check=True)
        if scores is None:
            scores = self.decision_function(spectra)
        proba = posteriors(scores, self.log_prior_)
        best = np.argmax(proba, axis=1) if len(spectra) else np.zeros(0, dtype=np.int64)
        lam = np.stack([s.eigenvalues for s in spectra]) if spectra else \
            np.zeros((0, self.n_eigs))
        m2 = np.stack([clean_mahalanobis2(m.eigen, lam) for m in self.models_], axis=1) \
            if spectra else np.zeros((0, len(self.models_)))
        nearest = m2.min(axis=1) if spectra else np.zeros(0)
        damaged = np.zeros(len(spectra))
        for j, m in enumerate(self.models_):
            rows = best == j
            if isinstance(m.eigen, DamageMixtureFit) and rows.any():
                damaged[rows] = damage_responsibility(m.eigen, lam[rows])
        p_value = chi2.sf(nearest, df=self.n_eigs)
        probability = proba.max(axis=1) if spectra else np.zeros(0)
        return {"predicted": self.classes_[best] if spectra else np.zeros(0, dtype=str),
                "probability": probability, "distance": np.sqrt(nearest),
                "p_value": p_value, "damaged": damaged,
                "low_confidence": (probability < LOW_PROBABILITY) | (p_value < FAR_P_VALUE)}

    def rank(self, X: Sequence[Spectrum | MeshLike], label: str) -> tuple[np.ndarray, np.ndarray]:
        """Retrieval with a class model as the query.

        Parameters
        ----------
        X : sequence of Spectrum or Mesh
            The collection to rank.
        label : str
            The query class.

        Returns
        -------
        order : numpy.ndarray, shape (n_meshes,), int64
            Indices into ``X``, best first (stable for ties: earlier items first).
        scores : numpy.ndarray, shape (n_meshes,)
            ``log p(M | S_label)`` of each item of ``X`` (in the order of ``X``).
        """
        check_is_fitted(self, "models_")
        matches = np.flatnonzero(self.classes_ == str(label))
        if matches.size == 0:
            raise ValueError(f"unknown class {label!r}; known: {list(self.classes_)}")
        model = self.models_[int(matches[0])]
        spectra = self._spectra(X, check=True)
        scores = self._score(spectra, [model])[:, 0]
        return np.argsort(-scores, kind="stable").astype(np.int64), scores

    # -- helpers -------------------------------------------------------------------------
    def spectrum_settings(self) -> SpectrumSettings:
        """The settings of the spectra this classifier is fitted on.

        ``laplacian``, ``laplacian_params``, ``n_eigs``, ``max_vertices`` and ``fill_holes``
        of these parameters, the :class:`~rmvm.spectrum.SpectrumSettings` defaults for the rest:
        compute the training spectra with it (``compute_spectra(paths,
        clf.spectrum_settings())``).
        Training spectra may have more eigenpairs (they are truncated), nothing else may
        differ.

        Raises
        ------
        ValueError
            For an unknown operator, ``n_eigs < 1`` or ``max_vertices < 100``.
        """
        return SpectrumSettings(laplacian=self.laplacian, n_eigs=self.n_eigs,
                                laplacian_params=self.laplacian_params or {},
                                max_vertices=self.max_vertices,
                                fill_holes=self.fill_holes)

    def damage_settings(self) -> DamageSettings:
        """How the damage profiles of ``eigen_model="damage"`` are made: compute them with
        ``rmvm.damage.damage_profiles(paths, clf.spectrum_settings(),
        clf.damage_settings())`` and pass them to :meth:`fit` as ``damage``.

        Raises
        ------
        ValueError
            For ``damage_copies < 1`` or a bad ``damage_vertices``.
        """
        return DamageSettings(n_copies=self.damage_copies, n_vertices=self.damage_vertices)

    def _displacements(self, X: Sequence[Spectrum | MeshLike],
                       damage: Sequence[np.ndarray | None] | None) -> np.ndarray | None:
        """The finite damage displacements of the training set, ``(n, n_eigs)``."""
        if self.eigen_model != "damage":
            if damage is not None:
                raise ValueError(f"damage profiles are used by eigen_model='damage' only, "
                                 f"not {self.eigen_model!r}")
            return None
        settings = self.damage_settings()
        if damage is None:
            damage = [damage_profile(item, self.spectrum_settings(), settings)
                      if isinstance(item, Mesh) else None for item in X]
        if len(damage) != len(X):
            raise ValueError(f"X has {len(X)} meshes but damage has {len(damage)} profiles")
        rows = []
        for i, profile in enumerate(damage):
            if profile is None:
                continue
            arr = np.asarray(profile, dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] < self.n_eigs:
                raise ValueError(f"damage profile {i} has shape {arr.shape}, expected "
                                 f"(n_copies, >= {self.n_eigs})")
            arr = arr[:, :self.n_eigs]
            rows.append(arr[np.isfinite(arr).all(axis=1)])
        if not rows:
            logger.warning("eigen_model='damage' without damage profiles (the training set "
                           "holds spectra): the model will not expect damaged meshes; "
                           "pass damage=rmvm.damage.damage_profiles(...)")
            return None
        return np.concatenate(rows)

    def _extra_eigenvalues(self, extra_X: Sequence[Spectrum | MeshLike] | None,
                           extra_y: Sequence[str] | None, settings_key: str
                           ) -> list[np.ndarray | None] | None:
        """Eigenvalues of the extra spectra per class (``None`` when there are none)."""
        if extra_X is None and extra_y is None:
            return None
        if extra_X is None or extra_y is None:
            raise ValueError("give both extra_X and extra_y, or neither")
        if self.eigen_model != "mixture":
            raise ValueError(f"extra_X is used by eigen_model='mixture' only, not "
                             f"{self.eigen_model!r}")
        more = self._spectra(extra_X)
        more_labels = np.asarray([str(v) for v in extra_y])
        if len(more_labels) != len(more):
            raise ValueError(f"extra_X has {len(more)} meshes but extra_y has "
                             f"{len(more_labels)} labels")
        if any(_settings_key(s) != settings_key for s in more):
            raise ValueError("extra spectra were computed with other settings than X")
        unknown = sorted(set(more_labels) - set(self.classes_))
        if unknown:
            raise ValueError(f"extra_y has labels not in y: {unknown}")
        return [np.stack([s.eigenvalues for s, lab in zip(more, more_labels, strict=True)
                          if lab == c])
                if np.any(more_labels == c) else None for c in self.classes_]

    def matcher(self) -> Matcher:
        """The matching strategy these parameters describe."""
        return make_matcher(**self._matcher_params())

    def _matcher_params(self) -> dict:
        """``make_matcher`` arguments: the strategy's name and the parameters it declares."""
        candidates = {"max_iter": self.match_iter, "n_samples": self.n_samples,
                      "n_refine": self.n_refine, "refine_iter": self.refine_iter}
        return {"name": self.matching, **matcher_params(self.matching, candidates)}

    def _backend(self) -> Backend:
        """The given backend (left open), or one made from ``n_jobs`` (closed after use)."""
        return using(self.backend, self.n_jobs)

    def _score(self, spectra: list[Spectrum], models: list[ClassModel]) -> np.ndarray:
        """``out[i, j] = models[j].score(spectra[i])``, in blocks of meshes."""
        params = self._matcher_params()
        weights = self._mesh_weights(spectra)
        with self._backend() as backend:
            workers = backend.workers
            blocks = chunks(len(spectra), 4 * workers if workers > 1 else 1)
            if len(blocks) > 1:  # on Dask: each spectrum and model shipped once
                spectra, models = backend.share(spectra), backend.share(models)
            parts = backend.map(
                _score_task,
                [([spectra[i] for i in block], models, params, self.terms,
                  self.correspondence, weights[block]) for block in blocks],
                desc="score", unit="block",
            )
        if not parts:
            return np.empty((0, len(models)))
        return np.concatenate(parts, axis=0)

    def _spectra(self, X: Sequence[Spectrum | MeshLike], check: bool = False) -> list[Spectrum]:
        out = []
        for i, item in enumerate(X):
            item = _as_item(item, i)
            if isinstance(item, Mesh):
                item = compute_spectrum(item, self.spectrum_settings())
            item = first_eigenpairs(item, self.n_eigs, f"item {i}")
            if check and _settings_key(item) != _settings_key_of(self.spectrum_settings_):
                raise ValueError(
                    f"item {i} ({item.source or 'spectrum'}) was computed with settings "
                    f"{item.settings}, the model with {self.spectrum_settings_}"
                )
            out.append(item)
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class CascadeScores:
    """Scores of a cascade (:meth:`RMVMClassifier.cascade_scores`).

    Attributes
    ----------
    scores : numpy.ndarray, shape (n_meshes, n_classes)
        ``log p(M | S_c)`` where ``matched``; elsewhere an upper bound of it (the
        eigenvalue term plus the weighted largest Gamma log-density, plus a rounding
        margin). What :meth:`RMVMClassifier.decision_function` returns.
    matched : numpy.ndarray of bool, shape (n_meshes, n_classes)
        Scored in full (matching included); all true for exhaustive scoring.
    pruned_mass : numpy.ndarray, shape (n_meshes,)
        Posterior mass of the unmatched classes computed from ``scores`` (their bounds):
        at most ``cascade``, and at least their exhaustive posterior mass; 0 where every
        class was matched.
    """

    scores: np.ndarray
    matched: np.ndarray
    pruned_mass: np.ndarray

    @property
    def n_matched(self) -> np.ndarray:
        """Classes scored in full per mesh, shape (n_meshes,), int64."""
        return self.matched.sum(axis=1).astype(np.int64)


def _as_item(item: object, i: int) -> Spectrum | Mesh:
    """A spectrum as it is; anything else as a mesh (:func:`rmvm.mesh_io.as_mesh`)."""
    if isinstance(item, Spectrum):
        return item
    try:
        return as_mesh(item)
    except TypeError:
        hint = " (X is a sequence of meshes: wrap a single mesh in a list)" \
            if isinstance(item, np.ndarray) else ""
        raise TypeError(f"item {i} of X is a {type(item).__name__}, expected a Spectrum or "
                        "a Mesh (or a trimesh.Trimesh, a meshio.Mesh, a (vertices, faces) "
                        f"pair; read files with rmvm.load_mesh){hint}") from None


def _in_unit_interval(value: float) -> bool:
    """Whether ``value`` is a real number in ``[0, 1]`` (anything else, e.g. a string: no)."""
    try:
        return 0.0 <= float(value) <= 1.0
    except (TypeError, ValueError):
        return False


def _finite_non_negative(value: float) -> bool:
    """Whether ``value`` is a finite real number ``>= 0`` (anything else: no)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return False
    return math.isfinite(number) and number >= 0.0


def _settings_key_of(settings: dict) -> str:
    return json.dumps(settings, sort_keys=True)


def _check_training_settings(spectra: Sequence[Spectrum], own: SpectrumSettings) -> None:
    """Refuse training spectra (already cut to ``own.n_eigs``) of other settings than ``own``.

    Raises
    ------
    ValueError
        Naming the first such spectrum's source, its settings and the classifier's.
    """
    expected = _settings_key_of(own.as_dict())
    for i, spectrum in enumerate(spectra):
        if _settings_key(spectrum) != expected:
            raise ValueError(
                f"training spectrum {i} ({spectrum.source or 'spectrum'}) was computed with "
                f"settings {spectrum.settings}, the classifier's are {own.as_dict()}; give "
                "the classifier the spectra's laplacian and laplacian_params (or compute "
                "the spectra with RMVMClassifier.spectrum_settings())"
            )


def _settings_key(spectrum: Spectrum) -> str:
    return _settings_key_of(spectrum.settings)


def log_posteriors(scores: np.ndarray, log_prior: np.ndarray) -> np.ndarray:
    """Log posteriors ``log p(S_c | M)`` from log-densities and log priors.

    Parameters
    ----------
    scores : numpy.ndarray, shape (n_meshes, n_classes)
    log_prior : numpy.ndarray, shape (n_classes,)

    Returns
    -------
    numpy.ndarray, shape (n_meshes, n_classes)
        Each row's exponentials sum to 1.
    """
    joint = np.asarray(scores, dtype=np.float64) + log_prior
    if joint.shape[0] == 0:
        return joint
    return joint - logsumexp(joint, axis=1, keepdims=True)


def posteriors(scores: np.ndarray, log_prior: np.ndarray) -> np.ndarray:
    """Posteriors ``p(S_c | M)`` from log-densities (``decision_function``) and log priors.

    Parameters
    ----------
    scores : numpy.ndarray, shape (n_meshes, n_classes)
    log_prior : numpy.ndarray, shape (n_classes,)

    Returns
    -------
    numpy.ndarray, shape (n_meshes, n_classes)
        Rows sum to 1: ``exp(j - max j) / sum exp(j - max j)`` of each row's joint
        ``j = scores + log_prior`` (the exponential of :func:`log_posteriors` up to the last
        bits; mesh-as-query distances are computed from these values).
    """
    joint = np.asarray(scores, dtype=np.float64) + log_prior
    if joint.size == 0:
        return joint
    p = np.exp(joint - joint.max(axis=1, keepdims=True))
    return p / p.sum(axis=1, keepdims=True)


def _fit_task(members: list[Spectrum], label: str, matcher_params: dict,
              correspondence: bool, fit_iter: int, min_sigma: float,
              terms: str) -> ClassModel:
    """Task: learn one class (see :func:`rmvm.model.fit_class_model`)."""
    with threadpool_limits(limits=1, user_api="blas"):  # see _SMALL_BLAS
        return fit_class_model(members, label, make_matcher(**matcher_params),
                               correspondence=correspondence, max_iter=fit_iter,
                               min_sigma=min_sigma, terms=terms, warn=False)


def _score_task(spectra: list[Spectrum], models: list[ClassModel], matcher_params: dict,
                terms: str, correspondence: bool, vector_weights: np.ndarray) -> np.ndarray:
    """Task: ``log p(M | S)`` of a block of meshes against every model, shape (n, n_models);
    ``vector_weights``: each mesh's weight of the eigenvector term."""
    matcher = make_matcher(**matcher_params)
    out = np.empty((len(spectra), len(models)))
    with threadpool_limits(limits=1, user_api="blas"):  # see _SMALL_BLAS
        for i, spec in enumerate(spectra):
            view = matcher.view(embedding_of(spec))
            for j, model in enumerate(models):
                out[i, j] = model.score(spec, matcher, terms=terms, view=view,
                                        correspondence=correspondence,
                                        vector_weight=float(vector_weights[i]))
    return out


def _distance_task(spectra: list[Spectrum], targets: list[list[int]],
                   models: list[ClassModel], matcher_params: dict,
                   correspondence: bool) -> list[list[float]]:
    """Task: ``d^2`` of each spectrum to the centroids of its listed models."""
    matcher = make_matcher(**matcher_params)
    with threadpool_limits(limits=1, user_api="blas"):  # see _SMALL_BLAS
        return [[models[j].distance(spec, matcher, correspondence=correspondence)
                 for j in js] for spec, js in zip(spectra, targets, strict=True)]


def _cascade_task(spectra: list[Spectrum], models: list[ClassModel], matcher_params: dict,
                  correspondence: bool, vector_weights: np.ndarray, log_prior: np.ndarray,
                  tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Task: the cascade (:meth:`RMVMClassifier.cascade_scores`) of a block of meshes;
    ``vector_weights``: each mesh's weight of the eigenvector term.

    Returns
    -------
    scores : numpy.ndarray, shape (n, n_models)
    matched : numpy.ndarray of bool, shape (n, n_models)
    pruned_mass : numpy.ndarray, shape (n,)
    """
    matcher = make_matcher(**matcher_params)
    n, c = len(spectra), len(models)
    scores = np.empty((n, c))
    matched = np.zeros((n, c), dtype=bool)
    mass = np.zeros(n)
    if n == 0:
        return scores, matched, mass
    log_tol = math.log(tol)
    with threadpool_limits(limits=1, user_api="blas"):  # see _SMALL_BLAS
        # The eigenvalue term mesh by mesh, as ClassModel.score computes it: a block-wise
        # evaluation would round differently with the block's size, and the bounds (the
        # scores of unmatched classes) would then depend on n_jobs and the backend.
        p = models[0].n_eigs
        eig = np.array([[float(m.eigen.logpdf(s.eigenvalues[:p])) for m in models]
                        for s in spectra]).reshape(n, c)
        vec = np.array([m.gamma.max_logpdf() for m in models])
        bound = eig + np.asarray(vector_weights, dtype=np.float64)[:, None] * vec
        bound = bound + _BOUND_MARGIN * (1.0 + np.abs(bound))  # (n, c), log-densities
        for i, spec in enumerate(spectra):
            row = bound[i] + log_prior  # joint
            view = matcher.view(embedding_of(spec))
            if np.isnan(row).any() or np.isposinf(row).any():
                order, stop = np.arange(c), False  # no usable bound: score every class
            else:
                order, stop = np.argsort(-row, kind="stable"), True
            top = row[order]
            # tail[k]: log sum exp of the bounds of order[k:] (tail[c] = -inf)
            tail = np.append(np.logaddexp.accumulate(top[::-1])[::-1], -np.inf)
            best, seen = -np.inf, -np.inf
            for k, j in enumerate(order):
                scores[i, j] = models[j].score(spec, matcher, terms="both", view=view,
                                               correspondence=correspondence,
                                               vector_weight=float(vector_weights[i]))
                matched[i, j] = True
                joint = scores[i, j] + log_prior[j]
                best, seen = max(best, joint), np.logaddexp(seen, joint)
                if stop and k + 1 < c and top[k + 1] < best:
                    left = tail[k + 1] - np.logaddexp(seen, tail[k + 1])
                    if left <= log_tol:
                        mass[i] = math.exp(left)
                        break
            rest = ~matched[i]
            scores[i, rest] = bound[i, rest]
    return scores, matched, mass
