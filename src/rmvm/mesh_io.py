"""Mesh files and other mesh objects: format detection, header checks, reading
(:func:`load_mesh`), and meshes from the objects of other libraries (:func:`as_mesh`).

:func:`load_mesh` reads a file with :func:`trimesh.load` (always ``process=False`` and
``maintain_order=True``, so no vertex is merged, split or reordered) and passes the arrays
to :func:`rmvm.mesh.mesh_from_arrays`; :func:`read_mesh_arrays` is its reading half alone
(raw arrays, no repair).

Before ``trimesh`` sees a file, the counts its header declares are checked against what the
file can hold, so that a lying or malicious header gives a clear :class:`MeshError` naming
the file and the counts — never a huge allocation, a silently shortened mesh or a message
from deep inside numpy:

- OFF (text): the first token must be an ``OFF`` keyword (``COFF``, ``NOFF``, ... too); the
  declared vertices and faces must fit in the file size (at least 6 and 8 bytes a line) and
  equal the number of non-empty, non-comment lines that follow; the line after the last
  declared vertex must be a face, and the last vertex line must have as many values as the
  first (so that counts moved between vertices and faces are caught too).
- PLY: the ``ply`` magic number; the declared elements must fit in the bytes after
  ``end_header`` (binary: the fixed sizes, three indices at least per face; ascii: two bytes
  a value); ascii files must have one data line per element, and the first and last line
  of each element must hold that element's properties.
- STL: a binary file must be exactly ``84 + 50 n`` bytes for the ``n`` triangles its header
  declares, else it must be ASCII (start with ``solid``).
- OFF, OBJ: NUL bytes in the first 64 KiB mean binary content, not a text mesh.

Notes on the file formats
-------------------------
OFF, PLY
    Vertices come back exactly in file order.
OBJ
    ``trimesh`` by default *splits* vertices that carry several texture coordinates or
    normals (seams) and drops unreferenced ones, which reorders and renumbers them.
    ``maintain_order=True`` disables this, so the ``v`` lines are kept in order; with
    several ``usemtl``/``o`` groups trimesh returns a scene whose parts share the same
    vertex list (or a prefix of it), which is recombined here into one vertex array.
STL
    STL stores every triangle with its own three corners (no shared vertices). Corners with
    bit-identical coordinates are merged here, numbered by first appearance in the file,
    so that the result is a connected surface. The triangulation and area are preserved,
    but the vertex numbering of the mesh that was exported is not.
Scenes (GLB, glTF, archives)
    All triangle geometries are put into one mesh with their scene-graph transforms applied,
    geometry after geometry.

Objects of other libraries
--------------------------
:func:`as_mesh` turns a ``trimesh.Trimesh`` (or ``trimesh.Scene``), a ``meshio.Mesh`` or a
``(vertices, faces)`` pair into a :class:`~rmvm.mesh.Mesh` through the same
:func:`~rmvm.mesh.mesh_from_arrays` as files, so the validation and repairs are the same;
the public entry points that take a mesh (:func:`rmvm.spectrum.compute_spectrum`,
:class:`rmvm.classifier.RMVMClassifier`, :func:`rmvm.damage.damage_profile`) call it. Neither
trimesh nor meshio is imported for this: an object is recognised by its class, looked up in
the modules already imported (an object of a library can only exist once that library is).
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from rmvm._errors import MeshError
from rmvm._text import plural
from rmvm.mesh import ComponentsPolicy, Mesh, mesh_from_arrays

__all__ = [
    "MeshLike",
    "as_mesh",
    "load_mesh",
    "mesh_file_format",
    "mesh_formats",
    "read_mesh_arrays",
]

log = logging.getLogger(__name__)

#: What :func:`as_mesh` accepts: a :class:`~rmvm.mesh.Mesh`, a ``trimesh.Trimesh`` or
#: ``trimesh.Scene``, a ``meshio.Mesh``, or a ``(vertices, faces)`` pair of array-likes.
#: (The annotation cannot name the optional libraries' classes, hence ``Any``.)
MeshLike = Mesh | tuple[Any, Any] | Any

# formats trimesh reads only as point clouds or 2D paths, never as triangle meshes
_NON_MESH_FORMATS = frozenset({"xyz", "dxf", "svg", "dwg"})
# formats trimesh always reads, told from the file name without importing trimesh (slow to
# import: ``rmvm check`` of one mesh would spend most of its time there)
_CORE_FORMATS = ("off", "obj", "ply", "stl")


# ----------------------------------------------------------------------------- header checks

_HEAD_BYTES = 65536  # headers (and the evidence of binary content) are looked for here
_PLY_TYPE_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1,
    "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}


def _unreadable(path: Path, reason: str) -> MeshError:
    return MeshError(str(path), f"cannot be read as a mesh: {reason}")


def _data_lines(text: str) -> list[str]:
    """Non-empty lines with ``#`` comments removed, stripped."""
    lines = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            lines.append(line)
    return lines


