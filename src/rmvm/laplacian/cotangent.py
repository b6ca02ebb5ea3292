"""Cotangent (linear FEM) Laplacian with lumped barycentric mass.

For an interior edge ``(i, j)`` with opposite angles ``alpha`` and ``beta`` in its two
triangles (one angle on a boundary edge),

.. math::

    S_{ij} = -\\tfrac12 (\\cot\\alpha + \\cot\\beta), \\qquad S_{ii} = -\\sum_{j \\ne i} S_{ij},

which is the P1 finite-element stiffness matrix ``S_ij = int grad phi_i . grad phi_j``; it
is symmetric positive semi-definite with zero row sums for any non-degenerate triangles,
obtuse ones included (an obtuse angle gives a negative cotangent and possibly a positive
off-diagonal entry, but every per-triangle stiffness matrix is PSD, hence so is the sum).
The mass is lumped: ``a_j`` = one third of the area of the faces around ``j``.

A near-degenerate triangle (a sliver or a needle, whose height is a tiny fraction of its
edges) has cotangents of order ``edge / height``: their large, cancelling entries make
``S`` ill-conditioned (with a height of ``1e-10`` to ``1e-11`` edge lengths on an
icosphere, no eigensolver returns a positive semi-definite result). When some ``|cot|``
exceeds :data:`COT_LIMIT`, the operator is built on the intrinsic Delaunay triangulation of
the same metric instead
(:mod:`rmvm.laplacian.intrinsic`: bounded, non-negative weights), with a warning;
``params["fallback"]`` then records it. On the meshes of ``../shared/data`` the largest
``|cot|`` is below ``3e3``, so none of them falls back.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from rmvm.geometry import vertex_areas
from rmvm.laplacian._base import LaplacianResult
from rmvm.laplacian.intrinsic import intrinsic_delaunay_laplacian

logger = logging.getLogger(__name__)

__all__ = ["COT_LIMIT", "cotangent_laplacian"]

#: Largest ``|cot|`` of a corner before :func:`cotangent_laplacian` falls back to the
#: intrinsic Delaunay operator (an angle of about ``6e-5`` degrees, or within that of
#: 180; reference meshes stay below ``3e3``).
COT_LIMIT: float = 1e6


def _laplacian_from_weights(
    rows: np.ndarray, cols: np.ndarray, w: np.ndarray, n: int
) -> sp.csr_matrix:
    """Weighted graph Laplacian ``L = diag(W 1) - W`` of a symmetric weight matrix ``W``.

    Parameters
    ----------
    rows, cols : numpy.ndarray, shape (n_pairs,), int
        Off-diagonal pairs ``(i, j)``, ``i != j``; each is mirrored to ``(j, i)``, so ``L``
        is exactly symmetric. Repeated pairs add up.
    w : numpy.ndarray, shape (n_pairs,), float64
        Their weights ``W_ij``.
    n : int
        Number of vertices.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n), float64
        ``L_ij = -W_ij`` off the diagonal, ``L_ii = sum_j W_ij`` (zero row sums up to
        rounding), duplicates summed, indices sorted. Shared by every operator here.
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    w = np.asarray(w, dtype=np.float64)
    diag = np.bincount(rows, weights=w, minlength=n) + np.bincount(cols, weights=w, minlength=n)
    ar = np.arange(n, dtype=np.int64)
    L = sp.coo_matrix(
        (
            np.concatenate([-w, -w, diag]),
            (np.concatenate([rows, cols, ar]), np.concatenate([cols, rows, ar])),
        ),
        shape=(n, n),
    ).tocsr()
    L.sum_duplicates()
    L.sort_indices()
    return L


