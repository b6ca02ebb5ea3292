"""Correspondence quality of a matching, measured against ground-truth vertex maps.

The classifier only uses the matching's distance ``d^2``; this module measures the map
itself, as in Kim, Lipman & Funkhouser, "Blended intrinsic maps" (SIGGRAPH 2011): for every
evaluated query vertex the geodesic distance on the target between its predicted partner
and its true partner, and the fraction of vertices whose error is at most ``r`` for ``r``
in a grid of radii.

Conventions
-----------
- **Ground truth** (``.vts`` files, as shipped with ``faust_5k`` and ``tosca_5k`` in
  ``vtx_5k/corres/``): one 1-based vertex index per line; row ``i`` of ``A.vts`` and row
  ``i`` of ``B.vts`` are corresponding vertices of meshes ``A`` and ``B`` of one collection.
  :func:`read_vts` returns 0-based indices. The rows sample a template, so one vertex may
  appear in several rows (on the 5k meshes about 3,200-3,600 distinct vertices per 5,000
  rows), with different partners on the other mesh: every such partner is *a true partner*.
  ``*.sym.vts`` files hold the left/right mirrored ground truth (row ``i`` is the mirror
  image of row ``i`` of the plain file).
- **Distances** are shortest paths in the edge graph of the mesh (Dijkstra on
  :func:`rmvm.geometry.edge_graph`) of the mesh *scaled to unit total area*
  (:func:`rmvm.spectrum.normalized_vertices`), i.e. geodesic distance divided by
  ``sqrt(total area)``, so radii are comparable across meshes. Edge paths zig-zag, so they
  overestimate the true geodesic distance (by a few percent on irregular meshes, at most
  ``sqrt(2)`` on a regular grid), and they are exact along edges.
- **Error of a query vertex** ``q`` with predicted partner ``t``:
  ``min_{t* in true partners of q} dist_target(t, t*)``. The ground-truth map (``q`` to its
  first true partner) therefore has error 0 everywhere. Only query vertices that have a
  ground truth (appear in the query's ``.vts``) are evaluated.
- **Curve**: ``curve[k] = fraction of evaluated vertices with error <= radii[k]``; the
  default grid is 51 radii from 0 to 0.25. **AUC** is the trapezoidal integral of the
  curve divided by ``radii[-1] - radii[0]``, in ``[0, 1]`` (1: every error is 0).
- **Pairs** are ordered: the query mesh is matched against the target mesh's embedding
  exactly as in classification (``matcher.match(matcher.view(embedding_of(q)),
  matcher.view(embedding_of(t)))``), and errors are measured on the target. The matching
  aligns eigenvectors only, so what is measured is how well the sign/rotation found by the
  matching turns the two spectral embeddings into a point-to-point map.
- **View rows to vertices**: every view carries the mesh vertex of each of its rows
  (:attr:`rmvm.matching.Embedding.vertices`: all vertices for ``exact``, the farthest-point
  prefix ``spectrum.order[:k]`` for ``sampled`` and ``refined``).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from rmvm._errors import DatasetError
from rmvm.correspondence import sample_embedding
from rmvm.geometry import edge_graph
from rmvm.matching import Matcher, affinity, point_map, upsample_map
from rmvm.mesh import Mesh
from rmvm.mesh_io import load_mesh, read_mesh_arrays
from rmvm.model import embedding_of
from rmvm.spectrum import Spectrum, normalized_vertices

if TYPE_CHECKING:
    from rmvm.cache import SpectrumCache

__all__ = [
    "CORRESPONDENCE_PAIRS",
    "DEFAULT_RADII",
    "DENSE_POINTS",
    "CorrespondenceResult",
    "GroundTruth",
    "PairCorrespondence",
    "correspondence_errors",
    "curve_auc",
    "error_curve",
    "evaluate_correspondence",
    "geodesic_distances",
    "geodesic_graph",
    "ground_truth_path",
    "has_ground_truth",
    "load_ground_truth",
    "match_vertices",
    "read_vts",
    "same_class_pairs",
]

logger = logging.getLogger(__name__)

#: Default number of seeded same-class pairs of the correspondence curves of a report
#: (:func:`rmvm.evaluation.run_report.correspondence_curves`, ``rmvm evaluate
#: --correspondence-pairs``).
CORRESPONDENCE_PAIRS = 5
#: Default radii of the error curve, in units of ``sqrt(total area)``.
DEFAULT_RADII = np.linspace(0.0, 0.25, 51)
#: Query vertices evaluated for a dense map (the first of the farthest-point order): as many
#: as the default sampled strategy's own pairs, so the two are measured on the same vertices.
DENSE_POINTS = 300
#: Sources per Dijkstra call (bounds memory at ``chunk * n_vertices`` floats).
_DIJKSTRA_CHUNK = 256


# ----------------------------------------------------------------------------- ground truth


def read_vts(path: str | os.PathLike[str], n_vertices: int | None = None) -> np.ndarray:
    """Read a ``.vts`` ground-truth file: one 1-based vertex index per line.

    Parameters
    ----------
    path : str or os.PathLike
    n_vertices : int, optional
        Number of vertices of the mesh the file belongs to; when given, indices above it
        are an error.

    Returns
    -------
    numpy.ndarray, shape (n_rows,), int64
        **0-based** vertex indices, in file order (row ``i`` of two files of one collection
        are corresponding vertices).

    Raises
    ------
    DatasetError
        Naming the file: missing or unreadable, empty, a line that is not one integer,
        an index below 1, or above ``n_vertices``.
    """
    where = str(Path(os.fspath(path)))
    try:
        text = Path(where).read_text(encoding="ascii")
    except OSError as exc:
        raise DatasetError(f"{where}: cannot be read: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{where}: is not a text .vts file ({exc})") from exc
    values: list[int] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        token = line.strip()
        if not token:
            continue
        fields = token.split()
        if len(fields) != 1:
            raise DatasetError(
                f"{where}: line {line_no}: expected one vertex index per line, got {token!r}")
        try:
            values.append(int(fields[0]))
        except ValueError:
            raise DatasetError(
                f"{where}: line {line_no}: not an integer vertex index: {fields[0]!r}"
            ) from None
    if not values:
        raise DatasetError(f"{where}: contains no vertex indices")
    idx = np.asarray(values, dtype=np.int64)
    if idx.min() < 1:
        line_no = int(np.argmax(idx < 1)) + 1
        raise DatasetError(
            f"{where}: indices are 1-based; found {int(idx.min())} (row {line_no})")
    if n_vertices is not None and idx.max() > n_vertices:
        raise DatasetError(
            f"{where}: index {int(idx.max())} exceeds the mesh's {n_vertices} vertices "
            "(indices are 1-based)")
    return idx - 1


def ground_truth_path(mesh_path: str | os.PathLike[str], *, symmetric: bool = False,
                      corres_dir: str | os.PathLike[str] | None = None) -> Path:
    """The ``.vts`` file of a mesh: ``<corres_dir>/<stem>[.sym].vts``.

    ``corres_dir`` defaults to the ``corres`` folder next to the mesh (the layout of
    ``faust_5k`` and ``tosca_5k``).
    """
    mesh_path = Path(os.fspath(mesh_path))
    folder = Path(os.fspath(corres_dir)) if corres_dir is not None else mesh_path.parent / "corres"
    return folder / f"{mesh_path.stem}{'.sym' if symmetric else ''}.vts"


def has_ground_truth(mesh_paths: Sequence[str | os.PathLike[str]], *,
                     corres_dir: str | os.PathLike[str] | None = None) -> bool:
    """Whether every mesh has a ``.vts`` file (:func:`ground_truth_path`); ``False`` for none."""
    paths = list(mesh_paths)
    return bool(paths) and all(ground_truth_path(p, corres_dir=corres_dir).is_file()
                               for p in paths)


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground-truth rows of one mesh, re-indexed to the vertices of its loaded mesh.

    Attributes
    ----------
    rows : numpy.ndarray, shape (n_rows,), int64
        Vertex of the loaded mesh at each row, ``-1`` where the file's vertex was removed by
        the mesh repairs of :func:`rmvm.mesh_io.load_mesh`.
    sym_rows : numpy.ndarray, shape (n_rows,), int64, or None
        The same for the mirrored ``.sym.vts`` file, when there is one.
    source : str
    """

    rows: np.ndarray
    sym_rows: np.ndarray | None
    source: str