def _check_file_header(path: Path, fmt: str, size: int) -> None:
    """Refuse a file whose header asks for more than the file holds (module docstring)."""
    if fmt not in ("off", "obj", "ply") and not fmt.startswith("stl"):
        return
    with open(path, "rb") as fh:
        head = fh.read(_HEAD_BYTES)
    if fmt in ("off", "obj") and b"\0" in head:
        raise _unreadable(
            path, f"contains binary data (NUL bytes), not a text {fmt.upper()} file"
        )
    if fmt == "off":
        _check_off(path, head, size)
    elif fmt == "ply":
        _check_ply(path, head, size)
    elif fmt.startswith("stl"):
        _check_stl(path, head, size)


def _check_off(path: Path, head: bytes, size: int) -> None:
    lines = _data_lines(head.decode("latin-1"))
    if not lines:
        raise _unreadable(path, "no OFF header (the file holds only blanks and comments)")
    tokens = lines[0].split()
    keyword = tokens[0]
    if not keyword.endswith("OFF"):
        raise _unreadable(path, f"no OFF header: the file starts with {lines[0][:40]!r}")
    if keyword.startswith("n") or "BINARY" in tokens[1:] or keyword.startswith("4"):
        return  # nOFF (dimension line), binary or 4D OFF: left to trimesh
    start, count_tokens = (1, tokens[1:]) if len(tokens) > 1 else (2, None)
    if count_tokens is None:
        if len(lines) < 2:
            if len(head) < size:
                return  # huge comment block; trimesh decides
            raise _unreadable(path, "OFF file has no vertex/face count line")
        count_tokens = lines[1].split()
    try:
        n_vertices, n_faces = int(count_tokens[0]), int(count_tokens[1])
    except (ValueError, IndexError):
        raise _unreadable(
            path, f"malformed OFF count line {' '.join(count_tokens)[:40]!r}"
        ) from None
    if n_vertices < 0 or n_faces < 0:
        raise _unreadable(path, f"OFF header declares negative counts {n_vertices} {n_faces}")
    declared = (
        f"OFF header declares {plural(n_vertices, 'vertex', 'vertices')} "
        f"and {plural(n_faces, 'face')}"
    )
    need = 6 * n_vertices + 8 * n_faces  # "0 0 0\n" and "3 0 1 2\n" at least
    if need > size:
        raise _unreadable(
            path, f"{declared}, which needs at least {need} bytes, but the file has {size} "
            "bytes (the counts are wrong)",
        )
    text = head if len(head) == size else path.read_bytes()
    data = _data_lines(text.decode("latin-1"))[start:]
    if len(data) != n_vertices + n_faces:
        what = "truncated file, or the counts are wrong" if len(data) < n_vertices + n_faces \
            else "the counts are wrong"
        raise _unreadable(
            path, f"{declared} ({n_vertices + n_faces} lines) but {len(data)} data lines "
            f"follow it ({what})",
        )
    # the totals agree; a count moved from faces to vertices (or back) shows at the seam
    if n_vertices and n_faces and not _is_off_face(data[n_vertices].split()):
        raise _unreadable(
            path, f"{declared}, but the line after the last declared vertex is not a face: "
            f"{data[n_vertices][:40]!r} (the counts are wrong)",
        )
    if n_vertices > 1 and len(data[n_vertices - 1].split()) != len(data[0].split()):
        raise _unreadable(
            path, f"{declared}, but the last declared vertex {data[n_vertices - 1][:40]!r} "
            f"does not look like the first {data[0][:40]!r} (the counts are wrong)",
        )


