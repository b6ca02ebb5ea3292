"""The two densities of the model: Gamma for eigenvector distances, log-normal for eigenvalues.

Both are fitted by maximum likelihood and evaluated as log-densities, so that the class
score of docs/method.md §4.7 is a plain sum. The paper's equations 11, 13 and 19 carry typos
(``sqrt(x)`` for ``x``; a missing square on sigma); the standard densities are used here.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

# scipy.special (digamma, gammaln, logsumexp, polygamma) is named as ``scipy.special.f``:
# scipy imports the submodule on first use, so importing this module (the command line
# does, for its option choices) does not pay for it (benchmarks/startup.md).

logger = logging.getLogger(__name__)

#: Distances below this are treated as this value (``log 0`` is undefined).
MIN_DISTANCE = 1e-9
#: Upper bound on the Gamma shape: all-equal samples have an infinite MLE.
MAX_SHAPE = 1e6


@dataclass(frozen=True)
class GammaFit:
    """A fitted Gamma distribution ``x ~ Gamma(shape=k, scale=theta)``.

    Attributes
    ----------
    shape : float
        ``k > 0``.
    scale : float
        ``theta > 0``; the mean is ``k * theta``.
    n_samples : int
        Number of samples the fit used.
    newton_steps : int
        Newton iterations taken after Minka's starting value.
    """

    shape: float
    scale: float
    n_samples: int = 0
    newton_steps: int = 0

    def logpdf(self, x: np.ndarray | float) -> np.ndarray:
        """Log-density ``(k-1) log x - x/theta - k log theta - log Gamma(k)``.

        ``x`` is clipped below at :data:`MIN_DISTANCE`.
        """
        x = np.maximum(np.asarray(x, dtype=np.float64), MIN_DISTANCE)
        k, th = self.shape, self.scale
        return (k - 1.0) * np.log(x) - x / th - k * np.log(th) - scipy.special.gammaln(k)

    def max_logpdf(self) -> float:
        """The largest value :meth:`logpdf` takes, over every ``x``.

        With the clipping at :data:`MIN_DISTANCE`, :meth:`logpdf` is, on
        ``[MIN_DISTANCE, inf)``, concave with its maximum at the mode ``(k - 1) theta``
        when ``k > 1``, and decreasing when ``k <= 1``; so the maximum is at
        ``max((k - 1) theta, MIN_DISTANCE)``. It bounds the eigenvector term of a score
        before any matching (the cascade of
        :meth:`rmvm.classifier.RMVMClassifier.cascade_scores`); it is exact up to the
        rounding of one evaluation, which the cascade covers by a margin.

        Returns
        -------
        float
        """
        return float(self.logpdf(max((self.shape - 1.0) * self.scale, MIN_DISTANCE)))


def fit_gamma(x: np.ndarray, *, tol: float = 1e-10, max_steps: int = 50) -> GammaFit:
    """Maximum-likelihood Gamma fit: Minka's closed-form start, then Newton steps.

    The MLE shape solves ``log k - digamma(k) = s`` with ``s = log(mean x) - mean(log x)``;
    Minka's start is ``k0 = (3 - s + sqrt((s - 3)^2 + 24 s)) / (12 s)``; then
    ``theta = mean(x) / k``.

    Parameters
    ----------
    x : array_like, shape (n_samples,)
        Non-negative samples (squared geodesic distances). Values below
        :data:`MIN_DISTANCE` are raised to it.
    tol : float
        Relative change of ``k`` at which Newton stops.
    max_steps : int
        Newton iteration cap.

    Returns
    -------
    GammaFit

    Notes
    -----
    Degenerate samples, which the MLE cannot handle, get documented fallbacks:

    - ``n_samples == 1``: shape 1 (an exponential) with the sample as mean.
    - all samples equal (``s`` = 0 to rounding): shape :data:`MAX_SHAPE`, the mean kept.
    """
    x = np.maximum(np.asarray(x, dtype=np.float64).ravel(), MIN_DISTANCE)
    if x.size == 0:
        raise ValueError("fit_gamma needs at least one sample")
    if not np.all(np.isfinite(x)):
        raise ValueError("fit_gamma got non-finite samples")
    mean = float(x.mean())
    if x.size == 1:
        logger.debug("Gamma fit on one sample: exponential with mean %.3g", mean)
        return GammaFit(1.0, mean, 1, 0)
    s = float(np.log(mean) - np.mean(np.log(x)))
    if s <= 1e-12:
        return GammaFit(MAX_SHAPE, mean / MAX_SHAPE, int(x.size), 0)
    k = (3.0 - s + np.sqrt((s - 3.0) ** 2 + 24.0 * s)) / (12.0 * s)
    steps = 0
    for steps in range(1, max_steps + 1):
        f = np.log(k) - scipy.special.digamma(k) - s
        fprime = 1.0 / k - scipy.special.polygamma(1, k)
        k_new = k - f / fprime
        if k_new <= 0:  # Newton overshoot: halve towards zero instead
            k_new = k / 2.0
        done = abs(k_new - k) <= tol * k
        k = k_new
        if done:
            break
    k = float(min(k, MAX_SHAPE))
    return GammaFit(k, mean / k, int(x.size), steps)


@dataclass(frozen=True)
class LogNormalFit:
    """Independent log-normal models of the eigenvalues, one per index.

    Attributes
    ----------
    mu : numpy.ndarray, shape (p,)
        Mean of ``log lambda_i``; ``exp(mu)`` is the geometric-mean spectrum ``Lambda_0``.
    sigma : numpy.ndarray, shape (p,)
        Standard deviation of ``log lambda_i`` (maximum likelihood, divisor N), raised to
        at least ``min_sigma``.
    """

    mu: np.ndarray
    sigma: np.ndarray

    def logpdf(self, eigenvalues: np.ndarray) -> np.ndarray:
        """Sum over indices of the log-normal log-densities.

        Parameters
        ----------
        eigenvalues : array_like, shape (p,) or (n_meshes, p)
            Positive eigenvalues, in the same order as ``mu``.

        Returns
        -------
        float or numpy.ndarray, shape (n_meshes,)
        """
        lam = np.asarray(eigenvalues, dtype=np.float64)
        if lam.shape[-1] != self.mu.shape[0]:
            raise ValueError(
                f"got {lam.shape[-1]} eigenvalues, the model has {self.mu.shape[0]}"
            )
        loglam = np.log(np.maximum(lam, np.finfo(float).tiny))
        z = (loglam - self.mu) / self.sigma
        per_index = -0.5 * z**2 - np.log(self.sigma) - 0.5 * np.log(2 * np.pi) - loglam
        return per_index.sum(axis=-1)


def fit_lognormal(eigenvalues: np.ndarray, *, min_sigma: float = 1e-2) -> LogNormalFit:
    """Fit one log-normal per eigenvalue index by maximum likelihood.

    Parameters
    ----------
    eigenvalues : array_like, shape (n_meshes, p)
        Positive eigenvalues of the class's meshes, ordered ascending per mesh.
    min_sigma : float
        Floor on ``sigma`` (in log units: 0.01 is a 1% relative spread). Without it a
        class of one mesh, or of identical meshes, has ``sigma = 0`` and an infinite density.

    Returns
    -------
    LogNormalFit
    """
    loglam = _log_eigenvalues(eigenvalues,
                              "fit_lognormal needs an (n_meshes, p) array with n_meshes >= 1")
    mu = loglam.mean(axis=0)
    sigma = np.maximum(loglam.std(axis=0), min_sigma)
    return LogNormalFit(mu, sigma)


def _log_eigenvalues(eigenvalues: np.ndarray, shape_error: str) -> np.ndarray:
    """``log`` of an (n_meshes, p) array of eigenvalues, refusing empty, non-finite or
    non-positive input (``shape_error`` is the message for a bad shape)."""
    lam = np.asarray(eigenvalues, dtype=np.float64)
    if lam.ndim != 2 or lam.shape[0] == 0:
        raise ValueError(shape_error)
    if np.any(~np.isfinite(lam)) or np.any(lam <= 0):
        raise ValueError("eigenvalues must be finite and positive")
    return np.log(lam)


#: Eigenvalue models: the paper's independent per-class log-normals, one shared (pooled,
#: shrunk) covariance of the log-eigenvalues across classes, or a mixture with that
#: covariance centred on every training spectrum (:func:`fit_mixture_lognormal`).
EIGEN_MODELS = ("lognormal", "pooled", "mixture", "damage")


class _CachedKernels:
    """Base of the eigenvalue models that keep :class:`_Kernels` (``functools.
    cached_property``, made on first use): their pickled state leaves the kernels out, and
    a worker that receives a model rebuilds them (the damage mixture's are as large as its
    displacements)."""

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if not isinstance(v, _Kernels)}


@dataclass(frozen=True)
class PooledLogNormalFit(_CachedKernels):
    """Multivariate log-normal eigenvalue model of one class, with a covariance shared by
    all classes (see :func:`fit_pooled_lognormal`) or one between that and the class's own
    (:func:`rmvm.pooling.fit_rda_lognormal`).

    Attributes
    ----------
    mu : numpy.ndarray, shape (p,)
        Class mean of ``log lambda``.
    cov : numpy.ndarray, shape (p, p)
        Covariance of ``log lambda`` (symmetric positive definite).
    shrinkage : float
        Weight of the diagonal target in ``cov`` (0: the pooled sample covariance).
    pooling : float
        Weight of the pooled covariance in ``cov`` against the class's own scatter
        (:func:`rmvm.pooling.fit_rda_lognormal`); 1: ``cov`` is the pooled covariance.
    """

    mu: np.ndarray
    cov: np.ndarray
    shrinkage: float
    pooling: float = 1.0

    @property
    def sigma(self) -> np.ndarray:
        """Per-index standard deviations ``sqrt(diag(cov))``, shape (p,)."""
        return np.sqrt(np.diag(self.cov))

    @functools.cached_property
    def _kernels(self) -> _Kernels:
        """The one kernel, its covariance factorised on first use."""
        return _Kernels(self.mu[None, :], self.cov)

    def logpdf(self, eigenvalues: np.ndarray) -> np.ndarray:
        """Log-density of the eigenvalues (a density of ``lambda``, Jacobian included).

        Parameters
        ----------
        eigenvalues : array_like, shape (p,) or (n_meshes, p)

        Returns
        -------
        float or numpy.ndarray, shape (n_meshes,)
        """
        return self._kernels.logpdf(eigenvalues)


def fit_pooled_lognormal(groups: Sequence[np.ndarray], *, shrinkage: float | None = None,
                         min_sigma: float = 1e-2) -> list[PooledLogNormalFit]:
    """Class means of ``log lambda`` with one covariance pooled over all classes.

    The within-class residuals of every class are pooled (divisor ``N - C``: unbiased), and
    the covariance is shrunk towards its diagonal, ``(1 - a) S + a diag(S)``, with ``a``
    from the Ledoit-Wolf formula (:func:`sklearn.covariance.ledoit_wolf_shrinkage`, on the
    standardised residuals) unless ``shrinkage`` is given. Pooling is what makes a class
    of two or three meshes usable: its own spread is not estimable, the collection's is;
    the off-diagonal terms capture that neighbouring eigenvalues move together.

    Parameters
    ----------
    groups : sequence of numpy.ndarray, each shape (n_c, p)
        Positive eigenvalues of each class's training meshes.
    shrinkage : float in [0, 1], optional
    min_sigma : float
        Floor of the per-index standard deviations (log units), as in
        :func:`fit_lognormal`.

    Notes
    -----
    A collection of **one mesh per class** has no within-class residual, so its spread is
    not estimable. Each class "mean" is then one mesh, and the variance of the class means
    about their grand mean is the between-class variance *plus* the within-class one: an
    upper bound (in expectation) of the within-class variance. Such a collection gets the
    isotropic covariance ``v I``, ``v`` the mean over the ``p`` indices of that variance
    (divisor ``C - 1``; floored at ``min_sigma**2``; shrinkage 1). Being isotropic, it
    leaves the nearest class (Euclidean in ``log lambda``) as it was; being an upper bound,
    it makes the posteriors cautious rather than certain. With one class and one mesh,
    the floor ``min_sigma**2 I``.

    Returns
    -------
    list of PooledLogNormalFit
        One per group, in order, sharing ``cov``.
    """
    logs = [_log_eigenvalues(lam, "every group needs an (n_meshes, p) array with "
                                  "n_meshes >= 1") for lam in groups]
    p = logs[0].shape[1]
    if any(g.shape[1] != p for g in logs):
        raise ValueError("groups have different numbers of eigenvalues")
    mus = [g.mean(axis=0) for g in logs]
    resid = np.concatenate([g - m for g, m in zip(logs, mus, strict=True)])
    dof = resid.shape[0] - len(logs)
    if dof < 1:  # one mesh per class: the spread of the class means bounds it (Notes)
        between = np.var(np.stack(mus), axis=0, ddof=1).mean() if len(mus) > 1 else 0.0
        cov = np.eye(p) * max(float(between), min_sigma**2)
        a = 1.0
    else:
        s = resid.T @ resid / dof
        sd = np.sqrt(np.maximum(np.diag(s), min_sigma**2))
        if shrinkage is None:
            from sklearn.covariance import ledoit_wolf_shrinkage  # slow to import

            a = float(ledoit_wolf_shrinkage(resid / sd, assume_centered=True))
            a = a if np.isfinite(a) else 1.0  # no spread at all: nothing to correlate
        else:
            a = float(shrinkage)
        if not 0.0 <= a <= 1.0:
            raise ValueError(f"shrinkage must be in [0, 1], got {a}")
        corr = s / np.outer(sd, sd)
        np.fill_diagonal(corr, 1.0)  # the floored variances
        corr = (1.0 - a) * corr + a * np.eye(p)
        if np.linalg.eigvalsh(corr).min() <= 1e-10:
            raise ValueError(f"the pooled covariance is singular ({dof} residual degrees of "
                             f"freedom for {p} eigenvalues): use a shrinkage above 0")
        cov = corr * np.outer(sd, sd)
    return [PooledLogNormalFit(m, cov, a) for m in mus]


@dataclass(frozen=True)
class MixtureLogNormalFit(_CachedKernels):
    """Equal-weight mixture of log-normals of one class, one centred on each of its training
    spectra, all with the covariance shared by the classes (see
    :func:`fit_mixture_lognormal`).

    Attributes
    ----------
    centres : numpy.ndarray, shape (n_centres, p)
        ``log lambda`` of the class's training spectra (and of any extra, eigenvalue-only
        spectra such as cut copies of them).
    cov : numpy.ndarray, shape (p, p)
        Kernel covariance of ``log lambda`` (the pooled within-class covariance).
    shrinkage : float
        Weight of the diagonal target in ``cov``.
    """

    centres: np.ndarray
    cov: np.ndarray
    shrinkage: float

    @property
    def mu(self) -> np.ndarray:
        """Mean of the centres, shape (p,)."""
        return self.centres.mean(axis=0)

    @property
    def sigma(self) -> np.ndarray:
        """Kernel standard deviations ``sqrt(diag(cov))``, shape (p,)."""
        return np.sqrt(np.diag(self.cov))

    def logpdf(self, eigenvalues: np.ndarray) -> np.ndarray:
        """Log-density of the eigenvalues (a density of ``lambda``, Jacobian included):
        ``log mean_i N(log lambda; c_i, cov) - sum_k log lambda_k``.

        Parameters
        ----------
        eigenvalues : array_like, shape (p,) or (n_meshes, p)

        Returns
        -------
        float or numpy.ndarray, shape (n_meshes,)
        """
        return self._kernels.logpdf(eigenvalues)

    @functools.cached_property
    def _kernels(self) -> _Kernels:
        """The centres, whitened on first use."""
        return _Kernels(self.centres, self.cov)


@dataclass(frozen=True)
class DamageMixtureFit(_CachedKernels):
    """Eigenvalue model of one class that expects damaged meshes (see
    :func:`fit_damage_mixture`).

    ``p(log lambda) = (1 - w) N(mu, cov) + w mean_j N(mu + d_j, h^2 cov)``: the pooled
    log-normal of the class (:class:`PooledLogNormalFit`), and the same moved by every
    damage displacement ``d_j`` with an ``h`` times wider kernel.

    Attributes
    ----------
    mu : numpy.ndarray, shape (p,)
        Class mean of ``log lambda``.
    displacements : numpy.ndarray, shape (n_displacements, p)
        Damage displacements of ``log lambda`` (:mod:`rmvm.damage`), shared by the classes.
    cov : numpy.ndarray, shape (p, p)
        Covariance of the clean part (pooled and shrunk, or per class: ``pooling``).
    bandwidth : float
        ``h``.
    weight : float
        ``w``, the prior weight of the damaged part.
    shrinkage : float
        Of ``cov``.
    pooling : float
        As :attr:`PooledLogNormalFit.pooling`.
    """

    mu: np.ndarray
    displacements: np.ndarray
    cov: np.ndarray
    bandwidth: float
    weight: float
    shrinkage: float
    pooling: float = 1.0

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations of the clean part ``sqrt(diag(cov))``, shape (p,)."""
        return np.sqrt(np.diag(self.cov))

    @functools.cached_property
    def _damaged(self) -> _Kernels:
        """The damaged part's kernels, whitened on first use (not pickled)."""
        return _Kernels(self.mu[None, :] + self.displacements, self.bandwidth**2 * self.cov)

    @functools.cached_property
    def _clean(self) -> _Kernels:
        """The clean part's one kernel, its covariance factorised on first use."""
        return _Kernels(self.mu[None, :], self.cov)

    def logpdf(self, eigenvalues: np.ndarray) -> np.ndarray:
        """Log-density of the eigenvalues (a density of ``lambda``, Jacobian included).

        Parameters
        ----------
        eigenvalues : array_like, shape (p,) or (n_meshes, p)

        Returns
        -------
        float or numpy.ndarray, shape (n_meshes,)
        """
        clean, damaged = self.parts(eigenvalues)
        return np.logaddexp(clean, damaged)

    def parts(self, eigenvalues: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The two weighted terms of :meth:`logpdf`: ``log((1 - w) N(mu, cov))`` and
        ``log(w mean_j N(mu + d_j, h^2 cov))`` (``-inf`` for a part of weight 0; the
        damaged part is not evaluated then).

        Parameters
        ----------
        eigenvalues : array_like, shape (p,) or (n_meshes, p)

        Returns
        -------
        (float or numpy.ndarray, float or numpy.ndarray)
            Each of shape (n_meshes,) for a 2-d input.
        """
        clean = self._clean.logpdf(eigenvalues)
        if not len(self.displacements) or self.weight == 0:
            return clean, np.full_like(clean, -np.inf)
        damaged = np.log(self.weight) + self._damaged.logpdf(eigenvalues)
        if self.weight == 1:
            return np.full_like(damaged, -np.inf), damaged
        return np.log1p(-self.weight) + clean, damaged


def fit_damage_mixture(groups: Sequence[np.ndarray], displacements: np.ndarray | None, *,
                       bandwidth: float = 4.0, weight: float = 0.5,
                       shrinkage: float | None = None, min_sigma: float = 1e-2,
                       max_displacements: int = 4096) -> list[DamageMixtureFit]:
    """Per class, the pooled log-normal and its damaged versions: :func:`damage_mixture`
    of :func:`fit_pooled_lognormal` on ``groups`` (class means, the pose covariance pooled
    over the classes).

    Parameters
    ----------
    groups : sequence of numpy.ndarray, each shape (n_c, p)
        Positive eigenvalues of each class's training meshes.
    displacements, bandwidth, weight, max_displacements
        As :func:`damage_mixture`.
    shrinkage, min_sigma
        As :func:`fit_pooled_lognormal`.

    Returns
    -------
    list of DamageMixtureFit
        One per group, in order, sharing ``cov`` and ``displacements``.
    """
    return damage_mixture(fit_pooled_lognormal(groups, shrinkage=shrinkage,
                                               min_sigma=min_sigma),
                          displacements, bandwidth=bandwidth, weight=weight,
                          max_displacements=max_displacements)


def damage_mixture(clean: Sequence[PooledLogNormalFit], displacements: np.ndarray | None, *,
                   bandwidth: float = 4.0, weight: float = 0.5,
                   max_displacements: int = 4096) -> list[DamageMixtureFit]:
    """Each clean class model in a mixture with its damaged versions.

    Every displacement, pooled over the training meshes of *all* classes (a cut or a hole
    moves a spectrum in much the same way whichever mesh it lands on, and far more than
    the classes differ), moves every class mean; those components get a kernel
    ``bandwidth`` times wider than the class's covariance, since one mesh's displacement
    only approximates another's. Measured against the alternatives in
    ``experiments/RESULTS.md``, "Damaged meshes".

    Parameters
    ----------
    clean : sequence of PooledLogNormalFit
        The class models of clean meshes (:func:`fit_pooled_lognormal`, or
        :func:`rmvm.pooling.fit_rda_lognormal` with a covariance per class).
    displacements : numpy.ndarray, shape (n, p), or None
        ``log lambda(damaged) - log lambda(clean)`` rows (finite); ``None`` or empty: the
        models are the clean ones.
    bandwidth : float
        At least 1.
    weight : float in [0, 1]
        Prior weight of the damaged part (0: the clean model only).
    max_displacements : int
        More displacements than this are subsampled (seeded, without replacement), which
        bounds the cost of a score on large collections.

    Returns
    -------
    list of DamageMixtureFit
        One per clean model, in order, sharing ``displacements``.
    """
    if not np.isfinite(bandwidth) or bandwidth < 1:
        raise ValueError(f"bandwidth must be at least 1, got {bandwidth}")
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"weight must be in [0, 1], got {weight}")
    p = clean[0].mu.shape[0]
    d = np.zeros((0, p)) if displacements is None else np.array(displacements, np.float64)
    if d.ndim != 2 or d.shape[1] != p:
        raise ValueError(f"displacements must have shape (n, {p}), got {d.shape}")
    if not np.isfinite(d).all():
        raise ValueError("displacements must be finite")
    if len(d) > max_displacements:
        keep = np.sort(np.random.default_rng(0).choice(len(d), max_displacements,
                                                       replace=False))
        d = d[keep]
    d.setflags(write=False)
    w = float(weight) if len(d) else 0.0
    return [DamageMixtureFit(fit.mu, d, fit.cov, float(bandwidth), w, fit.shrinkage,
                             fit.pooling) for fit in clean]


#: The eigenvalue model of one class: whichever fit ``eigen_model`` chose.
EigenFit = LogNormalFit | PooledLogNormalFit | MixtureLogNormalFit | DamageMixtureFit


def damage_responsibility(fit: DamageMixtureFit, eigenvalues: np.ndarray) -> np.ndarray:
    """Posterior weight of the damaged part of ``fit`` for each spectrum, in [0, 1].

    Near 1: under this class, the eigenvalues are far likelier as a damaged mesh's than as
    a clean one's.

    Parameters
    ----------
    fit : DamageMixtureFit
    eigenvalues : array_like, shape (n_meshes, p)

    Returns
    -------
    numpy.ndarray, shape (n_meshes,)
    """
    lam = np.atleast_2d(np.asarray(eigenvalues, dtype=np.float64))
    if fit.weight == 0 or not len(fit.displacements):
        return np.zeros(len(lam))
    clean, damaged = fit.parts(lam)
    return np.clip(1.0 - np.exp(clean - np.logaddexp(clean, damaged)), 0.0, 1.0)


def clean_mahalanobis2(fit: EigenFit, eigenvalues: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance of ``log lambda`` to the class mean under the clean
    covariance of ``fit`` (diagonal ``sigma**2`` for the paper's independent log-normals).

    Under the clean model this is chi-square distributed with ``p`` degrees of freedom, so
    a large value says the mesh is unlike every clean training mesh of the class.

    Parameters
    ----------
    fit : EigenFit
    eigenvalues : array_like, shape (n_meshes, p)

    Returns
    -------
    numpy.ndarray, shape (n_meshes,)
    """
    lam = np.atleast_2d(np.asarray(eigenvalues, dtype=np.float64))
    diff = np.log(np.maximum(lam, np.finfo(float).tiny)) - fit.mu
    cov = fit.cov if hasattr(fit, "cov") else np.diag(fit.sigma**2)
    chol = np.linalg.cholesky(cov)
    w = scipy.linalg.solve_triangular(chol, diff.T, lower=True)
    return np.einsum("ij,ij->j", w, w)


#: Centres per block of :func:`_kernel_logpdf` (a block is ``n x block x p`` floats).
_CENTRE_BLOCK = 256


def _kernel_logpdf(eigenvalues: np.ndarray, centres: np.ndarray, cov: np.ndarray
                   ) -> np.ndarray:
    """``log mean_i N(log lambda; centres_i, cov) - sum_k log lambda_k``.

    The density of ``lambda`` (Jacobian included) of an equal-weight mixture of
    log-normals; one centre is the multivariate log-normal. Mahalanobis distances are
    taken on whitened differences, in blocks of centres (no cancellation, bounded memory).

    Parameters
    ----------
    eigenvalues : array_like, shape (p,) or (n_meshes, p)
    centres : numpy.ndarray, shape (n_centres, p)
    cov : numpy.ndarray, shape (p, p)

    Returns
    -------
    float or numpy.ndarray, shape (n_meshes,)
    """
    return _Kernels(centres, cov).logpdf(eigenvalues)


class _Kernels:
    """The mixture of :func:`_kernel_logpdf` with its centres whitened once.

    A model that scores many meshes (every eigenvalue model but the per-index log-normals)
    keeps one, so that each score whitens only the mesh; the values are those of
    :func:`_kernel_logpdf`, to the bit.
    """

    def __init__(self, centres: np.ndarray, cov: np.ndarray) -> None:
        self.p = centres.shape[1]
        self.chol = np.linalg.cholesky(cov)
        self.wc = scipy.linalg.solve_triangular(self.chol, centres.T, lower=True).T  # (m, p)
        # The constant terms, each as the sum below took it.
        self.log_count = np.log(self.wc.shape[0])
        self.log_det = np.log(np.diag(self.chol)).sum()
        self.log_norm = 0.5 * self.p * np.log(2 * np.pi)

    def logpdf(self, eigenvalues: np.ndarray) -> np.ndarray:
        lam = np.asarray(eigenvalues, dtype=np.float64)
        p, chol, wc = self.p, self.chol, self.wc
        if lam.shape[-1] != p:
            raise ValueError(f"got {lam.shape[-1]} eigenvalues, the model has {p}")
        loglam = np.atleast_2d(np.log(np.maximum(lam, np.finfo(float).tiny)))
        if not np.isfinite(loglam).all():
            raise ValueError("eigenvalues must be finite")
        # The same LAPACK solve as with the finiteness check, which is done above.
        wx = scipy.linalg.solve_triangular(chol, loglam.T, lower=True,
                                           check_finite=False).T  # (n, p)
        d2 = np.empty((wx.shape[0], wc.shape[0]))
        for start in range(0, wc.shape[0], _CENTRE_BLOCK):
            diff = wx[:, None, :] - wc[None, start:start + _CENTRE_BLOCK, :]
            d2[:, start:start + _CENTRE_BLOCK] = np.einsum("ijk,ijk->ij", diff, diff)
        out = (_logsumexp_rows(-0.5 * d2) - self.log_count - self.log_det - self.log_norm
               - loglam.sum(axis=1))
        return out if lam.ndim == 2 else out[0]


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """``scipy.special.logsumexp(a, axis=1)`` of a finite ``(n, m)`` array, to the bit.

    The same steps as SciPy's (the maximum of each row and the count of its ties kept out
    of the sum, ``log1p`` of the rest) without its array-API dispatch, which cost more than
    the arithmetic in the eigenvalue term of every mesh against every class.
    """
    if a.shape[1] == 1:
        return a[:, 0].copy()  # log1p(0) + log(1) + a
    top = a.max(axis=1, keepdims=True)
    ties = a == top
    count = ties.astype(a.dtype).sum(axis=1, keepdims=True)
    rest = np.exp(np.where(ties, -np.inf, a) - top).sum(axis=1, keepdims=True)
    rest = np.where(rest == 0, rest, rest / count)
    return (np.log1p(rest) + np.log(count) + top)[:, 0]


def fit_mixture_lognormal(groups: Sequence[np.ndarray],
                          extra: Sequence[np.ndarray | None] | None = None, *,
                          shrinkage: float | None = None,
                          min_sigma: float = 1e-2) -> list[MixtureLogNormalFit]:
    """Per class, a mixture of log-normals centred on every training spectrum (a kernel
    density estimate of ``log lambda``), the kernel being the pooled within-class covariance.

    The covariance is that of :func:`fit_pooled_lognormal` on ``groups`` only (the pose
    variation of the clean training meshes); ``extra`` spectra (e.g. cut copies of the
    training meshes, for partial test meshes) only add centres. A mixture can follow a
    class whose spectra fall in several clusters (where a cut lands), which one Gaussian
    cannot (measured on partial test meshes in ``experiments/RESULTS.md``, "Partial meshes").

    Parameters
    ----------
    groups : sequence of numpy.ndarray, each shape (n_c, p)
        Positive eigenvalues of each class's training meshes.
    extra : sequence of numpy.ndarray (n_extra_c, p) or None, optional
        More centres per class (same order as ``groups``).
    shrinkage : float in [0, 1], optional
        Of the covariance; ``None``: Ledoit-Wolf.
    min_sigma : float
        Floor of the per-index standard deviations (log units).

    Returns
    -------
    list of MixtureLogNormalFit
        One per group, in order, sharing ``cov``.
    """
    pooled = fit_pooled_lognormal(groups, shrinkage=shrinkage, min_sigma=min_sigma)
    if extra is None:
        extra = [None] * len(groups)
    if len(extra) != len(groups):
        raise ValueError(f"extra has {len(extra)} groups, expected {len(groups)}")
    p = pooled[0].mu.shape[0]
    out = []
    for lam, more, fit in zip(groups, extra, pooled, strict=True):
        centres = _log_eigenvalues(lam, "every group needs an (n_meshes, p) array")
        if more is not None and len(more):
            more_log = _log_eigenvalues(more, "extra spectra need an (n, p) array")
            if more_log.shape[1] != p:
                raise ValueError(f"extra spectra have {more_log.shape[1]} eigenvalues, "
                                 f"the model {p}")
            centres = np.concatenate([centres, more_log])
        out.append(MixtureLogNormalFit(centres, fit.cov, fit.shrinkage))
    return out
