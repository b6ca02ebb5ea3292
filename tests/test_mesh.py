"""Tests of rmvm.mesh: the Mesh container, validation and repairs (arrays, no files)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from helpers import grid_arrays, perturbed_sphere, two_component_arrays

from rmvm._errors import MeshError
from rmvm.mesh import Mesh, Repair, mesh_from_arrays

LOGGER = "rmvm.mesh"

# ----------------------------------------------------------------------------- Mesh


def test_mesh_arrays_are_readonly_and_typed():
    v, f = perturbed_sphere()
    m = mesh_from_arrays(v, f)
    assert m.vertices.dtype == np.float64 and m.vertices.flags.c_contiguous
    assert m.faces.dtype == np.int64 and m.faces.shape == (len(f), 3)
    assert not m.vertices.flags.writeable and not m.faces.flags.writeable
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1.0
    with pytest.raises(AttributeError):
        m.source = "x"  # type: ignore[misc]
    assert m.n_vertices == len(v) and m.n_faces == len(f)
    assert "n_vertices=162" in repr(m)


def test_mesh_does_not_alias_input():
    v, f = perturbed_sphere()
    m = Mesh(v, f)
    v[0, 0] = 123.0
    assert m.vertices[0, 0] != 123.0
    assert v.flags.writeable  # the caller's array is untouched


def test_mesh_constructor_checks_shape_and_range():
    v, f = perturbed_sphere()
    with pytest.raises(MeshError, match="vertices must have shape"):
        Mesh(v[:, :2], f)
    with pytest.raises(MeshError, match="face indices must lie in"):
        Mesh(v[:10], f)


def test_area_and_vertex_areas():
    v, f = grid_arrays(3, 3)  # a 2 x 2 square
    m = mesh_from_arrays(v, f)
    assert m.area == pytest.approx(4.0)
    va = m.vertex_areas()
    assert va.shape == (9,)
    assert va.sum() == pytest.approx(4.0)
    assert m.mean_edge_length() == pytest.approx((12 * 1.0 + 4 * np.sqrt(2)) / 16)
    assert m.face_areas().shape == (8,)


def test_digests():
    v, f = perturbed_sphere()
    a = mesh_from_arrays(v, f, source="a")
    b = mesh_from_arrays(v.copy(), f.copy(), source="b")
    c = mesh_from_arrays(v * 2.0, f)
    assert a.digest() == b.digest()  # source is not part of the content key
    assert len(a.digest()) == 64
    assert a.digest() != c.digest()
    assert a.faces_digest() == c.faces_digest()  # same triangulation
    assert a.faces_digest() != a.digest()
    flipped = f[:, [0, 2, 1]]
    assert mesh_from_arrays(v, flipped).faces_digest() != a.faces_digest()


# ----------------------------------------------------------------------------- array validation


def test_nan_vertices_counted():
    v, f = perturbed_sphere()
    v[3, 1] = np.nan
    v[7] = np.inf
    with pytest.raises(MeshError, match=r"4 non-finite coordinate value") as ei:
        mesh_from_arrays(v, f, source="bad.off")
    assert str(ei.value).startswith("bad.off: ")


@pytest.mark.parametrize(
    "vertices, faces, fragment",
    [
        (np.zeros((4, 2)), [[0, 1, 2]], "vertices must have shape (n, 3)"),
        (np.zeros((0, 3)), [[0, 1, 2]], "has no vertices"),
        ([["a", "b", "c"]] * 4, [[0, 1, 2]], "vertices must be numbers"),
        (np.eye(4, 3), np.array([[0.0, 1.0, 2.0]]), "faces must be integer"),
        (np.eye(4, 3), np.zeros((0, 3), dtype=int), "has no faces"),
        (np.eye(4, 3), [], "has no faces"),
        (np.eye(4, 3), [[0, 1]], "k >= 3"),
        (np.eye(4, 3), [[0, 1, -1]], "found negative index -1"),
        (np.eye(4, 3), [[0, 1, 4]], "found index 4 with only 4 vertices"),
        (np.eye(4, 3), [[0, 1, 2]], "has 3 vertices, the spectrum needs at least 4"),
        (np.eye(4, 3), [[0, 1, 1], [2, 2, 2]], "all 2 faces are degenerate"),
        (np.zeros((4, 3)), [[0, 1, 2], [1, 2, 3]], "all 2 faces are degenerate"),
    ],
)
def test_array_validation_errors(vertices, faces, fragment):
    with pytest.raises(MeshError) as ei:
        mesh_from_arrays(vertices, faces, source="thing.off")
    assert fragment in str(ei.value)
    assert "thing.off" in str(ei.value)
    assert ei.value.source == "thing.off"


def test_index_error_names_range():
    with pytest.raises(MeshError, match=r"\[0, 3\]"):
        mesh_from_arrays(np.eye(4, 3), [[0, 1, 9]])


def test_bad_components_policy():
    v, f = perturbed_sphere()
    with pytest.raises(ValueError, match="components must be one of"):
        mesh_from_arrays(v, f, components="biggest")  # type: ignore[arg-type]


def test_polygons_fan_triangulated():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], float)
    m = mesh_from_arrays(v, [[0, 1, 2, 3], [1, 4, 5, 2]])
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]]
    # ragged: a quad, a triangle and a pentagon, in order
    v2 = np.vstack([v, [[3, 0.5, 0], [2.5, 1.5, 0]]])
    m2 = mesh_from_arrays(v2, [[0, 1, 2, 3], [1, 4, 2], [4, 6, 7, 5, 2]])
    assert m2.faces.tolist() == [
        [0, 1, 2],
        [0, 2, 3],
        [1, 4, 2],
        [4, 6, 7],
        [4, 7, 5],
        [4, 5, 2],
    ]
    assert m2.area == pytest.approx(mesh_from_arrays(v2, m2.faces).area)


# ----------------------------------------------------------------------------- repairs


def test_degenerate_faces_removed(caplog):
    v, f = grid_arrays(4, 4)
    v = np.vstack([v, [[1.5, 0.0, 0.0]]])  # on the edge 0-1 .. collinear with 0 and 4
    extra = np.array([[0, 0, 5], [0, 4, 16]])  # repeated index; zero area (collinear)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v, np.vstack([f, extra]), components="all", source="deg.off")
    assert m.n_faces == len(f)
    assert np.array_equal(m.faces, f)
    assert any("removed 2 degenerate face" in r.getMessage() for r in caplog.records)
    assert any("deg.off" in r.getMessage() for r in caplog.records)


def test_tiny_but_valid_faces_kept(caplog):
    v, f = grid_arrays(4, 4)
    m = mesh_from_arrays(v * 1e-8, f)  # the threshold is relative to the mean area
    assert m.n_faces == len(f)
    assert not caplog.records


def test_duplicate_faces_removed(caplog):
    v, f = grid_arrays(4, 4)
    dup = np.vstack([f[:3], f[1, [2, 1, 0]], f[3:], f[5][None]])
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v, dup)
    assert np.array_equal(m.faces, f)
    assert any("removed 2 duplicate face" in r.getMessage() for r in caplog.records)


def test_unreferenced_vertex_removed_order_kept(caplog):
    v, f = perturbed_sphere()
    # insert an unused vertex in the middle: index 50
    v2 = np.vstack([v[:50], [[9.0, 9.0, 9.0]], v[50:]])
    f2 = np.where(f >= 50, f + 1, f)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v2, f2)
    assert np.array_equal(m.vertices, v)
    assert np.array_equal(m.faces, f)
    assert any("removed 1 unreferenced vertex" in r.getMessage() for r in caplog.records)




def test_components_largest_kept(caplog):
    v, f, big_v, big_f = two_component_arrays()
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v, f, source="two.off")
    assert np.array_equal(m.vertices, big_v)
    assert np.array_equal(m.faces, big_f)
    msgs = [r.getMessage() for r in caplog.records]
    assert any("dropped 1 of 2 connected components" in s for s in msgs), msgs
    assert not any("unreferenced" in s for s in msgs)


def test_repairs_are_recorded_on_the_mesh():
    v, f, big_v, big_f = two_component_arrays()
    # two quads (a, b, c, a): each fans into a copy of a face and a degenerate triangle
    quads = np.hstack([big_f[:2], big_f[:2, :1]])
    polys = [list(row) for row in f] + [list(q + 9) for q in quads]
    polys += [list(f[-1][::-1]), [len(v) - 1, len(v) - 1, 0]]  # a duplicate, a degenerate
    v2 = np.vstack([v, [[7.0, 7.0, 7.0]]])  # an unreferenced vertex
    m = mesh_from_arrays(v2, polys)
    assert np.array_equal(m.vertices, big_v) and np.array_equal(m.faces, big_f)
    assert m.repairs == (
        Repair("triangulated_polygons", 2, n_faces_change=2),
        Repair("degenerate_faces", 3, n_faces_change=-3),
        Repair("duplicate_faces", 3, n_faces_change=-3),
        Repair("unreferenced_vertices", 1, n_vertices_change=-1),
        Repair("dropped_components", 1, n_vertices_change=-len(v) + len(big_v),
               n_faces_change=-len(f) + len(big_f)),
    )
    clean = mesh_from_arrays(m.vertices, m.faces)
    assert clean.repairs == () and "repairs" not in repr(m)
    assert (clean.digest(), clean.faces_digest()) == (m.digest(), m.faces_digest())


def test_components_refuse_and_all():
    v, f, _, _ = two_component_arrays()
    with pytest.raises(MeshError, match="has 2 connected components") as ei:
        mesh_from_arrays(v, f, components="refuse", source="two.off")
    assert "two.off" in str(ei.value)
    m = mesh_from_arrays(v, f, components="all")
    assert m.n_vertices == len(v) and m.n_faces == len(f)


def test_min_vertices_after_repairs():
    v, f, _, _ = two_component_arrays()
    with pytest.raises(MeshError, match="has 20 vertices, the spectrum needs at least 50"):
        mesh_from_arrays(v, f, min_vertices=50)


# ----------------------------------------------------------------------------- file round trips


# -- working resolution ---------------------------------------------------------------------
def test_limit_vertices_gives_at_most_the_limit() -> None:
    from rmvm.mesh import limit_vertices

    v, f = perturbed_sphere()
    mesh = mesh_from_arrays(v, f, source="s.off")
    assert limit_vertices(mesh, None) is mesh
    assert limit_vertices(mesh, mesh.n_vertices) is mesh
    for n in (100, 150, mesh.n_vertices - 1):
        small = limit_vertices(mesh, n)
        assert n - 20 <= small.n_vertices <= n
        assert small.source == "s.off" and small.faces.shape[1] == 3


def test_duplicate_faces_first_occurrence_kept_as_by_unique() -> None:
    """The lexsort of face_repairs keeps what ``np.unique(axis=0, return_index=True)``
    keeps: the first face of each set with the same corners, in input order."""
    from rmvm.mesh import face_repairs

    rng = np.random.default_rng(0)
    faces = rng.integers(0, 30, size=(2000, 3))
    faces = np.concatenate([faces, faces[rng.permutation(2000)[:400]][:, [2, 0, 1]]])
    keep, _ = face_repairs(faces, np.ones(len(faces)))
    ok = np.flatnonzero((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
                        & (faces[:, 0] != faces[:, 2]))
    _, first = np.unique(np.sort(faces[ok], axis=1), axis=0, return_index=True)
    np.testing.assert_array_equal(keep, ok[np.sort(first)])
