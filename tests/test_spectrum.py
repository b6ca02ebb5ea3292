import numpy as np
import pytest
import trimesh
from helpers import bumpy_ellipsoid, permuted

from rmvm._errors import SpectrumError
from rmvm.classifier import RMVMClassifier
from rmvm.mesh import mesh_from_arrays
from rmvm.presets import preset_params
from rmvm.spectrum import (
    SpectrumSettings,
    apply_sign_rule,
    compute_spectrum,
    farthest_point_order,
    normalized_vertices,
)


@pytest.fixture(scope="module")
def bumpy():
    return bumpy_ellipsoid(3)


def test_unit_sphere_spectrum_after_area_normalisation():
    s = trimesh.creation.icosphere(subdivisions=4)
    mesh = mesh_from_arrays(s.vertices * 3.0, s.faces)  # scale must not matter
    spec = compute_spectrum(mesh, n_eigs=15)
    # unit area: a sphere of radius 1/sqrt(4 pi), eigenvalues l(l+1) * 4 pi
    expected = np.repeat([2.0, 6.0, 12.0], [3, 5, 7]) * 4 * np.pi * (
        s.area / (4 * np.pi))  # the icosphere's area is slightly below 4 pi
    np.testing.assert_allclose(spec.eigenvalues, expected, rtol=0.01)
    assert spec.info["lambda0"] == pytest.approx(0.0, abs=1e-8)


def test_mass_orthonormal_and_stiefel(bumpy):
    spec = compute_spectrum(bumpy, n_eigs=10)
    gram = spec.eigenvectors.T @ (spec.mass[:, None] * spec.eigenvectors)
    np.testing.assert_allclose(gram, np.eye(10), atol=1e-10)
    phi = spec.stiefel()
    np.testing.assert_allclose(phi.T @ phi, np.eye(10), atol=1e-10)
    assert spec.mass.sum() == pytest.approx(1.0)
    assert np.all(np.diff(spec.eigenvalues) >= 0)
    # eigenvectors are orthogonal to the dropped constant one
    np.testing.assert_allclose(spec.mass @ spec.eigenvectors, 0.0, atol=1e-10)


def test_normalisation_centres_and_scales(bumpy):
    v = normalized_vertices(mesh_from_arrays(bumpy.vertices * 7 + 3, bumpy.faces))
    m = mesh_from_arrays(v, bumpy.faces)
    assert m.area == pytest.approx(1.0)
    np.testing.assert_allclose((m.vertex_areas()[:, None] * v).sum(0), 0.0, atol=1e-12)


def test_sign_rule_is_deterministic_and_order_free(bumpy):
    a = compute_spectrum(bumpy, n_eigs=12)
    other, perm = permuted(bumpy)
    b = compute_spectrum(other, n_eigs=12)
    np.testing.assert_allclose(b.eigenvalues, a.eigenvalues, rtol=1e-9)
    # same signs: the permuted copy's eigenvectors are the original's, reordered
    np.testing.assert_allclose(b.eigenvectors, a.eigenvectors[perm], atol=1e-6)
    third = a.mass @ a.eigenvectors**3
    assert np.all(third > 0)


def test_sign_rule_flips_only_signs():
    rng = np.random.default_rng(0)
    phi = rng.normal(size=(50, 4))
    mass = rng.uniform(0.5, 1.5, size=50)
    out = apply_sign_rule(phi, mass)
    ratio = out / phi
    assert np.all(np.isclose(np.abs(ratio), 1.0))
    np.testing.assert_array_equal(apply_sign_rule(-phi, mass), out)


def test_farthest_point_order_spreads_and_ignores_numbering():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(400, 3))
    order = farthest_point_order(pts, 50)
    assert len(set(order.tolist())) == 50
    perm = rng.permutation(400)
    order_perm = farthest_point_order(pts[perm], 50)
    np.testing.assert_array_equal(perm[order_perm], order)
    # greedy covering radius decreases monotonically
    d = [np.min(np.linalg.norm(pts[order[:k]] - pts[order[k]], axis=1)) for k in range(1, 50)]
    assert all(x >= y - 1e-12 for x, y in zip(d, d[1:], strict=False))


