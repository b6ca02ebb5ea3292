"""Belkin-Sun-Wang mesh Laplacian over *geodesic* (edge-graph) distances.

Same kernel and assembly as :mod:`rmvm.laplacian.belkin`,
``S = (diag(a * (K a)) - A K A) / (4 pi t^2)``, ``K_ij = exp(-d_ij^2 / 4t)``, but ``d_ij`` is
measured along the mesh, so parts that touch in space and are far apart on the surface (a
hand resting on a thigh, two separate components) are not coupled: the operator is (nearly)
invariant to isometric deformation, which the Euclidean kernel is not (docs/method.md §1.5).

``distance="graph"`` (default, as docs/method.md §1.5 states it)
    ``d_ij`` is the radius-limited edge-graph (Dijkstra) distance, cut at ``rho * h``
    (``h = 2 sqrt(t)``). Paths restricted to mesh edges zig-zag and overestimate the
    geodesic by a direction-dependent factor ``c`` (between 1 and ``2/sqrt(3)`` on an
    equilateral grid). The kernel's second moment is then ``c^-4`` times the one the
    ``1 / (4 pi t^2)`` normalisation assumes, a bias that does not vanish under refinement.
    So the stiffness is multiplied by a *moment calibration* measured on the mesh itself
    (:func:`_moment_calibration`, reported as ``params["calibration"]``), after which the
    unit-sphere eigenvalues converge (``tests/laplacian/test_laplacian.py`` bounds the error;
    ``docs/method.md`` §1.5 gives the reasoning, ``benchmarks/results/core.md`` the accuracy of
    each variant).

``distance="chord"``
    The edge graph only decides *which* pairs are coupled (graph distance at most
    ``rho * h * 2 / sqrt(3)``, so the zig-zag does not drop pairs inside the Euclidean
    radius), and the kernel is evaluated on their Euclidean distance, cut at ``rho * h``.
    Without contacts this is the ``"belkin"`` operator up to a few pairs near the cut-off
    (those whose edge path is much longer than their chord).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.sparse.csgraph import dijkstra

from rmvm.geometry import edge_graph, vertex_areas
from rmvm.laplacian._base import LaplacianResult
from rmvm.laplacian.belkin import _kernel_stiffness, _pair_sq_dist, _resolve_scales

logger = logging.getLogger(__name__)

__all__ = ["belkin_geodesic_laplacian"]

#: Upper bound, in bytes, of one chunk's dense ``(chunk, n_local)`` float64 distance block.
_CHUNK_BYTES = 64 * 2**20
#: Source vertices per Dijkstra chunk (at most; fewer when ``chunk_bytes`` says so). Chunks
#: are runs of the kd-tree's leaf order, so each covers a compact patch, and Dijkstra runs
#: on the subgraph within reach of the patch only. 256 measured fastest among 64..2048 on
#: FAUST (5k vertices) and TOSCA cat0 (28k).
_CHUNK_SOURCES = 256
#: Relative margin on the Euclidean reach of a chunk's subgraph (rounding of edge lengths).
_REACH_MARGIN = 1e-9

#: Worst-case ratio of edge-path length to straight distance on an equilateral grid; the
#: graph limit is the Euclidean radius times this, so zig-zag does not cut off pairs.
_ZIGZAG = 2.0 / math.sqrt(3.0)


def _geodesic_pairs(
    vertices: np.ndarray,
    faces: np.ndarray,
    limit: float,
    chunk_bytes: int = _CHUNK_BYTES,
    euclidean_limit: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex pairs closer than ``limit`` along the edge graph.

    Runs radius-limited Dijkstra from chunks of source vertices. A chunk is a run of the
    kd-tree's leaf order (a compact patch), and its Dijkstra runs on the subgraph induced by
    the vertices of a ball that holds every point within Euclidean distance ``limit`` of the
    patch (centre of its bounding box, radius half its diagonal plus ``limit``): an edge
    path of length at most ``limit`` never leaves the ``limit``-ball of its source, so the
    distances are exactly those on the whole graph, while the dense block per chunk is
    ``(chunk, n_local)`` instead of ``(chunk, n)`` (linear instead of quadratic time in
    ``n``). Only pairs ``i < j`` are kept, which makes the result exactly symmetric once
    mirrored.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
    faces : numpy.ndarray, shape (n_faces, 3), int64
    limit : float
        Edge-graph distance limit.
    chunk_bytes : int
        Upper bound of one chunk's dense distance block, in bytes (fewer sources per chunk
        when the local subgraph is large); at most :data:`_CHUNK_SOURCES` sources per chunk.
    euclidean_limit : float, optional
        If given, additionally keep only pairs with ``|p_i - p_j| <= euclidean_limit``
        (filtered per chunk, so memory stays bounded).

    Returns
    -------
    rows, cols : numpy.ndarray, shape (n_pairs,), int64
        Pairs with ``rows < cols`` and edge-graph distance ``<= limit``, in lexicographic
        order of ``(rows, cols)``; the result does not depend on the chunking.
    dist : numpy.ndarray, shape (n_pairs,), float64
        Their edge-graph distances.
    """
    from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import

    n = len(vertices)
    graph = edge_graph(vertices, faces)
    tree = cKDTree(vertices)
    leaf_order = np.asarray(tree.indices, dtype=np.int64)
    reach = float(limit) * (1.0 + _REACH_MARGIN)
    sq_limit = None if euclidean_limit is None else float(euclidean_limit) ** 2
    out_r, out_c, out_d = [], [], []
    start = 0
    per_chunk = _CHUNK_SOURCES
    while start < n:
        src = np.sort(leaf_order[start:start + per_chunk])
        lo, hi = vertices[src].min(axis=0), vertices[src].max(axis=0)
        centre, half = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))
        local = np.sort(np.asarray(tree.query_ball_point(centre, half + reach), dtype=np.int64))
        cap = max(1, chunk_bytes // (8 * max(local.size, 1)))
        if cap < src.size:  # the block would be too large: fewer sources, same start
            per_chunk = cap
            continue
        sub = graph[local][:, local]
        block = dijkstra(sub, directed=False, indices=np.searchsorted(local, src), limit=limit)
        r, c = np.nonzero(np.isfinite(block))
        d = block[r, c]
        del block
        r, c = src[r], local[c]
        keep = c > r
        r, c, d = r[keep], c[keep], d[keep]
        if sq_limit is not None:
            inside = _pair_sq_dist(vertices, r, c) <= sq_limit
            r, c, d = r[inside], c[inside], d[inside]
        out_r.append(r)
        out_c.append(c)
        out_d.append(d)
        start += src.size
        per_chunk = _CHUNK_SOURCES
    if not out_r:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    rows, cols, dist = np.concatenate(out_r), np.concatenate(out_c), np.concatenate(out_d)
    order = np.argsort(rows * np.int64(n) + cols)
    return rows[order], cols[order], dist[order]


def _moment_calibration(vertices: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                        sq_graph: np.ndarray, mass: np.ndarray, t: float) -> float:
    """Factor that gives the edge-graph kernel the second moment the normalisation assumes.

    The ``1 / (4 pi t^2)`` normalisation is exact when ``sum_j a_j K_ij |p_i - p_j|^2``
    equals its continuum value ``16 pi t^2``; with edge-graph distances inside ``K`` it is
    ``c^-4`` times smaller (``c`` the zig-zag factor), which is the whole sphere bias.
    The stiffness is multiplied by ``16 pi t^2`` over the area-weighted mean of that sum, a
    single number per mesh measured on the mesh itself.
    """
    chord2 = _pair_sq_dist(vertices, rows, cols)
    k = np.exp(-sq_graph / (4.0 * t)) * chord2
    n = len(vertices)
    moment = np.bincount(rows, mass[cols] * k, n) + np.bincount(cols, mass[rows] * k, n)
    mean = float(mass @ moment / mass.sum())
    return 16.0 * math.pi * t * t / mean if mean > 0 else 1.0


def belkin_geodesic_laplacian(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    t: float | None = None,
    rho: float = 3.0,
    distance: str = "graph",
) -> LaplacianResult:
    """Belkin-Sun-Wang mesh Laplacian whose kernel only couples surface-near pairs.

    Pairs within edge-graph distance ``rho * h * 2 / sqrt(3)`` are candidates; the kernel
    ``exp(-d_ij^2 / 4t)`` is evaluated on their edge-graph distance (``distance="graph"``,
    calibrated) or on their Euclidean distance (``distance="chord"``), cut at ``rho * h``
    (see the module docstring).

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
        Vertex positions.
    faces : numpy.ndarray, shape (n_faces, 3), int64
        Triangles (validated: indices in range).
    t : float, optional
        Heat-kernel time. Default ``(mean edge length)^2``, as for
        :func:`rmvm.laplacian.belkin.belkin_laplacian`.
    rho : float, default 3.0
        Truncation radius in units of ``h = 2 sqrt(t)``: the Euclidean cut-off is
        ``rho * h``, the Dijkstra limit ``rho * h * 2 / sqrt(3)``.
    distance : {"graph", "chord"}
        ``"graph"`` (default): the kernel is evaluated on the edge-graph distance itself, cut
        at ``rho * h`` (docs/method.md §1.5), and the stiffness is multiplied by the
        moment calibration of :func:`_moment_calibration` (``params["calibration"]``),
        which removes the zig-zag bias.
        ``"chord"``: pairs chosen by edge-graph distance ``<= rho h 2/sqrt(3)``, kernel on
        their Euclidean distance (no calibration needed).

    Returns
    -------
    LaplacianResult
        ``stiffness`` ``S`` (``n x n`` CSR, symmetric PSD, zero row sums, non-positive
        off-diagonal), ``mass`` (lumped vertex areas), ``name="belkin-geodesic"`` and
        ``params={"t": t, "rho": rho, "h": h, "graph_limit": rho * h * 2 / sqrt(3),
        "distance": distance, "calibration": c}`` with the resolved floats (``c = 1`` for
        ``"chord"``).

    Notes
    -----
    On a mesh with no spatial contacts between surface-distant parts, ``S`` equals the
    ``"belkin"`` stiffness up to pairs near the cut-off (see the module docstring); its
    unit-sphere error is then the kernel's ``O(t)`` bias, ``lambda - t lambda (lambda - 2) / 2``.

    Memory: the distances are computed in chunks of at most 256 source vertices, each on
    the subgraph within reach of its patch, whose dense ``(chunk, n_local)`` block stays
    below 64 MiB; only the sparse within-radius entries are kept. Time grows like
    ``n * (vertices within graph_limit of a patch) * log`` (linear in ``n`` at a fixed
    number of kernel neighbours; the earlier ``(chunk, n)`` blocks made it quadratic).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if distance not in ("chord", "graph"):
        raise ValueError(f"distance must be 'chord' or 'graph', got {distance!r}")
    t, h, radius = _resolve_scales(vertices, faces, t, rho)
    mass = vertex_areas(vertices, faces)
    kappa = 1.0
    if distance == "graph":
        graph_limit = radius
        rows, cols, dist = _geodesic_pairs(vertices, faces, graph_limit)
        sq = dist**2
        kappa = _moment_calibration(vertices, rows, cols, sq, mass, t)
    else:
        graph_limit = radius * _ZIGZAG
        rows, cols, _ = _geodesic_pairs(vertices, faces, graph_limit, euclidean_limit=radius)
        sq = _pair_sq_dist(vertices, rows, cols)  # as "belkin" computes it: same weights
    S = _kernel_stiffness(rows, cols, sq, mass, t)
    if kappa != 1.0:
        S = (S * kappa).tocsr()
    logger.debug(
        "belkin-geodesic: n=%d t=%.3g radius=%.3g graph_limit=%.3g nnz=%d",
        len(vertices),
        t,
        radius,
        graph_limit,
        S.nnz,
    )
    return LaplacianResult(
        stiffness=S,
        mass=mass,
        name="belkin-geodesic",
        params={"t": t, "rho": float(rho), "h": h, "graph_limit": float(graph_limit),
                "distance": distance, "calibration": float(kappa)},
    )
