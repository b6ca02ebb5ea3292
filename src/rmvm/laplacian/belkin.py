"""Belkin-Sun-Wang (2008) mesh Laplace operator with a Euclidean heat kernel.

The operator (Belkin, Sun & Wang, "Discrete Laplace operator on meshed surfaces", SoCG 2008)

.. math::

    L f(p_i) = \\frac{1}{4 \\pi t^2} \\sum_j a_j \\, e^{-|p_i - p_j|^2 / 4t} \\, (f(p_i) - f(p_j))

is written as the symmetric generalized eigenproblem ``S phi = lambda A phi`` with
``A = diag(a)`` (lumped vertex areas) and

.. math::

    S = \\frac{\\operatorname{diag}(a \\odot K a) - A K A}{4 \\pi t^2},
    \\qquad K_{ij} = e^{-d_{ij}^2 / 4t},

so ``A^{-1} S`` is exactly ``L`` and approximates ``-Delta`` (see ``_base`` for the sign
convention). The kernel is truncated at the radius ``rho * h`` with ``h = 2 sqrt(t)``; the
defaults ``t = (mean edge length)^2`` (i.e. ``h = 2 * mean edge``) and ``rho = 3`` are those
of the original authors' code. At the cut-off ``K = exp(-rho^2) ~ 1.2e-4`` for ``rho = 3``.

The kernel-to-stiffness assembly :func:`_kernel_stiffness` is shared with
:mod:`rmvm.laplacian.belkin_geodesic`, which uses the same Euclidean ``d`` but only on pairs
that are also close along the mesh edge graph.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import scipy.sparse as sp

from rmvm.geometry import edge_lengths, vertex_areas
from rmvm.laplacian._base import LaplacianResult
from rmvm.laplacian.cotangent import _laplacian_from_pairs

logger = logging.getLogger(__name__)

__all__ = ["belkin_laplacian"]


def _resolve_scales(
    vertices: np.ndarray, faces: np.ndarray, t: float | None, rho: float
) -> tuple[float, float, float]:
    """Resolve the kernel parameters.

    Returns
    -------
    t : float
        Heat-kernel time; ``(mean edge length)^2`` when ``t`` is ``None``.
    h : float
        Kernel width ``2 sqrt(t)``.
    radius : float
        Truncation radius ``rho * h``.

    Raises
    ------
    ValueError
        If ``t`` or ``rho`` is not a finite positive number, or the mesh has zero mean edge
        length (so no default ``t`` exists).
    """
    if t is None:
        t = _mean_edge_length(vertices, faces) ** 2
        if not (math.isfinite(t) and t > 0.0):
            raise ValueError(f"cannot derive a default t: mean edge length squared is {t!r}")
    t = float(t)
    rho = float(rho)
    if not (math.isfinite(t) and t > 0.0):
        raise ValueError(f"t must be a finite positive number, got {t!r}")
    if not (math.isfinite(rho) and rho > 0.0):
        raise ValueError(f"rho must be a finite positive number, got {rho!r}")
    h = 2.0 * math.sqrt(t)
    return t, h, rho * h


def _mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """:func:`rmvm.geometry.mean_edge_length`, with the unique edges found on int64 keys.

    The same edges in the same (lexicographic) order, so the same float; ``np.unique`` of
    one int64 key per edge replaces the slower ``np.unique(..., axis=0)`` (part of the
    operator speed-up in benchmarks/speed-2026-12-13.md, "Summary").
    """
    n = np.int64(len(vertices))
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    key = np.unique(np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1]))
    return float(edge_lengths(vertices, np.stack([key // n, key % n], axis=1)).mean())


def _kernel_stiffness(
    rows: np.ndarray, cols: np.ndarray, sq_dist: np.ndarray, mass: np.ndarray, t: float
) -> sp.csr_matrix:
    """Assemble the Belkin stiffness ``S = (diag(a * (K a)) - A K A) / (4 pi t^2)``.

    Parameters
    ----------
    rows, cols : numpy.ndarray, shape (n_pairs,), int
        Vertex pairs ``(i, j)`` with ``i < j``, each unordered pair at most once: the
        truncated kernel's support (strict upper triangle). The lower triangle is mirrored
        from it, so ``S`` is exactly symmetric. Fastest in lexicographic order (as
        :func:`_sorted_pairs` returns them); other orders are sorted first.
    sq_dist : numpy.ndarray, shape (n_pairs,), float64
        Squared distances ``d_ij^2`` of those pairs.
    mass : numpy.ndarray, shape (n_vertices,), float64
        Lumped vertex areas ``a``.
    t : float
        Heat-kernel time.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_vertices, n_vertices), float64
        Off-diagonal ``S_ij = -a_i a_j K_ij / (4 pi t^2) <= 0``; diagonal ``S_ii = -sum_{j != i}
        S_ij``, so ``S @ 1 = 0`` up to rounding and ``S`` is a weighted graph Laplacian
        (positive semi-definite).

    Notes
    -----
    The diagonal kernel term ``K_ii = 1`` adds ``a_i^2`` both to ``diag(a * (K a))`` and to
    ``(A K A)_ii``; it is left out of both, i.e. it cancels exactly instead of being added
    and subtracted in floating point.
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    w = mass[rows] * mass[cols] * np.exp(-np.asarray(sq_dist, dtype=np.float64) / (4.0 * t))
    w /= 4.0 * math.pi * t * t
    return _laplacian_from_pairs(rows, cols, w, len(mass))