def _is_off_face(tokens: list[str]) -> bool:
    """``k i_1 .. i_k [colour]`` with ``k >= 3`` and integer indices."""
    if not tokens or not tokens[0].isdigit():
        return False
    k = int(tokens[0])
    return k >= 3 and len(tokens) > k and all(_is_int(t) for t in tokens[1 : k + 1])


def _is_int(token: str) -> bool:
    return token.lstrip("+-").isdigit()


def _check_ply(path: Path, head: bytes, size: int) -> None:
    if not head.startswith(b"ply"):
        raise _unreadable(path, "no 'ply' magic number at the start: not a PLY file")
    end = head.find(b"end_header")
    if end < 0:
        return  # header longer than _HEAD_BYTES: left to trimesh
    newline = head.find(b"\n", end)
    data_start = len(head) if newline < 0 else newline + 1
    fmt = None
    # [name, count, fixed bytes, n scalars, [(csize, isize)], layout: "s" scalar / "l" list]
    elements: list[list] = []
    for raw in head[:end].decode("latin-1").splitlines()[1:]:
        tok = raw.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format" and len(tok) >= 2:
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) >= 3:
            try:
                count = int(tok[2])
            except ValueError:
                raise _unreadable(path, f"malformed PLY element line {raw.strip()[:40]!r}") \
                    from None
            if count < 0:
                raise _unreadable(path, f"PLY header declares {count} {tok[1]} elements")
            elements.append([tok[1], count, 0, 0, [], ""])
        elif tok[0] == "property" and elements:
            el = elements[-1]
            if len(tok) >= 5 and tok[1] == "list":
                if tok[2] not in _PLY_TYPE_SIZES or tok[3] not in _PLY_TYPE_SIZES:
                    return  # unknown type: left to trimesh
                el[4].append((_PLY_TYPE_SIZES[tok[2]], _PLY_TYPE_SIZES[tok[3]]))
                el[5] += "l"
            elif len(tok) >= 3 and tok[1] in _PLY_TYPE_SIZES:
                el[2] += _PLY_TYPE_SIZES[tok[1]]
                el[3] += 1
                el[5] += "s"
            else:
                return
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        return
    need = 0
    for name, count, fixed, n_scalar, lists, _ in elements:
        min_len = 3 if name == "face" else 0  # a face lists three vertices at least
        if fmt == "ascii":  # a digit and a separator per value
            per = 2 * n_scalar + sum(2 + 2 * min_len for _ in lists)
        else:
            per = fixed + sum(csize + min_len * isize for csize, isize in lists)
        need += count * per
    avail = size - data_start
    declared = "PLY header declares " + " and ".join(
        f"{count} {name} elements" for name, count, *_ in elements
    )
    if need > avail:
        raise _unreadable(
            path, f"{declared}, which needs at least {need} bytes of {fmt} data, but only "
            f"{avail} bytes follow the header (truncated file, or the counts are wrong)",
        )
    if fmt == "ascii":
        total = sum(count for _, count, *_ in elements)
        text = head if len(head) == size else path.read_bytes()
        data = [line for line in text[data_start:].decode("latin-1").splitlines()
                if line.strip()]
        if len(data) != total:
            what = "truncated file, or the counts are wrong" if len(data) < total \
                else "the counts are wrong"
            raise _unreadable(
                path, f"{declared} ({total} lines) but {len(data)} data lines follow the "
                f"header ({what})",
            )
        first = 0  # the totals agree; a count moved between elements shows at the seams
        for name, count, *_, layout in elements:
            for line in sorted({first, first + count - 1}) if count else ():
                if not _fits_ply_layout(data[line].split(), layout):
                    raise _unreadable(
                        path, f"{declared}, but data line {line + 1} {data[line][:40]!r} is "
                        f"not a {name} element (the counts are wrong)",
                    )
            first += count


