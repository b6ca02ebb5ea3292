"""A corpus of bad mesh files, generated here (seeded): each gives a specific error or a
documented repair from ``load_mesh`` / ``compute_spectrum``, a report from ``diagnose``,
and a named failure — never a traceback — from ``rmvm check`` and ``rmvm spectrum``."""

from __future__ import annotations

import json
import logging
import re
import time
import tracemalloc
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import trimesh
from helpers import bumpy_ellipsoid, concat_arrays
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from threadpoolctl import threadpool_limits

from rmvm._errors import MeshError, SpectrumError
from rmvm.cli import main
from rmvm.diagnosis import diagnose
from rmvm.mesh import mesh_from_arrays
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import compute_spectrum

P = 20  # n_eigs everywhere: loading in a batch needs P + 2 vertices



@pytest.fixture(autouse=True)
def _one_blas_thread():
    """Tiny dense eigenproblems: threads only cost (a lot, on a busy machine)."""
    with threadpool_limits(1):
        yield


# ----------------------------------------------------------------------------- writers


def _num(x: float) -> str:
    return repr(float(x))


def off_bytes(v: np.ndarray, f: np.ndarray, counts: tuple[int, int] | None = None) -> bytes:
    nv, nf = counts if counts is not None else (len(v), len(f))
    lines = ["OFF", f"{nv} {nf} 0"]
    lines += [" ".join(_num(x) for x in row) for row in v]
    lines += ["3 " + " ".join(str(int(i)) for i in row) for row in f]
    return ("\n".join(lines) + "\n").encode()


def obj_bytes(v: np.ndarray, f: np.ndarray, *, relative: bool = False) -> bytes:
    lines = ["v " + " ".join(_num(x) for x in row) for row in v]
    for row in f:  # every vertex is written before the faces: -1 is the last one
        idx = [int(i) - len(v) if relative else int(i) + 1 for i in row]
        lines.append("f " + " ".join(str(i) for i in idx))
    return ("\n".join(lines) + "\n").encode()


def _ply_header(fmt: str, nv: int, nf: int, scalar: str) -> bytes:
    return (
        f"ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty {scalar} x\n"
        f"property {scalar} y\nproperty {scalar} z\nelement face {nf}\n"
        "property list uchar int vertex_indices\nend_header\n"
    ).encode()


def ply_binary_bytes(v: np.ndarray, f: np.ndarray, counts: tuple[int, int] | None = None) -> bytes:
    nv, nf = counts if counts is not None else (len(v), len(f))
    rec = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"], rec["i"] = 3, f
    return (_ply_header("binary_little_endian", nv, nf, "double")
            + np.asarray(v, dtype="<f8").tobytes() + rec.tobytes())


def ply_ascii_bytes(v: np.ndarray, f: np.ndarray, counts: tuple[int, int] | None = None) -> bytes:
    nv, nf = counts if counts is not None else (len(v), len(f))
    body = "".join(" ".join(_num(x) for x in row) + "\n" for row in v)
    body += "".join("3 " + " ".join(str(int(i)) for i in row) + "\n" for row in f)
    return _ply_header("ascii", nv, nf, "double") + body.encode()


def stl_binary_bytes(v: np.ndarray, f: np.ndarray, count: int | None = None) -> bytes:
    rec = np.zeros(len(f), dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = v[f]
    n = len(f) if count is None else count
    return b"\0" * 80 + np.uint32(n).tobytes() + rec.tobytes()


# ----------------------------------------------------------------------------- meshes


def good_mesh() -> tuple[np.ndarray, np.ndarray]:
    """162 vertices, no symmetry (simple eigenvalues), coordinates of order 1."""
    m = bumpy_ellipsoid(subdivisions=2)
    return np.array(m.vertices), np.array(m.faces)


def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=0)
    return np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)


