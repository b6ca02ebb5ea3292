"""Triangle meshes: the :class:`Mesh` container, validation and repair.

Every mesh that enters the pipeline goes through :func:`mesh_from_arrays`, which checks the
arrays and applies a fixed sequence of repairs (each logged on the ``rmvm.mesh`` logger):

1. polygons with more than three corners are triangulated by a fan ``(p0, pi, pi+1)``;
2. degenerate triangles are removed: repeated vertex indices, or an area at most
   :data:`DEGENERATE_AREA_RTOL` times the mean triangle area (a triangle whose height is
   ~1e-12 of its base is numerically collinear and gives infinite cotangent weights);
3. duplicate triangles (the same set of three vertices, in any order or orientation) are
   removed, keeping the first;
4. vertices referenced by no triangle are removed; the remaining ones keep their relative
   order;
5. connected components (vertices linked by triangle edges) are handled according to
   ``components``: keep the largest, keep all, or refuse.

The mesh keeps the record of what was done (:attr:`Mesh.repairs`, a tuple of :class:`Repair`);
:func:`face_repairs` is steps 2 and 3 alone, which :mod:`rmvm.diagnosis` counts with.

Files are read by :mod:`rmvm.mesh_io` (:func:`rmvm.mesh_io.load_mesh`), which passes the
arrays to :func:`mesh_from_arrays`.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from rmvm import geometry
from rmvm._errors import MeshError

__all__ = [
    "DEGENERATE_AREA_RTOL",
    "ComponentsPolicy",
    "Mesh",
    "Repair",
    "face_repairs",
    "limit_vertices",
    "mesh_from_arrays",
    "working_mesh",
]

log = logging.getLogger("rmvm.mesh")

#: A triangle is degenerate when its area is at most this fraction of the mean triangle area.
DEGENERATE_AREA_RTOL: float = 1e-12

ComponentsPolicy = Literal["largest", "all", "refuse"]
_COMPONENT_POLICIES = ("largest", "all", "refuse")

def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _private_copy(a: Any, dtype: type) -> np.ndarray:
    """``a`` as a C-contiguous array of ``dtype`` that nobody else can write to."""
    if (
        isinstance(a, np.ndarray)
        and a.dtype == dtype
        and a.flags.c_contiguous
        and not a.flags.writeable
        and a.flags.owndata
    ):
        return a  # already private and read-only (as made by mesh_from_arrays)
    return np.array(a, dtype=dtype, order="C", copy=True)


@dataclass(frozen=True)
class Repair:
    """One repair that :func:`mesh_from_arrays` made (see the module docstring).

    Attributes
    ----------
    kind : str
        ``"triangulated_polygons"`` (polygons of more than three corners fan-triangulated),
        ``"degenerate_faces"``, ``"duplicate_faces"``, ``"unreferenced_vertices"`` (removed)
        or ``"dropped_components"`` (connected components other than the largest removed).
    count : int
        How many polygons, faces, vertices or components.
    n_vertices_change, n_faces_change : int
        What the repair did to the number of vertices and faces (negative: removed).
    """

    kind: str
    count: int
    n_vertices_change: int = 0
    n_faces_change: int = 0


@dataclass(frozen=True, eq=False)
class Mesh:
    """A validated triangle mesh; its arrays are read-only.

    Build one with :func:`mesh_from_arrays` or :func:`rmvm.mesh_io.load_mesh`, which validate
    and repair; the constructor itself only checks shapes and index range and copies the
    arrays.

    Attributes
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
        C-contiguous, read-only.
    faces : numpy.ndarray, shape (n_faces, 3), int64
        Vertex indices in ``[0, n_vertices)``, C-contiguous, read-only.
    source : str or None
        Where the mesh came from (a file path), used in messages; not part of the digests.
    repairs : tuple of Repair
        What :func:`mesh_from_arrays` repaired to make this mesh, in order (empty when
        nothing was); not part of the digests.
    """

    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    source: str | None = None
    repairs: tuple[Repair, ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        v = _private_copy(self.vertices, np.float64)
        f = _private_copy(self.faces, np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(self.source, f"vertices must have shape (n, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshError(self.source, f"faces must have shape (m, 3), got {f.shape}")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise MeshError(
                self.source, f"face indices must lie in [0, {len(v) - 1}] (0 .. n_vertices-1)"
            )
        object.__setattr__(self, "vertices", _readonly(v))
        object.__setattr__(self, "faces", _readonly(f))

    def __repr__(self) -> str:
        return f"Mesh(n_vertices={self.n_vertices}, n_faces={self.n_faces}, source={self.source!r})"

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        """Number of triangles."""
        return int(self.faces.shape[0])

    @property
    def area(self) -> float:
        """Total surface area (sum of the triangle areas)."""
        return float(geometry.face_areas(self.vertices, self.faces).sum())

    def face_areas(self) -> np.ndarray:
        """Area of each triangle.

        Returns
        -------
        numpy.ndarray, shape (n_faces,), float64
        """
        return geometry.face_areas(self.vertices, self.faces)

    def vertex_areas(self) -> np.ndarray:
        """Lumped (barycentric) vertex areas, one third of the area of the adjacent faces.

        Returns
        -------
        numpy.ndarray, shape (n_vertices,), float64
            Sums to :attr:`area`.
        """
        return geometry.vertex_areas(self.vertices, self.faces)

    def mean_edge_length(self) -> float:
        """Mean length of the unique undirected edges."""
        return geometry.mean_edge_length(self.vertices, self.faces)

    def digest(self) -> str:
        """Content key of the mesh (geometry and triangulation), e.g. for a cache.

        Returns
        -------
        str
            SHA-256 hex digest of a header (format tag, ``n_vertices``, ``n_faces``), the
            little-endian float64 vertex bytes and the little-endian int64 face bytes.
            :attr:`source` is not included: the same content under another name has the
            same digest.
        """
        h = hashlib.sha256()
        h.update(b"rmvm.Mesh/v1;")
        h.update(f"{self.n_vertices};{self.n_faces};".encode())
        h.update(np.ascontiguousarray(self.vertices, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.faces, dtype="<i8").tobytes())
        return h.hexdigest()

    def faces_digest(self) -> str:
        """Key of the triangulation alone (``n_vertices`` and faces, not the coordinates).

        Two meshes with equal ``faces_digest`` have the same connectivity with the same
        vertex numbering, i.e. vertex ``i`` of one corresponds to vertex ``i`` of the other.

        Returns
        -------
        str
            SHA-256 hex digest.
        """
        h = hashlib.sha256()
        h.update(b"rmvm.faces/v1;")
        h.update(f"{self.n_vertices};{self.n_faces};".encode())
        h.update(np.ascontiguousarray(self.faces, dtype="<i8").tobytes())
        return h.hexdigest()


# ----------------------------------------------------------------------------- validation


def _as_vertices(vertices: Any, source: str | None) -> np.ndarray:
    try:
        v = np.asarray(vertices)
    except Exception as exc:  # ragged lists and the like
        raise MeshError(source, f"vertices are not a numeric (n, 3) array: {exc}") from exc
    if v.dtype == object or not (
        np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)
    ):
        raise MeshError(source, f"vertices must be numbers, got dtype {v.dtype}")
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(source, f"vertices must have shape (n, 3), got {v.shape}")
    if v.shape[0] == 0:
        raise MeshError(source, "has no vertices")
    v = np.array(v, dtype=np.float64, order="C", copy=True)
    bad = int(np.count_nonzero(~np.isfinite(v)))
    if bad:
        raise MeshError(
            source, f"vertices contain {bad} non-finite coordinate value(s) (NaN or inf)"
        )
    return v


def _fan(polys: np.ndarray) -> np.ndarray:
    """Fan triangulation of ``(m, k)`` polygons into ``(m * (k - 2), 3)`` triangles."""
    k = polys.shape[1]
    if k == 3:
        return polys
    i = np.arange(1, k - 1)
    tri = np.stack(
        [np.broadcast_to(polys[:, :1], (len(polys), k - 2)), polys[:, i], polys[:, i + 1]],
        axis=2,
    )
    return tri.reshape(-1, 3)  # polygon-major: triangles of polygon 0 first


def _check_int(a: np.ndarray, source: str | None) -> None:
    if a.dtype == object or not np.issubdtype(a.dtype, np.integer):
        raise MeshError(source, f"faces must be integer vertex indices, got dtype {a.dtype}")


def _as_triangles(faces: Any, source: str | None) -> tuple[np.ndarray, int, int]:
    """Faces as ``(n, 3)`` int64 triangles, the polygons (k > 3) split and the faces added.

    ``faces`` is an ``(m, k)`` array or a ragged list of polygons.
    """
    try:
        f = np.asarray(faces)
        ragged = f.dtype == object
    except ValueError:  # inhomogeneous nested sequence: polygons of mixed sizes
        ragged = True
    if ragged:
        polys = []
        for j, poly in enumerate(faces):
            p = np.asarray(poly)
            _check_int(p, source)
            if p.ndim != 1 or p.shape[0] < 3:
                raise MeshError(source, f"face {j} must list at least 3 vertex indices")
            polys.append(p.astype(np.int64))
        if not polys:
            raise MeshError(source, "has no faces")
        by_size: dict[int, list[int]] = {}
        for j, p in enumerate(polys):
            by_size.setdefault(len(p), []).append(j)
        # triangulate, keeping the faces in input order
        pieces: dict[int, np.ndarray] = {}
        for k, idx in by_size.items():
            tris = _fan(np.stack([polys[j] for j in idx])).reshape(len(idx), k - 2, 3)
            for t, j in zip(tris, idx, strict=True):
                pieces[j] = t
        n_split = sum(len(idx) for k, idx in by_size.items() if k > 3)
        n_added = sum(len(idx) * (k - 3) for k, idx in by_size.items())
        return (np.concatenate([pieces[j] for j in range(len(polys))]).astype(np.int64),
                n_split, n_added)
    if f.size == 0:
        raise MeshError(source, "has no faces")
    _check_int(f, source)
    if f.ndim != 2 or (f.size and f.shape[1] < 3):
        raise MeshError(source, f"faces must have shape (n_faces, k) with k >= 3, got {f.shape}")
    if f.shape[0] == 0:
        raise MeshError(source, "has no faces")
    k = f.shape[1]
    return _fan(f.astype(np.int64)), (len(f) if k > 3 else 0), len(f) * (k - 3)


def face_repairs(
    faces: np.ndarray, areas: np.ndarray, *, keep_unmeasurable: bool = False
) -> tuple[np.ndarray, tuple[Repair, ...]]:
    """The degenerate and duplicate face repairs of :func:`mesh_from_arrays` (steps 2 and 3).

    Parameters
    ----------
    faces : numpy.ndarray, shape (n_faces, 3), int
        Triangles with valid vertex indices.
    areas : numpy.ndarray, shape (n_faces,), float
        Their areas (:func:`rmvm.geometry.face_areas`).
    keep_unmeasurable : bool
        Faces whose area is NaN or inf are kept and left out of the mean area (for raw
        arrays with non-finite coordinates, which :func:`mesh_from_arrays` refuses before);
        by default every area counts.

    Returns
    -------
    keep : numpy.ndarray, shape (n_kept,), int
        Increasing indices of the faces kept.
    repairs : tuple of Repair
        ``degenerate_faces`` then ``duplicate_faces``, each only when its count is not 0.
    """
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) \
        | (faces[:, 0] == faces[:, 2])
    measurable = np.isfinite(areas) if keep_unmeasurable else np.ones(len(faces), dtype=bool)
    ok = ~repeated & measurable
    mean_area = float(areas[ok].mean()) if ok.any() else 0.0
    degenerate = repeated | (measurable & (areas <= DEGENERATE_AREA_RTOL * mean_area))
    kept = np.flatnonzero(~degenerate)
    # The first of each set of faces with the same corners: a stable lexsort of the sorted
    # corners (np.unique(axis=0) sorts rows as opaque bytes, 10x slower at 1M faces).
    corners = np.sort(faces[kept], axis=1)
    order = np.lexsort((corners[:, 2], corners[:, 1], corners[:, 0]))
    corners = corners[order]
    starts = np.ones(len(order), dtype=bool)
    starts[1:] = np.any(corners[1:] != corners[:-1], axis=1)
    keep = kept[np.sort(order[starts])]
    n_degenerate, n_duplicate = len(faces) - len(kept), len(kept) - len(keep)
    repairs = [Repair(kind, n, n_faces_change=-n) for kind, n in
               (("degenerate_faces", n_degenerate), ("duplicate_faces", n_duplicate)) if n]
    return keep, tuple(repairs)


def _compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove unreferenced vertices, keeping the order of the others; returns the count."""
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    n_unused = int(len(vertices) - np.count_nonzero(used))
    if n_unused == 0:
        return vertices, faces, 0
    new_index = np.cumsum(used) - 1
    return vertices[used], new_index[faces], n_unused