def _fits_ply_layout(tokens: list[str], layout: str) -> bool:
    """Whether one ascii PLY line has the values of ``layout`` ("s" scalar, "l" list)."""
    i = 0
    for kind in layout:
        if kind == "s":
            i += 1
            continue
        if i >= len(tokens) or not tokens[i].isdigit():
            return False
        i += 1 + int(tokens[i])
    return i == len(tokens)


def _check_stl(path: Path, head: bytes, size: int) -> None:
    if head.lstrip()[:5].lower() == b"solid" and b"\0" not in head[:80]:
        if size < 84 or 84 + 50 * int.from_bytes(head[80:84], "little") != size:
            return  # ASCII STL
    if size < 84:
        raise _unreadable(
            path, f"{size} bytes: too short for a binary STL (84-byte header) and not an "
            "ASCII STL (no 'solid' keyword)",
        )
    n = int.from_bytes(head[80:84], "little")
    if 84 + 50 * n != size:
        raise _unreadable(
            path, f"binary STL header declares {n} triangles ({84 + 50 * n} bytes), but the "
            f"file has {size} bytes; not an ASCII STL either (no 'solid' keyword)",
        )


# ----------------------------------------------------------------------------- loading


def mesh_formats() -> frozenset[str]:
    """File formats (lower-case extensions) that ``trimesh`` can read as triangle meshes.

    Returns
    -------
    frozenset of str
        ``trimesh.available_formats()`` minus point-cloud and 2D-path formats (``xyz``,
        ``dxf``, ``svg``); includes ``off``, ``obj``, ``ply``, ``stl``, ``glb``, ``gltf``
        and archives such as ``zip`` or ``tar.gz`` (depending on the installed extras).
    """
    import trimesh

    return frozenset(str(f).lower() for f in trimesh.available_formats()) - _NON_MESH_FORMATS


def mesh_file_format(path: str | os.PathLike[str]) -> str | None:
    """The mesh format of a file name (longest matching extension), or None if unknown.

    Parameters
    ----------
    path : str or os.PathLike
        Only the name is looked at; the file need not exist.

    Returns
    -------
    str or None
        E.g. ``"off"`` for ``"a.OFF"``, ``"tar.gz"`` for ``"a.tar.gz"``.
    """
    name = Path(os.fspath(path)).name.lower()
    core = [fmt for fmt in _CORE_FORMATS if name.endswith("." + fmt)]
    if core:  # no other format ends with these (a longer match cannot exist)
        return core[0]
    matches = [fmt for fmt in mesh_formats() if name.endswith("." + fmt)]
    return max(matches, key=len) if matches else None


def _scene_arrays(scene: Any) -> tuple[np.ndarray, np.ndarray]:
    """One vertex and face array from the triangle geometries of a ``trimesh.Scene``."""
    import trimesh

    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
    graph = scene.graph
    nodes = list(graph.nodes_geometry)
    if nodes:
        for node in nodes:
            transform, name = graph[node]
            g = scene.geometry.get(name)
            if isinstance(g, trimesh.Trimesh) and len(g.faces):
                parts.append((np.asarray(g.vertices), np.asarray(g.faces), transform))
    else:
        for g in scene.geometry.values():
            if isinstance(g, trimesh.Trimesh) and len(g.faces):
                parts.append((np.asarray(g.vertices), np.asarray(g.faces), None))
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)

    def is_identity(t: np.ndarray | None) -> bool:
        return t is None or np.allclose(t, np.eye(4), rtol=0.0, atol=0.0)

    # OBJ with several materials/objects loaded with maintain_order=True: every part holds
    # the whole vertex list (or a prefix of it) and indexes into it with the file's numbering
    longest = max((p[0] for p in parts), key=len)
    if len(parts) > 1 and all(
        is_identity(t) and np.array_equal(pv, longest[: len(pv)]) for pv, _, t in parts
    ):
        return longest, np.concatenate([pf for _, pf, _ in parts])

    verts, faces, offset = [], [], 0
    for pv, pf, t in parts:
        if t is not None and not is_identity(t):
            pv = trimesh.transformations.transform_points(pv, t)
        verts.append(pv)
        faces.append(pf + offset)
        offset += len(pv)
    return np.concatenate(verts), np.concatenate(faces)


