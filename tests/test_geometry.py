import numpy as np
import trimesh

from rmvm.geometry import (
    boundary_loops,
    edge_graph,
    fill_holes,
    mean_edge_length,
    roughness,
    topology,
    unique_edges,
    vertex_areas,
    vertex_components,
)


def _two_triangles():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [6, 5, 5], [5, 6, 5], [9, 9, 9.0]])
    f = np.array([[0, 1, 2], [3, 4, 5]])
    return v, f


def test_edge_graph_is_symmetric_with_edge_lengths():
    v, f = _two_triangles()
    g = edge_graph(v, f)
    assert g.shape == (7, 7) and abs(g - g.T).max() == 0
    assert g.nnz == 12
    assert g[0, 1] == 1.0 and g[1, 2] == np.sqrt(2)
    # a zero-length edge stays an edge
    v0 = v.copy()
    v0[1] = v0[0]
    assert edge_graph(v0, f)[0, 1] > 0


def test_vertex_components_counts_isolated_vertices():
    v, f = _two_triangles()
    n, labels = vertex_components(len(v), f)
    assert n == 3
    assert labels[0] == labels[1] == labels[2] != labels[3] == labels[4] == labels[5]
    assert labels[6] not in labels[:6]


def test_areas_and_edges():
    v, f = _two_triangles()
    np.testing.assert_allclose(vertex_areas(v, f).sum(), 1.0)
    assert len(unique_edges(f)) == 6
    np.testing.assert_allclose(mean_edge_length(v, f), (2 + np.sqrt(2)) / 3)


def _sphere_with_holes(centres: np.ndarray, radius: float = 0.35):
    """An icosphere (642 vertices) without the faces whose centroid lies within ``radius``
    of one of the unit ``centres``: one hole per centre."""
    s = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    fc = v[f].mean(axis=1)
    cut = np.zeros(len(f), dtype=bool)
    for c in centres:
        cut |= np.linalg.norm(fc - c, axis=1) < radius
    return v, f[~cut]


def _directed_edges(f: np.ndarray) -> set[tuple[int, int]]:
    return {(int(a), int(b)) for a, b in np.concatenate([f[:, [0, 1]], f[:, [1, 2]],
                                                          f[:, [2, 0]]])}


def test_boundary_loops_follow_the_faces_and_fill_holes_closes_them_consistently():
    centres = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0]])
    v, f = _sphere_with_holes(centres)
    loops = boundary_loops(f)
    assert len(loops) == 3
    directed = _directed_edges(f)
    for loop in loops:
        ring = np.linalg.norm(v[loop].mean(axis=0))  # each loop is around one centre
        assert 0.8 < ring < 1.0
        for a, b in zip(loop, np.roll(loop, -1), strict=True):
            assert (int(a), int(b)) in directed and (int(b), int(a)) not in directed
    v2, f2, n = fill_holes(v, f)
    assert n == 3 and len(v2) == len(v) + 3 and len(f2) == len(f) + sum(map(len, loops))
    np.testing.assert_array_equal(v2[:len(v)], v)
    np.testing.assert_array_equal(f2[:len(f)], f)
    assert boundary_loops(f2) == []
    # closed and consistently oriented: every directed edge once, with its opposite
    d2 = np.concatenate([f2[:, [0, 1]], f2[:, [1, 2]], f2[:, [2, 0]]])
    assert len({tuple(e) for e in d2.tolist()}) == len(d2)
    assert _directed_edges(f2) == {(b, a) for a, b in _directed_edges(f2)}
    # a sphere again: Euler characteristic 2
    assert len(np.unique(f2)) - len(unique_edges(f2)) + len(f2) == 2


def test_fill_holes_leaves_a_closed_mesh_alone():
    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    v2, f2, n = fill_holes(v, f)
    assert n == 0 and v2 is v and f2 is f
    assert boundary_loops(f) == []