def mesh_from_arrays(
    vertices: Any,
    faces: Any,
    *,
    source: str | None = None,
    components: ComponentsPolicy = "largest",
    min_vertices: int = 4,
) -> Mesh:
    """Validate and repair vertex and face arrays into a :class:`Mesh`.

    Parameters
    ----------
    vertices : array_like, shape (n_vertices, 3)
        Finite coordinates (converted to float64).
    faces : array_like, shape (n_faces, k), k >= 3, integer
        Vertex indices in ``[0, n_vertices)``; polygons with ``k > 3`` corners are fan
        triangulated. A list of polygons of mixed sizes is accepted too.
    source : str, optional
        Name used in messages and stored on the mesh (usually the file path).
    components : {"largest", "all", "refuse"}
        What to do with a mesh made of several connected components: keep the one with the
        most vertices (a warning says how many were dropped; on a tie the one containing
        the lowest vertex index), keep all, or raise :class:`MeshError`.
    min_vertices : int
        Minimum number of vertices left after the repairs.

    Returns
    -------
    Mesh

    Raises
    ------
    MeshError
        Non-finite or mis-shaped vertices, non-integer or mis-shaped faces, no faces,
        indices out of range, every face degenerate, several components with
        ``components="refuse"``, or fewer than ``min_vertices`` vertices left.

    Notes
    -----
    The repairs (degenerate and duplicate faces, unreferenced vertices, components) are
    described in the module docstring; each is logged as a warning on ``rmvm.mesh`` with
    the count of removed items, and recorded in :attr:`Mesh.repairs` (with the fan
    triangulation of polygons, which is not logged).
    """
    if components not in _COMPONENT_POLICIES:
        raise ValueError(f"components must be one of {_COMPONENT_POLICIES}, got {components!r}")
    v = _as_vertices(vertices, source)
    f, n_split, n_added = _as_triangles(faces, source)
    _check_indices(f, len(v), source)
    where = source if source is not None else "<array>"
    repairs: list[Repair] = []
    if n_split:
        repairs.append(Repair("triangulated_polygons", n_split, n_faces_change=n_added))
    f = _remove_bad_faces(v, f, source, where, repairs)
    v, f, n_unused = _compact(v, f)
    if n_unused:
        log.warning(
            "%s: removed %d unreferenced vertex(es) (order of the others kept)", where, n_unused
        )
        repairs.append(Repair("unreferenced_vertices", n_unused, n_vertices_change=-n_unused))
    if components != "all" and len(v) > 1:
        v, f = _keep_largest_component(v, f, components, source, where, repairs)

    if len(v) < min_vertices:
        raise MeshError(
            source, f"has {len(v)} vertices, the spectrum needs at least {min_vertices}"
        )
    return Mesh(_readonly(v), _readonly(np.ascontiguousarray(f, dtype=np.int64)), source,
                tuple(repairs))