def _merge_identical(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge bit-identical vertices, numbered by first appearance."""
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")  # unique rows in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return vertices[first[order]], rank[inverse][faces]


def _plain_off_arrays(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """The arrays of a plain ASCII OFF file read with numpy, without importing trimesh.

    Plain: keyword ``OFF``, three coordinates per vertex, triangles only and no colours
    (the OFF files of the collections rmvm is measured on). The values are parsed as
    trimesh parses them (Python ``float``/``int`` of each token), so the arrays are the
    same. ``None`` for any other file, which trimesh then reads. Linear in the file size.
    """
    data = _data_lines(path.read_bytes().decode("latin-1"))
    if not data or data[0].split()[0] != "OFF":
        return None
    tokens = data[0].split()
    counts, body = (tokens[1:], data[1:]) if len(tokens) > 1 else (
        data[1].split() if len(data) > 1 else [], data[2:])
    try:
        n_vertices, n_faces = int(counts[0]), int(counts[1])
        vertices = np.array(" ".join(body[:n_vertices]).split(), dtype=np.float64)
        faces = np.array(" ".join(body[n_vertices:n_vertices + n_faces]).split(),
                         dtype=np.int64)
    except (ValueError, IndexError):
        return None
    if (len(body) != n_vertices + n_faces or vertices.size != 3 * n_vertices
            or faces.size != 4 * n_faces):
        return None
    faces = faces.reshape(n_faces, 4)
    if np.any(faces[:, 0] != 3) or (n_faces and (faces[:, 1:].min() < 0
                                                 or faces[:, 1:].max() >= n_vertices)):
        return None  # left to trimesh, which refuses indices out of range
    return vertices.reshape(n_vertices, 3), np.ascontiguousarray(faces[:, 1:])


def _trimesh_arrays(loaded: Any) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    if isinstance(loaded, trimesh.Scene):
        return _scene_arrays(loaded)
    if isinstance(loaded, trimesh.Trimesh):
        return np.asarray(loaded.vertices), np.asarray(loaded.faces)
    return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)


def read_mesh_arrays(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read the vertex and face arrays of a mesh file as stored, without any repair.

    This is the reading half of :func:`load_mesh` (which passes the arrays to
    :func:`mesh_from_arrays`); :func:`rmvm.diagnosis.diagnose` uses it to report what the
    file contains before anything is removed.

    Parameters
    ----------
    path : str or os.PathLike
        A mesh file; the format is taken from the extension (see :func:`load_mesh`).

    Returns
    -------
    vertices : numpy.ndarray, shape (n_vertices, 3)
        In file order; not validated (may hold NaN or inf).
    faces : numpy.ndarray, shape (n_faces, 3), integer
        Triangles as the reader returns them (polygons fan-triangulated by ``trimesh``);
        not validated (indices may be negative or out of range). STL corners with
        bit-identical coordinates are merged (see the module docstring), nothing else is.

    Raises
    ------
    MeshError
        The file is missing, a directory, empty, has an unknown extension, fails the header
        checks (module docstring), cannot be parsed, or contains no triangles. The message
        starts with the path.
    """
    p = Path(os.fspath(path))
    name = str(p)
    if not p.exists():
        raise MeshError(name, "file does not exist")
    if p.is_dir():
        raise MeshError(name, "is a directory, not a mesh file")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise MeshError(name, f"cannot be read: {exc}") from exc
    if size == 0:
        raise MeshError(name, "file is empty")
    fmt = mesh_file_format(p)
    if fmt is None:
        raise MeshError(
            name,
            f"unknown mesh file extension {p.suffix!r}; readable formats: "
            + ", ".join(sorted(mesh_formats())),
        )
    _check_file_header(p, fmt, size)
    plain = _plain_off_arrays(p) if fmt == "off" else None
    if plain is not None:
        if len(plain[1]) == 0:
            raise MeshError(name, "contains no triangle faces")
        return plain
    kwargs: dict[str, Any] = {"process": False, "maintain_order": True}
    if fmt == "obj":
        # skip_materials: do not resolve .mtl/texture images (needs Pillow, irrelevant here)
        kwargs.update(skip_materials=True, group_material=True)
    try:
        import trimesh

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. nanmedian on unreferenced OBJ vertices
            loaded = trimesh.load(name, file_type=fmt, **kwargs)
            vertices, faces = _trimesh_arrays(loaded)
    except ModuleNotFoundError as exc:
        if exc.name != "charset_normalizer":
            raise MeshError(
                name, f"cannot be read as a mesh: {type(exc).__name__}: {exc}"
            ) from exc
        # trimesh guesses the encoding of non-UTF-8 text with an optional package
        raise MeshError(
            name,
            f"cannot be read as a mesh: not UTF-8 text (is it really a {fmt.upper()} file? "
            "other encodings need the optional package charset_normalizer)",
        ) from exc
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}"
        if fmt == "ply" and "unexpected length" in str(exc):
            reason = ("the binary data does not match the element counts of the header "
                      f"(the counts are wrong, or lists differ in length; {reason})")
        raise MeshError(name, f"cannot be read as a mesh: {reason}") from exc
    if len(faces) == 0:
        raise MeshError(name, "contains no triangle faces")
    if fmt.startswith("stl"):
        vertices, faces = _merge_identical(np.asarray(vertices), np.asarray(faces))
    return np.asarray(vertices), np.asarray(faces)


