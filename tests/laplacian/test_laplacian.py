"""Tests of the discrete Laplace-Beltrami operators in ``rmvm.laplacian``."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.sparse.linalg import eigsh
from scipy.spatial import ConvexHull

from rmvm.geometry import face_areas, mean_edge_length
from rmvm.laplacian import (
    OPERATORS,
    LaplacianResult,
    compute_laplacian,
    operator_parameters,
)
from rmvm.laplacian.belkin_geodesic import _geodesic_pairs

NAMES = ["belkin", "belkin-geodesic", "cotangent", "intrinsic-delaunay"]
KERNEL_NAMES = ["belkin", "belkin-geodesic"]
#: l (l + 1) for l = 1, 2, 3 with multiplicities 3, 5, 7: the first 15 non-trivial
#: eigenvalues of the unit sphere.
SPHERE = np.repeat([2.0, 6.0, 12.0], [3, 5, 7])


def _mesh(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _random_sphere_mesh(n: int, seed: int, bumps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Irregular mesh: convex hull of random points on a sphere (obtuse triangles, but
    Delaunay, so every cot(alpha) + cot(beta) >= 0), radii then scaled by
    ``uniform(1 - bumps, 1 + bumps)``, which makes it non-Delaunay."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    f = ConvexHull(x).simplices.astype(np.int64)
    return x * rng.uniform(1 - bumps, 1 + bumps, size=(n, 1)), f


def _spectrum(res: LaplacianResult, k: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """Lowest ``k`` eigenpairs, ``k`` ending on a complete sphere cluster (9: l <= 2, 25:
    l <= 4). With ``k = 16`` (l <= 3) ARPACK missed an l = 3 eigenvalue in 2 of 120 random
    starts on icosphere(3) (0 of 120 with ``k = 25``); ``v0`` is fixed for reproducibility."""
    v0 = np.random.default_rng(0).standard_normal(res.stiffness.shape[0])
    vals, vecs = eigsh(res.stiffness, k=k, M=sp.diags(res.mass), sigma=-0.01, which="LM", v0=v0)
    order = np.argsort(vals)
    return vals[order], vecs[:, order]


@pytest.fixture(scope="module")
def spectra() -> dict:
    """Spectra of every operator on icosphere(3) and icosphere(4), computed once."""
    out = {}
    for sub in (3, 4):
        v, f = _mesh(sub)
        for name in NAMES:
            out[name, sub] = _spectrum(compute_laplacian(name, v, f))
    return out


@pytest.fixture(scope="module")
def irregular() -> dict:
    v, f = _random_sphere_mesh(300, seed=12345, bumps=0.3)
    return {"mesh": (v, f), "ops": {name: compute_laplacian(name, v, f) for name in NAMES}}


# --- structure -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_result_type_and_shapes(name, irregular):
    v, f = irregular["mesh"]
    res = irregular["ops"][name]
    assert isinstance(res, LaplacianResult)
    assert res.name == name
    assert sp.issparse(res.stiffness) and res.stiffness.format == "csr"
    assert res.stiffness.shape == (len(v), len(v))
    assert res.stiffness.dtype == np.float64
    assert res.mass.shape == (len(v),) and res.mass.dtype == np.float64


@pytest.mark.parametrize("name", NAMES)
def test_symmetric(name, irregular):
    S = irregular["ops"][name].stiffness
    assert abs(S - S.T).max() == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_zero_row_sums(name, irregular):
    S = irregular["ops"][name].stiffness
    scale = abs(S).max()
    np.testing.assert_allclose(S @ np.ones(S.shape[0]), 0.0, atol=1e-12 * scale)


@pytest.mark.parametrize("name", NAMES)
def test_positive_semidefinite(name, irregular):
    S = irregular["ops"][name].stiffness.toarray()
    eig = np.linalg.eigvalsh(S)
    assert eig[0] >= -1e-10 * abs(S).max()


def test_irregular_mesh_has_obtuse_triangles(irregular):
    """Guard: the PSD test is only meaningful for cotangent with negative cotangent sums."""
    v, f = irregular["mesh"]
    e = [v[f[:, (k + 2) % 3]] - v[f[:, (k + 1) % 3]] for k in range(3)]
    sq = np.stack([np.einsum("ij,ij->i", x, x) for x in e], axis=1)
    obtuse = 2 * sq.max(axis=1) > sq.sum(axis=1)
    assert obtuse.sum() > 10
    S = irregular["ops"]["cotangent"].stiffness
    off = S - sp.diags(S.diagonal())
    assert off.max() > 0.0  # negative cotangent sums do occur, yet S is PSD


@pytest.mark.parametrize("name", KERNEL_NAMES)
def test_kernel_off_diagonals_non_positive(name, irregular):
    S = irregular["ops"][name].stiffness
    off = (S - sp.diags(S.diagonal())).tocsr()
    off.eliminate_zeros()
    assert off.nnz > 0
    assert off.data.max() < 0.0


@pytest.mark.parametrize("name", NAMES)
def test_mass_positive_and_total_area(name, irregular):
    v, f = irregular["mesh"]
    a = irregular["ops"][name].mass
    assert np.all(a > 0)
    np.testing.assert_allclose(a.sum(), face_areas(v, f).sum(), rtol=1e-12)


@pytest.mark.parametrize("name", KERNEL_NAMES)
def test_params_resolved(name, irregular):
    v, f = irregular["mesh"]
    p = dict(irregular["ops"][name].params)
    e = mean_edge_length(v, f)
    extra = {"graph_limit", "distance", "calibration"} if name == "belkin-geodesic" else set()
    assert set(p) == {"t", "rho", "h"} | extra
    if extra:
        assert p.pop("distance") == "graph"
        assert p.pop("calibration") > 1.0  # edge paths are longer than chords
    assert all(type(x) is float for x in p.values())
    np.testing.assert_allclose(p["t"], e * e)
    np.testing.assert_allclose(p["h"], 2 * e)
    assert p["rho"] == 3.0
    p2 = compute_laplacian(name, v, f, t=0.01, rho=2).params
    if extra:
        np.testing.assert_allclose(p2.pop("graph_limit"), 2 * 0.2, rtol=1e-15)
        assert p2.pop("distance") == "graph"
        p2.pop("calibration")
    assert p2 == {"t": 0.01, "rho": 2.0, "h": 0.2}


def test_cotangent_params_empty(irregular):
    assert irregular["ops"]["cotangent"].params == {}


# --- agreement with independent formulas ---------------------------------------------------


def test_belkin_matches_dense_formula():
    """S = (diag(a * (K a)) - A K A) / (4 pi t^2), K untruncated (rho large), i = j included."""
    v, f = _random_sphere_mesh(60, seed=7)
    t = 0.05
    res = compute_laplacian("belkin", v, f, t=t, rho=100.0)
    a = res.mass
    d2 = ((v[:, None, :] - v[None, :, :]) ** 2).sum(-1)
    K = np.exp(-d2 / (4 * t))
    A = np.diag(a)
    S = (np.diag(a * (K @ a)) - A @ K @ A) / (4 * np.pi * t * t)
    np.testing.assert_allclose(res.stiffness.toarray(), S, rtol=1e-12, atol=1e-14 * abs(S).max())


def test_belkin_truncation_radius():
    v, f = _random_sphere_mesh(200, seed=3)
    res = compute_laplacian("belkin", v, f, t=0.002, rho=3.0)
    S = res.stiffness.tocoo()
    off = S.row != S.col
    d = np.linalg.norm(v[S.row[off]] - v[S.col[off]], axis=1)
    assert d.max() <= 3.0 * 2 * np.sqrt(0.002)
    full = ((v[:, None] - v[None]) ** 2).sum(-1) <= (3.0 * 2 * np.sqrt(0.002)) ** 2
    assert off.sum() == full.sum() - len(v)


def test_cotangent_matches_p1_fem():
    """Cotangent weights equal the P1 FEM stiffness sum_f A_f grad(phi_i) . grad(phi_j)."""
    v, f = _random_sphere_mesh(80, seed=11)
    n = len(v)
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    nrm = np.cross(p1 - p0, p2 - p0)
    area2 = np.linalg.norm(nrm, axis=1)
    unit = nrm / area2[:, None]
    # grad phi_k = (unit normal x opposite edge) / (2 A)
    grads = [np.cross(unit, p2 - p1), np.cross(unit, p0 - p2), np.cross(unit, p1 - p0)]
    grads = [g / area2[:, None] for g in grads]
    S = np.zeros((n, n))
    for i in range(3):
        for j in range(3):
            w = 0.5 * area2 * np.einsum("ij,ij->i", grads[i], grads[j])
            np.add.at(S, (f[:, i], f[:, j]), w)
    res = compute_laplacian("cotangent", v, f)
    np.testing.assert_allclose(res.stiffness.toarray(), S, atol=1e-12 * abs(S).max())


def test_geodesic_chunks_match_single_block():
    v, f = _mesh(2)
    limit = 0.5
    one = _geodesic_pairs(v, f, limit)
    small = _geodesic_pairs(v, f, limit, chunk_bytes=8 * len(v) * 7)  # 7 sources per chunk
    for x, y in zip(one, small, strict=True):
        np.testing.assert_array_equal(x, y)
    r, c, d = one
    assert np.all(r < c) and np.all(d <= limit) and np.all(d > 0)
    # every kept distance is at least the Euclidean one (edge paths are longer than chords)
    chord = np.linalg.norm(v[r] - v[c], axis=1)
    assert np.all(d >= chord - 1e-12)
    # the per-chunk Euclidean filter keeps exactly the pairs with chord <= euclidean_limit
    for chunk_bytes in (None, 8 * len(v) * 7):
        kw = {} if chunk_bytes is None else {"chunk_bytes": chunk_bytes}
        r2, c2, d2 = _geodesic_pairs(v, f, limit, euclidean_limit=0.3, **kw)
        inside = chord <= 0.3
        assert 0 < inside.sum() < len(r)
        for x, y in zip((r2, c2, d2), (r[inside], c[inside], d[inside]), strict=True):
            np.testing.assert_array_equal(x, y)


def test_geodesic_kernel_uses_chord_lengths():
    """distance="chord": pairs are chosen by edge-graph distance <= rho h 2/sqrt(3), weights
    use the Euclidean distance cut at rho h: on a sphere (no contacts) the operator is the
    Euclidean one up to a few pairs at the very edge of the kernel."""
    v, f = _mesh(3)
    b = compute_laplacian("belkin", v, f)
    g = compute_laplacian("belkin-geodesic", v, f, distance="chord")
    radius = 3.0 * b.params["h"]
    assert g.params["graph_limit"] == pytest.approx(radius * 2 / np.sqrt(3))
    G = g.stiffness.tocoo()
    off = G.row != G.col
    chord = np.linalg.norm(v[G.row[off]] - v[G.col[off]], axis=1)
    assert chord.max() <= radius
    # same weight as belkin on every pair geodesic keeps
    np.testing.assert_allclose(
        G.data[off], np.asarray(b.stiffness[G.row[off], G.col[off]]).ravel(), rtol=1e-12
    )
    # belkin pairs geodesic drops are at the cut-off only, with negligible weight
    D = (b.stiffness - g.stiffness).tocoo()
    D.eliminate_zeros()
    dropped = D.row != D.col
    assert dropped.sum() < 0.02 * off.sum()
    d = np.linalg.norm(v[D.row[dropped]] - v[D.col[dropped]], axis=1)
    assert d.min() > 0.95 * radius
    assert abs(D.data[dropped]).max() < 1e-3 * abs(G.data[off]).max()


def test_geodesic_does_not_couple_touching_parts():
    """Two disjoint spheres 0.05 apart: Euclidean kernel couples them, the geodesic one not."""
    v1, f1 = _mesh(2)
    v = np.concatenate([v1, v1 + [2.05, 0.0, 0.0]])
    f = np.concatenate([f1, f1 + len(v1)])
    rho = 3.0
    t = mean_edge_length(v, f) ** 2
    assert 0.05 < rho * 2 * np.sqrt(t)  # the gap is inside the kernel radius
    n1 = len(v1)
    for name, kw, coupled in (("belkin", {}, True), ("belkin-geodesic", {}, False),
                              ("belkin-geodesic", {"distance": "chord"}, False)):
        S = compute_laplacian(name, v, f, **kw).stiffness
        cross = abs(S[:n1, n1:]).sum()
        assert bool(cross > 0) is coupled


# --- spectrum ------------------------------------------------------------------------------


def _rel_err(vals: np.ndarray) -> np.ndarray:
    return (vals[1:16] - SPHERE) / SPHERE


def test_cotangent_unit_sphere_eigenvalues(spectra):
    vals, _ = spectra["cotangent", 4]
    np.testing.assert_allclose(vals[1:16], SPHERE, rtol=0.02)


@pytest.mark.parametrize("kw", [{}, {"distance": "chord"}])
def test_kernel_bias_at_default_t(kw, spectra):
    """At the default t = (mean edge)^2 the Euclidean-distance kernels (belkin, and
    belkin-geodesic with chord distances) miss 2% on icosphere(4) (-3.1% at l = 3), and that
    miss is the continuum kernel bias: on the unit sphere the heat-kernel operator at time t
    has eigenvalues ~ lambda - t lambda (lambda - 2) / 2 (Funk-Hecke, first order in t),
    which the mesh operators follow to 0.6%, i.e. the error is not discretization.
    """
    v, f = _mesh(4)
    t = mean_edge_length(v, f) ** 2
    predicted = SPHERE - t * SPHERE * (SPHERE - 2) / 2
    vals = spectra["belkin", 4][0] if not kw else \
        _spectrum(compute_laplacian("belkin-geodesic", v, f, **kw))[0]
    np.testing.assert_allclose(vals[1:16], predicted, rtol=0.006)
    err = _rel_err(vals)
    assert -0.035 < err.min() < -0.025  # outside the 2% bound of the finer-t test below


def test_calibrated_graph_kernel_at_default_t(spectra):
    """The default belkin-geodesic (edge-graph distances, moment-calibrated) at the default
    t: 10.5% (ico3) -> 3.8% (ico4) max error, the same order as the Euclidean kernel's
    continuum bias, and converging (1.8% at ico5, measured)."""
    e3 = np.abs(_rel_err(spectra["belkin-geodesic", 3][0])).max()
    e4 = np.abs(_rel_err(spectra["belkin-geodesic", 4][0])).max()
    assert e4 < 0.045 and e4 < e3 / 2.5


@pytest.fixture(scope="module")
def fine_t_spectra() -> dict:
    """Kernel operators on icosphere(4) at t = (0.5 mean edge)^2 (h = mean edge)."""
    v, f = _mesh(4)
    t = (0.5 * mean_edge_length(v, f)) ** 2
    return {name: _spectrum(compute_laplacian(name, v, f, t=t)) for name in KERNEL_NAMES}


@pytest.mark.parametrize("name", KERNEL_NAMES)
def test_kernel_unit_sphere_eigenvalues_fine_t(name, fine_t_spectra):
    """Quartering t cuts the O(t) kernel bias about fourfold: within 2% (measured 1.0%)."""
    vals, _ = fine_t_spectra[name]
    np.testing.assert_allclose(vals[1:16], SPHERE, rtol=0.02)


def test_geodesic_spectrum_matches_belkin(spectra):
    """No contacts on a sphere: belkin-geodesic with chord distances has the Euclidean
    operator's spectrum."""
    v, f = _mesh(4)
    chord = _spectrum(compute_laplacian("belkin-geodesic", v, f, distance="chord"))[0]
    np.testing.assert_allclose(chord[1:16], spectra["belkin", 4][0][1:16], rtol=1e-3)


