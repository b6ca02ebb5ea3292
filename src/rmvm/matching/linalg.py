"""Linear algebra of matching: affinities, Procrustes, distances, sign starts, quantiles."""

from __future__ import annotations

import numpy as np

from rmvm.matching.embedding import Embedding, MatchResult

#: Quantile levels used to compare eigenvector value distributions.
_QUANTILES = np.linspace(0.01, 0.99, 99)


def affinity(fq: np.ndarray, ft: np.ndarray) -> np.ndarray:
    """``-|fq_i - ft_j|^2`` for every pair of rows: the assignment's objective.

    For a square assignment this ranks permutations exactly as ``Tr(W^T P)`` does (the
    squared norms add the same constant to every permutation); for a rectangular one it
    does not favour rows of large norm, which the plain inner product would. Computed on
    function values (not Stiefel rows), so point counts and weights do not bias it.

    Parameters
    ----------
    fq : numpy.ndarray, shape (m, p)
        Query values, already rotated.
    ft : numpy.ndarray, shape (n, p)

    Returns
    -------
    numpy.ndarray, shape (m, n)
    """
    out = fq @ ft.T
    out *= 2.0
    out -= np.einsum("ij,ij->i", fq, fq)[:, None]
    out -= np.einsum("ij,ij->i", ft, ft)[None, :]
    return out


def orthonormalize(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The nearest ``F'`` to ``F`` with ``F'^T diag(w) F' = I``: ``F' = F G^{-1/2}``.

    ``G = F^T diag(w) F`` is the Gram matrix of the sampled functions; the symmetric
    inverse square root changes each column as little as possible (orthogonal polar factor
    of ``diag(sqrt(w)) F``), keeping signs and order.

    Parameters
    ----------
    values : numpy.ndarray, shape (n, p)
    weights : numpy.ndarray, shape (n,)
    """
    x = np.sqrt(weights)[:, None] * values
    u, _, vt = np.linalg.svd(x, full_matrices=False)
    return (u @ vt) / np.sqrt(weights)[:, None]


def procrustes(b: np.ndarray) -> np.ndarray:
    """Orthogonal ``R`` maximising ``Tr(R^T B)``: ``R = U V^T`` for ``B = U L V^T``.

    Parameters
    ----------
    b : numpy.ndarray, shape (p, p)
    """
    u, _, vt = np.linalg.svd(b)
    return u @ vt


def polar(m: np.ndarray) -> np.ndarray:
    """Orthogonal-polar factor ``U V^T`` of ``m = U L V^T`` (nearest orthonormal columns).

    Parameters
    ----------
    m : numpy.ndarray, shape (n, p)

    Returns
    -------
    numpy.ndarray, shape (n, p)
    """
    return polar_with_norm(m)[0]


def polar_with_norm(m: np.ndarray) -> tuple[np.ndarray, float]:
    """:func:`polar` of ``m`` and its nuclear norm ``Tr((U V^T)^T m) = sum L`` (how well the
    nearest orthonormal columns agree with ``m``), from one SVD.

    Parameters
    ----------
    m : numpy.ndarray, shape (n, p)

    Returns
    -------
    (numpy.ndarray, shape (n, p), float)
    """
    u, singular, vt = np.linalg.svd(m, full_matrices=False)
    return u @ vt, float(singular.sum())


def matched_distance(xq: np.ndarray, xt: np.ndarray, rot: np.ndarray, norm: float) -> float:
    """``2p - 2 Tr(R^T xq^T xt) / norm``, clipped at 0.

    Parameters
    ----------
    xq, xt : numpy.ndarray, shape (n_matched, p)
        Matched Stiefel rows, pair by pair.
    rot : numpy.ndarray, shape (p, p)
    norm : float
        The sum of ``sqrt(w_q w_t)`` over the matched pairs (1 for a full, equal-weight match).
    """
    p = xq.shape[1]
    trace = float(np.einsum("ij,ij->", xq @ rot, xt))
    return max(0.0, 2.0 * p - 2.0 * trace / max(norm, 1e-300))


def align_identity(query: Embedding, target: Embedding) -> MatchResult:
    """Alignment of two embeddings in vertex correspondence (row ``i`` matches row ``i``).

    Only the rotation is estimated (one Procrustes step is optimal for a fixed ``P``).
    ``d^2 = 2p - 2 Tr(R^T X_*^T X_0) = ||X_* R - X_0||_F^2``: both Stiefel matrices are
    orthonormal, so no normaliser is needed (the ``sum sqrt(w_* w_0)`` of
    :func:`matched_distance` is for views of different point counts; with the vertex areas
    of two poses of one triangulation it is below 1 and would make test distances smaller
    than the training distances of :func:`rmvm.model.fit_class_model`, which use none).
    """
    if query.n_points != target.n_points:
        raise ValueError("identity alignment needs embeddings with the same number of rows")
    xq, xt = query.stiefel(), target.stiefel()
    rot = procrustes(xq.T @ xt)
    rows = np.arange(query.n_points, dtype=np.int64)
    return MatchResult(rot, rows, rows, matched_distance(xq, xt, rot, 1.0), 1, True)


def initial_signs(query: Embedding, target: Embedding, *, confidence: bool = False
                  ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Correspondence-free sign start: compare each eigenvector's value distribution.

    Column ``k`` of the query is flipped when the quantile function of ``-phi_k`` is
    closer (in L2) to the target's than that of ``phi_k``.

    Returns
    -------
    signs : numpy.ndarray, shape (p,)
        ``+1`` or ``-1`` per column of the query.
    certainty : numpy.ndarray, shape (p,)
        Only with ``confidence=True``: ``|keep - flip| / (keep + flip)`` in ``[0, 1]``,
        near 0 for (nearly) symmetric distributions whose sign the test cannot tell.
    """
    qq = weighted_quantiles(query.values, query.mass, _QUANTILES)
    qt = weighted_quantiles(target.values, target.mass, _QUANTILES)
    flipped = -qq[::-1]
    keep = ((qq - qt) ** 2).sum(axis=0)
    flip = ((flipped - qt) ** 2).sum(axis=0)
    signs = np.where(flip < keep, -1.0, 1.0)
    if not confidence:
        return signs
    return signs, np.abs(keep - flip) / np.maximum(keep + flip, 1e-300)


def weighted_quantiles(values: np.ndarray, weights: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Column-wise quantiles of weighted samples.

    Parameters
    ----------
    values : numpy.ndarray, shape (n, p)
    weights : numpy.ndarray, shape (n,)
    levels : numpy.ndarray, shape (q,)
        In (0, 1).

    Returns
    -------
    numpy.ndarray, shape (q, p)
    """
    order = np.argsort(values, axis=0)
    sorted_vals = np.take_along_axis(values, order, axis=0)
    cum = np.cumsum(weights[order], axis=0)
    cum = (cum - 0.5 * weights[order]) / cum[-1]
    out = np.empty((levels.shape[0], values.shape[1]))
    for k in range(values.shape[1]):
        out[:, k] = np.interp(levels, cum[:, k], sorted_vals[:, k])
    return out
