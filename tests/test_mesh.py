"""Tests of rmvm.mesh (the Mesh container, validation/repairs) and rmvm.mesh_io (file loading)."""

from __future__ import annotations

import csv
import hashlib
import logging
from pathlib import Path

import numpy as np
import pytest
import trimesh

from rmvm._errors import MeshError
from rmvm.mesh import Mesh, Repair, mesh_from_arrays
from rmvm.mesh_io import load_mesh, mesh_file_format, mesh_formats

LOGGER = "rmvm.mesh"


# ----------------------------------------------------------------------------- helpers


def _sphere(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A perturbed icosphere with randomly permuted vertex numbering.

    Coordinates are float32-representable so that every format (PLY and STL store float32)
    round-trips them exactly.
    """
    rng = np.random.default_rng(seed)
    base = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(base.vertices) * (1.0 + 0.05 * rng.standard_normal((len(base.vertices), 1)))
    v = v.astype(np.float32).astype(np.float64)
    perm = rng.permutation(len(v))  # new index of old vertex i is inv[i]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    return v[perm], inv[np.asarray(base.faces)].astype(np.int64)


def _fmt(x: float) -> str:
    return repr(float(x))


def _write_off(path: Path, v: np.ndarray, polys) -> None:
    lines = ["OFF", f"{len(v)} {len(polys)} 0"]
    lines += [" ".join(_fmt(c) for c in row) for row in v]
    lines += [f"{len(p)} " + " ".join(str(int(i)) for i in p) for p in polys]
    path.write_text("\n".join(lines) + "\n")


def _write_obj(path: Path, v: np.ndarray, polys, *, uv_seams: bool = False) -> None:
    """OBJ; with ``uv_seams`` each face corner gets its own ``vt`` and a ``vn`` (seams)."""
    lines = ["# test", "mtllib missing.mtl", "o thing"]
    lines += ["v " + " ".join(_fmt(c) for c in row) for row in v]
    if uv_seams:
        n_corners = sum(len(p) for p in polys)
        rng = np.random.default_rng(1)
        lines += [f"vt {a:.6f} {b:.6f}" for a, b in rng.random((n_corners, 2))]
        lines += ["vn 0 0 1", "vn 0 1 0"]
        k = 0
        out = []
        for j, p in enumerate(polys):
            corners = []
            for i in p:
                k += 1
                corners.append(f"{int(i) + 1}/{k}/{1 + j % 2}")
            out.append("f " + " ".join(corners))
        lines += ["usemtl skin"] + out
    else:
        lines += ["f " + " ".join(str(int(i) + 1) for i in p) for p in polys]
    path.write_text("\n".join(lines) + "\n")


def _export(path: Path, v: np.ndarray, f: np.ndarray, **kw) -> None:
    t = trimesh.Trimesh(v, f, process=False)
    path.write_bytes(trimesh.exchange.ply.export_ply(t, **kw))


def _grid(nx: int = 4, ny: int = 4, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat (nx x ny)-vertex grid of 2 (nx-1)(ny-1) triangles, shifted along x."""
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="ij")
    v = np.column_stack([xs.ravel() + offset, ys.ravel(), np.zeros(nx * ny)])
    f = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            f += [[a, b, c], [a, c, d]]
    return v, np.array(f, dtype=np.int64)


# ----------------------------------------------------------------------------- Mesh


def test_mesh_arrays_are_readonly_and_typed():
    v, f = _sphere()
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
    v, f = _sphere()
    m = Mesh(v, f)
    v[0, 0] = 123.0
    assert m.vertices[0, 0] != 123.0
    assert v.flags.writeable  # the caller's array is untouched


def test_mesh_constructor_checks_shape_and_range():
    v, f = _sphere()
    with pytest.raises(MeshError, match="vertices must have shape"):
        Mesh(v[:, :2], f)
    with pytest.raises(MeshError, match="face indices must lie in"):
        Mesh(v[:10], f)


def test_area_and_vertex_areas():
    v, f = _grid(3, 3)  # a 2 x 2 square
    m = mesh_from_arrays(v, f)
    assert m.area == pytest.approx(4.0)
    va = m.vertex_areas()
    assert va.shape == (9,)
    assert va.sum() == pytest.approx(4.0)
    assert m.mean_edge_length() == pytest.approx((12 * 1.0 + 4 * np.sqrt(2)) / 16)
    assert m.face_areas().shape == (8,)