def load_ground_truth(mesh_path: str | os.PathLike[str], mesh: Mesh | None = None, *,
                      corres_dir: str | os.PathLike[str] | None = None) -> GroundTruth:
    """Read a mesh's ``.vts`` (and ``.sym.vts`` if present), in the loaded mesh's indices.

    The files index the vertices *of the file*; :func:`rmvm.mesh_io.load_mesh` may drop
    vertices (unreferenced ones, small components), keeping the order of the others. When
    it did, the indices are mapped through that order and rows of dropped vertices get
    ``-1``.

    Parameters
    ----------
    mesh_path : str or os.PathLike
    mesh : Mesh, optional
        The loaded mesh (read with :func:`rmvm.mesh_io.load_mesh` when omitted).
    corres_dir : path-like, optional
        See :func:`ground_truth_path`.

    Raises
    ------
    DatasetError
        When the ``.vts`` file is missing or bad (see :func:`read_vts`).
    """
    path = ground_truth_path(mesh_path, corres_dir=corres_dir)
    if not path.is_file():
        raise DatasetError(f"{path}: ground-truth file of {mesh_path} does not exist")
    mesh = mesh if mesh is not None else load_mesh(mesh_path)
    raw_vertices, _ = read_mesh_arrays(mesh_path)
    n_file = len(raw_vertices)
    remap = _file_to_mesh_index(np.asarray(raw_vertices, dtype=np.float64), mesh.vertices)
    rows = remap[read_vts(path, n_file)]
    sym_path = ground_truth_path(mesh_path, symmetric=True, corres_dir=corres_dir)
    sym = remap[read_vts(sym_path, n_file)] if sym_path.is_file() else None
    if sym is not None and sym.shape != rows.shape:
        raise DatasetError(f"{sym_path}: has {sym.shape[0]} rows, {path} has {rows.shape[0]}")
    return GroundTruth(rows, sym, str(path))