def _check_indices(f: np.ndarray, n: int, source: str | None) -> None:
    """Refuse face indices outside ``[0, n)``."""
    fmin, fmax = int(f.min()), int(f.max())
    if fmin < 0:
        raise MeshError(
            source,
            f"face indices must lie in [0, {n - 1}] (0 .. n_vertices-1); "
            f"found negative index {fmin}",
        )
    if fmax >= n:
        raise MeshError(
            source,
            f"face indices must lie in [0, {n - 1}] (0 .. n_vertices-1); "
            f"found index {fmax} with only {n} vertices",
        )


def _remove_bad_faces(v: np.ndarray, f: np.ndarray, source: str | None, where: str,
                      repairs: list[Repair]) -> np.ndarray:
    """Steps 2 and 3 (:func:`face_repairs`), logged and appended to ``repairs``."""
    keep, face_fixes = face_repairs(f, geometry.face_areas(v, f))
    counts = {r.kind: r.count for r in face_fixes}
    n_degenerate = counts.get("degenerate_faces", 0)
    if n_degenerate == len(f):
        raise MeshError(
            source, f"all {len(f)} faces are degenerate (repeated vertices or zero area)"
        )
    if n_degenerate:
        log.warning(
            "%s: removed %d degenerate face(s) (repeated vertex or area <= %g x mean area)",
            where,
            n_degenerate,
            DEGENERATE_AREA_RTOL,
        )
    if counts.get("duplicate_faces", 0):
        log.warning("%s: removed %d duplicate face(s)", where, counts["duplicate_faces"])
    repairs.extend(face_fixes)
    return f[keep]


