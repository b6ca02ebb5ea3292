"""The fast paths of the operators and the eigensolver equal the straightforward versions.

- Belkin assembly from sorted kd-tree pairs (:func:`_laplacian_from_pairs`) equals the
  generic COO assembly (:func:`_laplacian_from_weights`) in any pair order.
- Geodesic pairs from Dijkstra on local subgraphs equal Dijkstra on the whole edge graph.
- Shift-invert with the symmetric-mode SuperLU factorisation gives the eigenpairs of plain
  ``eigsh(..., sigma=...)``, and is deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import trimesh
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

import rmvm.spectrum as rs
from rmvm.geometry import edge_graph, vertex_areas
from rmvm.laplacian import compute_laplacian
from rmvm.laplacian.belkin import _pair_sq_dist, _resolve_scales, _sorted_pairs
from rmvm.laplacian.belkin_geodesic import _geodesic_pairs
from rmvm.laplacian.cotangent import _laplacian_from_pairs, _laplacian_from_weights


@pytest.fixture(scope="module")
def bumpy():
    """A 2562-vertex sphere with bumps and uneven vertex spacing (no symmetry)."""
    s = trimesh.creation.icosphere(subdivisions=4)
    v = np.asarray(s.vertices)
    rng = np.random.default_rng(3)
    r = 1.0 + 0.1 * np.sin(3 * v[:, 0]) * np.cos(2 * v[:, 1]) + 0.02 * rng.standard_normal(len(v))
    return v * r[:, None] * [1.0, 0.8, 0.6], np.asarray(s.faces, dtype=np.int64)


def _reference_belkin(v, f):
    """The straightforward Belkin stiffness (per-pair einsum, generic COO assembly)."""
    t, _, radius = _resolve_scales(v, f, None, 3.0)
    mass = vertex_areas(v, f)
    pairs = np.array(sorted(cKDTree(v).query_pairs(radius)), dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    d = v[i] - v[j]
    w = mass[i] * mass[j] * np.exp(-np.einsum("ij,ij->i", d, d) / (4 * t)) / (4 * math.pi * t * t)
    return _laplacian_from_weights(i, j, w, len(v))


def test_belkin_matches_the_straightforward_assembly(bumpy):
    v, f = bumpy
    ref = _reference_belkin(v, f)
    new = compute_laplacian("belkin", v, f).stiffness
    assert new.has_canonical_format and new.indices.dtype == ref.indices.dtype
    np.testing.assert_array_equal(new.indptr, ref.indptr)
    np.testing.assert_array_equal(new.indices, ref.indices)
    assert abs(new - ref).max() <= 1e-12 * abs(ref).max()


@pytest.mark.parametrize("shuffle", [False, True])
def test_pairs_assembly_equals_generic_assembly(shuffle):
    rng = np.random.default_rng(0)
    n = 300
    pairs = np.unique(np.sort(rng.integers(0, n, (4000, 2)), axis=1), axis=0)
    pairs = pairs[pairs[:, 0] < pairs[:, 1]]
    w = rng.random(len(pairs))
    if shuffle:
        p = rng.permutation(len(pairs))
        pairs, w = pairs[p], w[p]
    a = _laplacian_from_pairs(pairs[:, 0], pairs[:, 1], w, n)
    b = _laplacian_from_weights(pairs[:, 0], pairs[:, 1], w, n)
    assert a.has_canonical_format
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_allclose(a.data, b.data, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.asarray(a.sum(axis=1)).ravel(), 0.0, atol=1e-12)


def test_sorted_pairs_and_squared_distances():
    rng = np.random.default_rng(1)
    v = rng.standard_normal((50, 3))
    pairs = np.array([[5, 2], [0, 9], [3, 1], [0, 4]])
    r, c = _sorted_pairs(pairs, len(v))
    np.testing.assert_array_equal(r, [0, 0, 1, 2])
    np.testing.assert_array_equal(c, [4, 9, 3, 5])
    np.testing.assert_allclose(_pair_sq_dist(v, r, c), ((v[r] - v[c]) ** 2).sum(1), rtol=1e-15)


def _whole_graph_pairs(v, f, limit):
    dist = dijkstra(edge_graph(v, f), directed=False, limit=limit)
    r, c = np.nonzero(np.isfinite(dist))
    keep = c > r
    return r[keep].astype(np.int64), c[keep].astype(np.int64), dist[r[keep], c[keep]]


@pytest.mark.parametrize("chunk_bytes", [None, 8 * 200 * 5])
def test_local_dijkstra_equals_whole_graph_dijkstra(bumpy, chunk_bytes):
    v, f = bumpy
    limit = 0.25
    kw = {} if chunk_bytes is None else {"chunk_bytes": chunk_bytes}
    got = _geodesic_pairs(v, f, limit, **kw)
    ref = _whole_graph_pairs(v, f, limit)
    assert len(ref[0]) > 20 * len(v)
    for x, y in zip(got, ref, strict=True):
        np.testing.assert_array_equal(x, y)  # same pairs, order and distances, bit for bit


def test_local_dijkstra_on_touching_components():
    """Two spheres 0.01 apart: no pair across, although their kd-tree balls overlap."""
    s = trimesh.creation.icosphere(subdivisions=3)
    v1 = np.asarray(s.vertices)
    v = np.vstack([v1, v1 + [2.01, 0.0, 0.0]])
    f = np.vstack([s.faces, s.faces + len(v1)]).astype(np.int64)
    got = _geodesic_pairs(v, f, 0.5)
    ref = _whole_graph_pairs(v, f, 0.5)
    for x, y in zip(got, ref, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.any((got[0] < len(v1)) & (got[1] >= len(v1)))


@pytest.mark.parametrize("kind", ["cotangent", "belkin"])
def test_symmetric_shift_invert_equals_plain_eigsh(bumpy, kind):
    v, f = bumpy
    op = compute_laplacian(kind, v, f)
    S = sp.csc_matrix(op.stiffness)
    M = sp.diags(op.mass).tocsc()
    sigma = -1e-6 * float(abs(S.diagonal()).max() / op.mass.max())
    v0 = np.random.default_rng(0).standard_normal(S.shape[0])
    k = 12
    ev, vec = rs._shift_invert(S, M, k, sigma, v0)
    ev_ref, vec_ref = spla.eigsh(S, k=k, M=M, sigma=sigma, which="LM", v0=v0)
    o, o_ref = np.argsort(ev), np.argsort(ev_ref)
    ev, vec, ev_ref, vec_ref = ev[o], vec[:, o], ev_ref[o_ref], vec_ref[:, o_ref]
    np.testing.assert_allclose(ev[1:], ev_ref[1:], rtol=1e-10)
    assert abs(ev[0]) < 1e-10 * ev[1]
    a, b = rs.apply_sign_rule(vec[:, 1:], op.mass), rs.apply_sign_rule(vec_ref[:, 1:], op.mass)
    np.testing.assert_allclose(a, b, atol=1e-7 * abs(b).max())


def test_solve_is_deterministic(bumpy):
    v, f = bumpy
    op = compute_laplacian("cotangent", v, f)
    first = rs._solve(op.stiffness, op.mass, 11, "bumpy")
    second = rs._solve(op.stiffness, op.mass, 11, "bumpy")
    assert first[2]["solver"].startswith("shift-invert")
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