def _file_to_mesh_index(file_vertices: np.ndarray, mesh_vertices: np.ndarray) -> np.ndarray:
    """Index in the loaded mesh of each file vertex (``-1``: removed); order is kept."""
    n_file, n_mesh = len(file_vertices), len(mesh_vertices)
    if n_file == n_mesh:
        return np.arange(n_file, dtype=np.int64)
    remap = np.full(n_file, -1, dtype=np.int64)
    j = 0
    for i in range(n_file):  # the kept vertices are a subsequence of the file's
        if j < n_mesh and np.array_equal(file_vertices[i], mesh_vertices[j]):
            remap[i] = j
            j += 1
    if j != n_mesh:
        raise DatasetError("loaded mesh vertices are not a subsequence of the file's vertices")
    return remap


def _partner_pairs(query_rows: np.ndarray, target_rows: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Distinct (query vertex, true target vertex) pairs of aligned ground-truth rows,
    sorted by query vertex (rows with a ``-1`` on either side are dropped)."""
    query_rows = np.asarray(query_rows, dtype=np.int64)
    target_rows = np.asarray(target_rows, dtype=np.int64)
    if query_rows.shape != target_rows.shape or query_rows.ndim != 1:
        raise ValueError(f"ground-truth rows of the two meshes must have the same length; got "
                         f"{query_rows.shape} and {target_rows.shape}")
    ok = (query_rows >= 0) & (target_rows >= 0)
    pairs = np.unique(np.stack([query_rows[ok], target_rows[ok]], axis=1), axis=0)
    return pairs[:, 0], pairs[:, 1]


def ground_truth_map(query_rows: np.ndarray, target_rows: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The ground truth as a map: every query vertex with a true partner, and one of them.

    Parameters
    ----------
    query_rows, target_rows : numpy.ndarray, shape (n_rows,), int64
        Aligned ground-truth rows of the two meshes (0-based, ``-1``: none).

    Returns
    -------
    query_vertices, target_vertices : numpy.ndarray, shape (n_mapped,), int64
        Distinct query vertices (ascending) and their smallest true partner.
    """
    q, t = _partner_pairs(query_rows, target_rows)
    first = np.r_[True, q[1:] != q[:-1]]
    return q[first], t[first]


# ----------------------------------------------------------------------------- geodesics


def geodesic_graph(mesh: Mesh, *, normalize: bool = True, refine: bool = True
                   ) -> sp.csr_matrix:
    """Weighted vertex graph of a mesh for :func:`geodesic_distances`.

    Parameters
    ----------
    mesh : Mesh
    normalize : bool
        Use the mesh scaled to unit total area (default), so that distances are in units
        of ``sqrt(total area)``.
    refine : bool
        Besides the edges (:func:`rmvm.geometry.edge_graph`), link the two far corners of
        every pair of triangles sharing an edge by their distance in the unfolded pair,
        when that straight segment stays inside it (convex quadrilateral): an exact surface
        path. This removes most of the zig-zag excess of edge paths (as bounded by the grid
        and great-circle tests of ``tests/evaluation/test_correspondence.py``) at the cost of
        at most one more link per interior edge. With ``refine=False`` only edges are used.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_vertices, n_vertices)
        Symmetric, path lengths as weights; every weight is the length of a path on the
        surface, so graph distances are upper bounds of geodesic distances.
    """
    vertices = normalized_vertices(mesh) if normalize else np.asarray(mesh.vertices)
    faces = np.asarray(mesh.faces)
    graph = edge_graph(vertices, faces)
    if not refine:
        return graph
    c, d, length = _diamond_links(vertices, faces)
    g = graph.tocoo()
    rows = np.r_[g.row, c, d]
    cols = np.r_[g.col, d, c]
    weights = np.r_[g.data, length, length]
    n = len(vertices)
    key = rows.astype(np.int64) * n + cols
    order = np.lexsort((weights, key))  # by link, shortest first
    key, weights = key[order], weights[order]
    first = np.r_[True, key[1:] != key[:-1]]
    key, weights = key[first], weights[first]
    return sp.csr_matrix((weights, (key // n, key % n)), shape=(n, n))


def _diamond_links(vertices: np.ndarray, faces: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Far corners ``c, d`` of each pair of faces sharing an edge ``ab`` whose unfolded
    segment ``cd`` crosses ``ab``, and the segment's length; shape (n_links,) each."""
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    opp = np.roll(faces, -2, axis=1).reshape(-1)
    key = np.minimum(a, b).astype(np.int64) * len(vertices) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    key, a, b, opp = key[order], a[order], b[order], opp[order]
    _, first, count = np.unique(key, return_index=True, return_counts=True)
    first = first[count == 2]  # interior manifold edges: exactly two faces
    ea, eb, c, d = a[first], b[first], opp[first], opp[first + 1]
    pa, pb = vertices[ea], vertices[eb]
    ab = pb - pa
    length_ab = np.linalg.norm(ab, axis=1)
    ok = length_ab > 0
    e = ab / np.where(ok, length_ab, 1.0)[:, None]
    rc, rd = vertices[c] - pa, vertices[d] - pa
    xc, xd = np.einsum("ij,ij->i", rc, e), np.einsum("ij,ij->i", rd, e)
    yc = np.linalg.norm(rc - xc[:, None] * e, axis=1)
    yd = -np.linalg.norm(rd - xd[:, None] * e, axis=1)
    height = yc - yd
    ok &= (height > 0) & (c != d)
    cross = xc + (xd - xc) * yc / np.where(height > 0, height, 1.0)
    ok &= (cross > 0) & (cross < length_ab)
    length = np.hypot(xc - xd, height)
    return c[ok], d[ok], np.maximum(length[ok], np.finfo(float).tiny)


def geodesic_distances(mesh: Mesh | sp.spmatrix, sources: np.ndarray, *,
                       min_only: bool = False, normalize: bool = True) -> np.ndarray:
    """Edge-path (Dijkstra) distances from source vertices to every vertex.

    Parameters
    ----------
    mesh : Mesh or scipy.sparse matrix
        A mesh, or its graph from :func:`geodesic_graph` (reuse it for many calls).
    sources : array_like of int, shape (n_sources,)
        Vertex indices.
    min_only : bool
        Return the distance of every vertex to its nearest source instead of one row per
        source (one multi-source Dijkstra).
    normalize : bool
        For a mesh: distances on the unit-area mesh (see :func:`geodesic_graph`).

    Returns
    -------
    numpy.ndarray, shape (n_sources, n_vertices), or (n_vertices,) with ``min_only``
        ``inf`` for vertices not connected to the source.
    """
    graph = geodesic_graph(mesh, normalize=normalize) if isinstance(mesh, Mesh) else mesh
    n = graph.shape[0]
    src = np.asarray(sources, dtype=np.int64).reshape(-1)
    if src.size and (src.min() < 0 or src.max() >= n):
        raise ValueError(f"source vertices must lie in [0, {n - 1}]")
    if min_only:
        if src.size == 0:
            return np.full(n, np.inf)
        return dijkstra(graph, directed=False, indices=src, min_only=True)
    out = np.empty((src.size, n))
    for start in range(0, src.size, _DIJKSTRA_CHUNK):
        chunk = src[start:start + _DIJKSTRA_CHUNK]
        out[start:start + chunk.size] = dijkstra(graph, directed=False, indices=chunk)
    return out


def _distances_to_sets(graph: sp.spmatrix, points: np.ndarray, set_owner: np.ndarray,
                       set_members: np.ndarray, n_sets: int) -> np.ndarray:
    """``min_{m in set k} dist(points[k], m)`` for each set ``k``.

    ``set_owner[j]`` is the set of member vertex ``set_members[j]``. Dijkstra runs from the
    distinct members in chunks; only the needed entries are kept.
    """
    out = np.full(n_sets, np.inf)
    if set_members.size == 0:
        return out
    uniq, inverse = np.unique(set_members, return_inverse=True)
    for start in range(0, uniq.size, _DIJKSTRA_CHUNK):
        chunk = uniq[start:start + _DIJKSTRA_CHUNK]
        dist = dijkstra(graph, directed=False, indices=chunk)
        sel = (inverse >= start) & (inverse < start + chunk.size)
        owners = set_owner[sel]
        vals = dist[inverse[sel] - start, points[owners]]
        np.minimum.at(out, owners, vals)
    return out


# ----------------------------------------------------------------------------- errors, curves


def correspondence_errors(
    query_vertices: np.ndarray,
    predicted: np.ndarray,
    query_rows: np.ndarray,
    target_rows: np.ndarray,
    target: Mesh | sp.spmatrix,
) -> tuple[np.ndarray, np.ndarray]:
    """Geodesic error on the target of a predicted vertex map, per evaluated query vertex.

    Parameters
    ----------
    query_vertices : array_like of int, shape (n_pred,)
        Query mesh vertices of the predicted map (distinct).
    predicted : array_like of int, shape (n_pred,)
        Target mesh vertex predicted for each of them.
    query_rows, target_rows : numpy.ndarray, shape (n_rows,), int64
        Aligned 0-based ground-truth rows of the query and target meshes
        (:func:`read_vts` / :attr:`GroundTruth.rows`; ``-1``: no vertex).
    target : Mesh or scipy.sparse matrix
        The target mesh, or its :func:`geodesic_graph`.

    Returns
    -------
    evaluated : numpy.ndarray, shape (n_eval,), int64
        The query vertices of ``query_vertices`` that have a ground truth, ascending.
    errors : numpy.ndarray, shape (n_eval,), float64
        ``min`` over the true partners ``t*`` of each of them of the edge-path distance
        between its predicted partner and ``t*``, on the unit-area target (see the module
        docstring).
    """
    qv = np.asarray(query_vertices, dtype=np.int64).reshape(-1)
    pred = np.asarray(predicted, dtype=np.int64).reshape(-1)
    if qv.shape != pred.shape:
        raise ValueError(f"query_vertices and predicted must have the same length; got "
                         f"{qv.shape[0]} and {pred.shape[0]}")
    if np.unique(qv).size != qv.size:
        raise ValueError("query_vertices must be distinct")
    graph = geodesic_graph(target) if isinstance(target, Mesh) else target
    if pred.size and (pred.min() < 0 or pred.max() >= graph.shape[0]):
        raise ValueError(f"predicted target vertices must lie in [0, {graph.shape[0] - 1}]")
    gq, gt = _partner_pairs(query_rows, target_rows)
    order = np.argsort(qv)
    qv, pred = qv[order], pred[order]
    has_gt = np.isin(qv, gq)
    evaluated, pred = qv[has_gt], pred[has_gt]
    keep = np.isin(gq, evaluated)
    owner = np.searchsorted(evaluated, gq[keep])
    errors = _distances_to_sets(graph, pred, owner, gt[keep], evaluated.size)
    return evaluated, errors


def error_curve(errors: np.ndarray, radii: np.ndarray = DEFAULT_RADII) -> np.ndarray:
    """Fraction of errors at most each radius (Kim et al. 2011).

    Parameters
    ----------
    errors : array_like, shape (n_eval,)
    radii : array_like, shape (n_radii,)
        Ascending, in the units of ``errors``.

    Returns
    -------
    numpy.ndarray, shape (n_radii,), float64
        Non-decreasing, in ``[0, 1]``; all NaN when ``errors`` is empty.
    """
    e = np.sort(np.asarray(errors, dtype=np.float64).reshape(-1))
    r = np.asarray(radii, dtype=np.float64)
    if e.size == 0:
        return np.full(r.shape, np.nan)
    return np.searchsorted(e, r, side="right") / e.size


def curve_auc(curve: np.ndarray, radii: np.ndarray = DEFAULT_RADII) -> float:
    """Normalised area under an error curve: ``trapz(curve, radii) / (radii[-1] - radii[0])``.

    Returns a number in ``[0, 1]``; 1 when every error is 0.
    """
    c = np.asarray(curve, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    if r.size < 2 or not r[-1] > r[0]:
        raise ValueError("radii must hold at least two ascending values")
    return float(np.trapezoid(c, r) / (r[-1] - r[0]))


# ----------------------------------------------------------------------------- matching


def match_vertices(matcher: Matcher, query: Spectrum, target: Spectrum, *,
                   start: str = "matcher", dense: bool = False,
                   dense_points: int | None = None, n_eigs: int | None = None,
                   upsample: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Match two meshes as in classification and return the map as vertex ids.

    Parameters
    ----------
    matcher : Matcher
    query, target : Spectrum
    start : {"matcher", "identity"}
        ``"matcher"``: the full matching (``matcher.match`` on the two views).
        ``"identity"``: a single assignment at the rotation ``R = I`` (the deterministic
        sign rule of :mod:`rmvm.spectrum` only, no sign search, no Procrustes), a lower
        reference of what the alignment adds.
    dense : bool
        ``False``: the matching's own pairs, on the views' vertices (a strategy whose
        pairs repeat query rows, such as ``refined``'s pull-back pairs, gives instead each
        query view row its nearest target view row at the found rotation). ``True``: every
        query vertex to its nearest target vertex in the full-resolution embeddings at the
        found rotation (:func:`rmvm.matching.point_map`; ``R = I`` for
        ``start="identity"``), a map at full resolution whatever the view.
    dense_points : int, optional
        With ``dense``: map only the first ``dense_points`` query vertices of the
        farthest-point order ``query.order`` (evaluating every vertex of a 5k mesh costs
        thousands of Dijkstra runs); all vertices when ``None``.
    n_eigs : int, optional
        Eigenpairs the matching uses (the first; default all of the spectra's).
    upsample : bool
        With ``dense``: refine the map with all the spectra's eigenpairs by
        :func:`rmvm.matching.upsample_map` (ZoomOut), starting from the matching's rotation,
        iterated on the stored farthest-point samples (``spectrum.order``); the last
        orthogonal map then maps the evaluated vertices at full resolution.

    Returns
    -------
    query_vertices, target_vertices : numpy.ndarray, shape (n_matched,), int64
        Matched vertex ids of the two meshes (query ids distinct).
    d2 : float
        The matching's squared distance (``nan`` for ``start="identity"``).
    """
    full_q, full_t = query, target
    if n_eigs is not None:
        query, target = query.truncated(n_eigs), target.truncated(n_eigs)
    qv = matcher.view(embedding_of(query))
    tv = matcher.view(embedding_of(target))
    if start == "matcher":
        res = matcher.match(qv, tv)
        rows, cols, d2, rot = res.query_rows, res.target_rows, float(res.d2), res.rotation
    elif start == "identity":
        rows, cols = matcher.assign(affinity(qv.values, tv.values))
        d2, rot = float("nan"), np.eye(qv.values.shape[1])
    else:
        raise ValueError(f"start must be 'matcher' or 'identity', got {start!r}")
    if dense:
        ids = (np.arange(query.n_vertices, dtype=np.int64) if dense_points is None
               else np.asarray(query.order[:dense_points], dtype=np.int64))
        if upsample:
            # ZoomOut on the stored farthest-point samples (ZoomOut's own speed-up), then
            # the last map applied to the evaluated vertices at full resolution.
            big, _ = upsample_map(sample_embedding(full_q), sample_embedding(full_t), rot)
            k = big.shape[0]
            return ids, point_map(full_q.eigenvectors[ids, :k] @ big,
                                  full_t.eigenvectors[:, :k]), d2
        return ids, point_map(query.eigenvectors[ids] @ rot, target.eigenvectors), d2
    if np.unique(rows).size != rows.size:
        rows = np.arange(qv.n_points, dtype=np.int64)
        cols = point_map(qv.values @ rot, tv.values)
    return qv.vertices[rows], tv.vertices[cols], d2


# ----------------------------------------------------------------------------- dataset runs


def same_class_pairs(labels: Sequence[str], n_pairs: int | None = 20, seed: int = 0
                     ) -> list[tuple[int, int]]:
    """Seeded random ordered pairs ``(query, target)`` of distinct items of one class.

    Parameters
    ----------
    labels : sequence of str, shape (n_items,)
    n_pairs : int or None
        How many (all of them, in a seeded random order, when ``None`` or larger than
        their number).
    seed : int

    Returns
    -------
    list of (int, int)
        Indices into ``labels``; a prefix of the list for a larger ``n_pairs`` with the same
        seed is the list for a smaller one.
    """
    labels = list(labels)
    allp = [(i, j) for i in range(len(labels)) for j in range(len(labels))
            if i != j and labels[i] == labels[j]]
    order = np.random.default_rng(seed).permutation(len(allp))
    k = len(allp) if n_pairs is None else min(int(n_pairs), len(allp))
    return [allp[int(o)] for o in order[:k]]


@dataclass(frozen=True, eq=False)
class PairCorrespondence:
    """Correspondence quality of one ordered pair.

    Attributes
    ----------
    query, target : int
        Indices into the dataset.
    label : str
    curve : numpy.ndarray, shape (n_radii,)
        Error curve of the matching's map.
    symmetric_curve : numpy.ndarray, shape (n_radii,) or None
        Curve of ``min(error, error to the mirrored partner)`` (symmetry-aware), when the
        ``.sym.vts`` files exist.
    n_evaluated : int
        Query vertices evaluated (matched and with a ground truth).
    mean_error : float
    flip_fraction : float
        Among evaluated vertices whose true and mirrored partners are more than
        ``flip_min_separation`` apart, the fraction whose predicted partner is closer to
        the mirrored one (``nan`` without ``.sym.vts`` or such vertices).
    d2 : float
        Squared distance of the matching.
    references : dict of str to numpy.ndarray, shape (n_radii,)
        Curves of other maps of the same evaluated query vertices: ``"ground_truth"``
        (each to its first true partner: must be 1 at ``r = 0``), ``"random"`` (uniformly
        random target vertices, seeded) and ``"view_oracle"`` (to the target view's vertex
        nearest a true partner: the best any map into the view can do); and
        ``"identity_start"`` (the map of :func:`match_vertices` with ``start="identity"``,
        on its own matched vertices). Only those requested are present.
    seconds : float
        Wall time of the matching.
    """

    query: int
    target: int
    label: str
    curve: np.ndarray
    symmetric_curve: np.ndarray | None
    n_evaluated: int
    mean_error: float
    flip_fraction: float
    d2: float
    references: dict = field(default_factory=dict)
    seconds: float = 0.0


@dataclass(frozen=True, eq=False)
class CorrespondenceResult:
    """Correspondence quality of one strategy over pairs of a dataset.

    Attributes
    ----------
    strategy : str
    params : dict
    radii : numpy.ndarray, shape (n_radii,)
    pairs : list of PairCorrespondence
    """

    strategy: str
    params: dict
    radii: np.ndarray
    pairs: list[PairCorrespondence]

    def mean_curve(self, which: str = "curve") -> np.ndarray:
        """Mean over pairs (each pair weighs the same) of ``"curve"``, ``"symmetric"`` or a
        reference name; shape (n_radii,), NaN where no pair has it."""
        found = [self._curve(p, which) for p in self.pairs]
        curves = [c for c in found if c is not None]
        if not curves:
            return np.full(self.radii.shape, np.nan)
        return np.nanmean(np.stack(curves), axis=0)

    def auc(self, which: str = "curve") -> float:
        """:func:`curve_auc` of :meth:`mean_curve`."""
        return curve_auc(self.mean_curve(which), self.radii)

    def at(self, radius: float, which: str = "curve") -> float:
        """The mean curve at ``radius`` (linear interpolation between grid radii)."""
        return float(np.interp(radius, self.radii, self.mean_curve(which)))

    @staticmethod
    def _curve(pair: PairCorrespondence, which: str) -> np.ndarray | None:
        if which == "curve":
            return pair.curve
        if which == "symmetric":
            return pair.symmetric_curve
        return pair.references.get(which)


def evaluate_correspondence(
    dataset: Sequence,
    matcher: Matcher,
    *,
    pairs: Sequence[tuple[int, int]] | None = None,
    n_pairs: int = 20,
    seed: int = 0,
    cache: SpectrumCache | None = None,
    laplacian: str = "cotangent",
    n_eigs: int = 20,
    radii: np.ndarray = DEFAULT_RADII,
    corres_dir: str | os.PathLike[str] | None = None,
    references: Sequence[str] = ("ground_truth", "random", "identity_start", "view_oracle"),
    flip_min_separation: float = 0.1,
    n_jobs: int = 1,
    dense: bool = False,
    dense_points: int | None = DENSE_POINTS,
    spectra: Sequence[Spectrum] | None = None,
    upsample: int | None = None,
    on_pair: Callable[[PairCorrespondence], None] | None = None,
) -> CorrespondenceResult:
    """Run a matcher on same-class pairs of a dataset and measure its maps.

    Parameters
    ----------
    dataset : rmvm.datasets.Dataset
        From :func:`rmvm.datasets.load_dataset`; every mesh needs a ``.vts`` file
        (:func:`ground_truth_path`).
    matcher : Matcher
    pairs : sequence of (int, int), optional
        Ordered ``(query, target)`` indices; default :func:`same_class_pairs` with
        ``n_pairs`` and ``seed``.
    cache : rmvm.cache.SpectrumCache, optional
        Spectra are computed by :func:`rmvm.batch.compute_spectra` through it.
    laplacian, n_eigs
        Spectrum settings.
    radii : numpy.ndarray, shape (n_radii,)
    corres_dir : path-like, optional
        Folder of the ``.vts`` files (default: ``corres`` next to each mesh).
    references : sequence of str
        Reference curves to compute per pair (see :class:`PairCorrespondence`);
        ``"identity_start"`` costs one more assignment per pair.
    flip_min_separation : float
        Minimum distance (unit-area target) between a vertex's true and mirrored partners
        for it to count in :attr:`PairCorrespondence.flip_fraction`.
    n_jobs : int
        Worker processes for the spectra.
    dense : bool
        Measure the full-resolution map at each matching's rotation instead of the
        matching's own pairs (:func:`match_vertices`); the result's strategy is then named
        ``"<name>+dense"``, and the view oracle is the whole target mesh.
    dense_points : int or None
        Query vertices evaluated with ``dense``: the first ``dense_points`` of each
        query's farthest-point order (default :data:`DENSE_POINTS`, the vertices the
        default ``sampled`` strategy's own pairs are evaluated on), or all (``None``).
    spectra : sequence of Spectrum, optional
        Spectra already computed, one per item of ``dataset`` in its order (``cache``,
        ``laplacian`` and ``n_jobs`` are then unused; ``n_eigs`` still sets the mesh check).
    upsample : int, optional
        ``K > n_eigs``: spectra of ``K`` eigenpairs; the matching uses the first
        ``n_eigs`` and its dense map is refined with all ``K`` (ZoomOut,
        :func:`rmvm.matching.upsample_map`); implies ``dense``; the strategy is named
        ``"<name>+zoomout<K>"``.
    on_pair : callable, optional
        Called with each pair's result as soon as it is measured (e.g. a progress bar).

    Returns
    -------
    CorrespondenceResult

    Raises
    ------
    DatasetError
        A mesh or spectrum failed, or a ground-truth file is missing or bad.
    """
    from rmvm.batch import compute_spectra

    radii = np.asarray(radii, dtype=np.float64)
    labels = [item.label for item in dataset]
    if pairs is None:
        pairs = same_class_pairs(labels, n_pairs, seed)
    pairs = [(int(a), int(b)) for a, b in pairs]
    needed = sorted({i for pair in pairs for i in pair})
    paths = [dataset[i].path for i in needed]
    if upsample is not None and upsample <= n_eigs:
        raise ValueError(f"upsample ({upsample}) must exceed n_eigs ({n_eigs})")
    dense = dense or upsample is not None
    if spectra is None:
        batch = compute_spectra(paths, laplacian=laplacian, n_eigs=upsample or n_eigs,
                                cache=cache, n_jobs=n_jobs)
        if batch.failures:
            raise DatasetError("; ".join(batch.failures[i] for i in sorted(batch.failures)))
        # No failure: every path has its spectrum.
        found = [s for s in batch.spectra if s is not None]
    else:
        if len(spectra) != len(dataset):
            raise ValueError(f"{len(spectra)} spectra for a dataset of {len(dataset)} meshes")
        found = [spectra[i] for i in needed]
    by_index = dict(zip(needed, found, strict=True))
    meshes: dict[int, Mesh] = {}
    truth: dict[int, GroundTruth] = {}
    graphs: dict[int, sp.csr_matrix] = {}
    for i, path in zip(needed, paths, strict=True):
        meshes[i] = load_mesh(path, min_vertices=n_eigs + 2)
        if meshes[i].n_vertices != by_index[i].n_vertices:
            raise DatasetError(f"{path}: spectrum has {by_index[i].n_vertices} vertices, the "
                               f"mesh {meshes[i].n_vertices}")
        truth[i] = load_ground_truth(path, meshes[i], corres_dir=corres_dir)
    rng = np.random.default_rng(seed)
    results = []
    for qi, ti in pairs:
        if ti not in graphs:
            graphs[ti] = geodesic_graph(meshes[ti])
        results.append(_evaluate_pair(
            matcher, qi, ti, labels[qi], by_index[qi], by_index[ti], truth[qi], truth[ti],
            graphs[ti], radii, references, flip_min_separation, rng, dense, dense_points,
            n_eigs if upsample is not None else None))
        r = results[-1]
        logger.info("%s %s -> %s: AUC %.3f, %d vertices, mean error %.3f, flips %.2f, %.1f s",
                    matcher.name, dataset[qi].path.name, dataset[ti].path.name,
                    curve_auc(r.curve, radii), r.n_evaluated, r.mean_error, r.flip_fraction,
                    r.seconds)
        if on_pair is not None:
            on_pair(r)
    name = (f"{matcher.name}+zoomout{upsample}" if upsample is not None
            else f"{matcher.name}+dense" if dense else matcher.name)
    params = {**matcher.params(), "dense": dense}
    if dense:
        params["dense_points"] = dense_points
    if upsample is not None:
        params["upsample"] = upsample
    return CorrespondenceResult(name, params, radii, results)


def _evaluate_pair(matcher: Matcher, qi: int, ti: int, label: str, sq: Spectrum, st: Spectrum,
                   gq: GroundTruth, gt: GroundTruth, graph: sp.csr_matrix, radii: np.ndarray,
                   references: Sequence[str], flip_min_separation: float,
                   rng: np.random.Generator, dense: bool = False,
                   dense_points: int | None = None,
                   upsample_from: int | None = None) -> PairCorrespondence:
    start = time.perf_counter()
    qv, tv, d2 = match_vertices(matcher, sq, st, dense=dense, dense_points=dense_points,
                                n_eigs=upsample_from, upsample=upsample_from is not None)
    seconds = time.perf_counter() - start
    evaluated, errors = correspondence_errors(qv, tv, gq.rows, gt.rows, graph)
    curve = error_curve(errors, radii)
    sym_curve, flip = None, float("nan")
    if gq.sym_rows is not None and gt.sym_rows is not None:
        # Row i of the plain query file and of the target's .sym file: the mirrored partner.
        _, sym_errors = correspondence_errors(qv, tv, gq.rows, gt.sym_rows, graph)
        sym_curve = error_curve(np.minimum(errors, sym_errors), radii)
        mq, mt = ground_truth_map(gq.rows, gt.rows)
        on = np.isin(mq, evaluated)
        _, separation = correspondence_errors(mq[on], mt[on], gq.rows, gt.sym_rows, graph)
        far = separation > flip_min_separation
        if far.any():
            flip = float(np.mean(sym_errors[far] < errors[far]))
    refs: dict[str, np.ndarray] = {}
    if "ground_truth" in references or "random" in references:
        # On the vertices the strategy was evaluated on.
        mq, mt = ground_truth_map(gq.rows, gt.rows)
        on = np.isin(mq, evaluated)
        mq, mt = mq[on], mt[on]
        if "ground_truth" in references:
            refs["ground_truth"] = error_curve(
                correspondence_errors(mq, mt, gq.rows, gt.rows, graph)[1], radii)
        if "random" in references:
            rand = rng.integers(0, graph.shape[0], size=mq.size)
            refs["random"] = error_curve(
                correspondence_errors(mq, rand, gq.rows, gt.rows, graph)[1], radii)
    if "identity_start" in references:
        iq, it, _ = match_vertices(matcher, sq, st, start="identity", dense=dense,
                                   dense_points=dense_points, n_eigs=upsample_from)
        refs["identity_start"] = error_curve(
            correspondence_errors(iq, it, gq.rows, gt.rows, graph)[1], radii)
    if "view_oracle" in references:
        target_ids = (np.arange(st.n_vertices, dtype=np.int64) if dense else
                      matcher.view(embedding_of(st)).vertices)
        to_view = geodesic_distances(graph, target_ids, min_only=True)
        q_ok, t_ok = _partner_pairs(gq.rows, gt.rows)
        keep = np.isin(q_ok, evaluated)
        best = np.full(evaluated.size, np.inf)
        np.minimum.at(best, np.searchsorted(evaluated, q_ok[keep]), to_view[t_ok[keep]])
        refs["view_oracle"] = error_curve(best, radii)
    return PairCorrespondence(
        query=qi, target=ti, label=label, curve=curve, symmetric_curve=sym_curve,
        n_evaluated=int(evaluated.size),
        mean_error=float(errors.mean()) if errors.size else float("nan"),
        flip_fraction=flip, d2=d2, references=refs, seconds=seconds)
