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


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """Undirected edges of a triangle mesh, each once, as sorted index pairs.

    Returns
    -------
    numpy.ndarray, shape (n_edges, 2), int64
        ``edges[:, 0] < edges[:, 1]``, rows in lexicographic order.
    """
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0).astype(np.int64)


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
