"""Class covariances between one pooled and one per class (regularised discriminant analysis).

A collection of one object per class in several poses has the same within-class spread in
every class, and one covariance pooled over the classes (:func:`rmvm.stats.fit_pooled_lognormal`)
estimates it best. A collection of *categories* (different cups, different animals of a
kind) does not: a class of several objects spreads far more than a class of one, and a
pooled covariance makes the wide class too narrow and the tight class too wide. Friedman's
regularised discriminant analysis (RDA, Friedman 1989, *J. Am. Stat. Assoc.* 84:165)
interpolates between the two,

    Sigma_c(a) = ((1 - a) W_c + a N S) / ((1 - a) n_c + a N),

with ``W_c`` the scatter matrix of class ``c`` about its mean (``n_c`` meshes), ``S`` the
pooled, shrunk covariance and ``N`` the number of training meshes: ``a = 1`` is the pooled
model; as ``a`` falls, a class's own scatter takes over, the faster the more meshes the class
has. The pooling weight ``a`` is chosen from the training data by leave-one-out: each
training mesh is left out of its class's mean and scatter, and the ``a`` that gives the held
out meshes the highest log-posterior of their own class wins (:func:`choose_pooling`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from scipy.special import logsumexp

from rmvm.stats import (
    PooledLogNormalFit,
    _kernel_logpdf,
    _log_eigenvalues,
    fit_pooled_lognormal,
)

__all__ = ["POOLING_GRID", "choose_pooling", "class_covariances", "fit_rda_lognormal",
           "loo_log_posterior"]

logger = logging.getLogger(__name__)

#: Pooling weights :func:`choose_pooling` tries (1: the pooled model). Small values matter:
#: with ``N`` training meshes a class's own scatter weighs as much as the pooled covariance
#: already at ``a ~ n_c / N``.
POOLING_GRID = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)


def class_covariances(scatters: Sequence[np.ndarray], counts: Sequence[float],
                      pooled: np.ndarray, pooling: float,
                      total: float | None = None) -> list[np.ndarray]:
    """``Sigma_c(a)`` of every class (module docstring).

    Parameters
    ----------
    scatters : sequence of numpy.ndarray, each shape (p, p)
        ``W_c``: sum of the outer products of a class's residuals about its mean.
    counts : sequence of float
        ``n_c``, meshes per class.
    pooled : numpy.ndarray, shape (p, p)
        ``S``, symmetric positive definite.
    pooling : float in (0, 1]
        ``a``.
    total : float, optional
        ``N``; default ``sum(counts)`` (given when one class's scatter has a mesh left out
        of it, while ``S`` and ``N`` stay those of the whole training set).

    Returns
    -------
    list of numpy.ndarray, each shape (p, p), symmetric positive definite
    """
    if not 0.0 < pooling <= 1.0:
        raise ValueError(f"pooling must be in (0, 1], got {pooling}")
    total = float(np.sum(counts)) if total is None else float(total)
    return [((1.0 - pooling) * w + pooling * total * pooled)
            / ((1.0 - pooling) * n + pooling * total) for w, n in zip(scatters, counts,
                                                                      strict=True)]


def _class_scatters(logs: Sequence[np.ndarray]
                    ) -> tuple[list[np.ndarray], list[np.ndarray], list[float]]:
    """Means, scatter matrices ``W_c`` and counts ``n_c`` of the classes' ``log lambda``."""
    mus = [g.mean(axis=0) for g in logs]
    scatters = [(g - m).T @ (g - m) for g, m in zip(logs, mus, strict=True)]
    return mus, scatters, [float(len(g)) for g in logs]