def test_faces_of_opposite_windings_make_no_boundary():
    # A closed sphere with one face's winding flipped (as vertex clustering leaves some):
    # the half-edges of that face have no opposite, but every edge has two faces, so there
    # is no hole. The old rule saw a 3-vertex loop there and "filled" it with a copy of the
    # face, a duplicate face on non-manifold edges.
    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64).copy()
    f[7] = f[7, ::-1]
    assert boundary_loops(f) == []
    v2, f2, n = fill_holes(v, f)
    assert n == 0 and v2 is v and f2 is f


def test_a_slit_is_left_open():
    # Remove one face of a sphere and move one of its corners onto the midpoint of the
    # opposite edge: the hole it leaves encloses no area (as when a degenerate face was
    # dropped). Its patch would be a zero-area triangle, whose cotangents are unbounded, so
    # the loop stays open; a round hole beside it is still filled.
    s = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(s.vertices).copy(), np.asarray(s.faces, dtype=np.int64)
    a, b, c = f[0]
    v[c] = 0.5 * (v[a] + v[b])
    round_hole = np.linalg.norm(v[f].mean(axis=1) - [0, 0, 1.0], axis=1) < 0.25
    keep = np.ones(len(f), dtype=bool)
    keep[0] = False
    keep &= ~round_hole
    f = f[keep]
    assert len(boundary_loops(f)) == 2
    v2, f2, n = fill_holes(v, f)
    assert n == 1 and len(v2) == len(v) + 1
    loops = boundary_loops(f2)
    assert len(loops) == 1 and sorted(loops[0].tolist()) == sorted([a, b, c])


def test_unique_edges_are_sorted_unique_pairs():
    faces = np.array([[0, 1, 2], [2, 1, 3], [3, 4, 2]])
    np.testing.assert_array_equal(unique_edges(faces),
                                  [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3], [2, 4], [3, 4]])
    assert unique_edges(np.zeros((0, 3), dtype=np.int64)).shape == (0, 2)


def test_topology_counts_loops_glued_edges_and_handles():
    sphere = trimesh.creation.icosphere(2)
    torus = trimesh.creation.torus(1.0, 0.3)
    assert topology(len(sphere.vertices), sphere.faces) == {
        "boundary_loops": 0, "nonmanifold_edges": 0, "genus": 0}
    assert topology(len(torus.vertices), torus.faces)["genus"] == 1
    # two caps cut off the sphere: two loops, still genus 0 (an annulus)
    z = sphere.vertices[sphere.faces].mean(axis=1)[:, 2]
    band = sphere.faces[np.abs(z) < 0.5]
    assert topology(len(sphere.vertices), band) == {
        "boundary_loops": 2, "nonmanifold_edges": 0, "genus": 0}
    # a third triangle on one edge: non-manifold, genus undefined
    fan = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    assert topology(5, fan) == {"boundary_loops": 1, "nonmanifold_edges": 1, "genus": None}
    # two spheres: two components, genus 0 in all
    f2 = np.concatenate([sphere.faces, sphere.faces + len(sphere.vertices)])
    assert topology(2 * len(sphere.vertices), f2)["genus"] == 0


def test_roughness_is_the_median_angle_between_neighbouring_faces():
    box = trimesh.creation.box()
    # 12 triangles: 6 diagonals inside flat sides (0 degrees), 12 cube edges (90)
    assert roughness(box.vertices, box.faces) == 90.0
    flat = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    assert roughness(flat, np.array([[0, 1, 2], [0, 2, 3]])) == 0.0
    assert roughness(flat, np.array([[0, 1, 2]])) == 0.0  # no edge of two faces
    # finer spheres turn by less between faces; vertex noise does not go away
    coarse, fine = trimesh.creation.icosphere(2), trimesh.creation.icosphere(4)
    assert roughness(fine.vertices, fine.faces) < 0.3 * roughness(coarse.vertices, coarse.faces)
    rng = np.random.default_rng(0)
    edge = mean_edge_length(fine.vertices, fine.faces)
    noisy = fine.vertices * (1 + 0.3 * edge * rng.standard_normal((len(fine.vertices), 1)))
    assert roughness(noisy, fine.faces) > 4 * roughness(fine.vertices, fine.faces)
