"""Tests of rmvm.mesh_io: file formats, header checks, loading with vertex order kept."""

from __future__ import annotations

import csv
import hashlib
import logging
from pathlib import Path

import numpy as np
import pytest
import trimesh
from helpers import grid_arrays, perturbed_sphere, two_component_arrays

from rmvm._errors import MeshError
from rmvm.mesh_io import load_mesh, mesh_file_format, mesh_formats

LOGGER = "rmvm.mesh"

# ----------------------------------------------------------------------------- helpers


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


@pytest.mark.parametrize("kind", ["off", "obj", "obj_uv_seams", "ply_binary", "ply_ascii"])
def test_roundtrip_keeps_vertex_order(tmp_path, kind):
    v, f = perturbed_sphere(seed=3)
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
    v, f = perturbed_sphere(seed=4)
    path = tmp_path / "m.obj"
    _write_obj(path, v, f, uv_seams=True)
    default = trimesh.load(path, process=False)
    assert len(default.vertices) > len(v)
    assert load_mesh(path).n_vertices == len(v)


@pytest.mark.parametrize("with_uv", [False, True])
def test_obj_several_materials_share_vertices(tmp_path, with_uv):
    """Several usemtl/o groups: trimesh returns a scene whose parts all carry the whole
    vertex list (without vt) or a prefix of it (with vt); load_mesh recombines them."""
    v, f = perturbed_sphere(seed=5)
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
    v, f = perturbed_sphere(seed=6)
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
    v, f = perturbed_sphere(seed=7)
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
    v, f = perturbed_sphere(seed=8)
    path = tmp_path / "m.glb"
    trimesh.Trimesh(v, f, process=False).export(path)
    m = load_mesh(path)
    assert np.array_equal(m.vertices, v)
    assert np.array_equal(m.faces, f)


def test_pathlike_and_uppercase_extension(tmp_path):
    v, f = perturbed_sphere()
    path = tmp_path / "UPPER.OFF"
    _write_off(path, v, f)
    assert load_mesh(path).n_vertices == len(v)
    assert load_mesh(str(path)).n_vertices == len(v)


@pytest.mark.parametrize("suffix", ["off", "obj", "ply"])
def test_quads_load_as_two_triangles(tmp_path, suffix):
    v, _ = grid_arrays(4, 3)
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
    v, _ = grid_arrays(3, 2)  # 6 vertices: (0,0) (0,1) (1,0) (1,1) (2,0) (2,1)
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
    v, f, big_v, _ = two_component_arrays()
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


# -- the plain OFF reader (numpy, without importing trimesh) -----------------------------
@pytest.mark.parametrize("header", ["OFF\n{nv} {nf} 0\n", "# made by hand\nOFF\n{nv} {nf}\n",
                                    "OFF {nv} {nf} 0\n"])
def test_plain_off_reader_gives_trimesh_arrays(tmp_path: Path, header: str) -> None:
    from rmvm.mesh_io import _plain_off_arrays, read_mesh_arrays

    v, f = perturbed_sphere()
    path = tmp_path / "m.off"
    body = "".join(f"{_fmt(x)} {_fmt(y)} {_fmt(z)}\n" for x, y, z in v)
    body += "".join(f"3 {a} {b} {c}\n" for a, b, c in f)
    path.write_text(header.format(nv=len(v), nf=len(f)) + body)
    plain = _plain_off_arrays(path)
    assert plain is not None
    ref = trimesh.load(str(path), file_type="off", process=False, maintain_order=True)
    assert np.array_equal(plain[0], ref.vertices) and plain[0].dtype == np.float64
    assert np.array_equal(plain[1], ref.faces) and plain[1].shape == (len(f), 3)
    got = read_mesh_arrays(path)
    assert np.array_equal(got[0], ref.vertices) and np.array_equal(got[1], ref.faces)


def test_plain_off_reader_leaves_other_off_files_to_trimesh(tmp_path: Path) -> None:
    from rmvm.mesh_io import _plain_off_arrays

    v, _ = grid_arrays(2, 2)
    cases = {"quad": "OFF\n4 1 0\n" + "".join(f"{x} {y} {z}\n" for x, y, z in v[:4])
             + "4 0 1 3 2\n",
             "colour": "COFF\n3 1 0\n0 0 0 1 1 1 1\n1 0 0 1 1 1 1\n0 1 0 1 1 1 1\n3 0 1 2\n",
             "face colour": "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2 255 0 0\n"}
    for name, text in cases.items():
        path = tmp_path / f"{name.replace(' ', '_')}.off"
        path.write_text(text)
        assert _plain_off_arrays(path) is None, name
    # and read_mesh_arrays still reads them (through trimesh): the quad as two triangles
    from rmvm.mesh_io import read_mesh_arrays

    assert read_mesh_arrays(tmp_path / "quad.off")[1].shape == (2, 3)
