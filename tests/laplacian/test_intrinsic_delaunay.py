"""The intrinsic Delaunay operator, and the cotangent operator's fallback to it on slivers."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.spatial import ConvexHull

from rmvm.laplacian import compute_laplacian
from rmvm.laplacian import cotangent as cotangent_module
from rmvm.mesh import mesh_from_arrays
from rmvm.spectrum import SpectrumError, SpectrumSettings, compute_spectrum


def _sphere() -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _with_sliver(height: float) -> tuple[np.ndarray, np.ndarray]:
    """The sphere with face 0 split at a new vertex ``height`` (a fraction of the distance
    to the third corner) off the midpoint of its first edge: one sliver triangle."""
    v, f = _sphere()
    a, b, c = f[0]
    mid = (v[a] + v[b]) / 2
    n = len(v)
    v2 = np.vstack([v, mid + height * (v[c] - mid)])
    f2 = np.vstack([f[1:], [[a, b, n], [b, c, n], [c, a, n]]])
    return v2, f2


def _eigenvalues(v: np.ndarray, f: np.ndarray, laplacian: str = "cotangent") -> np.ndarray:
    return compute_spectrum(mesh_from_arrays(v, f),
                            SpectrumSettings(n_eigs=15, laplacian=laplacian)).eigenvalues


def test_a_sliver_falls_back_and_keeps_the_spectrum():
    """A sliver of height 1e-11 changes the surface by nothing: its spectrum must be the
    sphere's. The cotangent operator falls back to the intrinsic Delaunay one for it."""
    sphere = _eigenvalues(*_sphere())
    v, f = _with_sliver(1e-11)
    op = compute_laplacian("cotangent", v, f)
    assert op.params["fallback"] == "intrinsic-delaunay"
    assert op.params["max_cot"] > cotangent_module.COT_LIMIT
    np.testing.assert_allclose(_eigenvalues(v, f), sphere, rtol=1e-4)


def test_without_the_fallback_the_sliver_mesh_fails(monkeypatch):
    """Guard: the plain cotangent operator of that mesh has no usable spectrum, so the test
    above tests the fallback."""
    monkeypatch.setattr(cotangent_module, "COT_LIMIT", np.inf)
    v, f = _with_sliver(1e-11)
    assert compute_laplacian("cotangent", v, f).params == {}
    with pytest.raises(SpectrumError, match="no eigensolver succeeded"):
        _eigenvalues(v, f)


def test_a_mild_sliver_does_not_fall_back():
    """Below the limit the cotangent operator is the plain one (here |cot| is about 5e3)."""
    v, f = _with_sliver(1e-4)
    assert compute_laplacian("cotangent", v, f).params == {}


def test_equals_cotangent_on_a_delaunay_mesh():
    """The convex hull of points on a sphere is Delaunay: no edge flips, the same matrices
    up to the mollification of the edge lengths (1e-5 of the mean edge length)."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=(200, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    f = ConvexHull(x).simplices.astype(np.int64)
    cot = compute_laplacian("cotangent", x, f)
    idt = compute_laplacian("intrinsic-delaunay", x, f)
    scale = abs(cot.stiffness).max()
    assert abs(cot.stiffness - idt.stiffness).max() < 1e-3 * scale
    np.testing.assert_allclose(idt.mass, cot.mass, rtol=1e-3)


def test_non_negative_weights_where_cotangent_has_negative_ones():
    """On a non-Delaunay mesh the cotangent operator has positive off-diagonal entries
    (negative edge weights); the intrinsic Delaunay operator has none (maximum principle)."""
    rng = np.random.default_rng(12345)
    x = rng.normal(size=(300, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    f = ConvexHull(x).simplices.astype(np.int64)
    v = x * rng.uniform(0.7, 1.3, size=(300, 1))
    off = [(op.stiffness - sp.diags(op.stiffness.diagonal())).tocsr()
           for op in (compute_laplacian(n, v, f) for n in ("cotangent", "intrinsic-delaunay"))]
    assert off[0].max() > 0.0
    assert off[1].max() <= 1e-12 * abs(off[1]).max()