def test_digests():
    v, f = _sphere()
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
    v, f = _sphere()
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
    v, f = _sphere()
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
    v, f = _grid(4, 4)
    v = np.vstack([v, [[1.5, 0.0, 0.0]]])  # on the edge 0-1 .. collinear with 0 and 4
    extra = np.array([[0, 0, 5], [0, 4, 16]])  # repeated index; zero area (collinear)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v, np.vstack([f, extra]), components="all", source="deg.off")
    assert m.n_faces == len(f)
    assert np.array_equal(m.faces, f)
    assert any("removed 2 degenerate face" in r.getMessage() for r in caplog.records)
    assert any("deg.off" in r.getMessage() for r in caplog.records)


def test_tiny_but_valid_faces_kept(caplog):
    v, f = _grid(4, 4)
    m = mesh_from_arrays(v * 1e-8, f)  # the threshold is relative to the mean area
    assert m.n_faces == len(f)
    assert not caplog.records


def test_duplicate_faces_removed(caplog):
    v, f = _grid(4, 4)
    dup = np.vstack([f[:3], f[1, [2, 1, 0]], f[3:], f[5][None]])
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v, dup)
    assert np.array_equal(m.faces, f)
    assert any("removed 2 duplicate face" in r.getMessage() for r in caplog.records)


def test_unreferenced_vertex_removed_order_kept(caplog):
    v, f = _sphere()
    # insert an unused vertex in the middle: index 50
    v2 = np.vstack([v[:50], [[9.0, 9.0, 9.0]], v[50:]])
    f2 = np.where(f >= 50, f + 1, f)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v2, f2)
    assert np.array_equal(m.vertices, v)
    assert np.array_equal(m.faces, f)
    assert any("removed 1 unreferenced vertex" in r.getMessage() for r in caplog.records)


def _two_components() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    small_v, small_f = _grid(3, 3)
    big_v, big_f = _grid(5, 4, offset=10.0)
    v = np.vstack([small_v, big_v])
    f = np.vstack([small_f, big_f + len(small_v)])
    return v, f, big_v, big_f


def test_components_largest_kept(caplog):
    v, f, big_v, big_f = _two_components()
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = mesh_from_arrays(v, f, source="two.off")
    assert np.array_equal(m.vertices, big_v)
    assert np.array_equal(m.faces, big_f)
    msgs = [r.getMessage() for r in caplog.records]
    assert any("dropped 1 of 2 connected components" in s for s in msgs), msgs
    assert not any("unreferenced" in s for s in msgs)


def test_repairs_are_recorded_on_the_mesh():
    v, f, big_v, big_f = _two_components()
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
    v, f, _, _ = _two_components()
    with pytest.raises(MeshError, match="has 2 connected components") as ei:
        mesh_from_arrays(v, f, components="refuse", source="two.off")
    assert "two.off" in str(ei.value)
    m = mesh_from_arrays(v, f, components="all")
    assert m.n_vertices == len(v) and m.n_faces == len(f)


def test_min_vertices_after_repairs():
    v, f, _, _ = _two_components()
    with pytest.raises(MeshError, match="has 20 vertices, the spectrum needs at least 50"):
        mesh_from_arrays(v, f, min_vertices=50)


# ----------------------------------------------------------------------------- file round trips


@pytest.mark.parametrize("kind", ["off", "obj", "obj_uv_seams", "ply_binary", "ply_ascii"])
def test_roundtrip_keeps_vertex_order(tmp_path, kind):
    v, f = _sphere(seed=3)
    if kind == "off":
        path = tmp_path / "m.off"
        _write_off(path, v, f)
    elif kind == "obj":
        path = tmp_path / "m.obj"
        _write_obj(path, v, f)
    elif kind == "obj_uv_seams":
        path = tmp_path / "m.obj"
        _write_obj(path, v, f, uv_seams=True)
    else:
        path = tmp_path / "m.ply"
        _export(path, v, f, encoding=kind.split("_")[1])
    m = load_mesh(path)
    assert m.n_vertices == len(v)
    assert np.array_equal(m.vertices, v)
    assert np.array_equal(m.faces, f)
    assert m.source == str(path)


def test_obj_uv_seams_would_split_without_maintain_order(tmp_path):
    """Documents why load_mesh passes maintain_order=True: trimesh's default splits seams."""
    v, f = _sphere(seed=4)
    path = tmp_path / "m.obj"
    _write_obj(path, v, f, uv_seams=True)
    default = trimesh.load(path, process=False)
    assert len(default.vertices) > len(v)
    assert load_mesh(path).n_vertices == len(v)