def load_mesh(
    path: str | os.PathLike[str],
    *,
    components: ComponentsPolicy = "largest",
    min_vertices: int = 4,
) -> Mesh:
    """Read a triangle mesh file, keeping the file's vertex order.

    Parameters
    ----------
    path : str or os.PathLike
        An OFF, OBJ, PLY (ascii or binary), STL file, or anything else ``trimesh.load``
        reads as triangles (see :func:`mesh_formats`); the format is taken from the
        extension (case-insensitive).
    components, min_vertices
        As in :func:`mesh_from_arrays`.

    Returns
    -------
    Mesh
        ``vertices`` of shape (n_vertices, 3) in file order (after the repairs of
        :func:`mesh_from_arrays`), ``faces`` of shape (n_faces, 3), ``source`` the path.

    Raises
    ------
    MeshError
        The file is missing, a directory, empty, has an unknown extension, fails the header
        checks, cannot be parsed, contains no triangles, or fails the validation of
        :func:`mesh_from_arrays`. The message starts with the path.

    Notes
    -----
    See the module docstring for what each format gives (STL corners are merged) and for
    the header checks. The file is read by :func:`read_mesh_arrays`.
    """
    vertices, faces = read_mesh_arrays(path)
    return mesh_from_arrays(
        vertices,
        faces,
        source=str(Path(os.fspath(path))),
        components=components,
        min_vertices=min_vertices,
    )


# ----------------------------------------------------------------------------- other objects

#: meshio cell types that are surface polygons (``polygon`` blocks hold polygons of one size).
_MESHIO_SURFACE_CELLS = ("triangle", "quad", "polygon")


def _instance_of(obj: object, module: str, name: str) -> bool:
    """Whether ``obj`` is a ``module.name``, without importing ``module``."""
    lib = sys.modules.get(module)
    cls = getattr(lib, name, None) if lib is not None else None
    return isinstance(cls, type) and isinstance(obj, cls)


def _meshio_arrays(mesh: Any) -> tuple[np.ndarray, Any]:
    """Points and surface cells of a ``meshio.Mesh`` (triangles, quads, polygons, in order)."""
    blocks, ignored = [], []
    for block in mesh.cells:
        if block.type in _MESHIO_SURFACE_CELLS or block.type.startswith("polygon"):
            blocks.append(np.asarray(block.data))
        else:
            ignored.append(block.type)
    if not blocks:
        raise MeshError(None, "the meshio.Mesh has no triangle, quad or polygon cells (cell "
                        f"types: {', '.join(ignored) or 'none'}); rmvm needs a surface mesh")
    if ignored:
        log.warning("meshio.Mesh: ignored %s of types %s (not surface polygons)",
                    plural(len(ignored), "cell block"), ", ".join(sorted(set(ignored))))
    if len({b.shape[1] for b in blocks}) == 1:
        return np.asarray(mesh.points), np.concatenate(blocks)
    # polygons of several sizes: a ragged list, fan-triangulated by mesh_from_arrays
    return np.asarray(mesh.points), [row for b in blocks for row in b]


