"""Small builders shared by the tests (no test functions here)."""

from __future__ import annotations

import numpy as np
import trimesh

from rmvm.mesh import Mesh, mesh_from_arrays


def bumpy_ellipsoid(subdivisions: int = 3, seed: int = 0) -> Mesh:
    """An icosphere stretched into an ellipsoid with smooth random bumps.

    No symmetry, so its Laplacian eigenvalues are simple (well separated) and its
    eigenvectors are unique up to sign: the right input for sign and matching tests.
    """
    rng = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(sphere.vertices, dtype=np.float64)
    centres = rng.normal(size=(4, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    bump = sum(0.25 * np.exp(-np.sum((v - c) ** 2, axis=1) / 0.3) for c in centres)
    v = v * (1.0 + bump)[:, None] * np.array([1.6, 1.0, 0.7])
    return mesh_from_arrays(v, np.asarray(sphere.faces, dtype=np.int64), source="bumpy")


def permuted(mesh: Mesh, seed: int = 1) -> tuple[Mesh, np.ndarray]:
    """The same mesh with vertices in a random order.

    Returns the mesh and ``perm`` with ``new.vertices[i] == mesh.vertices[perm[i]]``.
    """
    rng = np.random.default_rng(seed)
    perm = rng.permutation(mesh.n_vertices)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(perm.size)
    return mesh_from_arrays(mesh.vertices[perm], inverse[mesh.faces], source="permuted"), perm


def concat_arrays(*meshes: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Vertex and face arrays of several meshes side by side (faces re-indexed)."""
    vs, fs, offset = [], [], 0
    for v, f in meshes:
        vs.append(v)
        fs.append(f + offset)
        offset += len(v)
    return np.vstack(vs), np.vstack(fs)