def test_farthest_point_order_is_the_greedy_order_in_any_dimension():
    rng = np.random.default_rng(2)
    for dim in (2, 3, 5):
        pts = rng.normal(size=(300, dim))
        order = farthest_point_order(pts, 300)
        assert sorted(order.tolist()) == list(range(300))
        assert order[0] == np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1))
        # each point is the one farthest from those before it
        for k in range(1, 300, 37):
            gap = np.linalg.norm(pts[:, None] - pts[order[:k]][None], axis=2).min(axis=1)
            assert order[k] == np.argmax(gap)


def test_too_few_vertices_is_a_clear_error():
    tet = mesh_from_arrays(np.eye(4, 3), [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
                           source="tet.off")
    with pytest.raises(SpectrumError, match=r"tet.off: has 4 vertices.*needs at least 22"):
        compute_spectrum(tet, n_eigs=20)


def test_dense_fallback_agrees_with_lanczos(bumpy, monkeypatch):
    ref = compute_spectrum(bumpy, n_eigs=8)
    import scipy.sparse.linalg as spla

    def broken(*args, **kwargs):
        raise RuntimeError("factorization is exactly singular")

    monkeypatch.setattr(spla, "eigsh", broken)
    spec = compute_spectrum(bumpy, n_eigs=8)
    assert spec.info["solver"] == "dense"
    np.testing.assert_allclose(spec.eigenvalues, ref.eigenvalues, rtol=1e-8)
    np.testing.assert_allclose(spec.eigenvectors, ref.eigenvectors, atol=1e-6)


def test_every_operator_gives_a_valid_spectrum(bumpy):
    for name in ("cotangent", "belkin", "belkin-geodesic"):
        spec = compute_spectrum(bumpy, laplacian=name, n_eigs=6)
        assert spec.settings["laplacian"] == name
        assert np.all(spec.eigenvalues > 0)


def test_truncated(bumpy):
    spec = compute_spectrum(bumpy, n_eigs=8)
    t = spec.truncated(5)
    assert t.n_eigs == 5 and t.settings["n_eigs"] == 5
    np.testing.assert_array_equal(t.eigenvectors, spec.eigenvectors[:, :5])
    with pytest.raises(ValueError):
        spec.truncated(9)


def test_settings_defaults_and_recorded_dict():
    s = SpectrumSettings()
    assert (s.laplacian, s.n_eigs, s.laplacian_params, s.normalize, s.sample_size) == (
        "cotangent", 20, (), True, 1000)
    assert s.fill_holes is True
    assert s.as_dict() == {"laplacian": "cotangent", "laplacian_params": {}, "n_eigs": 20,
                           "normalize": True, "fill_holes": True}
    # without hole filling: exactly the dictionary recorded before it (spectra, models,
    # cache keys), and a dictionary without the key reads back as not filled
    k = SpectrumSettings(fill_holes=False)
    assert list(k.as_dict()) == ["laplacian", "laplacian_params", "n_eigs", "normalize"]
    assert SpectrumSettings.from_dict(k.as_dict()) == k
    assert SpectrumSettings.from_dict(s.as_dict()) == s
    b = SpectrumSettings("belkin", 8, {"t": 1e-3, "rho": 3.0}, normalize=False,
                         fill_holes=False)
    assert b.laplacian_params == (("rho", 3.0), ("t", 1e-3))
    assert b.as_dict() == {"laplacian": "belkin", "laplacian_params": {"rho": 3.0, "t": 1e-3},
                           "n_eigs": 8, "normalize": False}
    assert list(b.as_dict()["laplacian_params"]) == ["rho", "t"]


def test_settings_are_immutable_hashable_and_round_trip():
    a = SpectrumSettings("belkin", 8, {"t": 1e-3, "rho": 3.0})
    b = SpectrumSettings("belkin", 8, [("rho", 3.0), ("t", 1e-3)])
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != a.replace(sample_size=500) and a.replace(n_eigs=9).n_eigs == 9
    with pytest.raises(AttributeError):
        a.n_eigs = 3
    assert SpectrumSettings.from_dict(a.as_dict()) == a
    assert SpectrumSettings.from_dict(a.as_dict(), sample_size=7).sample_size == 7
    assert SpectrumSettings(n_eigs=np.int64(5)).n_eigs == 5
    assert type(SpectrumSettings(n_eigs=np.int64(5)).n_eigs) is int


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"n_eigs": 0}, "n_eigs must be at least 1, got 0"),
    ({"n_eigs": 2.5}, "n_eigs must be an integer"),
    ({"sample_size": 0}, "sample_size must be at least 1, got 0"),
    ({"laplacian": "fem"}, "unknown Laplacian operator 'fem'; valid names: 'belkin'"),
    ({"laplacian_params": 3}, "laplacian_params must be a mapping"),
])
def test_settings_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SpectrumSettings(**kwargs)
    with pytest.raises(ValueError, match=message):
        SpectrumSettings().replace(**kwargs)


