"""Pointwise maps from a rotation: nearest neighbours, closest-point refinement, ZoomOut."""

from __future__ import annotations

import numpy as np

from rmvm.matching.embedding import Embedding
from rmvm.matching.linalg import procrustes

#: Rows per block of :func:`point_map` (a block of distances is ``_NN_BLOCK x n`` floats).
_NN_BLOCK = 256


def point_map(fq: np.ndarray, ft: np.ndarray, *, dtype: type[np.floating] = np.float64
              ) -> np.ndarray:
    """Nearest row of ``ft`` for every row of ``fq`` (Euclidean), exact, in linear memory.

    Brute force in blocks of :data:`_NN_BLOCK` rows (BLAS products): in ``p = 20``
    dimensions a k-d tree prunes little (benchmarks/SPEED.md), and the memory is
    ``O((m + n) p + _NN_BLOCK n)``. Ties go to the lowest index.

    Parameters
    ----------
    fq : numpy.ndarray, shape (m, p)
        Query points (e.g. query eigenvector values already rotated, ``F_* R``).
    ft : numpy.ndarray, shape (n, p)
    dtype : numpy.float64 or numpy.float32
        Precision of the distances. Single precision halves the time of the products;
        distances closer than about ``1e-7`` of the rows' squared norms may then be
        ordered either way.

    Returns
    -------
    numpy.ndarray, shape (m,), int64
        Row of ``ft`` nearest to each row of ``fq``.
    """
    fq, ft = _point_sets("point_map", fq, ft, dtype)
    if ft.shape[0] == 0:
        raise ValueError("point_map needs at least one target row")
    norms = np.einsum("ij,ij->i", ft, ft)
    # -2 q.t as one product: scaling by a power of two is exact, so the distances are
    # those of scaling the block, without its extra pass over every distance.
    fq = fq * -2.0
    out = np.empty(fq.shape[0], dtype=np.int64)
    # One buffer for every block: a fresh temporary per block is often a fresh mmap (above
    # glibc's threshold), whose page faults slow ``refined`` matching down in a process
    # that had not allocated much before (benchmarks/speed-2026-12-13.md, "Summary", whole
    # evaluation).
    buffer = np.empty((min(_NN_BLOCK, fq.shape[0]), ft.shape[0]), dtype=fq.dtype)
    for start in range(0, fq.shape[0], _NN_BLOCK):
        rows = fq[start:start + _NN_BLOCK]
        block = np.matmul(rows, ft.T, out=buffer[: rows.shape[0]])
        block += norms[None, :]
        out[start:start + _NN_BLOCK] = block.argmin(axis=1)
    return out


def _point_sets(caller: str, fq: np.ndarray, ft: np.ndarray, dtype: type[np.floating]
                ) -> tuple[np.ndarray, np.ndarray]:
    """Both point sets in ``dtype``, checked to be ``(rows, p)`` arrays of one ``p``."""
    fq = np.asarray(fq, dtype=dtype)
    ft = np.asarray(ft, dtype=dtype)
    if fq.ndim != 2 or ft.ndim != 2 or fq.shape[1] != ft.shape[1]:
        raise ValueError(f"{caller} needs two (rows, p) arrays with the same p; got "
                         f"{fq.shape} and {ft.shape}")
    return fq, ft


def mutual_point_maps(fq: np.ndarray, ft: np.ndarray, *,
                      dtype: type[np.floating] = np.float64) -> tuple[np.ndarray, np.ndarray]:
    """``point_map(fq, ft)`` and ``point_map(ft, fq)`` from one product, in linear memory.

    Both directions need the same inner products ``fq @ ft.T``; each block of
    :data:`_NN_BLOCK` query rows gives its rows' nearest target rows and updates a running
    nearest query row of every target row (ties to the lowest index, as
    :func:`point_map`). The distances are those of :func:`point_map` in each direction,
    so the maps agree with it except where two distances tie to rounding.

    Parameters
    ----------
    fq : numpy.ndarray, shape (m, p)
    ft : numpy.ndarray, shape (n, p)
    dtype : numpy.float64 or numpy.float32
        As :func:`point_map`.

    Returns
    -------
    to_target : numpy.ndarray, shape (m,), int64
        Row of ``ft`` nearest to each row of ``fq``.
    to_query : numpy.ndarray, shape (n,), int64
        Row of ``fq`` nearest to each row of ``ft``.
    """
    fq, ft = _point_sets("mutual_point_maps", fq, ft, dtype)
    if fq.shape[0] == 0 or ft.shape[0] == 0:
        raise ValueError("mutual_point_maps needs at least one row on each side")
    m, n = fq.shape[0], ft.shape[0]
    norms_t = np.einsum("ij,ij->i", ft, ft)
    norms_q = np.einsum("ij,ij->i", fq, fq)
    scaled = fq * -2.0  # -2 q.t as one product, exactly (see point_map)
    to_target = np.empty(m, dtype=np.int64)
    to_query = np.zeros(n, dtype=np.int64)
    best = np.full(n, np.inf, dtype=fq.dtype)
    columns = np.arange(n)
    size = min(_NN_BLOCK, m)
    products = np.empty((size, n), dtype=fq.dtype)  # one buffer each: see point_map
    scratch = np.empty((size, n), dtype=fq.dtype)
    for start in range(0, m, _NN_BLOCK):
        rows = scaled[start:start + _NN_BLOCK]
        k = rows.shape[0]
        block = np.matmul(rows, ft.T, out=products[:k])
        # Target rows' nearest query row: norms of the query rows, minimum over the block.
        dist = np.add(block, norms_q[start:start + k, None], out=scratch[:k])
        arg = dist.argmin(axis=0)
        value = dist[arg, columns]
        better = value < best  # strictly: an earlier block keeps a tie
        best[better] = value[better]
        to_query[better] = arg[better] + start
        block += norms_t[None, :]
        to_target[start:start + k] = block.argmin(axis=1)
    return to_target, to_query


