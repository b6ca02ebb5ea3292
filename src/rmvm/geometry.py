"""Elementary per-face and per-vertex quantities of triangle meshes, as plain arrays.

Every function takes ``vertices`` of shape ``(n_vertices, 3)`` float64 and ``faces`` of shape
``(n_faces, 3)`` int64 (already validated: indices in range) and does no validation itself.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of each triangle.

    Returns
    -------
    numpy.ndarray, shape (n_faces,), float64
    """
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(v1 - v0, v2 - v0), axis=1)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Lumped (barycentric) vertex areas ``a_j = sum_{f ni j} A(f) / 3``.

    Returns
    -------
    numpy.ndarray, shape (n_vertices,), float64
        Sums to the total surface area.
    """
    third = np.repeat(face_areas(vertices, faces) / 3.0, 3)
    return np.bincount(faces.ravel(), weights=third, minlength=len(vertices))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals, following the face winding.

    Returns
    -------
    numpy.ndarray, shape (n_vertices, 3), float64
        The normalised sum of the incident faces' ``(v1 - v0) x (v2 - v0)`` (a zero normal
        stays zero).
    """
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    fn = np.cross(v1 - v0, v2 - v0)  # length = twice the area
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, norm, out=np.zeros_like(vn), where=norm > 0)


def outward_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face and vertex normals, pointing outwards.

    Face normals follow the winding ``(v1 - v0) x (v2 - v0)``, vertex normals are the
    area-weighted means of the incident faces' (:func:`vertex_normals`);
    both are negated when the signed volume about the area-weighted centroid is negative
    (inward winding), so that meshes of either winding give outward normals.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3)
    faces : numpy.ndarray, shape (n_faces, 3), int64

    Returns
    -------
    face_normals : numpy.ndarray, shape (n_faces, 3)
    vertex_normals : numpy.ndarray, shape (n_vertices, 3)
    """
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    cross = np.cross(v1 - v0, v2 - v0)
    twice_area = np.linalg.norm(cross, axis=1)
    centre = (twice_area[:, None] * (v0 + v1 + v2) / 3).sum(0) / max(twice_area.sum(), 1e-300)
    volume = float(np.einsum("ij,ij->", v0 - centre, np.cross(v1 - centre, v2 - centre)))
    outward = -1.0 if volume < 0 else 1.0
    fn = outward * cross / np.maximum(twice_area, 1e-300)[:, None]
    return fn, outward * vertex_normals(vertices, faces)


def _face_edges(faces: np.ndarray) -> np.ndarray:
    """The three edges of every face as sorted index pairs, shape (3 n_faces, 2), int64:
    row ``k * n_faces + i`` is edge ``k`` of face ``i`` (``(0, 1)``, ``(1, 2)``, ``(2, 0)``)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """Undirected edges of a triangle mesh, each once, as sorted index pairs.

    Returns
    -------
    numpy.ndarray, shape (n_edges, 2), int64
        ``edges[:, 0] < edges[:, 1]``, rows in lexicographic order.
    """
    e = _face_edges(faces)
    if e.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # One int64 key per edge sorts as the pairs do lexicographically (both indices are
    # below n), and a 1-D unique is several times faster than ``unique(axis=0)``.
    n = int(e.max()) + 1
    keys = np.unique(e[:, 0] * n + e[:, 1])
    return np.stack([keys // n, keys % n], axis=1)


def edge_lengths(vertices: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Euclidean length of each edge; ``edges`` has shape ``(n_edges, 2)``."""
    return np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean length of the unique undirected edges."""
    return float(edge_lengths(vertices, unique_edges(faces)).mean())


def edge_graph(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric sparse graph of the mesh edges, weighted by their lengths.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_vertices, n_vertices)
        ``G[i, j] = G[j, i] = |p_i - p_j|`` for every edge; zero-length edges get the
        smallest positive float, since an explicit zero would read as "no edge".
    """
    e = unique_edges(faces)
    w = np.maximum(edge_lengths(vertices, e), np.finfo(float).tiny)
    n = len(vertices)
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    return sp.coo_matrix((np.concatenate([w, w]), (rows, cols)), shape=(n, n)).tocsr()


def vertex_components(n_vertices: int, faces: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the mesh through its faces.

    Returns
    -------
    n_components : int
        Vertices referenced by no face count as components of their own.
    labels : numpy.ndarray, shape (n_vertices,), int32
        Component of every vertex.
    """
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])  # two edges per face connect all three
    graph = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)),
                          shape=(n_vertices, n_vertices))
    return connected_components(graph, directed=False)


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """The boundary of a triangle mesh as closed loops of vertices.

    A boundary half-edge is a directed face edge ``a -> b`` (in the face's vertex order)
    of an edge ``{a, b}`` that no other face has, in either direction. Loops follow those
    half-edges, so each runs in the direction of the faces beside it. An edge between two
    faces of opposite windings is not boundary (the surface is closed there, only its
    orientation flips). A vertex where two loops touch is visited once by each.

    Returns
    -------
    list of numpy.ndarray, each shape (m,), int64, m >= 3
        Vertex indices in order, the last one joined to the first. Boundary half-edges
        that close no loop (faces of opposite orientations side by side) are left out.
    """
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    if not len(half):
        return []
    n = int(half.max()) + 1
    key = half.min(axis=1) * n + half.max(axis=1)
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    border = half[counts[inverse] == 1]
    if not len(border):
        return []
    out_edges: dict[int, list[int]] = {}
    for i, a in enumerate(border[:, 0].tolist()):
        out_edges.setdefault(a, []).append(i)
    used = np.zeros(len(border), dtype=bool)
    loops = []
    for start in range(len(border)):
        if used[start]:
            continue
        loop, i = [], start
        while True:
            used[i] = True
            a, b = int(border[i, 0]), int(border[i, 1])
            loop.append(a)
            if b == int(border[start, 0]):
                break
            nxt = [j for j in out_edges.get(b, ()) if not used[j]]
            if not nxt:
                loop = []
                break
            i = nxt[0]
        if len(loop) >= 3:
            loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def topology(n_vertices: int, faces: np.ndarray) -> dict[str, int | None]:
    """What a change of topology changes: boundary loops, non-manifold edges, handles.

    A cut or a hole adds boundary loops; parts glued where they touch add edges shared
    by more than two faces, or handles. ``genus`` is ``(2 C - chi - B) / 2`` with
    ``chi = V - E + F`` over the referenced vertices, ``C`` the components and ``B`` the
    boundary loops (as :attr:`rmvm.diagnosis.MeshReport.genus`); ``None`` where that is
    not a surface's (non-manifold edges, or an odd count).

    Parameters
    ----------
    n_vertices : int
    faces : numpy.ndarray, shape (n_faces, 3), int

    Returns
    -------
    dict
        ``boundary_loops`` (loops of edges that one face has), ``nonmanifold_edges``
        (edges of more than two faces) and ``genus`` (int or None). A sphere: 0, 0, 0; a
        torus: 0, 0, 1; a disc: 1, 0, 0.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if not len(f):
        return {"boundary_loops": 0, "nonmanifold_edges": 0, "genus": None}
    e = _face_edges(f)
    keys, counts = np.unique(e[:, 0] * n_vertices + e[:, 1], return_counts=True)
    border = keys[counts == 1]
    n_loops = 0
    if len(border):
        a, b = border // n_vertices, border % n_vertices
        graph = sp.coo_matrix((np.ones(len(border), dtype=np.int8), (a, b)),
                              shape=(n_vertices, n_vertices))
        _, labels = connected_components(graph, directed=False)
        n_loops = int(len(np.unique(labels[a])))
    nonmanifold = int(np.count_nonzero(counts > 2))
    used = np.unique(f)
    _, labels = vertex_components(n_vertices, f)
    n_components = int(len(np.unique(labels[used])))
    twice = 2 * n_components - (len(used) - len(keys) + len(f)) - n_loops
    genus = twice // 2 if nonmanifold == 0 and twice >= 0 and twice % 2 == 0 else None
    return {"boundary_loops": n_loops, "nonmanifold_edges": nonmanifold, "genus": genus}


def roughness(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Median angle between the normals of two faces that share an edge, in degrees.

    Over the edges of exactly two faces (zero-area faces left out). A smooth surface
    sampled at ``n`` vertices turns by an angle that shrinks as ``n`` grows; vertex noise
    of a fixed share of the edge length adds an angle that does not (measured on real
    and noisy meshes: ``experiments/RESULTS.md``, "The chosen weight, capped by topology
    and roughness").

    Returns
    -------
    float
        In ``[0, 180]``; 0 for a mesh without such edges.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    v = np.asarray(vertices, dtype=np.float64)
    normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(normal, axis=1)
    ok = length > 0
    f, normal = f[ok], normal[ok] / length[ok, None]
    if not len(f):
        return 0.0
    e = _face_edges(f)
    key = e[:, 0] * (int(e.max()) + 1) + e[:, 1]
    face = np.tile(np.arange(len(f)), 3)
    order = np.argsort(key, kind="stable")
    key, face = key[order], face[order]
    _, start, count = np.unique(key, return_index=True, return_counts=True)
    two = start[count == 2]
    if not len(two):
        return 0.0
    cos = np.einsum("ij,ij->i", normal[face[two]], normal[face[two + 1]])
    return float(np.degrees(np.median(np.arccos(np.clip(cos, -1.0, 1.0)))))


#: Least area of a patch of :func:`fill_holes`, as a share of the area of a circle of the
#: loop's perimeter (a round hole: 1; a slit: 0).
SLIT_RATIO = 1e-6


def fill_holes(vertices: np.ndarray, faces: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, int]:
    """Close every boundary loop with a fan of triangles around its centroid.

    A loop that encloses no area (a slit, e.g. where a degenerate face was dropped: its
    patch would be triangles of zero area, whose cotangents are unbounded) is left open:
    one whose patch area is below :data:`SLIT_RATIO` times that of a circle of the same
    perimeter.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n, 3)
    faces : numpy.ndarray, shape (m, 3)

    Returns
    -------
    vertices : numpy.ndarray, shape (n + k, 3)
        The input vertices, unchanged and in order, then one new vertex per filled loop of
        more than three vertices (the mean of its vertices).
    faces : numpy.ndarray, shape (m + t, 3), int64
        The input faces, unchanged and in order, then the patches. A patch's triangles run
        against the loop (:func:`boundary_loops`), so they are oriented like the faces
        beside them.
    n_loops : int
        Loops filled; 0 (and the input arrays) for a closed mesh, or when every loop is
        a slit.
    """
    loops = boundary_loops(faces)
    if not loops:
        return vertices, faces, 0
    new_vertices = [np.asarray(vertices, dtype=np.float64)]
    new_faces = [np.asarray(faces, dtype=np.int64)]
    nxt = len(vertices)
    filled = 0
    for loop in loops:
        ring = vertices[loop]
        centre, after = ring.mean(axis=0), np.roll(ring, -1, axis=0)
        area = 0.5 * np.linalg.norm(np.cross(ring - centre, after - centre), axis=1).sum()
        perimeter = np.linalg.norm(after - ring, axis=1).sum()
        if not area > SLIT_RATIO * perimeter**2 / (4 * np.pi):
            continue
        filled += 1
        if len(loop) == 3:
            new_faces.append(loop[::-1][None])
            continue
        new_vertices.append(centre[None])
        # the loop's half-edge a -> b gets the patch triangle (b, a, centre)
        new_faces.append(np.stack([np.roll(loop, -1), loop, np.full(len(loop), nxt)], axis=1))
        nxt += 1
    if not filled:
        return vertices, faces, 0
    return np.concatenate(new_vertices), np.concatenate(new_faces), filled
