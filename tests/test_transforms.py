"""Tests of the SHREC'10 robustness transformations (rmvm.transforms)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from rmvm import geometry
from rmvm import transforms as T
from rmvm.mesh import Mesh, mesh_from_arrays
from rmvm.transforms import (
    TRANSFORMS,
    apply_transform,
    parse_transform,
    transform_specs,
)

NAMES = list(TRANSFORMS)
RANDOM = ["noise", "sampling", "holes", "partiality"]  # outputs that depend on the seed


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def sphere() -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=3)
    return mesh_from_arrays(np.asarray(s.vertices), np.asarray(s.faces), source="sphere")


@pytest.fixture(scope="module")
def worm() -> Mesh:
    from rmvm.synthetic import make_collection

    (shape,) = make_collection(n_classes=1, n_poses=1, n_vertices=(800, 900), seed=0)
    return mesh_from_arrays(shape.vertices, shape.faces, source="worm")


def _edge_face_counts(mesh: Mesh) -> np.ndarray:
    f = mesh.faces
    keys = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    return np.unique(keys, axis=0, return_counts=True)[1]


def _n_components(mesh: Mesh) -> int:
    return int(geometry.vertex_components(mesh.n_vertices, mesh.faces)[0])


def _euler(mesh: Mesh) -> int:
    return mesh.n_vertices - len(geometry.unique_edges(mesh.faces)) + mesh.n_faces


def _assert_valid(mesh: Mesh) -> None:
    f = mesh.faces
    assert f.min() >= 0 and f.max() < mesh.n_vertices
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    assert mesh.face_areas().min() > 0
    assert len(np.unique(f.ravel())) == mesh.n_vertices  # no unreferenced vertex
    assert _n_components(mesh) == 1


# ----------------------------------------------------------------------------- parsing


def test_parse_transform():
    assert parse_transform("partiality:3") == ("partiality", 3)
    assert parse_transform("noise") == ("noise", 1)
    assert parse_transform(" Holes : 5 ") == ("holes", 5)
    assert parse_transform("isometry:2") == ("isometry", 2)


@pytest.mark.parametrize("spec", ["noise:0", "noise:6", "noise:-1", "noise:x", "noise:2.5",
                                  "noise:"])
def test_parse_transform_bad_strength(spec):
    with pytest.raises(ValueError, match="strength"):
        parse_transform(spec)


def test_parse_transform_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match="unknown transform 'blur'") as info:
        parse_transform("blur:2")
    for name in NAMES:
        assert name in str(info.value)


def test_transform_specs_expand_ranges_and_lists():
    assert transform_specs(["noise:1-3,partiality:2", " Noise:2 ", "holes"]) == [
        "noise:1", "noise:2", "noise:3", "partiality:2", "holes:1"]
    assert transform_specs([]) == [] and transform_specs([" , "]) == []


@pytest.mark.parametrize("item", ["melt:2", "noise:1-9", "noise:0-2", "noise:a-b", "noise:3-1"])
def test_transform_specs_refuse_what_parse_transform_refuses(item):
    with pytest.raises(ValueError, match="unknown transform|strength"):
        transform_specs([item])


def test_apply_transform_arguments(sphere):
    out = apply_transform(sphere, "noise", 2)
    assert out.source == "sphere[noise:2]"
    assert apply_transform(sphere, "noise:2", 2).source == "sphere[noise:2]"
    assert apply_transform(sphere, "scale").source == "sphere[scale:1]"
    with pytest.raises(ValueError, match="twice"):
        apply_transform(sphere, "noise:2", 3)
    with pytest.raises(ValueError, match="strength"):
        apply_transform(sphere, "noise", 7)
    with pytest.raises(ValueError, match="seed"):
        apply_transform(sphere, "noise", 1, seed=-1)
    nameless = Mesh(sphere.vertices, sphere.faces)
    assert apply_transform(nameless, "isometry").source == "<array>[isometry:1]"


# ----------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("name", NAMES)
def test_deterministic(sphere, name):
    a = apply_transform(sphere, name, 3, seed=4)
    b = apply_transform(sphere, name, 3, seed=4)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.faces, b.faces)


@pytest.mark.parametrize("name", RANDOM)
def test_seed_changes_result(sphere, name):
    a = apply_transform(sphere, name, 3, seed=0)
    b = apply_transform(sphere, name, 3, seed=1)
    assert a.vertices.shape != b.vertices.shape or not np.array_equal(a.vertices, b.vertices)


def test_isometry_is_identity(sphere):
    out = apply_transform(sphere, "isometry", 5)
    assert np.array_equal(out.vertices, sphere.vertices)
    assert np.array_equal(out.faces, sphere.faces)


# ----------------------------------------------------------------------------- noise, scale


@pytest.mark.parametrize("along_normals", [True, False])
def test_noise_rms_matches_documented_sigma(sphere, along_normals):
    k = 4
    out = T.noise(sphere, k, np.random.default_rng(0), along_normals=along_normals)
    assert np.array_equal(out.faces, sphere.faces)
    rms = np.sqrt(np.mean(np.sum((out.vertices - sphere.vertices) ** 2, axis=1)))
    sigma = T.NOISE_LEVEL * k * sphere.mean_edge_length()
    assert rms == pytest.approx(sigma, rel=0.2)


def test_noise_grows_with_strength(sphere):
    rms = [np.sqrt(np.mean((apply_transform(sphere, "noise", k).vertices
                            - sphere.vertices) ** 2)) for k in (1, 3, 5)]
    assert rms[0] < rms[1] < rms[2]


@pytest.mark.parametrize("k", [1, 4])
def test_scale_area(sphere, k):
    out = apply_transform(sphere, "scale", k, seed=3)
    ratio = out.area / sphere.area
    assert min(abs(ratio / 2.0**k - 1), abs(ratio * 2.0**k - 1)) < 1e-9
    assert np.array_equal(out.faces, sphere.faces)


def test_scale_draws_both_signs(sphere):
    ratios = {round(np.log2(apply_transform(sphere, "scale", 2, seed=s).area / sphere.area))
              for s in range(12)}
    assert ratios == {-2, 2}


# ----------------------------------------------------------------------------- sampling


def test_sampling_counts_and_validity(sphere):
    counts = []
    for k in range(1, 6):
        out = apply_transform(sphere, "sampling", k, seed=0)
        target = T.SAMPLING_FRACTIONS[k - 1] * sphere.n_vertices
        assert abs(out.n_vertices - target) <= 0.15 * target
        _assert_valid(out)
        assert out.area == pytest.approx(sphere.area, rel=0.1)
        # a watertight genus-0 manifold stays one
        assert np.all(_edge_face_counts(out) == 2)
        assert _euler(out) == 2
        counts.append(out.n_vertices)
    assert counts == sorted(counts, reverse=True) and len(set(counts)) == 5


def test_sampling_not_in_correspondence(worm):
    out = apply_transform(worm, "sampling", 1)
    # the first vertices are not the input's first vertices (shuffled order)
    assert not np.allclose(out.vertices[:20], worm.vertices[:20])
    assert out.area == pytest.approx(worm.area, rel=0.1)
    assert np.all(_edge_face_counts(out) == 2)


def test_sampling_keeps_boundary(sphere):
    cut = apply_transform(sphere, "partiality", 3)
    out = T.sampling(cut, 3, np.random.default_rng(0))
    _assert_valid(out)
    # boundary vertices never move: the boundary is kept exactly
    counts = _edge_face_counts(out)
    assert np.all(counts <= 2)
    assert np.count_nonzero(counts == 1) == np.count_nonzero(_edge_face_counts(cut) == 1)


# ----------------------------------------------------------------------------- holes, partiality


@pytest.mark.parametrize("mesh_name", ["sphere", "worm"])
def test_holes_area(request, mesh_name):
    mesh = request.getfixturevalue(mesh_name)
    removed = []
    for k in (1, 3, 5):
        out = apply_transform(mesh, "holes", k)
        _assert_valid(out)
        assert np.count_nonzero(_edge_face_counts(out) == 1) > 0
        frac = 1.0 - out.area / mesh.area
        target = T.HOLES_PER_STRENGTH * k * T.HOLE_AREA
        # each hole overshoots its area by less than one triangle (~0.1 % here), and cut-off
        # pieces are limited to 0.1 % per hole
        assert abs(frac - target) <= 0.1 * target + 0.005, (k, frac)
        removed.append(frac)
    assert removed == sorted(removed)


@pytest.mark.parametrize("mesh_name", ["sphere", "worm"])
def test_partiality_area(request, mesh_name):
    mesh = request.getfixturevalue(mesh_name)
    removed = []
    for k in range(1, 6):
        out = apply_transform(mesh, "partiality", k)
        _assert_valid(out)
        assert np.count_nonzero(_edge_face_counts(out) == 1) > 0
        frac = 1.0 - out.area / mesh.area
        target = T.PARTIALITY_FRACTIONS[k - 1]
        # a centre is accepted within 5 % (relative); 15 % leaves room for the fallback
        assert abs(frac - target) <= 0.15 * target, (k, frac)
        removed.append(frac)
    assert removed == sorted(removed)


# ----------------------------------------------------------------------------- topology


def _icosphere_arrays():
    s = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)


def _greedy_by_loop(pairs, n):
    used, out = np.zeros(n, dtype=bool), []
    for i, j in pairs:
        if not (used[i] or used[j]):
            used[i] = used[j] = True
            out.append((i, j))
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def test_greedy_matching_in_rounds_equals_the_sequential_rule():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(2, 40))
        pairs = rng.integers(0, n, size=(int(rng.integers(1, 150)), 2))
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        np.testing.assert_array_equal(T._greedy_matching(pairs, n), _greedy_by_loop(pairs, n))
    # a chain 0-1-2-3 in the order (1, 2), (0, 1), (2, 3): the first pair blocks both others
    np.testing.assert_array_equal(T._greedy_matching(np.array([[1, 2], [0, 1], [2, 3]]), 4),
                                  [[1, 2]])


def test_topology_joins_two_close_spheres():
    v, f = _icosphere_arrays()
    gap = 0.25 * geometry.mean_edge_length(v, f)
    u = v[0]  # the icosphere is centrally symmetric: the copy has a vertex at (1 + gap) u
    two = mesh_from_arrays(np.vstack([v, v + (2.0 + gap) * u]), np.vstack([f, f + len(v)]),
                           components="all")
    assert _n_components(two) == 2
    for k in (1, 3):
        out = T.topology(two, k, np.random.default_rng(0))
        welded = two.n_vertices - out.n_vertices
        assert 1 <= welded < len(v)  # both spheres kept, joined by the welded vertices
        assert _n_components(out) == 1
        _assert_valid(out)
    # k = 1 welds only the facing pair of vertices
    assert T.topology(two, 1, np.random.default_rng(0)).n_vertices == two.n_vertices - 1


def test_topology_closes_a_bent_tube():
    # an elongated ellipsoid bent into a C whose ends nearly touch (about one edge apart)
    v, f = _icosphere_arrays()
    v = v * np.array([2.0, 0.5, 0.5])
    bend = 2.0 / (np.pi - 0.12)
    th = v[:, 0] / bend
    c_shape = np.stack([(bend + v[:, 1]) * np.sin(th), -(bend + v[:, 1]) * np.cos(th),
                        v[:, 2]], axis=1)
    mesh = mesh_from_arrays(c_shape, f, source="C")
    assert _euler(mesh) == 2
    assert T.topology(mesh, 1, np.random.default_rng(0)).n_vertices == mesh.n_vertices
    welded = []
    for k in (3, 5):
        out = apply_transform(mesh, "topology", k)
        _assert_valid(out)
        welded.append(mesh.n_vertices - out.n_vertices)
        assert _euler(out) < 2  # a shortcut: no longer a sphere
    assert 0 < welded[0] <= welded[1]


def test_topology_leaves_a_convex_sphere_alone(sphere, caplog):
    with caplog.at_level(logging.DEBUG, logger="rmvm.transforms"):
        out = apply_transform(sphere, "topology", 5)
    assert np.array_equal(out.vertices, sphere.vertices)
    assert np.array_equal(out.faces, sphere.faces)
    assert "no close parts" in caplog.text


# ----------------------------------------------------------------------------- spectra


def test_no_repair_warnings(worm, caplog):
    with caplog.at_level(logging.WARNING, logger="rmvm.mesh"):
        for name in NAMES:
            apply_transform(worm, name, 5)
    assert caplog.text == ""


@pytest.mark.parametrize("name", NAMES)
def test_spectrum_of_transformed_mesh(worm, name):
    from rmvm.spectrum import compute_spectrum

    out = apply_transform(worm, name, 3, seed=2)
    assert out.n_vertices >= 0.3 * worm.n_vertices
    spec = compute_spectrum(out, n_eigs=10)
    assert np.all(np.isfinite(spec.eigenvalues)) and np.all(spec.eigenvalues > 0)


# ----------------------------------------------------------------------------- combined damage


def test_combined_specs_parse_in_order():
    assert T.parse_stages("noise:2+holes:3") == [("noise", 2), ("holes", 3)]
    assert T.parse_stages("scan:4") == [("holes", 4), ("sampling", 4), ("noise", 4)]
    assert transform_specs(["noise:2+Holes:2,scan:1-2"]) == [
        "noise:2+holes:2", "scan:1", "scan:2"]


@pytest.mark.parametrize("item", ["noise:2+", "noise:1-3+holes:1", "noise:2+melt:1"])
def test_combined_specs_refuse_bad_parts(item):
    with pytest.raises(ValueError, match="empty part|strength|unknown transform"):
        transform_specs([item])


def test_combined_first_stage_is_the_single_transform(sphere):
    # holes then noise: the hole boundary is exactly that of holes:2 alone, and the noise
    # moves the surviving vertices off it; area lost as holes:2 loses it
    alone = apply_transform(sphere, "holes:2", seed=3)
    both = apply_transform(sphere, "holes:2+noise:1", seed=3)
    assert both.source == "sphere[holes:2+noise:1]"
    assert both.vertices.shape == alone.vertices.shape
    np.testing.assert_array_equal(both.faces, alone.faces)
    assert not np.allclose(both.vertices, alone.vertices)
    # the noise stage draws what noise:1 alone draws on the holed mesh's vertex count,
    # from the input mesh's digest
    assert both.digest() == apply_transform(sphere, "holes:2+noise:1", seed=3).digest()
    with pytest.raises(ValueError, match="carries its strengths"):
        apply_transform(sphere, "holes:2+noise:1", 2)


def test_scan_removes_area_and_vertices(sphere):
    out = apply_transform(sphere, "scan:3", seed=0)
    _assert_valid(out)
    assert np.count_nonzero(_edge_face_counts(out) == 1) > 0  # holes have boundaries
    n_kept = len(out.vertices) / len(sphere.vertices)
    assert n_kept < T.SAMPLING_FRACTIONS[2] * (1 - 0.5 * 3 * T.HOLES_PER_STRENGTH
                                               * T.HOLE_AREA) + 0.02
    assert out.source == "sphere[scan:3]"