def refine_rotation(query: Embedding, target: Embedding, rotation: np.ndarray, *,
                    max_iter: int = 10, dtype: type[np.floating] = np.float64
                    ) -> np.ndarray:
    """Iterative closest points in the spectral embedding, both directions.

    Each iteration maps every query row to its nearest target row and every target row to
    its nearest query row at the current rotation (:func:`mutual_point_maps` of ``F_* R``
    and ``F_0``: both directions from one product), then solves Procrustes on the union of
    the two pair sets in Stiefel rows: ``R = polar(X_*[i]^T X_0[j] + ...)``. It stops when
    the rotation stops changing (``1e-10``) or after ``max_iter`` iterations. Using both
    directions keeps one side from collapsing onto a few points of the other (a one-sided
    closest-point map is not a bijection).

    Parameters
    ----------
    query, target : Embedding
        With the same ``p``; any point counts and weights.
    rotation : numpy.ndarray, shape (p, p)
        Start, in the convention ``W = X_* R X_0^T``.
    max_iter : int
    dtype : numpy.float64 or numpy.float32
        Precision of the nearest-neighbour searches (:func:`point_map`).

    Returns
    -------
    numpy.ndarray, shape (p, p)
        The refined orthogonal rotation.
    """
    rot = np.asarray(rotation, dtype=np.float64)
    fq, ft = query.values, target.values
    xq, xt = query.stiefel(), target.stiefel()
    for _ in range(max_iter):
        to_target, to_query = mutual_point_maps(fq @ rot, ft, dtype=dtype)
        new = procrustes(xq.T @ xt[to_target] + xq[to_query].T @ xt)
        done = bool(np.abs(new - rot).max() < 1e-10)
        rot = new
        if done:
            break
    return rot


def upsample_map(query: Embedding, target: Embedding, rotation: np.ndarray, *,
                 step: int = 1, dtype: type[np.floating] = np.float64
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Spectral upsampling of the map a rotation induces (ZoomOut, Melzi et al. 2019).

    Starting from the nearest-neighbour map at ``rotation`` on the first ``k = p`` columns,
    repeat with ``k`` grown by ``step`` up to all ``K`` columns of the embeddings: the
    orthogonal ``k x k`` map that best carries the query's first ``k`` eigenvectors onto
    the target's through the current point map (Procrustes, weighted by the query's point
    weights: ``C = polar(F_*^T W F_0[T])``), then the nearest-neighbour map at ``C``
    (:func:`point_map`). Each step costs one nearest-neighbour search; memory is linear.
    The map only refines within the basin it starts in: a left/right mirrored start stays
    mirrored.

    Parameters
    ----------
    query, target : Embedding
        Full-resolution embeddings with ``K >= p`` columns each (spectra computed with
        more eigenpairs than the matching used).
    rotation : numpy.ndarray, shape (p, p)
        The matching's rotation on the first ``p`` columns (``W = X_* R X_0^T``).
    step : int
        Columns added per step.
    dtype : numpy.float64 or numpy.float32
        Precision of the nearest-neighbour searches (:func:`point_map`); the maps ``C``
        are solved in double precision.

    Returns
    -------
    rotation : numpy.ndarray, shape (K, K)
        The last orthogonal map.
    mapping : numpy.ndarray, shape (n_query,), int64
        Target row of every query row.
    """
    rot = np.asarray(rotation, dtype=np.float64)
    p, big = rot.shape[0], query.values.shape[1]
    if target.values.shape[1] != big or big < p:
        raise ValueError(f"upsample_map needs embeddings with the same K >= p = {p} columns; "
                         f"got {big} and {target.values.shape[1]}")
    if step < 1:
        raise ValueError(f"step must be at least 1, got {step}")
    fq, ft, w = query.values, target.values, query.mass
    mapping = point_map(fq[:, :p] @ rot, ft[:, :p], dtype=dtype)
    k = p
    while k < big:
        k = min(big, k + step)
        rot = procrustes(fq[:, :k].T @ (w[:, None] * ft[mapping, :k]))
        mapping = point_map(fq[:, :k] @ rot, ft[:, :k], dtype=dtype)
    return rot, mapping