def _pair_arrays(obj: Any) -> tuple[Any, Any] | None:
    """``obj`` as ``(vertices, faces)`` when it is a pair of array-likes, else None."""
    if not isinstance(obj, (tuple, list)) or len(obj) != 2:
        return None
    if any(isinstance(part, (str, bytes, os.PathLike, Mesh)) for part in obj):
        return None
    return obj[0], obj[1]


def as_mesh(
    obj: MeshLike,
    *,
    source: str | None = None,
    components: ComponentsPolicy = "largest",
    min_vertices: int = 4,
) -> Mesh:
    """A validated :class:`~rmvm.mesh.Mesh` from a mesh object of rmvm or another library.

    Parameters
    ----------
    obj : Mesh, trimesh.Trimesh, trimesh.Scene, meshio.Mesh or (vertices, faces)
        A :class:`~rmvm.mesh.Mesh` is returned as it is (it was validated when built).
        A ``trimesh.Trimesh`` gives its ``vertices`` and ``faces`` as they are (trimesh
        may already have merged vertices when it loaded a file with its default
        ``process=True``); a ``trimesh.Scene`` its triangle geometries with their
        transforms, as for scene files. A ``meshio.Mesh`` gives its ``points`` and its
        ``triangle``, ``quad`` and ``polygon`` cells (other cell types, e.g. ``line`` or
        ``tetra``, are ignored with a warning). A pair ``(vertices, faces)``: array-likes
        of shape ``(n, 3)`` and ``(m, k)``, ``k >= 3`` (or a ragged list of polygons).
    source : str, optional
        Name used in messages and stored on the mesh; default the file a ``trimesh``
        object says it was loaded from (``source.file_path``, or ``metadata["file_path"]``
        in older trimesh), else none.
    components, min_vertices
        As in :func:`~rmvm.mesh.mesh_from_arrays`; not used for a :class:`~rmvm.mesh.Mesh`.

    Returns
    -------
    Mesh
        After the validation and repairs of :func:`~rmvm.mesh.mesh_from_arrays`, exactly
        as :func:`load_mesh` makes of a file holding the same arrays.

    Raises
    ------
    TypeError
        For any other object (a file path included: read files with :func:`load_mesh`);
        the message names the type given.
    MeshError
        When the arrays fail the validation of :func:`~rmvm.mesh.mesh_from_arrays`, or a
        ``meshio.Mesh`` has no surface cells.

    Examples
    --------
    >>> import numpy as np
    >>> from rmvm.mesh_io import as_mesh
    >>> tetra = (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [9, 9, 9]]),
    ...          np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    >>> as_mesh(tetra).n_vertices  # the unreferenced vertex [9, 9, 9] is removed
    4
    """
    if isinstance(obj, Mesh):
        return obj
    arrays: tuple[Any, Any] | None
    if _instance_of(obj, "trimesh", "Trimesh") or _instance_of(obj, "trimesh", "Scene"):
        arrays = _trimesh_arrays(obj)
        if source is None:  # trimesh >= 4.5 keeps it on .source, older ones in .metadata
            path = getattr(getattr(obj, "source", None), "file_path", None) \
                or getattr(obj, "metadata", {}).get("file_path")
            source = str(path) if path else None
        if len(arrays[1]) == 0:
            raise MeshError(source, f"the {type(obj).__name__} holds no triangle faces")
    elif _instance_of(obj, "meshio", "Mesh"):
        arrays = _meshio_arrays(obj)
    else:
        arrays = _pair_arrays(obj)
    if arrays is None:
        what = type(obj).__module__ + "." + type(obj).__qualname__ \
            if type(obj).__module__ != "builtins" else type(obj).__qualname__
        hint = "; read a file with rmvm.load_mesh(path)" \
            if isinstance(obj, (str, os.PathLike)) else ""
        raise TypeError(
            f"cannot make a mesh of a {what}: expected an rmvm.Mesh, a trimesh.Trimesh, a "
            f"meshio.Mesh or a (vertices, faces) pair{hint}"
        )
    return mesh_from_arrays(arrays[0], arrays[1], source=source, components=components,
                            min_vertices=min_vertices)