def test_compute_spectrum_takes_settings_or_overrides(bumpy):
    settings = SpectrumSettings(n_eigs=6, sample_size=50)
    a = compute_spectrum(bumpy, settings)
    b = compute_spectrum(bumpy, n_eigs=6, sample_size=50)
    c = compute_spectrum(bumpy, SpectrumSettings(n_eigs=9), n_eigs=6, sample_size=50)
    for other in (b, c):
        np.testing.assert_array_equal(other.eigenvalues, a.eigenvalues)
        np.testing.assert_array_equal(other.eigenvectors, a.eigenvectors)
        np.testing.assert_array_equal(other.order, a.order)
    assert a.settings == settings.as_dict() and a.order.shape == (50,)
    with pytest.raises(TypeError, match="unexpected keyword"):
        compute_spectrum(bumpy, n_eig=6)
    with pytest.raises(TypeError, match="SpectrumSettings"):
        compute_spectrum(bumpy, settings.as_dict())


# -- working resolution (max_vertices) ------------------------------------------------------
def test_decimated_fine_sphere_keeps_the_sphere_eigenvalues():
    """A finely subdivided sphere (10242 vertices) brought to at most 2000 vertices keeps
    the first 15 eigenvalues of the unit-area sphere, l(l+1) * 4 pi (l = 1, 2, 3), within
    1.5 % (the full-resolution mesh: 0.05 %; an icosphere of 2562 vertices: 1 %)."""
    s = trimesh.creation.icosphere(subdivisions=5)
    mesh = mesh_from_arrays(s.vertices * 2.0, s.faces)
    spec = compute_spectrum(mesh, n_eigs=15, max_vertices=2000)
    assert spec.n_vertices <= 2000 and spec.n_vertices > 1900
    assert spec.eigenvectors.shape == (spec.n_vertices, 15)
    expected = np.repeat([2.0, 6.0, 12.0], [3, 5, 7]) * 4 * np.pi
    np.testing.assert_allclose(spec.eigenvalues, expected, rtol=0.015)
    assert spec.settings["max_vertices"] == 2000


def test_max_vertices_leaves_small_meshes_and_records_only_when_set(bumpy):
    full = compute_spectrum(bumpy, n_eigs=5)
    same = compute_spectrum(bumpy, n_eigs=5, max_vertices=bumpy.n_vertices)
    np.testing.assert_array_equal(same.eigenvalues, full.eigenvalues)
    assert "max_vertices" not in full.settings
    assert same.settings == {**full.settings, "max_vertices": bumpy.n_vertices}
    assert SpectrumSettings.from_dict(same.settings).max_vertices == bumpy.n_vertices
    assert SpectrumSettings.from_dict(full.settings).max_vertices is None


