"""Known answers of ``rmvm.diagnosis.diagnose`` on constructed meshes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh
from helpers import concat_arrays
from threadpoolctl import threadpool_limits

from rmvm.diagnosis import MeshReport, diagnose
from rmvm.mesh import mesh_from_arrays
from rmvm.mesh_io import load_mesh


@pytest.fixture(autouse=True)
def _one_blas_thread():
    """Tiny dense eigenproblems: threads only cost (a lot, on a busy machine)."""
    with threadpool_limits(1):
        yield


def icosphere(subdivisions: int = 2, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices) + [offset, 0.0, 0.0], np.asarray(s.faces, dtype=np.int64)


def open_cube() -> tuple[np.ndarray, np.ndarray]:
    """A unit cube (12 triangles) with the two triangles of its +x side removed."""
    box = trimesh.creation.box()
    v, f = np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int64)
    keep = ~np.all(np.isclose(v[f][:, :, 0], 0.5), axis=1)
    assert np.count_nonzero(~keep) == 2
    return v, f[keep]


def test_icosphere_is_clean():
    v, f = icosphere()
    r = diagnose((v, f), n_eigs=10)
    assert (r.n_vertices, r.n_faces, r.n_edges) == (162, 320, 480)
    assert (r.n_boundary_edges, r.n_boundary_loops) == (0, 0)
    assert (r.n_components, r.largest_component_vertices) == (1, 162)
    assert r.manifold and r.problems() == [] and r.repairs() == {}
    assert r.n_vertices - r.n_edges + r.n_faces == 2  # Euler characteristic of a sphere
    assert r.usable and r.spectrum_ok and r.spectrum_checked and r.spectrum_solver
    assert (r.loaded_vertices, r.loaded_faces) == (162, 320)
    np.testing.assert_allclose(r.area, trimesh.Trimesh(v, f, process=False).area)
    np.testing.assert_allclose(r.bbox_diagonal, np.linalg.norm(np.ptp(v, axis=0)))
    assert r.self_intersections is None and "self-intersections not checked" in r.notes[0]


def test_genus_counts_handles():
    sphere = diagnose(icosphere(), spectrum=False)
    assert sphere.genus == 0
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    r = diagnose((np.asarray(torus.vertices), np.asarray(torus.faces)), spectrum=False)
    assert r.genus == 1 and r.to_dict()["genus"] == 1
    assert any(p.startswith("genus 1: 1 handle") for p in r.problems())
    assert diagnose(open_cube(), spectrum=False).genus == 0  # a disc: one boundary loop
    # a thick ring (a closed tube bent round, as welding a limb to the body makes one)
    ring = trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.2)
    assert diagnose((np.asarray(ring.vertices), np.asarray(ring.faces)),
                    spectrum=False).genus == 1


def test_open_cube_has_one_boundary_loop():
    r = diagnose(open_cube(), spectrum=False)
    assert (r.n_vertices, r.n_faces) == (8, 10)
    assert (r.n_boundary_edges, r.n_boundary_loops) == (4, 1)
    assert r.manifold and r.n_components == 1
    assert r.problems() == ["1 boundary loop (4 boundary edges; holes or cuts, closed before "
                            "the eigensolve unless --keep-holes)"]
    assert r.spectrum_ok is None and not r.spectrum_checked
    assert not r.loadable and "has 8 vertices, the spectrum needs at least 22" in r.load_error


def test_two_spheres_are_two_components():
    r = diagnose(concat_arrays(icosphere(1), icosphere(2, offset=5.0)), spectrum=False)
    assert (r.n_components, r.largest_component_vertices) == (2, 162)
    assert r.repairs() == {"dropped_components": 1, "dropped_vertices": 42}
    assert "2 connected components (largest: 162 of 204 vertices)" in r.problems()
    assert r.loadable and r.loaded_vertices == 162


def test_nonmanifold_fan_has_one_nonmanifold_edge():
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1.0]])
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    r = diagnose((v, f), n_eigs=2)
    assert (r.n_nonmanifold_edges, r.n_nonmanifold_vertices) == (1, 0)
    assert (r.n_edges, r.n_boundary_edges, r.n_boundary_loops) == (7, 6, 1)
    assert not r.manifold and "1 non-manifold edge" in r.problems()
    assert r.usable  # used as it is: no repair for non-manifold meshes


def test_bowtie_has_one_nonmanifold_vertex():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0.0]])
    f = np.array([[0, 1, 2], [0, 3, 4]])
    r = diagnose((v, f), spectrum=False)
    assert (r.n_nonmanifold_vertices, r.n_nonmanifold_edges) == (1, 0)
    assert r.n_components == 1  # linked through the shared vertex
    assert (r.n_boundary_edges, r.n_boundary_loops) == (6, 1)  # touching loops count once
    assert r.problems()[0] == "1 non-manifold vertex"


def test_sphere_with_a_tunnel_vertex_is_manifold_elsewhere():
    """Gluing two vertices of a closed surface makes exactly that vertex non-manifold."""
    v, f = icosphere(1)
    top, bottom = int(np.argmax(v[:, 2])), int(np.argmin(v[:, 2]))
    glued = np.where(f == bottom, top, f)
    r = diagnose((v, glued), spectrum=False)
    assert r.n_nonmanifold_vertices == 1 and r.n_nonmanifold_edges == 0
    assert r.n_unreferenced_vertices == 1


def test_repairs_are_counted_as_load_mesh_does_them():
    v, f = icosphere(1)
    v = np.vstack([v, v[:3], [[9.0, 9.0, 9.0]]])  # 3 duplicate, 4 unreferenced vertices
    extra = [[0, 0, 1], [f[0, 2], f[0, 1], f[0, 0]], [f[1, 1], f[1, 2], f[1, 0]],
             [0, 1, 1]]  # 2 repeated-index, 2 duplicates (reversed, rotated)
    r = diagnose((v, np.vstack([f, extra])), n_eigs=5)
    assert (r.n_degenerate_faces, r.n_duplicate_faces) == (2, 2)
    assert (r.n_unreferenced_vertices, r.n_duplicate_vertices) == (4, 3)
    assert r.repairs() == {"degenerate_faces": 2, "duplicate_faces": 2,
                           "unreferenced_vertices": 4}
    assert r.problems() == ["2 degenerate faces", "2 duplicate faces",
                            "4 unreferenced vertices", "3 duplicate vertices"]
    mesh = mesh_from_arrays(v, np.vstack([f, extra]))
    assert (r.loaded_vertices, r.loaded_faces) == (mesh.n_vertices, mesh.n_faces) == (42, 80)
    assert r.usable


def test_zero_area_face_is_degenerate():
    v, f = icosphere(1)
    v = np.vstack([v, (v[0] + v[1]) / 2])  # on the edge 0-1: a zero-area sliver
    r = diagnose((v, np.vstack([f, [[0, 1, len(v) - 1]]])), spectrum=False)
    assert r.n_degenerate_faces == 1 and r.n_unreferenced_vertices == 1


def test_invalid_arrays_are_reported_not_raised():
    v, f = icosphere(1)
    bad = v.copy()
    bad[3] = [np.nan, np.inf, 0.0]
    r = diagnose((bad, f))
    assert r.n_nonfinite == 2 and not r.loadable and r.spectrum_ok is False
    assert "non-finite" in r.spectrum_error
    assert r.problems()[0] == "2 non-finite coordinate values (NaN/inf)"
    r = diagnose((v, np.vstack([f, [[0, 1, 500], [0, -2, 1]]])))
    assert r.n_invalid_faces == 2 and r.n_faces == 82 and r.n_edges == 120
    assert r.problems() == ["2 faces with indices out of range"]
    assert not r.usable and "face indices must lie in" in r.spectrum_error
    r = diagnose((v[:, :2], f))
    assert not r.readable and "shape" in r.read_error


def test_unreadable_file_gives_a_report(tmp_path):
    path = tmp_path / "missing.off"
    r = diagnose(path)
    assert not r.readable and not r.usable and r.source == str(path)
    assert r.read_error == f"{path}: file does not exist"
    assert r.problems() == ["unreadable: file does not exist"]
    json.dumps(r.to_dict())


def test_file_and_mesh_inputs(tmp_path):
    v, f = icosphere(2)
    path = tmp_path / "sphere.off"
    trimesh.Trimesh(v, f, process=False).export(path)
    from_file = diagnose(path, n_eigs=6)
    from_mesh = diagnose(load_mesh(path), n_eigs=6)
    assert from_file.source == from_mesh.source == str(path)
    fields = [f.name for f in dataclasses.fields(MeshReport) if f.name != "notes"]
    assert {k: getattr(from_file, k) for k in fields} == {k: getattr(from_mesh, k)
                                                         for k in fields}
    d = from_file.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d["usable"] is True and d["problems"] == [] and d["n_eigs"] == 6
    with pytest.raises(dataclasses.FrozenInstanceError):
        from_file.n_vertices = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="n_eigs"):
        diagnose(path, n_eigs=0)


def test_polygon_faces_are_fan_triangulated():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    r = diagnose((v, [[0, 1, 2, 3]]), spectrum=False)
    assert (r.n_faces, r.n_edges, r.n_boundary_edges) == (2, 5, 4)



@pytest.mark.parametrize("high", [1, 7, 5000])
def test_unique_pairs_is_numpy_unique_of_the_rows(high):
    """The keyed unique of the edge and fan counts: ``np.unique(axis=0)``'s rows, order and
    counts."""
    from rmvm.diagnosis import _unique_pairs

    rng = np.random.default_rng(high)
    pairs = rng.integers(0, high, size=(3000, 2))
    rows, counts = _unique_pairs(pairs)
    expected, expected_counts = np.unique(pairs, axis=0, return_counts=True)
    np.testing.assert_array_equal(rows, expected)
    np.testing.assert_array_equal(counts, expected_counts)
    assert rows.dtype == np.int64 and rows.shape[1] == 2
