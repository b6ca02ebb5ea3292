"""``as_mesh``: meshes of other libraries (trimesh, meshio) and ``(vertices, faces)`` pairs
get the validation and repairs of files, and the same spectrum as the file of the same mesh."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from rmvm import MeshError, RMVMClassifier, compute_spectrum, load_mesh
from rmvm.damage import DamageSettings, damage_profile
from rmvm.mesh_io import as_mesh
from rmvm.synthetic import make_collection


def _write_off(path, vertices, faces):
    with open(path, "w", encoding="ascii") as fh:
        fh.write(f"OFF\n{len(vertices)} {len(faces)} 0\n")
        np.savetxt(fh, vertices, fmt="%.17g")
        for f in faces:
            fh.write(f"{len(f)} " + " ".join(str(int(i)) for i in f) + "\n")


@pytest.fixture(scope="module")
def damaged_arrays():
    """A synthetic body with one unreferenced vertex and one duplicated face appended."""
    shape = make_collection(1, 1, seed=0, n_vertices=(300, 300))[0]
    vertices = np.vstack([shape.vertices, [[5.0, 5.0, 5.0]]])
    faces = np.vstack([shape.faces, shape.faces[:1, ::-1]])
    return vertices, faces, len(shape.vertices), len(shape.faces)


@pytest.fixture(scope="module")
def from_file(damaged_arrays, tmp_path_factory):
    vertices, faces, *_ = damaged_arrays
    path = tmp_path_factory.mktemp("interop") / "body.off"
    _write_off(path, vertices, faces)
    return load_mesh(path)


def _objects(vertices, faces):
    objs = {"pair": (vertices, faces), "list pair": [vertices.tolist(), faces.tolist()],
            "trimesh": trimesh.Trimesh(vertices, faces, process=False)}
    meshio = _meshio()
    if meshio is not None:
        objs["meshio"] = meshio.Mesh(vertices, [("triangle", faces)])
    return objs


def _meshio():
    try:
        import meshio
    except ImportError:
        return None
    return meshio


def test_every_object_gets_the_repairs_of_the_file(damaged_arrays, from_file):
    vertices, faces, n_clean, f_clean = damaged_arrays
    assert from_file.n_vertices == n_clean and from_file.n_faces == f_clean
    assert [r.kind for r in from_file.repairs] == ["duplicate_faces", "unreferenced_vertices"]
    for name, obj in _objects(vertices, faces).items():
        mesh = as_mesh(obj)
        assert mesh.digest() == from_file.digest(), name
        assert mesh.repairs == from_file.repairs, name
        np.testing.assert_array_equal(mesh.vertices, from_file.vertices)


def test_every_object_gives_the_spectrum_of_the_file(damaged_arrays, from_file):
    vertices, faces, *_ = damaged_arrays
    ref = compute_spectrum(from_file, n_eigs=8)
    objects = _objects(vertices, faces)
    assert "meshio" in objects or _meshio() is None
    for name, obj in objects.items():
        spec = compute_spectrum(obj, n_eigs=8)
        np.testing.assert_array_equal(spec.eigenvalues, ref.eigenvalues, err_msg=name)
        np.testing.assert_array_equal(spec.eigenvectors, ref.eigenvectors, err_msg=name)
        assert spec.faces_digest == ref.faces_digest


def test_trimesh_source_is_the_file_it_was_loaded_from(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    path = tmp_path / "tetra.off"
    _write_off(path, v, f)
    loaded = trimesh.load(path, process=False)
    assert as_mesh(loaded).source == str(path)
    assert as_mesh(loaded, source="mine").source == "mine"
    assert as_mesh(trimesh.Trimesh(v, f, process=False)).source is None
    scene = trimesh.Scene([trimesh.Trimesh(v, f, process=False)])
    assert as_mesh(scene).n_faces == 4


def _triangles(mesh):
    """The oriented triangles, each started at its lowest index, sorted."""
    return sorted(tuple(np.roll(f, -int(np.argmin(f))).tolist()) for f in mesh.faces)


def test_polygons_are_fan_triangulated_as_in_files(tmp_path):
    # a unit cube of six quads: 8 vertices, 12 triangles after the fan split (0 i i+1); a
    # file's quads are split by trimesh, which lists the triangles in another order
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    quads = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6],
                      [0, 2, 6, 4], [1, 5, 7, 3]])
    path = tmp_path / "cube.off"
    _write_off(path, v, quads)
    ref = load_mesh(path)
    assert ref.n_faces == 12
    mesh = as_mesh((v, quads))
    assert _triangles(mesh) == _triangles(ref)
    np.testing.assert_array_equal(mesh.faces[:2], [[0, 1, 3], [0, 3, 2]])
    assert [(r.kind, r.count) for r in mesh.repairs] == [("triangulated_polygons", 6)]
    np.testing.assert_allclose(compute_spectrum(mesh, n_eigs=4).eigenvalues,
                               compute_spectrum(ref, n_eigs=4).eigenvalues, rtol=1e-10)
    meshio = _meshio()
    if meshio is None:
        pytest.skip("meshio is not installed")
    np.testing.assert_array_equal(as_mesh(meshio.Mesh(v, [("quad", quads)])).faces, mesh.faces)
    # triangles and quads in two blocks: quads split in place, block order kept
    tris = np.array([[0, 1, 3], [0, 3, 2]])
    mixed = as_mesh(meshio.Mesh(v, [("triangle", tris), ("quad", quads[1:])]))
    np.testing.assert_array_equal(mixed.faces, as_mesh((v, list(tris) + list(quads[1:]))).faces)


def test_meshio_cells_other_than_surfaces(caplog):
    meshio = _meshio()
    if meshio is None:
        pytest.skip("meshio is not installed")
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    tris = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with caplog.at_level(logging.WARNING, logger="rmvm.mesh_io"):
        mesh = as_mesh(meshio.Mesh(v, [("triangle", tris), ("line", [[0, 1]])]))
    assert mesh.n_faces == 4
    assert "ignored 1 cell block of types line" in caplog.text
    with pytest.raises(MeshError, match="no triangle, quad or polygon cells .*tetra"):
        as_mesh(meshio.Mesh(v, [("tetra", [[0, 1, 2, 3]])]))


def test_validation_errors_are_those_of_arrays():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]])
    with pytest.raises(MeshError, match="^<array>: "):
        as_mesh((v, [[0, 1, 2], [0, 1, 3]]))
    with pytest.raises(MeshError, match="out of range|must lie in"):
        as_mesh((np.zeros((4, 3)) + np.eye(4, 3), [[0, 1, 7]]))


@pytest.mark.parametrize("obj, named", [
    (3, "int"), ("mesh.off", "str"), ({"vertices": 1}, "dict"),
    (np.zeros((4, 3)), "numpy.ndarray"), ((np.zeros((4, 3)),), "tuple"),
])
def test_anything_else_is_a_type_error_naming_it(obj, named):
    with pytest.raises(TypeError, match=f"cannot make a mesh of a {named}: expected"):
        as_mesh(obj)
    with pytest.raises(TypeError):
        compute_spectrum(obj)


def test_a_path_is_pointed_to_load_mesh():
    with pytest.raises(TypeError, match=r"rmvm\.load_mesh"):
        as_mesh("mesh.off")


@pytest.fixture(scope="module")
def small_collection():
    shapes = make_collection(2, 3, seed=0, n_vertices=(250, 300))
    return [(s.vertices, s.faces) for s in shapes], [s.label for s in shapes]


def test_classifier_takes_pairs_and_trimesh_like_meshes(small_collection):
    pairs, labels = small_collection
    params = dict(n_eigs=6, matching="sampled", n_samples=60, eigen_model="pooled")
    meshes = [as_mesh(p) for p in pairs]
    clf = RMVMClassifier(**params).fit(meshes[1:], labels[1:])
    twin = RMVMClassifier(**params).fit(pairs[1:], labels[1:])
    query = [trimesh.Trimesh(*pairs[0], process=False)]
    expected = clf.decision_function(meshes[:1])
    np.testing.assert_array_equal(twin.decision_function(meshes[:1]), expected)
    np.testing.assert_array_equal(clf.decision_function(query), expected)
    np.testing.assert_array_equal(clf.decision_function(pairs[:1]), expected)
    assert list(clf.predict(query)) == list(clf.predict(meshes[:1]))
    order, _ = clf.rank(pairs, labels[0])
    assert list(order) == list(clf.rank(meshes, labels[0])[0])
    with pytest.raises(TypeError, match="item 0 of X is a ndarray.*wrap a single mesh"):
        clf.predict(pairs[0])


def test_damage_profile_takes_a_pair(small_collection):
    pairs, _ = small_collection
    settings = DamageSettings(n_copies=2, n_vertices=200)
    expected = damage_profile(as_mesh(pairs[0]), damage=settings)
    np.testing.assert_array_equal(damage_profile(pairs[0], damage=settings), expected)