def _keep_largest_component(
    v: np.ndarray, f: np.ndarray, components: ComponentsPolicy, source: str | None,
    where: str, repairs: list[Repair],
) -> tuple[np.ndarray, np.ndarray]:
    """Step 5 with ``components`` "largest" or "refuse"; a drop is logged and recorded."""
    n = len(v)
    n_comp, labels = geometry.vertex_components(n, f)
    if n_comp <= 1:
        return v, f
    if components == "refuse":
        raise MeshError(
            source,
            f"has {n_comp} connected components (components='refuse'); "
            "use components='largest' or 'all'",
        )
    sizes = np.bincount(labels)
    keep_label = int(np.argmax(sizes))
    keep_face = labels[f[:, 0]] == keep_label
    n_dropped_v = int(n - sizes[keep_label])
    n_dropped_f = int(np.count_nonzero(~keep_face))
    log.warning(
        "%s: dropped %d of %d connected components (%d vertices, %d faces); "
        "kept the largest (%d vertices)",
        where,
        n_comp - 1,
        n_comp,
        n_dropped_v,
        n_dropped_f,
        int(sizes[keep_label]),
    )
    v, f, _ = _compact(v, f[keep_face])
    repairs.append(Repair("dropped_components", n_comp - 1,
                          n_vertices_change=-n_dropped_v, n_faces_change=-n_dropped_f))
    return v, f


