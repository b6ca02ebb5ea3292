"""Dense correspondence (rmvm.correspondence): known answers on real and moved meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from rmvm.correspondence import (
    _badness,
    _Candidate,
    _choose,
    correspond,
    orientation_score,
    outward_normals,
)
from rmvm.mesh import Mesh, mesh_from_arrays, working_mesh
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import compute_spectrum, normalized_vertices


@pytest.fixture(scope="module")
def body(data_dir: Path) -> Mesh:
    """A FAUST body, centred: about symmetric under x -> -x (its left/right axis), not
    front/back."""
    mesh = load_mesh(data_dir / "faust_5k" / "vtx_5k" / "tr_reg_000.off")
    v = np.asarray(mesh.vertices)
    return mesh_from_arrays(v - v.mean(axis=0), mesh.faces, source="tr_reg_000")


def _mirror(mesh: Mesh) -> Mesh:
    """The mirror image (x -> -x), vertex i onto vertex i, windings kept outward."""
    v = np.asarray(mesh.vertices) * [-1.0, 1.0, 1.0]
    return mesh_from_arrays(v, np.asarray(mesh.faces)[:, ::-1], source="mirror")


def _distances(a: np.ndarray, b: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Euclidean distances of paired points, in units of sqrt(area of mesh)."""
    return np.linalg.norm(a - b, axis=1) / np.sqrt(mesh.vertex_areas().sum())


def _mean_distance(a: np.ndarray, b: np.ndarray, mesh: Mesh) -> float:
    return float(_distances(a, b, mesh).mean())


def _median_distance(a: np.ndarray, b: np.ndarray, mesh: Mesh) -> float:
    return float(np.median(_distances(a, b, mesh)))


def test_a_body_maps_onto_its_mirror_image_by_the_reflection_not_the_identity(body: Mesh
                                                                              ) -> None:
    mirror = _mirror(body)
    v = np.asarray(body.vertices)
    mv = np.asarray(mirror.vertices)
    # The orientation-preserving map sends each point to the mirror image's point at the
    # same place (the body's left/right partner); the identity reverses orientation.
    kept = correspond(body, mirror)
    assert kept.orientation > 0.3
    assert _median_distance(mv[kept.map], v, body) < 0.04  # measured 0.026 (0.039 before c54c8a6)
    assert _median_distance(mv, v, body) > 0.1  # what the identity would give
    # Away from the plane of symmetry almost no vertex is its own partner.
    side = np.abs(v[:, 0]) > 0.05 * np.sqrt(body.vertex_areas().sum())
    assert np.mean(kept.map[side] == np.flatnonzero(side)) < 0.05  # measured 0.009 (identity: 1)
    flipped = correspond(body, mirror, orientation="reverse",
                         spectra=(kept.source_spectrum, kept.target_spectrum))
    assert flipped.orientation < -0.5
    assert np.mean(flipped.map == np.arange(body.n_vertices)) > 0.9


def test_a_rigidly_moved_and_remeshed_copy_maps_back_onto_itself(body: Mesh) -> None:
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # a rotation, not a reflection
    coarse = working_mesh(body, 3500)  # a different triangulation
    moved = mesh_from_arrays(np.asarray(coarse.vertices) @ q.T + [0.3, -1.0, 2.0],
                             coarse.faces, source="moved")
    result = correspond(body, moved)
    assert result.map.shape == (body.n_vertices,)
    assert result.map.min() >= 0 and result.map.max() < moved.n_vertices
    back = (np.asarray(moved.vertices)[result.map] - [0.3, -1.0, 2.0]) @ q
    # The nearest coarse vertex of each body vertex is about 0.01 away; a mirrored map
    # would be about 0.1-0.3 away.
    assert _mean_distance(back, np.asarray(body.vertices), body) < 0.04
    assert result.orientation > 0.5