@pytest.mark.parametrize("bad", [0, 99, 1.5, "big"])
def test_max_vertices_must_be_a_count_of_at_least_100(bad):
    with pytest.raises(ValueError, match="max_vertices"):
        SpectrumSettings(max_vertices=bad)


def test_cache_key_includes_max_vertices(bumpy):
    from rmvm.cache import spectrum_key

    keys = {spectrum_key(bumpy, SpectrumSettings(max_vertices=n)) for n in (None, 500, 1000)}
    assert len(keys) == 3


def test_filled_holes_give_back_the_sphere_eigenvalues():
    """A unit-area sphere with three holes of about 3 % of its area each: with the holes
    filled (the default), its first 15 eigenvalues, l(l+1) * 4 pi (l = 1, 2, 3), are within
    4 %, against errors of more than 10 % with the holes open; the eigenvectors are those of
    the input's vertices and mass-orthonormal."""
    s = trimesh.creation.icosphere(subdivisions=4)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    fc = v[f].mean(axis=1)
    cut = np.zeros(len(f), dtype=bool)
    for c in ([1.0, 0, 0], [0, -1.0, 0], [0, 0.6, 0.8]):
        cut |= np.linalg.norm(fc - np.asarray(c), axis=1) < 0.35
    mesh = mesh_from_arrays(v, f[~cut], source="holes")
    expected = 4 * np.pi * np.repeat([2.0, 6.0, 12.0], [3, 5, 7])
    filled = compute_spectrum(mesh, n_eigs=15)
    opened = compute_spectrum(mesh, n_eigs=15, fill_holes=False)
    assert filled.settings["fill_holes"] is True and "fill_holes" not in opened.settings
    assert filled.info["filled_holes"] == 3 and 0.05 < filled.info["filled_area"] < 0.15
    assert opened.info["filled_holes"] == 0
    assert np.max(np.abs(filled.eigenvalues / expected - 1)) < 0.04
    assert np.max(np.abs(opened.eigenvalues / expected - 1)) > 0.10
    assert filled.eigenvectors.shape == (mesh.n_vertices, 15)
    assert filled.mass.shape == (mesh.n_vertices,) and filled.mass.sum() < 1
    gram = filled.eigenvectors.T @ (filled.mass[:, None] * filled.eigenvectors)
    np.testing.assert_allclose(gram, np.eye(15), atol=1e-10)
    assert filled.order.max() < mesh.n_vertices


def test_a_closed_mesh_has_the_same_spectrum_with_or_without_hole_filling(bumpy):
    a = compute_spectrum(bumpy, n_eigs=8)
    b = compute_spectrum(bumpy, n_eigs=8, fill_holes=False)
    np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
    np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)
    assert a.info["filled_holes"] == 0 and a.info["filled_area"] == 0.0


def test_a_filled_wide_cut_disconnects_the_belkin_operator_so_the_paper_preset_keeps_holes():
    """A sphere with a cap of a quarter of its area cut off. Closed by the fan of §2.8,
    the cut's centre lies farther than the Belkin kernel's cut-off (six mean edges) from
    every other vertex: a second zero eigenvalue, refused. The paper preset leaves the cut
    open, as G&T do, and gets a spectrum (the cotangent fan keeps its triangles, so the
    default operator is connected either way)."""
    s = trimesh.creation.icosphere(subdivisions=4)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    mesh = mesh_from_arrays(v, f[v[f].mean(axis=1)[:, 2] < 0.5], source="cut")
    with pytest.raises(SpectrumError, match="cut: zero .* disconnected"):
        compute_spectrum(mesh, n_eigs=10, laplacian="belkin")
    paper = RMVMClassifier(**preset_params("paper")).spectrum_settings()
    assert paper.fill_holes is False and paper.laplacian == "belkin"
    spec = compute_spectrum(mesh, paper)
    assert spec.info["filled_holes"] == 0 and np.all(spec.eigenvalues > 1.0)
    assert compute_spectrum(mesh, n_eigs=10).info["filled_holes"] == 1