# -------------------------------------------------------------------- working resolution


def working_mesh(mesh: Mesh, n_vertices: int) -> Mesh:
    """``mesh`` decimated to about ``n_vertices`` vertices (quadric edge collapse,
    ``fast-simplification``), or ``mesh`` itself when it has no more than that (or
    ``n_vertices == 0``). Duplicate triangles the decimation leaves are dropped quietly;
    the largest connected piece is kept.
    """
    if n_vertices <= 0 or len(mesh.vertices) <= n_vertices:
        return mesh
    import fast_simplification

    v, f = fast_simplification.simplify(
        np.ascontiguousarray(mesh.vertices, dtype=np.float32),
        np.ascontiguousarray(mesh.faces, dtype=np.int32),
        target_reduction=1.0 - n_vertices / len(mesh.vertices))
    level = log.level
    log.setLevel(logging.ERROR)  # the decimation's duplicates are expected
    try:
        return mesh_from_arrays(v.astype(np.float64), f.astype(np.int64), source=mesh.source,
                                components="largest")
    finally:
        log.setLevel(level)


def limit_vertices(mesh: Mesh, max_vertices: int | None) -> Mesh:
    """``mesh`` brought down to at most ``max_vertices`` vertices, for the eigensolve.

    A mesh with more vertices is decimated by :func:`working_mesh` (quadric edge collapse).
    The decimation lands a few vertices above its target, so the target is set 0.2 % (at
    least 8 vertices) below ``max_vertices``, and lowered by any remaining overshoot in a
    new pass (rare: each pass costs a decimation of the whole mesh). Time and memory are
    linear in the size of the mesh.

    Parameters
    ----------
    mesh : Mesh
    max_vertices : int or None
        The most vertices kept; ``None``: no limit (``mesh`` itself is returned, as it is
        when it has no more than ``max_vertices`` vertices).

    Returns
    -------
    Mesh
        Vertices of shape (m, 3) with ``m <= max_vertices`` (float32-rounded positions),
        faces of shape (k, 3); the largest connected piece; ``source`` kept.
    """
    if max_vertices is None or mesh.n_vertices <= max_vertices:
        return mesh
    target = max_vertices - max(8, max_vertices // 500)
    for _ in range(8):
        small = working_mesh(mesh, target)
        if small.n_vertices <= max_vertices:
            log.info("%s: decimated from %d to %d vertices (max_vertices=%d)",
                        mesh.source or "<array>", mesh.n_vertices, small.n_vertices,
                        max_vertices)
            return small
        target -= max(1, small.n_vertices - max_vertices)
    raise MeshError(mesh.source or "<array>",
                    f"cannot be decimated to at most {max_vertices} vertices")