def test_orientation_score_is_plus_one_for_the_identity_and_minus_one_for_a_mirror(
        body: Mesh) -> None:
    v = normalized_vertices(body)
    _, n = outward_normals(v, np.asarray(body.faces))
    samples = compute_spectrum(body, n_eigs=4).order[:200]
    identity = np.arange(body.n_vertices)
    assert orientation_score(v, n, v, n, identity, samples) == pytest.approx(1.0)
    mv = v * [-1.0, 1.0, 1.0]
    _, mn = outward_normals(mv, np.asarray(body.faces)[:, ::-1])
    assert orientation_score(v, n, mv, mn, identity, samples) == pytest.approx(-1.0)


def test_outward_normals_do_not_depend_on_the_winding() -> None:
    # An octahedron, wound inwards: the normals still point away from the centre.
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5],
                  [3, 1, 5], [0, 3, 5]])
    for faces in (f, f[:, ::-1]):
        fn, vn = outward_normals(v, faces)
        centres = v[faces].mean(axis=1)
        assert np.all(np.einsum("ij,ij->i", fn, centres) > 0)
        assert np.allclose(vn, v)


def test_bad_arguments_are_refused(body: Mesh) -> None:
    with pytest.raises(ValueError, match="align_eigs"):
        correspond(body, body, n_eigs=30, align_eigs=40)
    with pytest.raises(ValueError, match="orientation"):
        correspond(body, body, orientation="sideways")  # type: ignore[arg-type]
    small = compute_spectrum(body, n_eigs=10)
    with pytest.raises(ValueError, match="eigenpairs"):
        correspond(body, body, spectra=(small, small))
    with pytest.raises(ValueError, match="workers"):
        correspond(body, body, workers=0)


def test_the_map_does_not_depend_on_the_number_of_threads(body: Mesh) -> None:
    # The mirror image, asked for the reversing map, runs every job: both sign searches,
    # the descriptor maps with negated operators, ZoomOut and the blocks of the vertex map.
    spectra = (compute_spectrum(body, n_eigs=30), compute_spectrum(_mirror(body), n_eigs=30))
    one = correspond(body, _mirror(body), n_eigs=30, spectra=spectra, workers=1,
                     orientation="reverse")
    three = correspond(body, _mirror(body), n_eigs=30, spectra=spectra, workers=3,
                       orientation="reverse")
    np.testing.assert_array_equal(one.map, three.map)
    assert one.info["candidates"] == three.info["candidates"]


def test_the_map_of_a_mesh_onto_itself_is_the_identity(body: Mesh) -> None:
    result = correspond(body, body, n_eigs=30)
    assert np.mean(result.map == np.arange(body.n_vertices)) > 0.99
    assert cKDTree(np.asarray(body.vertices)).n == body.n_vertices


def test_the_choice_takes_the_median_descriptor_residual_among_orientation_preserving(
) -> None:
    # ``good``: a few samples far off (a large mean), most of them close (a small median);
    # ``even``: every sample a little off (mean = median); ``mirror`` fits best but
    # reverses orientation.
    good = _Candidate(0.9, 1.0, np.eye(2), 10.0, 0.1)
    even = _Candidate(0.9, 1.0, np.eye(2), 1.0, 0.5)
    mirror = _Candidate(-0.8, 0.1, np.eye(2), 0.01, 0.01)
    assert _badness(good) == pytest.approx(np.sqrt(0.1))
    assert _choose([even, good, mirror], 1.0, 0.3) is good
    assert _choose([even, good, mirror], -1.0, 0.3) is mirror
    # none preserves orientation: the one of highest score
    assert _choose([mirror], 1.0, 0.3) is mirror


def test_each_candidate_reports_its_mean_and_median_descriptor_residual(body: Mesh
                                                                         ) -> None:
    result = correspond(body, body, n_eigs=30)
    chosen = [c for c in result.info["candidates"] if c["chosen"]]
    assert len(chosen) == 1
    for c in result.info["candidates"]:
        assert 0.0 <= c["descriptors_median"] and 0.0 <= c["descriptors"]
    # the identity moves no signature
    assert chosen[0]["descriptors_median"] == pytest.approx(0.0, abs=1e-12)