def _sorted_pairs(pairs: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unordered vertex pairs as lexicographically sorted ``(rows, cols)``, ``rows < cols``.

    Parameters
    ----------
    pairs : numpy.ndarray, shape (n_pairs, 2), int
        Pairs of distinct vertices in any order and orientation, each unordered pair once
        (``cKDTree.query_pairs(..., output_type="ndarray")``).
    n : int
        Number of vertices.

    Returns
    -------
    rows, cols : numpy.ndarray, shape (n_pairs,), int64
        Sorted by ``(rows, cols)``: a counting sort by row and a short sort per row (the
        CSR conversion), which is cheaper than ``np.sort`` of ``rows * n + cols`` keys.
    """
    pairs = np.asarray(pairs).reshape(-1, 2)
    lo, hi = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    pattern = sp.csr_matrix((np.ones(lo.size, dtype=np.int8), (lo, hi)), shape=(n, n))
    pattern.sort_indices()
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(pattern.indptr))
    return rows, pattern.indices.astype(np.int64)


def _pair_sq_dist(vertices: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances ``|p_i - p_j|^2`` of vertex pairs.

    Gathers one coordinate at a time from contiguous copies (no ``(n_pairs, 3)``
    temporaries, unlike ``einsum("ij,ij->i", d, d)`` on the differences). Sums
    ``(dx^2 + dy^2) + dz^2``, so it may differ from that ``einsum`` (whose summation order
    is numpy's choice) in the last bit.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
    rows, cols : numpy.ndarray, shape (n_pairs,), int64

    Returns
    -------
    numpy.ndarray, shape (n_pairs,), float64
    """
    sq = np.zeros(rows.shape[0])
    for k in range(vertices.shape[1]):
        x = np.ascontiguousarray(vertices[:, k])
        d = np.take(x, rows)
        d -= np.take(x, cols)
        d *= d
        sq += d
    return sq


def belkin_laplacian(
    vertices: np.ndarray, faces: np.ndarray, *, t: float | None = None, rho: float = 3.0
) -> LaplacianResult:
    """Belkin-Sun-Wang mesh Laplacian with a Euclidean heat kernel.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
        Vertex positions ``p_i``.
    faces : numpy.ndarray, shape (n_faces, 3), int64
        Triangles (validated: indices in range).
    t : float, optional
        Heat-kernel time. Default ``(mean edge length)^2`` (kernel width ``h = 2 sqrt(t)`` =
        twice the mean edge length), so ``t`` follows the mesh scale and the eigenvalues
        scale like ``1 / c^2`` when the mesh is scaled by ``c``.
    rho : float, default 3.0
        Truncation radius in units of ``h``: pairs with ``|p_i - p_j| > rho * h`` get
        ``K_ij = 0``.

    Returns
    -------
    LaplacianResult
        ``stiffness`` ``S`` (``n x n`` CSR, symmetric PSD, zero row sums, non-positive
        off-diagonal), ``mass`` ``a`` (lumped vertex areas), ``name="belkin"`` and
        ``params={"t": t, "rho": rho, "h": h}`` with the resolved floats.

    Notes
    -----
    Euclidean distances couple parts that touch in space but are far apart on the surface
    (a hand resting on a thigh), so this operator is not isometry-invariant; see
    :func:`rmvm.laplacian.belkin_geodesic.belkin_geodesic_laplacian`.

    Accuracy: the operator approximates ``-Delta`` with a bias of order ``t lambda^2``, not
    only a discretization error. On the unit sphere its continuum (Funk-Hecke) eigenvalues
    are ``lambda - t lambda (lambda - 2) / 2 + O(t^2)`` with ``lambda = l (l + 1)``: the
    eigenvalues come out low, increasingly with ``l``, and halving ``h`` reduces the bias
    about fourfold as long as the kernel still covers enough vertices
    (``tests/laplacian/test_laplacian.py`` bounds it on icospheres).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    t, h, radius = _resolve_scales(vertices, faces, t, rho)
    mass = vertex_areas(vertices, faces)
    from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import

    pairs = cKDTree(vertices).query_pairs(radius, output_type="ndarray")
    i, j = _sorted_pairs(pairs, len(vertices))
    del pairs
    sq = _pair_sq_dist(vertices, i, j)
    S = _kernel_stiffness(i, j, sq, mass, t)
    logger.debug("belkin: n=%d t=%.3g radius=%.3g nnz=%d", len(vertices), t, radius, S.nnz)
    return LaplacianResult(
        stiffness=S, mass=mass, name="belkin", params={"t": t, "rho": float(rho), "h": h}
    )
