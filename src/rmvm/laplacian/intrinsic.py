"""Cotangent Laplacian of the intrinsic Delaunay triangulation (Sharp & Crane 2020).

The mesh's edge lengths define a piecewise-flat metric; flipping edges *intrinsically*
(without moving a vertex) until every edge is Delaunay gives another triangulation of the
same metric, whose cotangent weights are all non-negative and bounded however thin the
input's triangles are. Its cotangent stiffness and lumped mass are a Laplace-Beltrami
operator of the same surface: on a mesh that is already Delaunay they are the input's
cotangent operator, elsewhere a better-conditioned discretisation of the same metric. The
"tufted cover" of Sharp & Crane ("A Laplacian for Nonmanifold Triangle Meshes", SGP 2020)
extends this to non-manifold edges and vertices, and a mollification of the edge lengths
(``MOLLIFY_FACTOR`` times the mean edge length, added to every length) makes degenerate
triangles non-degenerate. The implementation is the maintained ``robust-laplacian``
package (geometry-central).

This module is the ``"intrinsic-delaunay"`` operator, and the fallback of the
``"cotangent"`` operator for meshes whose cotangents are unbounded
(:data:`rmvm.laplacian.cotangent.COT_LIMIT`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rmvm.laplacian._base import LaplacianResult

__all__ = ["MOLLIFY_FACTOR", "intrinsic_delaunay_laplacian"]

#: Mollification of ``robust-laplacian`` (its default): ``MOLLIFY_FACTOR`` times the mean
#: edge length is added to every edge length before the intrinsic flips.
MOLLIFY_FACTOR: float = 1e-5


def intrinsic_delaunay_laplacian(vertices: np.ndarray, faces: np.ndarray) -> LaplacianResult:
    """Cotangent stiffness and lumped mass of the mesh's intrinsic Delaunay triangulation.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
    faces : numpy.ndarray, shape (n_faces, 3), int64
        Triangles; non-manifold edges and vertices are allowed (tufted cover).

    Returns
    -------
    LaplacianResult
        ``stiffness`` ``S`` (``n x n`` CSR, symmetric PSD, zero row sums, non-positive
        off-diagonal entries), ``mass`` (one third of the intrinsic triangles' areas around
        each vertex, which sum to the surface's area up to the mollification),
        ``name="intrinsic-delaunay"``, ``params={}``.
    """
    import robust_laplacian  # imported here: only this operator and its fallback need it

    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    stiffness, mass = robust_laplacian.mesh_laplacian(vertices, faces,
                                                      mollify_factor=MOLLIFY_FACTOR)
    stiffness = sp.csr_matrix(stiffness, dtype=np.float64)
    stiffness = (0.5 * (stiffness + stiffness.T)).tocsr()  # exactly symmetric
    return LaplacianResult(stiffness=stiffness,
                           mass=np.asarray(mass.diagonal(), dtype=np.float64),
                           name="intrinsic-delaunay", params={})
