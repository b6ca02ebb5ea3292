"""Small builders shared by the tests (no test functions here)."""

from __future__ import annotations

import contextlib
import io
import json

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


def perturbed_sphere(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A perturbed icosphere with randomly permuted vertex numbering.

    Coordinates are float32-representable so that every format (PLY and STL store float32)
    round-trips them exactly.
    """
    rng = np.random.default_rng(seed)
    base = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(base.vertices) * (1.0 + 0.05 * rng.standard_normal((len(base.vertices), 1)))
    v = v.astype(np.float32).astype(np.float64)
    perm = rng.permutation(len(v))  # new index of old vertex i is inv[i]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    return v[perm], inv[np.asarray(base.faces)].astype(np.int64)


def grid_arrays(nx: int = 4, ny: int = 4, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat (nx x ny)-vertex grid of 2 (nx-1)(ny-1) triangles, shifted along x."""
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="ij")
    v = np.column_stack([xs.ravel() + offset, ys.ravel(), np.zeros(nx * ny)])
    f = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            f += [[a, b, c], [a, c, d]]
    return v, np.array(f, dtype=np.int64)


def two_component_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    small_v, small_f = grid_arrays(3, 3)
    big_v, big_f = grid_arrays(5, 4, offset=10.0)
    v = np.vstack([small_v, big_v])
    f = np.vstack([small_f, big_f + len(small_v)])
    return v, f, big_v, big_f


def evaluate_json(argv: list[str]) -> dict:
    """``rmvm ARGV --json --no-progress`` in this process: its JSON output (exit code 0)."""
    from rmvm.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main([*argv, "--json", "--no-progress"])
    assert code == 0
    return json.loads(buf.getvalue())