def test_graph_distance_calibration_removes_the_zigzag_bias():
    """Edge-graph distances inside the kernel shrink its second moment by c^-4 (c ~ 1.09,
    the zig-zag factor): uncalibrated, sphere eigenvalues sit ~28% low at ico3 and ico4
    alike (a triangulation-dependent factor refinement does not remove). The calibration
    factor measured on the mesh is what brings them back."""
    for sub in (3, 4):
        v, f = _mesh(sub)
        t = (0.5 * mean_edge_length(v, f)) ** 2  # small t: kernel bias below 1.5%
        res = compute_laplacian("belkin-geodesic", v, f, t=t)
        kappa = res.params["calibration"]
        assert 1.15 < kappa < 1.3
        S = res.stiffness
        assert abs(S - S.T).max() < 1e-12 * abs(S).max()
        np.testing.assert_allclose(np.asarray(S.sum(axis=1)).ravel(), 0.0, atol=1e-9)
        ratio = _spectrum(res)[0][1:16] / SPHERE
        assert 0.7 < np.median(ratio) / kappa < 0.9  # the uncalibrated bias
        np.testing.assert_allclose(ratio, 1.0, atol=0.035 if sub == 3 else 0.015)
    with pytest.raises(ValueError, match="distance must be"):
        compute_laplacian("belkin-geodesic", *_mesh(1), distance="geodesic")