@pytest.mark.parametrize("with_uv", [False, True])
def test_obj_several_materials_share_vertices(tmp_path, with_uv):
    """Several usemtl/o groups: trimesh returns a scene whose parts all carry the whole
    vertex list (without vt) or a prefix of it (with vt); load_mesh recombines them."""
    v, f = _sphere(seed=5)
    lines = ["mtllib none.mtl"] + ["v " + " ".join(_fmt(c) for c in row) for row in v]
    if with_uv:
        lines += [f"vt {a:.6f} {a:.6f}" for a in np.linspace(0.0, 1.0, 3 * len(f))]
    k = 0
    for j, chunk in enumerate(np.array_split(f, 3)):
        lines.append(f"o part{j}")
        lines.append(f"usemtl mat{j}")
        for tri in chunk:
            if with_uv:
                lines.append("f " + " ".join(f"{i + 1}/{k + c + 1}" for c, i in enumerate(tri)))
                k += 3
            else:
                lines.append("f " + " ".join(str(i + 1) for i in tri))
    path = tmp_path / "multi.obj"
    path.write_text("\n".join(lines) + "\n")
    m = load_mesh(path, components="refuse")
    assert np.array_equal(m.vertices, v)
    assert sorted(map(tuple, m.faces.tolist())) == sorted(map(tuple, f.tolist()))