def _laplacian_from_pairs(
    rows: np.ndarray, cols: np.ndarray, w: np.ndarray, n: int
) -> sp.csr_matrix:
    """:func:`_laplacian_from_weights` for unique, sorted pairs, without any index sort.

    Parameters
    ----------
    rows, cols : numpy.ndarray, shape (n_pairs,), int64
        Strict upper-triangle pairs ``rows < cols``, each unordered pair once, in
        lexicographic order of ``(rows, cols)`` (checked; pairs that are not are sorted
        first, which costs an ``argsort``).
    w : numpy.ndarray, shape (n_pairs,), float64
        Their weights ``W_ij``.
    n : int
        Number of vertices.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n), float64
        The same matrix as :func:`_laplacian_from_weights` (same pattern for non-zero
        weights, canonical format; off-diagonal entries bit-identical, the diagonal summed
        in pair order).

    Notes
    -----
    The strict upper triangle ``U`` is written as CSR straight from the sorted pairs; the
    matrix is then ``U + U^T + diag`` by scipy's linear-time transpose and canonical
    merges (``x + 0`` is exact, so the values are unchanged; an exactly zero weight is
    dropped from the pattern). No ``coo -> csr`` conversion or per-row sort is needed.
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    w = np.asarray(w, dtype=np.float64)
    key = rows * np.int64(n) + cols
    if key.size > 1 and not bool(np.all(key[1:] > key[:-1])):
        order = np.argsort(key, kind="stable")
        rows, cols, w = rows[order], cols[order], w[order]
    del key
    diag = np.bincount(rows, weights=w, minlength=n) + np.bincount(cols, weights=w, minlength=n)
    idx = np.int32 if max(2 * rows.size + n, n) < np.iinfo(np.int32).max else np.int64
    indptr = np.zeros(n + 1, dtype=idx)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    upper = sp.csr_matrix((-w, cols.astype(idx), indptr), shape=(n, n))
    upper.has_sorted_indices = True
    L = (upper + upper.T.tocsr() + sp.diags(diag, format="csr")).tocsr()
    L.sort_indices()  # a no-op: the merges keep the columns sorted
    return L


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> LaplacianResult:
    """Cotangent stiffness and lumped mass of a triangle mesh.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
        Vertex positions.
    faces : numpy.ndarray, shape (n_faces, 3), int64
        Triangles (validated: indices in range). Non-manifold edges simply accumulate the
        cotangents of all their triangles.

    Returns
    -------
    LaplacianResult
        ``stiffness`` ``S`` (``n x n`` CSR, symmetric PSD, zero row sums), ``mass`` (lumped
        vertex areas), ``name="cotangent"``, ``params={}``; for a mesh with a corner of
        ``|cot| > COT_LIMIT``, the intrinsic Delaunay operator's ``S`` and mass
        (:func:`rmvm.laplacian.intrinsic.intrinsic_delaunay_laplacian`), with
        ``params={"fallback": "intrinsic-delaunay", "max_cot": ...}``.

    Notes
    -----
    A zero-area (degenerate) triangle has undefined cotangents; its contribution is set to
    zero (it also contributes zero mass), and a warning is logged.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n = len(vertices)
    cot = np.zeros((len(faces), 3))
    # cot[:, k]: cotangent of the angle at corner k, opposite the edge (k+1, k+2).
    double_area = None
    for k in range(3):
        o = vertices[faces[:, k]]
        u = vertices[faces[:, (k + 1) % 3]] - o
        v = vertices[faces[:, (k + 2) % 3]] - o
        cross = np.linalg.norm(np.cross(u, v), axis=1)
        if double_area is None:
            double_area = cross
        dot = np.einsum("ij,ij->i", u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            cot[:, k] = dot / cross
    assert double_area is not None  # set on the first corner
    degenerate = ~(double_area > 0.0) | ~np.all(np.isfinite(cot), axis=1)
    if degenerate.any():
        logger.warning(
            "cotangent: %d degenerate (zero-area) faces contribute nothing", int(degenerate.sum())
        )
        cot[degenerate] = 0.0
    max_cot = float(np.abs(cot).max()) if cot.size else 0.0
    if max_cot > COT_LIMIT:
        logger.warning(
            "cotangent: a near-degenerate triangle (|cot| up to %.3g > %.3g) makes the "
            "cotangent operator ill-conditioned; using the intrinsic Delaunay triangulation "
            "of the same surface for this mesh", max_cot, COT_LIMIT)
        robust = intrinsic_delaunay_laplacian(vertices, faces)
        return LaplacianResult(stiffness=robust.stiffness, mass=robust.mass, name="cotangent",
                               params={"fallback": "intrinsic-delaunay", "max_cot": max_cot})
    i = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    j = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    S = _laplacian_from_weights(i, j, 0.5 * cot.T.ravel(), n)
    mass = vertex_areas(vertices, faces)
    return LaplacianResult(stiffness=S, mass=mass, name="cotangent", params={})