@pytest.mark.parametrize("name", NAMES)
def test_refinement_reduces_error(name, spectra):
    """icosphere(3) -> icosphere(4): the error converges, not just decreases (measured
    factors: ~3.7 for belkin at the default t, ~4 for cotangent, ~2.8 for the calibrated
    edge-graph kernel, whose zig-zag spread converges more slowly)."""
    e3 = np.abs(_rel_err(spectra[name, 3][0])).max()
    e4 = np.abs(_rel_err(spectra[name, 4][0])).max()
    assert e4 < e3 / (2.5 if name == "belkin-geodesic" else 3)


@pytest.mark.parametrize("name", NAMES)
def test_first_eigenpair_constant(name, spectra):
    vals, vecs = spectra[name, 4]
    assert abs(vals[0]) < 1e-8
    assert vals[1] > 1.0
    phi = vecs[:, 0] * np.sign(vecs[:, 0].sum())
    np.testing.assert_allclose(phi, phi.mean(), rtol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_scaling(name):
    v, f = _mesh(2)
    c = 3.7
    base, _ = _spectrum(compute_laplacian(name, v, f), k=9)
    scaled, _ = _spectrum(compute_laplacian(name, c * v, f), k=9)
    np.testing.assert_allclose(scaled[1:], base[1:] / c**2, rtol=1e-8)


# --- registry and errors -------------------------------------------------------------------


def test_registry():
    assert set(OPERATORS) == set(NAMES)
    assert operator_parameters("belkin") == ("t", "rho")
    assert operator_parameters("belkin-geodesic") == ("t", "rho", "distance")
    assert operator_parameters("cotangent") == ()


def test_unknown_operator():
    v, f = _mesh(0)
    with pytest.raises(ValueError, match="unknown Laplacian operator 'fem'.*'belkin'.*'cotangent'"):
        compute_laplacian("fem", v, f)


@pytest.mark.parametrize(
    ("name", "params", "match"),
    [
        ("cotangent", {"t": 0.1}, "'cotangent' does not take parameter.*'t'.*no parameters"),
        ("belkin", {"sigma": 1.0}, "'belkin' does not take parameter.*'sigma'.*'t', 'rho'"),
        ("belkin-geodesic", {"h": 1.0}, "'belkin-geodesic' does not take.*'h'"),
    ],
)
def test_bad_parameter(name, params, match):
    v, f = _mesh(0)
    with pytest.raises(ValueError, match=match):
        compute_laplacian(name, v, f, **params)


@pytest.mark.parametrize("name", KERNEL_NAMES)
@pytest.mark.parametrize("params", [{"t": 0.0}, {"t": -1.0}, {"t": float("nan")}, {"rho": 0.0}])
def test_bad_parameter_values(name, params):
    v, f = _mesh(0)
    with pytest.raises(ValueError, match="must be a finite positive number"):
        compute_laplacian(name, v, f, **params)


def test_cotangent_degenerate_face_ignored(caplog):
    v, f = _mesh(1)
    bad = np.concatenate([f, [[0, 0, 1], [2, 3, 2]]])
    with caplog.at_level("WARNING", logger="rmvm.laplacian.cotangent"):
        res = compute_laplacian("cotangent", v, bad)
    assert "2 degenerate" in caplog.text
    ref = compute_laplacian("cotangent", v, f)
    assert np.all(np.isfinite(res.stiffness.data))
    np.testing.assert_allclose(res.stiffness.toarray(), ref.stiffness.toarray(), atol=1e-14)