def triangles(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` disjoint triangles of the same size at seeded positions."""
    base = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    v = (base[None] + rng.uniform(-50, 50, size=(n, 1, 3))).reshape(-1, 3)
    return v, np.arange(3 * n).reshape(n, 3)


def fan() -> tuple[np.ndarray, np.ndarray]:
    """Three triangles on the edge 0-1."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1.0]])
    return v, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])


def with_fin() -> tuple[np.ndarray, np.ndarray]:
    """The good mesh with a third triangle on one edge (one non-manifold edge)."""
    v, f = good_mesh()
    a, b = f[0, 0], f[0, 1]
    tip = (v[a] + v[b]) / 2 + 0.3 * (v[a] + v[b])
    return np.vstack([v, tip]), np.vstack([f, [a, b, len(v)]])


def pinched() -> tuple[np.ndarray, np.ndarray]:
    """Two copies of the good mesh glued at one vertex (a non-manifold vertex)."""
    v, f = good_mesh()
    top = int(np.argmax(v[:, 2]))
    mirror = v.copy()
    mirror[:, 2] = 2 * v[top, 2] - mirror[:, 2]
    keep = np.arange(len(v)) != top
    new_index = np.full(len(v), -1)
    new_index[keep] = len(v) + np.arange(len(v) - 1)
    new_index[top] = top
    return np.vstack([v, mirror[keep]]), np.vstack([f, new_index[f][:, ::-1]])


def soup() -> tuple[np.ndarray, np.ndarray]:
    """The good mesh with every face on its own three (duplicated) vertices."""
    v, f = good_mesh()
    return v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3)


def _nan_at(i: int, j: int, value: float) -> Callable[[np.random.Generator], bytes]:
    def build(rng: np.random.Generator) -> bytes:
        v, f = good_mesh()
        v[i, j] = value
        return off_bytes(v, f)
    return build


def _garbage(n: int) -> Callable[[np.random.Generator], bytes]:
    return lambda rng: bytes(rng.integers(0, 256, n, dtype=np.uint8))


# ----------------------------------------------------------------------------- the corpus


@dataclass(frozen=True)
class Case:
    """One bad input.

    ``load``: (error class, regex) that ``load_mesh(path)`` raises, or None when it loads;
    ``spectrum``: the same for ``compute_spectrum(mesh, n_eigs=P)`` of a loaded mesh;
    ``usable``: whether ``rmvm spectrum -p P`` (loading with P + 2 vertices) succeeds;
    ``report``: fields ``diagnose(path)`` must give.
    """

    name: str
    filename: str
    build: Callable[[np.random.Generator], bytes]
    load: tuple[type[Exception], str] | None
    spectrum: tuple[type[Exception], str] | None = None
    usable: bool = False
    report: dict = field(default_factory=dict)


def _unreadable(fragment: str) -> tuple[type[Exception], str]:
    return MeshError, "cannot be read as a mesh: " + fragment


GOOD_V, GOOD_F = good_mesh()
NV, NF = len(GOOD_V), len(GOOD_F)  # 162, 320

CASES = [
    Case("empty_file", "empty.off", lambda rng: b"",
         (MeshError, "file is empty"), report={"readable": False}),
    Case("truncated_binary_ply", "truncated.ply",
         lambda rng: ply_binary_bytes(GOOD_V, GOOD_F)[:3000],
         _unreadable(rf"PLY header declares {NV} vertex elements and {NF} face elements, "
                     r"which needs at least \d+ bytes of binary_little_endian data, but only "
                     r"\d+ bytes follow the header \(truncated file"),
         report={"readable": False}),
    Case("garbage_off", "garbage.off", _garbage(4096),
         _unreadable(r"contains binary data \(NUL bytes\), not a text OFF file"),
         report={"readable": False}),
    Case("garbage_ply", "garbage.ply", _garbage(4096),
         _unreadable("no 'ply' magic number at the start: not a PLY file"),
         report={"readable": False}),
    Case("garbage_obj", "garbage.obj", _garbage(4096),
         _unreadable(r"contains binary data \(NUL bytes\), not a text OBJ file"),
         report={"readable": False}),
    Case("garbage_stl", "garbage.stl", _garbage(4096),
         _unreadable(r"binary STL header declares \d+ triangles \(\d+ bytes\), but the file "
                     r"has 4096 bytes; not an ASCII STL either"),
         report={"readable": False}),
    Case("garbage_text_off", "text.off", lambda rng: b"hello world\nnot a mesh\n",
         _unreadable("no OFF header: the file starts with 'hello world'"),
         report={"readable": False}),
    Case("ply_named_off", "wrong_extension.off", lambda rng: ply_binary_bytes(GOOD_V, GOOD_F),
         _unreadable(r"contains binary data \(NUL bytes\), not a text OFF file"),
         report={"readable": False}),
    Case("off_named_ply", "wrong_extension.ply", lambda rng: off_bytes(GOOD_V, GOOD_F),
         _unreadable("no 'ply' magic number"), report={"readable": False}),
    Case("off_more_vertices_declared", "more_declared.off",
         lambda rng: off_bytes(GOOD_V, GOOD_F, counts=(NV + 10, NF)),
         _unreadable(rf"OFF header declares {NV + 10} vertices and {NF} faces "
                     rf"\({NV + 10 + NF} lines\) but {NV + NF} data lines follow it "
                     r"\(truncated file, or the counts are wrong\)"),
         report={"readable": False}),
    Case("off_fewer_vertices_declared", "fewer_declared.off",
         lambda rng: off_bytes(GOOD_V, GOOD_F, counts=(NV - 10, NF)),
         _unreadable(rf"OFF header declares {NV - 10} vertices and {NF} faces "
                     rf"\({NV - 10 + NF} lines\) but {NV + NF} data lines follow it "
                     r"\(the counts are wrong\)"),
         report={"readable": False}),
    Case("off_truncated", "truncated.off",
         lambda rng: b"\n".join(off_bytes(GOOD_V, GOOD_F).split(b"\n")[:300]) + b"\n",
         _unreadable(rf"OFF header declares {NV} vertices and {NF} faces \({NV + NF} lines\) "
                     r"but 298 data lines follow it \(truncated file"),
         report={"readable": False}),
    Case("nan_coordinates", "nan.off", _nan_at(5, 1, np.nan),
         (MeshError, r"vertices contain 1 non-finite coordinate value\(s\) \(NaN or inf\)"),
         report={"n_nonfinite": 1, "n_vertices": NV, "n_components": 1}),
    Case("inf_coordinates", "inf.off",
         lambda rng: off_bytes(np.where(np.arange(NV)[:, None] == 7, [np.inf, -np.inf, 0.0],
                                        GOOD_V), GOOD_F),
         (MeshError, r"vertices contain 2 non-finite coordinate value\(s\)"),
         report={"n_nonfinite": 2, "n_vertices": NV}),
    Case("index_out_of_range_off", "range.off",
         lambda rng: off_bytes(GOOD_V, np.vstack([GOOD_F, [0, 1, 9999]])),
         # trimesh's OFF reader checks the range itself; either message is specific
         (MeshError, "face index outside the range of its vertices|found index 9999"),
         report={}),
    Case("index_out_of_range_ply", "range.ply",
         lambda rng: ply_binary_bytes(GOOD_V, np.vstack([GOOD_F, [0, 1, 9999]])),
         (MeshError, rf"face indices must lie in \[0, {NV - 1}\].*found index 9999 with only "
                     rf"{NV} vertices"),
         report={"n_invalid_faces": 1, "n_faces": NF + 1, "n_components": 1}),
    Case("negative_index_off", "negative.off",
         lambda rng: off_bytes(GOOD_V, np.vstack([GOOD_F, [0, 1, -1]])),
         (MeshError, "face index outside the range of its vertices|found negative index -1"),
         report={}),
    Case("negative_index_ply", "negative.ply",
         lambda rng: ply_ascii_bytes(GOOD_V, np.vstack([GOOD_F, [0, 1, -1]])),
         (MeshError, r"face indices must lie in .*found negative index -1"),
         report={"n_invalid_faces": 1}),
    # OBJ: negative indices are relative to the last vertex (the OBJ specification)
    Case("obj_relative_indices", "relative.obj",
         lambda rng: obj_bytes(GOOD_V, GOOD_F, relative=True), None, usable=True,
         report={"n_vertices": NV, "n_faces": NF, "n_invalid_faces": 0,
                 "n_boundary_edges": 0}),
    Case("single_triangle", "triangle.off",
         lambda rng: off_bytes(np.eye(3), np.array([[0, 1, 2]])),
         (MeshError, "has 3 vertices, the spectrum needs at least 4"),
         report={"n_vertices": 3, "n_boundary_edges": 3, "n_boundary_loops": 1,
                 "n_components": 1}),
    Case("fewer_vertices_than_p", "icosahedron.off", lambda rng: off_bytes(*icosahedron()),
         None,
         (SpectrumError, rf"has 12 vertices, a spectrum of {P} eigenpairs needs at least "
                         rf"{P + 2}"),
         report={"n_vertices": 12, "n_components": 1, "n_boundary_edges": 0,
                 "loadable": False}),
    Case("all_faces_degenerate", "flat.off",
         lambda rng: off_bytes(np.c_[np.arange(6.0), np.zeros(6), np.zeros(6)],
                               np.array([[0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4, 5]])),
         (MeshError, r"all 4 faces are degenerate \(repeated vertices or zero area\)"),
         report={"n_degenerate_faces": 4, "n_components": 0}),
    Case("disconnected_triangles", "debris.off",
         lambda rng: off_bytes(*triangles(2000, rng)),
         (MeshError, "has 3 vertices, the spectrum needs at least 4"),
         report={"n_components": 2000, "largest_component_vertices": 3,
                 "n_boundary_loops": 2000}),
    Case("mesh_with_debris", "mesh_debris.off",
         lambda rng: off_bytes(*concat_arrays(good_mesh(), triangles(1000, rng))), None,
         usable=True, report={"n_components": 1001, "largest_component_vertices": NV,
                              "loaded_vertices": NV}),
    Case("nonmanifold_fan", "fan.off", lambda rng: off_bytes(*fan()), None,
         (SpectrumError, rf"has 5 vertices, a spectrum of {P} eigenpairs needs at least "
                         rf"{P + 2}"),
         report={"n_nonmanifold_edges": 1, "n_nonmanifold_vertices": 0,
                 "n_boundary_edges": 6}),
    Case("nonmanifold_fin", "fin.off", lambda rng: off_bytes(*with_fin()), None, usable=True,
         report={"n_nonmanifold_edges": 1, "n_boundary_edges": 2, "n_boundary_loops": 1}),
    Case("nonmanifold_vertex", "pinched.off", lambda rng: off_bytes(*pinched()), None,
         usable=True, report={"n_nonmanifold_vertices": 1, "n_nonmanifold_edges": 0,
                              "n_components": 1, "n_boundary_edges": 0}),
    Case("duplicate_vertices_unreferenced", "dup_unreferenced.off",
         lambda rng: off_bytes(np.vstack([GOOD_V, GOOD_V[rng.choice(NV, 20, replace=False)]]),
                               GOOD_F), None, usable=True,
         report={"n_duplicate_vertices": 20, "n_unreferenced_vertices": 20,
                 "loaded_vertices": NV}),
    # duplicate vertices in use are not merged: a triangle soup falls apart
    Case("duplicate_vertices_soup", "soup.off", lambda rng: off_bytes(*soup()),
         (MeshError, "has 3 vertices, the spectrum needs at least 4"),
         report={"n_duplicate_vertices": 3 * NF - NV, "n_components": NF}),
    # ... except in STL, whose corners are merged on reading
    Case("duplicate_vertices_stl", "soup.stl", lambda rng: stl_binary_bytes(*soup()), None,
         usable=True, report={"n_vertices": NV, "n_duplicate_vertices": 0,
                              "n_components": 1}),
    Case("huge_coordinates", "huge.off", lambda rng: off_bytes(GOOD_V * 1e30, GOOD_F), None,
         usable=True, report={"n_components": 1}),
    Case("tiny_coordinates", "tiny.off", lambda rng: off_bytes(GOOD_V * 1e-30, GOOD_F), None,
         usable=True, report={"n_components": 1}),
    Case("off_2billion_faces", "huge_header.off",
         lambda rng: off_bytes(np.eye(3), np.array([[0, 1, 2]]), counts=(3, 2_000_000_000)),
         _unreadable("OFF header declares 3 vertices and 2000000000 faces, which needs at "
                     r"least 16000000018 bytes, but the file has \d+ bytes"),
         report={"readable": False}),
    Case("ply_2billion_faces_binary", "huge_header_bin.ply",
         lambda rng: ply_binary_bytes(np.eye(3), np.array([[0, 1, 2]]),
                                      counts=(3, 2_000_000_000)),
         _unreadable("PLY header declares 3 vertex elements and 2000000000 face elements, "
                     r"which needs at least 26000000072 bytes of binary_little_endian data"),
         report={"readable": False}),
    Case("ply_2billion_faces_ascii", "huge_header_ascii.ply",
         lambda rng: ply_ascii_bytes(np.eye(3), np.array([[0, 1, 2]]),
                                     counts=(3, 2_000_000_000)),
         _unreadable("PLY header declares 3 vertex elements and 2000000000 face elements, "
                     r"which needs at least 16000000018 bytes of ascii data"),
         report={"readable": False}),
    Case("stl_2billion_triangles", "huge_header.stl",
         lambda rng: stl_binary_bytes(np.eye(3), np.array([[0, 1, 2]]), count=2_000_000_000),
         _unreadable(r"binary STL header declares 2000000000 triangles \(100000000084 bytes\), "
                     "but the file has 134 bytes"),
         report={"readable": False}),
]
BY_NAME = {c.name: c for c in CASES}
N_CASES = len(CASES)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Path]:
    """Every case written to its file; each seeded by its name."""
    root = tmp_path_factory.mktemp("bad_inputs")
    paths = {}
    for case in CASES:
        rng = np.random.default_rng(zlib.crc32(case.name.encode()))
        path = root / case.filename
        assert not path.exists(), f"two cases write {case.filename}"
        path.write_bytes(case.build(rng))
        paths[case.name] = path
    return paths


@pytest.fixture(scope="module")
def good_spectrum():
    return compute_spectrum(mesh_from_arrays(GOOD_V, GOOD_F), n_eigs=P)


def test_corpus_size():
    assert N_CASES == 36
    assert len({c.filename for c in CASES}) == N_CASES


# ----------------------------------------------------------------------------- library


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_load_and_spectrum(corpus, case):
    path = corpus[case.name]
    if case.load is not None:
        cls, pattern = case.load
        with pytest.raises(cls, match=pattern) as ei:
            load_mesh(path)
        assert type(ei.value) is cls
        assert ei.value.source == str(path)
        assert str(ei.value).startswith(str(path))
        return
    mesh = load_mesh(path)
    if case.spectrum is not None:
        cls, pattern = case.spectrum
        with pytest.raises(cls, match=pattern) as ei:
            compute_spectrum(mesh, n_eigs=P)
        assert type(ei.value) is cls and str(ei.value).startswith(str(path))
    else:
        spec = compute_spectrum(mesh, n_eigs=P)
        assert np.all(np.isfinite(spec.eigenvalues)) and np.all(spec.eigenvalues > 0)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_diagnose_never_raises(corpus, case):
    path = corpus[case.name]
    report = diagnose(path, n_eigs=P)
    assert report.source == str(path)
    for key, want in case.report.items():
        assert getattr(report, key) == want, (key, report)
    assert report.usable is case.usable
    json.dumps(report.to_dict())  # JSON-plain
    if not report.usable:
        reason = report.read_error or report.spectrum_error
        assert reason and reason.startswith(str(path))
    if report.readable:
        assert report.n_vertices > 0
    else:
        assert report.problems() == [f"unreadable: {report.read_error[len(str(path)) + 2:]}"]


@pytest.mark.parametrize("name", ["off_2billion_faces", "ply_2billion_faces_binary",
                                  "ply_2billion_faces_ascii", "stl_2billion_triangles"])
def test_huge_headers_fail_fast_without_allocating(corpus, name):
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(MeshError, match="2000000000"):
            load_mesh(corpus[name])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - start < 2.0
    assert peak < 8 * 2**20, f"peak {peak / 2**20:.1f} MiB"


def test_fewer_vertices_than_p_when_loading_for_a_spectrum(corpus):
    with pytest.raises(MeshError, match=rf"has 12 vertices, the spectrum needs at least {P + 2}"):
        load_mesh(corpus["fewer_vertices_than_p"], min_vertices=P + 2)


def test_disconnected_triangles_largest_kept_with_warning(corpus, caplog):
    with caplog.at_level(logging.WARNING, logger="rmvm.mesh"):
        with pytest.raises(MeshError, match="has 3 vertices, the spectrum needs at least 4"):
            load_mesh(corpus["disconnected_triangles"])
    assert any("dropped 1999 of 2000 connected components" in r.getMessage()
               for r in caplog.records)


@pytest.mark.parametrize("name", ["huge_coordinates", "tiny_coordinates", "mesh_with_debris",
                                  "duplicate_vertices_unreferenced", "obj_relative_indices"])
def test_repairs_give_the_clean_spectrum(corpus, good_spectrum, name, caplog):
    """Area normalisation, dropped debris, dropped unreferenced vertices: same spectrum."""
    with caplog.at_level(logging.WARNING, logger="rmvm.mesh"):
        mesh = load_mesh(corpus[name])
    assert np.array_equal(mesh.faces, GOOD_F)
    spec = compute_spectrum(mesh, n_eigs=P)
    np.testing.assert_allclose(spec.eigenvalues, good_spectrum.eigenvalues, rtol=1e-6)
    np.testing.assert_allclose(spec.stiefel(), good_spectrum.stiefel(), atol=1e-6)
    logged = " ".join(r.getMessage() for r in caplog.records)
    if name == "mesh_with_debris":
        assert "dropped 1000 of 1001 connected components" in logged
    if name == "duplicate_vertices_unreferenced":
        assert "removed 20 unreferenced vertex(es)" in logged


def test_stl_soup_is_merged(corpus, good_spectrum):
    mesh = load_mesh(corpus["duplicate_vertices_stl"])
    assert (mesh.n_vertices, mesh.n_faces) == (NV, NF)
    spec = compute_spectrum(mesh, n_eigs=P)  # float32 corners: close, not equal
    np.testing.assert_allclose(spec.eigenvalues, good_spectrum.eigenvalues, rtol=1e-4)


def test_nonmanifold_meshes_are_used_as_they_are(corpus):
    """No repair for non-manifold edges or vertices: the operator handles them."""
    fin = load_mesh(corpus["nonmanifold_fin"])
    assert (fin.n_vertices, fin.n_faces) == (NV + 1, NF + 1)
    pinch = load_mesh(corpus["nonmanifold_vertex"])
    assert (pinch.n_vertices, pinch.n_faces) == (2 * NV - 1, 2 * NF)


# ----------------------------------------------------------------------------- command line


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def test_check_cli_on_the_whole_corpus(corpus, capsys):
    paths = [str(corpus[c.name]) for c in CASES]
    assert main(["check", "-p", str(P), *paths]) == 3
    captured = capsys.readouterr()
    lines = _lines(captured.out)
    assert len(lines) == N_CASES + 1  # one per file and the summary
    for case, line in zip(CASES, lines, strict=False):
        assert line.startswith(str(corpus[case.name]) + "  "), line
        assert line.endswith("spectrum ok") is case.usable, line
    n_usable = sum(c.usable for c in CASES)
    assert lines[-1].startswith(f"{N_CASES} meshes: {n_usable} usable, "
                                f"{N_CASES - n_usable} not usable")
    assert "Traceback" not in captured.err
    failed = [line for line in captured.err.splitlines() if line.startswith("rmvm: failed: ")]
    assert len(failed) == N_CASES - n_usable


def test_check_cli_json(corpus, capsys):
    names = ["empty_file", "nonmanifold_fin", "disconnected_triangles"]
    assert main(["check", "--json", *(str(corpus[n]) for n in names)]) == 3
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    rows = {Path(r["path"]).name: r for r in doc["meshes"]}
    assert rows["empty.off"]["readable"] is False
    assert rows["fin.off"]["n_nonmanifold_edges"] == 1 and rows["fin.off"]["usable"]
    assert rows["debris.off"]["repairs"]["dropped_components"] == 1999
    assert doc["summary"]["n_usable"] == 1
    assert doc["summary"]["problems"]["unreadable"] == 1
    assert {Path(f["path"]).name for f in doc["failures"]} == {"empty.off", "debris.off"}
    assert "Traceback" not in captured.err


def test_spectrum_cli_on_the_whole_corpus(corpus, tmp_path, capsys):
    good = tmp_path / "good.off"
    good.write_bytes(off_bytes(GOOD_V, GOOD_F))
    paths = [str(corpus[c.name]) for c in CASES] + [str(good)]
    code = main(["spectrum", "--no-cache", "--json", "--no-progress", "-p", str(P), *paths])
    captured = capsys.readouterr()
    assert code == 3
    assert "Traceback" not in captured.err
    doc = json.loads(captured.out)
    done = {r["path"] for r in doc["spectra"]}
    assert str(good) in done
    assert done == {str(good)} | {str(corpus[c.name]) for c in CASES if c.usable}
    _check_failures(doc, corpus, captured.err)


def _check_failures(doc: dict, corpus: dict[str, Path], captured_err: str) -> None:
    """Every unusable case is named with its own reason; no usable one is."""
    failures = {f["path"]: f["reason"] for f in doc["failures"]}
    bad = [c for c in CASES if not c.usable]
    assert set(failures) == {str(corpus[c.name]) for c in bad}
    for case in bad:
        reason = failures[str(corpus[case.name])]
        assert reason.startswith(str(corpus[case.name]) + ": ")
        assert "unexpected" not in reason, reason
        if case.load is not None:
            assert re.search(case.load[1], reason) or "the spectrum needs at least" in reason
        else:  # loads with 4 vertices but not with P + 2
            assert f"the spectrum needs at least {P + 2}" in reason
        assert f"rmvm: failed: {reason}" in captured_err
    assert "Traceback" not in captured_err


def test_fit_and_predict_cli_on_the_whole_corpus(corpus, tmp_path, capsys):
    """The corpus inside a labelled dataset: fit and predict keep going, name each bad file
    and still use the good ones (exit 3)."""
    rng = np.random.default_rng(7)
    good = []
    for k in range(4):  # two classes: the good mesh, and the same stretched along x
        v = GOOD_V * (np.array([1.6, 1.0, 1.0]) if k >= 2 else 1.0)
        v = v + rng.normal(scale=1e-3, size=v.shape)
        path = tmp_path / f"good{k}.off"
        path.write_bytes(off_bytes(v, GOOD_F))
        good.append(path)
    rows = [f"{p},{'round' if k < 2 else 'long'}" for k, p in enumerate(good)]
    rows += [f"{corpus[c.name]},{'round' if i % 2 else 'long'}" for i, c in enumerate(CASES)]
    manifest = tmp_path / "labels.csv"
    manifest.write_text("path,label\n" + "\n".join(rows) + "\n")
    model = tmp_path / "m.rmvm"
    code = main(["fit", str(manifest), "-o", str(model), "--no-cache", "--json",
                 "--no-progress", "-p", str(P), "--n-samples", "100"])
    captured = capsys.readouterr()
    assert code == 3 and model.is_file()
    _check_failures(json.loads(captured.out), corpus, captured.err)

    paths = [str(p) for p in good] + [str(corpus[c.name]) for c in CASES]
    code = main(["predict", str(model), *paths, "--no-cache", "--json", "--no-progress"])
    captured = capsys.readouterr()
    assert code == 3
    doc = json.loads(captured.out)
    _check_failures(doc, corpus, captured.err)
    predicted = {r["path"]: r["predicted"] for r in doc["predictions"]}
    assert [predicted[str(p)] for p in good] == ["round", "round", "long", "long"]
    assert set(predicted) == {str(p) for p in good} | {str(corpus[c.name]) for c in CASES
                                                         if c.usable}


# ----------------------------------------------------------------------------- properties
# Random small inputs (derandomized: the same examples on every run).

PROPERTY = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def raw_arrays(draw) -> tuple[np.ndarray, np.ndarray]:
    """Up to 12 vertices on a coarse grid (so duplicates and zero areas happen), an
    occasional NaN/inf, and up to 16 faces with indices slightly out of range."""
    n = draw(st.integers(1, 12))
    coords = draw(st.lists(st.sampled_from([0.0, 1.0, 2.0, -1.5, 3.25]), min_size=3 * n,
                           max_size=3 * n))
    v = np.array(coords).reshape(n, 3)
    if draw(st.integers(0, 9)) == 0:
        v[draw(st.integers(0, n - 1)), draw(st.integers(0, 2))] = draw(
            st.sampled_from([np.nan, np.inf, -np.inf]))
    m = draw(st.integers(1, 16))
    idx = draw(st.lists(st.integers(-1, n), min_size=3 * m, max_size=3 * m))
    return v, np.array(idx, dtype=np.int64).reshape(m, 3)


@PROPERTY
@given(raw_arrays())
def test_property_validation_repairs_or_refuses(arrays):
    v, f = arrays
    try:
        mesh = mesh_from_arrays(v, f, min_vertices=4)
    except MeshError as exc:
        assert str(exc).startswith("<array>: ")
        mesh = None
    report = diagnose((v, f), n_eigs=2, spectrum=False)  # never raises
    assert report.readable and report.n_vertices == len(v) and report.n_faces == len(f)
    assert report.loadable is (mesh is not None)
    if mesh is None:
        return
    fm = np.asarray(mesh.faces)
    assert np.all(np.isfinite(mesh.vertices))
    assert fm.min() >= 0 and fm.max() < mesh.n_vertices
    assert np.all((fm[:, 0] != fm[:, 1]) & (fm[:, 1] != fm[:, 2]) & (fm[:, 0] != fm[:, 2]))
    assert len(np.unique(np.sort(fm, axis=1), axis=0)) == len(fm)
    assert len(np.unique(fm)) == mesh.n_vertices  # every vertex referenced
    assert np.all(mesh.face_areas() > 0)
    dropped = report.repairs().get("dropped_vertices", 0)
    assert mesh.n_vertices == report.n_vertices - report.n_unreferenced_vertices - dropped
    assert report.n_invalid_faces == 0 and report.n_nonfinite == 0


@PROPERTY
@given(raw_arrays(), st.sampled_from(["cotangent", "belkin", "belkin-geodesic"]))
def test_property_operators_on_accepted_meshes(arrays, name):
    try:
        mesh = mesh_from_arrays(*arrays, min_vertices=4)
    except MeshError:
        return
    from rmvm.laplacian import compute_laplacian
    from rmvm.spectrum import normalized_vertices

    op = compute_laplacian(name, normalized_vertices(mesh), np.asarray(mesh.faces))
    S = op.stiffness.toarray()
    assert np.all(np.isfinite(S)) and np.all(np.isfinite(op.mass)) and np.all(op.mass >= 0)
    scale = max(np.abs(S).max(), 1e-300)
    np.testing.assert_allclose(S, S.T, atol=1e-10 * scale)
    np.testing.assert_allclose(S.sum(axis=1), 0.0, atol=1e-10 * scale)
    assert np.linalg.eigvalsh(S).min() >= -1e-8 * scale  # positive semi-definite
    try:
        spec = compute_spectrum(mesh, laplacian=name, n_eigs=2)
    except SpectrumError as exc:
        assert str(exc).startswith("<array>: ")
    else:
        assert np.all(np.isfinite(spec.eigenvalues)) and np.all(spec.eigenvalues > 0)


@PROPERTY
@given(st.binary(min_size=1, max_size=600), st.sampled_from(["off", "ply", "obj", "stl"]),
       st.sampled_from([b"", b"OFF\n", b"ply\nformat ascii 1.0\n", b"solid x\n"]))
def test_property_loader_on_random_bytes(tmp_path_factory, data, ext, prefix):
    path = tmp_path_factory.getbasetemp() / f"random.{ext}"
    path.write_bytes(prefix + data)
    try:
        load_mesh(path)
    except MeshError as exc:
        assert exc.source == str(path)
    report = diagnose(path, n_eigs=2, spectrum=False)  # never raises
    assert report.readable or report.read_error.startswith(str(path))


@PROPERTY
@given(st.integers(-3, 3), st.integers(-3, 3), st.sampled_from(["off", "ply_ascii", "ply"]))
def test_property_lying_counts(corpus, dv, df, kind):
    """Counts off by a few: refused with the counts named, or exactly the true mesh."""
    v, f = icosahedron()
    counts = (len(v) + dv, len(f) + df)
    writer = {"off": off_bytes, "ply_ascii": ply_ascii_bytes, "ply": ply_binary_bytes}[kind]
    path = corpus["empty_file"].parent / f"counts_{kind}.{kind[:3]}"
    path.write_bytes(writer(v, f, counts=counts))
    if (dv, df) == (0, 0):
        assert np.array_equal(load_mesh(path).faces, f)
        return
    pattern = r"header declares .*\d+ (vertices|vertex elements).*the counts are wrong"
    if kind == "ply":  # trimesh's exact-length check comes first when the data is longer
        pattern += "|binary data does not match the element counts of the header"
    with pytest.raises(MeshError, match=pattern):
        load_mesh(path)