def test_obj_unreferenced_vertex_dropped_with_warning(tmp_path, caplog):
    v, f = _sphere(seed=6)
    v2 = np.vstack([v[:10], [[5.0, 5.0, 5.0]], v[10:]])
    f2 = np.where(f >= 10, f + 1, f)
    path = tmp_path / "u.obj"
    _write_obj(path, v2, f2)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = load_mesh(path)
    assert np.array_equal(m.vertices, v)
    assert any("removed 1 unreferenced" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("ascii_", [False, True])
def test_stl_corners_merged_area_preserved(tmp_path, ascii_):
    v, f = _sphere(seed=7)
    t = trimesh.Trimesh(v, f, process=False)
    path = tmp_path / "m.stl"
    if ascii_:
        path.write_text(trimesh.exchange.stl.export_stl_ascii(t))
    else:
        path.write_bytes(trimesh.exchange.stl.export_stl(t))
    raw = trimesh.load(path, process=False)
    assert len(raw.vertices) == 3 * len(f)  # STL has no shared vertices
    m = load_mesh(path, components="refuse")
    # corners merged: the original vertex count, numbered by first appearance
    assert m.n_vertices == len(v)
    assert m.n_faces == len(f)
    assert m.area == pytest.approx(t.area, rel=1e-6)
    # same triangles as geometric sets
    tri_in = np.sort(v[f].reshape(len(f), -1), axis=0)
    tri_out = np.sort(m.vertices[m.faces].reshape(len(f), -1), axis=0)
    assert np.allclose(tri_in, tri_out, atol=1e-6)


def test_glb_roundtrip(tmp_path):
    v, f = _sphere(seed=8)
    path = tmp_path / "m.glb"
    trimesh.Trimesh(v, f, process=False).export(path)
    m = load_mesh(path)
    assert np.array_equal(m.vertices, v)
    assert np.array_equal(m.faces, f)


def test_pathlike_and_uppercase_extension(tmp_path):
    v, f = _sphere()
    path = tmp_path / "UPPER.OFF"
    _write_off(path, v, f)
    assert load_mesh(path).n_vertices == len(v)
    assert load_mesh(str(path)).n_vertices == len(v)


@pytest.mark.parametrize("suffix", ["off", "obj", "ply"])
def test_quads_load_as_two_triangles(tmp_path, suffix):
    v, _ = _grid(4, 3)
    quads = [
        [i * 3 + j, (i + 1) * 3 + j, (i + 1) * 3 + j + 1, i * 3 + j + 1]
        for i in range(3)
        for j in range(2)
    ]
    path = tmp_path / f"quads.{suffix}"
    if suffix == "off":
        _write_off(path, v, quads)
    elif suffix == "obj":
        _write_obj(path, v, quads)
    else:
        header = [
            "ply",
            "format ascii 1.0",
            f"element vertex {len(v)}",
            "property double x",
            "property double y",
            "property double z",
            f"element face {len(quads)}",
            "property list uchar int vertex_indices",
            "end_header",
        ]
        body = [" ".join(_fmt(c) for c in row) for row in v]
        body += ["4 " + " ".join(map(str, q)) for q in quads]
        path.write_text("\n".join(header + body) + "\n")
    m = load_mesh(path)
    assert m.n_faces == 2 * len(quads)
    assert m.n_vertices == len(v)
    assert m.area == pytest.approx(3.0 * 2.0)
    # every triangle lies inside one quad
    tri_sets = {frozenset(t) for t in m.faces.tolist()}
    for q in quads:
        inside = [t for t in tri_sets if t <= set(q)]
        assert len(inside) == 2


def test_mixed_polygon_off(tmp_path):
    v, _ = _grid(3, 2)  # 6 vertices: (0,0) (0,1) (1,0) (1,1) (2,0) (2,1)
    path = tmp_path / "mixed.off"
    _write_off(path, v, [[0, 2, 3, 1], [2, 4, 5], [2, 5, 3]])
    m = load_mesh(path)
    assert m.n_faces == 4
    assert m.area == pytest.approx(2.0)


# ----------------------------------------------------------------------------- file errors


def _check_error(exc: pytest.ExceptionInfo, path: Path, fragment: str) -> None:
    msg = str(exc.value)
    assert isinstance(exc.value, MeshError)
    assert path.name in msg, msg
    assert fragment in msg, msg
    assert exc.value.source == str(path)


def test_missing_file(tmp_path):
    path = tmp_path / "nope.off"
    with pytest.raises(MeshError) as ei:
        load_mesh(path)
    _check_error(ei, path, "does not exist")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.off"
    path.write_text("")
    with pytest.raises(MeshError) as ei:
        load_mesh(path)
    _check_error(ei, path, "file is empty")


def test_directory(tmp_path):
    path = tmp_path / "dir.off"
    path.mkdir()
    with pytest.raises(MeshError) as ei:
        load_mesh(path)
    _check_error(ei, path, "is a directory")


def test_unknown_extension(tmp_path):
    path = tmp_path / "mesh.xyz123"
    path.write_text("hello")
    with pytest.raises(MeshError) as ei:
        load_mesh(path)
    _check_error(ei, path, "unknown mesh file extension '.xyz123'")


@pytest.mark.parametrize(
    "name, content",
    [
        ("garbage.off", b"hello world\nthis is not a mesh\n"),
        ("garbage.ply", bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8))),
        ("garbage.stl", bytes(np.random.default_rng(1).integers(0, 256, 301, dtype=np.uint8))),
        ("garbage.glb", b"glTF\x02\x00\x00\x00garbage"),
        ("trunc.off", b"OFF\n10 5 0\n0 0 0\n"),
    ],
)
def test_unreadable_content(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(MeshError) as ei:
        load_mesh(path)
    _check_error(ei, path, "cannot be read as a mesh")


@pytest.mark.parametrize(
    "name, text, fragment",
    [
        ("lorem.obj", "lorem ipsum\n", "contains no triangle faces"),
        ("points.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n", "contains no triangle faces"),
        (
            "range.off",
            "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 7\n",
            "cannot be read as a mesh",
        ),
        (
            "range.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 9\n",
            "cannot be read as a mesh",
        ),
        (
            "nan.off",
            "OFF\n4 2 0\n0 0 0\n1 0 nan\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n",
            "1 non-finite coordinate value",
        ),
        ("tri.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "has 3 vertices"),
        (
            "flat.off",
            "OFF\n4 2 0\n0 0 0\n1 0 0\n2 0 0\n3 0 0\n3 0 1 2\n3 1 2 3\n",
            "all 2 faces are degenerate",
        ),
    ],
)
def test_invalid_content(tmp_path, name, text, fragment):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MeshError) as ei:
        load_mesh(path)
    _check_error(ei, path, fragment)


def test_two_component_file(tmp_path, caplog):
    v, f, big_v, _ = _two_components()
    path = tmp_path / "two.off"
    _write_off(path, v, f)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        m = load_mesh(path)
    assert np.array_equal(m.vertices, big_v)
    assert any(
        "two.off" in r.getMessage() and "dropped 1" in r.getMessage() for r in caplog.records
    )
    with pytest.raises(MeshError) as ei:
        load_mesh(path, components="refuse")
    _check_error(ei, path, "has 2 connected components")


def test_formats():
    fmts = mesh_formats()
    assert {"off", "obj", "ply", "stl", "glb"} <= fmts
    assert "xyz" not in fmts
    assert mesh_file_format("a/b/Shape.PLY") == "ply"
    assert mesh_file_format("x.txt") is None


# ----------------------------------------------------------------------------- real data


def test_real_faust_mesh(data_dir):
    root = data_dir / "faust_5k"
    with open(root / "labels.csv", newline="") as fh:
        row = next(r for r in csv.DictReader(fh) if r["path"] == "vtx_5k/tr_reg_000.off")
    m = load_mesh(root / row["path"])
    assert m.n_vertices == int(row["n_vertices"])
    assert m.n_faces == int(row["n_faces"])
    # faces_md5_10: first 10 hex digits of the md5 of the int64 face array, file order
    digest = hashlib.md5(np.ascontiguousarray(m.faces, dtype="<i8").tobytes()).hexdigest()
    assert digest[:10] == row["faces_md5_10"]
    assert m.area > 0
    assert np.isfinite(m.vertices).all()