def loo_log_posterior(groups: Sequence[np.ndarray], pooled: np.ndarray,
                      pooling: float) -> float:
    """Mean leave-one-out log-posterior of the true class at pooling weight ``a``.

    Each training mesh of a class with at least two meshes is removed from its class's mean,
    scatter and count; its log-density under that class and under the other classes' full
    fits gives a posterior (uniform priors). The pooled covariance ``S`` is kept (it is
    shared by all the fits and changes little by one mesh).

    Parameters
    ----------
    groups : sequence of numpy.ndarray, each shape (n_c, p)
        Positive eigenvalues of each class's training meshes.
    pooled : numpy.ndarray, shape (p, p)
    pooling : float in (0, 1]

    Returns
    -------
    float
        ``nan`` when no class has two meshes.
    """
    logs = [_log_eigenvalues(lam, "every group needs an (n_meshes, p) array")
            for lam in groups]
    mus, scatters, counts = _class_scatters(logs)
    covs = class_covariances(scatters, counts, pooled, pooling)
    total = float(np.sum(counts))
    # Every training mesh under every class's full fit: one call per class (densities of
    # lambda; the Jacobian is the same for every class and cancels).
    every = np.concatenate([np.atleast_2d(lam) for lam in groups])
    full = np.stack([_kernel_logpdf(every, mus[k][None, :], covs[k])
                     for k in range(len(logs))], axis=1)  # (N, n_classes)
    starts = np.cumsum([0] + [len(g) for g in logs])
    out: list[float] = []
    for c, (lam, g) in enumerate(zip(groups, logs, strict=True)):
        n = len(g)
        if n < 2:
            continue
        others = full[starts[c]:starts[c] + n]
        for i in range(n):
            r = g[i] - mus[c]
            mu = (n * mus[c] - g[i]) / (n - 1)
            w = scatters[c] - (n / (n - 1)) * np.outer(r, r)
            (cov,) = class_covariances([w], [n - 1.0], pooled, pooling, total=total)
            row = others[i].copy()
            row[c] = _kernel_logpdf(lam[i], mu[None, :], cov)
            out.append(float(row[c] - logsumexp(row)))
    return float(np.mean(out)) if out else float("nan")


def choose_pooling(groups: Sequence[np.ndarray], pooled: np.ndarray,
                   grid: Sequence[float] = POOLING_GRID) -> float:
    """The pooling weight of ``grid`` with the highest :func:`loo_log_posterior`.

    Ties (within ``1e-3`` nats per mesh) go to the largest weight, the pooled side: a
    collection whose classes spread alike keeps the pooled model.

    Parameters
    ----------
    groups : sequence of numpy.ndarray, each shape (n_c, p)
        Positive eigenvalues of each class's training meshes.
    pooled : numpy.ndarray, shape (p, p)
    grid : sequence of float in (0, 1]

    Returns
    -------
    float
        1.0 when no class has two training meshes.
    """
    scores = np.array([loo_log_posterior(groups, pooled, a) for a in grid])
    if not np.isfinite(scores).any():
        return 1.0
    best = np.nanmax(scores)
    return float(max(a for a, s in zip(grid, scores, strict=True)
                     if np.isfinite(s) and s >= best - 1e-3))


def fit_rda_lognormal(groups: Sequence[np.ndarray], *, pooling: float | None = None,
                      shrinkage: float | None = None,
                      min_sigma: float = 1e-2) -> list[PooledLogNormalFit]:
    """Class means of ``log lambda`` with covariances between one pooled and one per class.

    The pooled covariance is :func:`rmvm.stats.fit_pooled_lognormal`'s (shrunk towards its
    diagonal by ``shrinkage``, Ledoit-Wolf when ``None``); each class's is ``Sigma_c(a)``
    of the module docstring, with the pooling weight ``a`` from :func:`choose_pooling`
    unless ``pooling`` is given.

    Parameters
    ----------
    groups : sequence of numpy.ndarray, each shape (n_c, p)
        Positive eigenvalues of each class's training meshes.
    pooling : float in (0, 1], optional
    shrinkage : float in [0, 1], optional
    min_sigma : float
        As :func:`rmvm.stats.fit_pooled_lognormal`.

    Returns
    -------
    list of PooledLogNormalFit
        One per group, in order, each with its own ``cov`` and the chosen ``pooling``;
        at ``pooling = 1`` exactly :func:`~rmvm.stats.fit_pooled_lognormal`'s fits (one
        shared matrix).
    """
    pooled = fit_pooled_lognormal(groups, shrinkage=shrinkage, min_sigma=min_sigma)
    s = pooled[0].cov
    a = choose_pooling(groups, s) if pooling is None else float(pooling)
    logger.info("class covariances: pooling weight %.3g", a)
    if a == 1.0:
        return pooled  # exactly the pooled model, one shared matrix
    logs = [_log_eigenvalues(lam, "every group needs an (n_meshes, p) array")
            for lam in groups]
    mus, scatters, counts = _class_scatters(logs)
    covs = class_covariances(scatters, counts, s, a)
    return [PooledLogNormalFit(m, cov, pooled[0].shrinkage, pooling=a)
            for m, cov in zip(mus, covs, strict=True)]
