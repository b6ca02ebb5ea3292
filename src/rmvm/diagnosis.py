"""Diagnosis of meshes as they are stored: what is wrong, what loading would repair.

:func:`diagnose` reads a file with :func:`rmvm.mesh_io.read_mesh_arrays` (no repair), counts the
usual defects of real meshes, then tries what the pipeline does — :func:`rmvm.mesh_io.load_mesh`
(the same arrays through :func:`rmvm.mesh.mesh_from_arrays`, with the ``min_vertices`` of a
spectrum of ``n_eigs`` eigenpairs) and :func:`rmvm.spectrum.compute_spectrum` — and records
whether that succeeds. It never raises for a bad mesh: an unreadable file gives a report with
``readable=False`` and the reason.

What is counted
---------------
The counts follow the repair sequence of :func:`rmvm.mesh.mesh_from_arrays`, so that they say
what loading would change; the degenerate and duplicate faces are found by the same function,
:func:`rmvm.mesh.face_repairs` (which also works on arrays that loading refuses):

``n_invalid_faces``
    Faces with a vertex index outside ``[0, n_vertices)``; they make loading fail, and are
    left out of every other count.
``n_degenerate_faces``
    Repeated vertex index, or area at most :data:`rmvm.mesh.DEGENERATE_AREA_RTOL` times the
    mean triangle area (removed by loading).
``n_duplicate_faces``
    Among the other faces, those with the same three vertices as an earlier one (removed).
``n_unreferenced_vertices``
    Vertices used by no face once those faces are gone (removed).
``n_duplicate_vertices``
    Vertices with bit-identical coordinates to an earlier vertex. *Not* repaired: loading
    never merges vertices (except STL corners, merged while reading), so duplicates split
    the surface into seams, boundaries or separate components.

The topology is that of the faces left after the face repairs, all components together:

``n_edges``, ``n_boundary_edges``, ``n_nonmanifold_edges``
    Unique undirected edges; those in exactly one face; those in more than two faces.
``n_boundary_loops``
    Connected components of the graph of boundary edges (two holes that touch at a vertex
    count as one loop).
``n_nonmanifold_vertices``
    Vertices whose incident faces form more than one fan (faces linked through the edges
    at the vertex), e.g. the shared corner of a bow-tie.
``n_components``, ``largest_component_vertices``
    Connected components (through triangle edges) of the referenced vertices; loading keeps
    the largest and drops the others.

``area`` (of the repaired faces), ``bbox_diagonal`` (of the finite vertices: the scale) and
``n_nonfinite`` (NaN or inf coordinate values) complete the report. Self-intersections are not
checked: an exact test needs a bounding-volume hierarchy and costs more than everything else
here together (``self_intersections`` is ``None`` and a note says so).
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from rmvm import geometry
from rmvm._errors import MeshError, RMVMError
from rmvm._text import plural
from rmvm.mesh import Mesh, face_repairs, mesh_from_arrays
from rmvm.mesh_io import read_mesh_arrays
from rmvm.spectrum import compute_spectrum

__all__ = ["MeshReport", "diagnose"]

log = logging.getLogger(__name__)

SELF_INTERSECTION_NOTE = (
    "self-intersections not checked (an exact test needs a bounding-volume hierarchy)"
)


@dataclass(frozen=True)
class MeshReport:
    """What :func:`diagnose` found in one mesh; every field is a plain Python value.

    Attributes
    ----------
    source : str or None
        The file path (``None`` for arrays without a name).
    readable : bool
        False when the file could not be read at all (``read_error`` says why); every count
        is then 0.
    read_error : str or None
        The :class:`~rmvm._errors.MeshError` message of an unreadable file.
    n_vertices, n_faces : int
        As stored (faces after fan triangulation of polygons).
    n_nonfinite : int
        Coordinate values that are NaN or inf.
    n_invalid_faces : int
        Faces with a vertex index outside ``[0, n_vertices)``.
    n_degenerate_faces, n_duplicate_faces, n_unreferenced_vertices : int
        What loading removes (module docstring).
    n_duplicate_vertices : int
        Vertices with the coordinates of an earlier vertex (not merged by loading).
    n_edges, n_boundary_edges, n_boundary_loops, n_nonmanifold_edges : int
        Edge topology of the repaired faces.
    n_nonmanifold_vertices : int
        Vertices whose incident faces form more than one fan.
    n_components, largest_component_vertices : int
        Connected components of the referenced vertices and the size of the largest.
    area : float
        Total area of the repaired faces, in the file's units.
    bbox_diagonal : float
        Length of the diagonal of the bounding box of the finite vertices.
    self_intersections : int or None
        Always ``None``: not checked (see ``notes``).
    n_eigs : int
        ``p`` of the spectrum that was tried.
    loadable : bool
        Whether :func:`rmvm.mesh_io.load_mesh` (with ``min_vertices = n_eigs + 2``) succeeds.
    load_error : str or None
        Its error message otherwise.
    loaded_vertices, loaded_faces : int or None
        Size of the mesh that loading gives (after the repairs).
    spectrum_checked : bool
        Whether the spectrum was tried (``diagnose(..., spectrum=False)`` skips it).
    spectrum_ok : bool or None
        Whether :func:`rmvm.spectrum.compute_spectrum` succeeded (``None``: not tried;
        False when the mesh does not even load).
    spectrum_error : str or None
        The reason it failed (the load error when the mesh does not load).
    spectrum_solver : str or None
        The eigensolver that succeeded.
    notes : tuple of str
        Remarks about the diagnosis itself (what was not checked).
    """

    source: str | None
    readable: bool = True
    read_error: str | None = None
    n_vertices: int = 0
    n_faces: int = 0
    n_nonfinite: int = 0
    n_invalid_faces: int = 0
    n_degenerate_faces: int = 0
    n_duplicate_faces: int = 0
    n_unreferenced_vertices: int = 0
    n_duplicate_vertices: int = 0
    n_edges: int = 0
    n_boundary_edges: int = 0
    n_boundary_loops: int = 0
    n_nonmanifold_edges: int = 0
    n_nonmanifold_vertices: int = 0
    n_components: int = 0
    largest_component_vertices: int = 0
    area: float = 0.0
    bbox_diagonal: float = 0.0
    self_intersections: int | None = None
    n_eigs: int = 20
    loadable: bool = False
    load_error: str | None = None
    loaded_vertices: int | None = None
    loaded_faces: int | None = None
    spectrum_checked: bool = False
    spectrum_ok: bool | None = None
    spectrum_error: str | None = None
    spectrum_solver: str | None = None
    notes: tuple[str, ...] = field(default=(SELF_INTERSECTION_NOTE,))

    @property
    def usable(self) -> bool:
        """True when the mesh loads and, if the spectrum was tried, its spectrum succeeded."""
        return self.loadable and (self.spectrum_ok is not False)

    @property
    def manifold(self) -> bool:
        """No non-manifold edge or vertex (boundaries allowed)."""
        return self.n_nonmanifold_edges == 0 and self.n_nonmanifold_vertices == 0

    @property
    def genus(self) -> int | None:
        """Handles of the surface (all components together): ``(2 C - chi - B) / 2`` with
        ``chi = V - E + F`` of the repaired faces, ``C`` components and ``B`` boundary
        loops; ``None`` when not defined (non-manifold, unreadable or empty).

        A body or an animal scanned whole has genus 0: handles there are usually parts
        glued together (touching limbs welded by the scan), which change the spectrum as
        ``--transform topology`` does.
        """
        if not self.readable or not self.manifold or not self.n_edges:
            return None
        faces = (self.n_faces - self.n_invalid_faces - self.n_degenerate_faces
                 - self.n_duplicate_faces)
        chi = self.n_vertices - self.n_unreferenced_vertices - self.n_edges + faces
        twice = 2 * self.n_components - chi - self.n_boundary_loops
        return twice // 2 if twice >= 0 and twice % 2 == 0 else None

    def repairs(self) -> dict[str, int]:
        """What loading removes, by kind; zero counts left out.

        Returns
        -------
        dict of str to int
            Keys among ``degenerate_faces``, ``duplicate_faces``, ``unreferenced_vertices``,
            ``dropped_components`` and ``dropped_vertices`` (vertices of the dropped
            components).
        """
        n_referenced = self.n_vertices - self.n_unreferenced_vertices
        counts = {
            "degenerate_faces": self.n_degenerate_faces,
            "duplicate_faces": self.n_duplicate_faces,
            "unreferenced_vertices": self.n_unreferenced_vertices,
            "dropped_components": max(self.n_components - 1, 0),
            "dropped_vertices": max(n_referenced - self.largest_component_vertices, 0)
            if self.n_components > 1 else 0,
        }
        return {k: v for k, v in counts.items() if v}

    def problems(self) -> list[str]:
        """Short human-readable descriptions of every defect found; empty when none.

        Returns
        -------
        list of str
            E.g. ``["3 non-manifold edges", "2 boundary loops (48 boundary edges)"]``.
        """
        if not self.readable:
            reason = self.read_error or ""
            prefix = f"{self.source}: "
            return [f"unreadable: {reason[len(prefix):] if reason.startswith(prefix) else reason}"]
        out = []
        if self.n_nonfinite:
            out.append(plural(self.n_nonfinite, "non-finite coordinate value") + " (NaN/inf)")
        if self.n_invalid_faces:
            out.append(plural(self.n_invalid_faces, "face") + " with indices out of range")
        if self.n_nonmanifold_edges:
            out.append(plural(self.n_nonmanifold_edges, "non-manifold edge"))
        if self.n_nonmanifold_vertices:
            out.append(plural(self.n_nonmanifold_vertices, "non-manifold vertex",
                              "non-manifold vertices"))
        if self.n_boundary_edges:
            out.append(f"{plural(self.n_boundary_loops, 'boundary loop')} "
                       f"({plural(self.n_boundary_edges, 'boundary edge')}; holes or cuts, "
                       "closed before the eigensolve unless --keep-holes)")
        if self.genus:
            out.append(f"genus {self.genus}: {plural(self.genus, 'handle')} (parts glued "
                       "together, unless the object has holes through it)")
        if self.n_components > 1:
            out.append(f"{self.n_components} connected components (largest: "
                       f"{self.largest_component_vertices} of "
                       f"{self.n_vertices - self.n_unreferenced_vertices} vertices)")
        if self.n_degenerate_faces:
            out.append(plural(self.n_degenerate_faces, "degenerate face"))
        if self.n_duplicate_faces:
            out.append(plural(self.n_duplicate_faces, "duplicate face"))
        if self.n_unreferenced_vertices:
            out.append(plural(self.n_unreferenced_vertices, "unreferenced vertex",
                              "unreferenced vertices"))
        if self.n_duplicate_vertices:
            out.append(plural(self.n_duplicate_vertices, "duplicate vertex",
                              "duplicate vertices"))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON-plain values, with ``usable``, ``problems`` and ``repairs``.

        Returns
        -------
        dict
            Every field of the dataclass (``notes`` as a list) plus ``usable`` (bool),
            ``manifold`` (bool), ``genus`` (int or None), ``problems`` (list of str) and
            ``repairs`` (dict).
        """
        d = dataclasses.asdict(self)
        d["notes"] = list(self.notes)
        d["usable"] = self.usable
        d["manifold"] = self.manifold
        d["genus"] = self.genus
        d["problems"] = self.problems()
        d["repairs"] = self.repairs()
        return d


def diagnose(
    path_or_mesh: str | os.PathLike[str] | Mesh | tuple[Any, Any],
    *,
    n_eigs: int = 20,
    spectrum: bool = True,
) -> MeshReport:
    """Report the defects of a mesh and whether its spectrum can be computed.

    Parameters
    ----------
    path_or_mesh : str, os.PathLike, Mesh or (vertices, faces)
        A mesh file (read without repair), an already validated :class:`~rmvm.mesh.Mesh`
        (its spectrum is computed as it is), or raw arrays: ``vertices`` of shape
        ``(n_vertices, 3)`` and ``faces`` of shape ``(n_faces, k)``, ``k >= 3``.
    n_eigs : int
        ``p``: loading requires ``p + 2`` vertices and the spectrum has ``p`` eigenpairs,
        as in ``rmvm spectrum``.
    spectrum : bool
        Try the eigensolve (the costly part: a few tenths of a second for 5,000 vertices);
        when false, only loading is tried.

    Returns
    -------
    MeshReport
        Never raises for a bad mesh: an unreadable file gives ``readable=False``, a failed
        load or eigensolve is recorded in ``load_error`` / ``spectrum_error``.

    Raises
    ------
    ValueError
        When ``n_eigs < 1``.
    """
    if n_eigs < 1:
        raise ValueError(f"n_eigs must be at least 1, got {n_eigs}")
    if isinstance(path_or_mesh, Mesh):
        return _diagnose_mesh(path_or_mesh, n_eigs, spectrum)
    if isinstance(path_or_mesh, tuple):
        source = None
        try:
            vertices = np.asarray(path_or_mesh[0], dtype=np.float64)
            faces = _triangles(path_or_mesh[1])
        except (ValueError, TypeError, MeshError) as exc:
            return MeshReport(source=None, readable=False, read_error=str(exc),
                              n_eigs=n_eigs)
    else:
        source = str(Path(os.fspath(path_or_mesh)))
        try:
            vertices, faces = read_mesh_arrays(source)
        except (MeshError, OSError) as exc:
            log.debug("%s: unreadable: %s", source, exc)
            return MeshReport(source=source, readable=False, read_error=str(exc),
                              n_eigs=n_eigs)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        return MeshReport(source=source, readable=False, n_eigs=n_eigs,
                          read_error=f"vertices must have shape (n, 3), got {vertices.shape}")
    counts = _structure(vertices, faces)
    mesh, load_error = None, None
    try:
        mesh = mesh_from_arrays(vertices, faces, source=source, min_vertices=n_eigs + 2)
    except MeshError as exc:
        load_error = str(exc)
    report = MeshReport(source=source, n_eigs=n_eigs, **counts)
    return _with_spectrum(report, mesh, load_error, spectrum)


def _diagnose_mesh(mesh: Mesh, n_eigs: int, spectrum: bool) -> MeshReport:
    counts = _structure(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    report = MeshReport(source=mesh.source, n_eigs=n_eigs, **counts)
    return _with_spectrum(report, mesh, None, spectrum)


def _with_spectrum(
    report: MeshReport, mesh: Mesh | None, load_error: str | None, spectrum: bool
) -> MeshReport:
    """``report`` completed with the outcome of loading and of the eigensolve."""
    if mesh is None:
        return dataclasses.replace(
            report, loadable=False, load_error=load_error, spectrum_checked=spectrum,
            spectrum_ok=False if spectrum else None,
            spectrum_error=load_error if spectrum else None,
        )
    report = dataclasses.replace(report, loadable=True, loaded_vertices=mesh.n_vertices,
                                 loaded_faces=mesh.n_faces)
    if not spectrum:
        return report
    try:
        # Only whether a spectrum is computed (and by which solver) is reported, so no
        # farthest-point sample order (sample_size=1; 0.15 s at 5,000 vertices).
        spec = compute_spectrum(mesh, n_eigs=report.n_eigs, sample_size=1)
    except RMVMError as exc:
        return dataclasses.replace(report, spectrum_checked=True, spectrum_ok=False,
                                   spectrum_error=str(exc))
    except Exception as exc:  # noqa: BLE001 -- a diagnosis reports, it does not crash
        log.debug("unexpected eigensolver failure on %s", report.source, exc_info=True)
        return dataclasses.replace(report, spectrum_checked=True, spectrum_ok=False,
                                   spectrum_error=f"unexpected {type(exc).__name__}: {exc}")
    solver = spec.info.get("solver")
    return dataclasses.replace(report, spectrum_checked=True, spectrum_ok=True,
                               spectrum_solver=None if solver is None else str(solver))


def _triangles(faces: Any) -> np.ndarray:
    """Raw faces as ``(m, 3)`` int64, polygons fan-triangulated; indices not checked."""
    f = np.asarray(faces)
    if f.ndim == 2 and f.shape[1] == 3 and np.issubdtype(f.dtype, np.integer):
        return f.astype(np.int64)
    if f.ndim == 2 and f.shape[0] == 0:
        return np.zeros((0, 3), dtype=np.int64)
    polys = [np.asarray(p, dtype=np.int64) for p in faces]
    tris: list[tuple[np.integer, np.integer, np.integer]] = []
    for j, p in enumerate(polys):
        if p.ndim != 1 or len(p) < 3:
            raise MeshError(None, f"face {j} must list at least 3 vertex indices")
        tris.extend((p[0], p[i], p[i + 1]) for i in range(1, len(p) - 1))
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _structure(vertices: np.ndarray, faces: np.ndarray) -> dict[str, Any]:
    """The counts of :class:`MeshReport` (module docstring) of raw arrays.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3), float
        May hold NaN or inf.
    faces : numpy.ndarray, shape (n_faces, 3), integer
        May hold indices out of range.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n, m = len(v), len(f)
    finite = np.isfinite(v)
    finite_rows = finite.all(axis=1)
    in_range = ((f >= 0) & (f < n)).all(axis=1)
    fv = f[in_range]

    # -- face repairs: those of mesh_from_arrays, with their record
    with np.errstate(invalid="ignore", over="ignore"):
        areas = geometry.face_areas(v, fv)
    keep, face_fixes = face_repairs(fv, areas, keep_unmeasurable=True)
    removed = {r.kind: r.count for r in face_fixes}
    f2 = fv[keep]
    used = np.zeros(n, dtype=bool)
    used[f2.ravel()] = True
    area2 = areas[keep]

    # -- edges
    if len(f2):
        e = np.sort(np.concatenate([f2[:, [0, 1]], f2[:, [1, 2]], f2[:, [2, 0]]]), axis=1)
        edges, per_edge = _unique_pairs(e)
    else:
        edges, per_edge = np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
    boundary = edges[per_edge == 1]
    n_loops = 0
    if len(boundary):
        _, labels = connected_components(_graph(boundary, n), directed=False)
        n_loops = len(np.unique(labels[boundary[:, 0]]))

    # -- components of the referenced vertices
    n_components, largest = 0, 0
    if len(f2):
        _, labels = geometry.vertex_components(n, f2)
        sizes = np.bincount(labels[used])
        sizes = sizes[sizes > 0]
        n_components, largest = len(sizes), int(sizes.max())

    # -- duplicate vertices: identical coordinates
    n_unique = len(np.unique(v, axis=0)) if n else 0
    bbox = float(np.linalg.norm(np.ptp(v[finite_rows], axis=0))) if finite_rows.any() else 0.0
    return {
        "n_vertices": int(n),
        "n_faces": int(m),
        "n_nonfinite": int(np.count_nonzero(~finite)),
        "n_invalid_faces": int(m - np.count_nonzero(in_range)),
        "n_degenerate_faces": removed.get("degenerate_faces", 0),
        "n_duplicate_faces": removed.get("duplicate_faces", 0),
        "n_unreferenced_vertices": int(n - np.count_nonzero(used)),
        "n_duplicate_vertices": int(n - n_unique),
        "n_edges": int(len(edges)),
        "n_boundary_edges": int(len(boundary)),
        "n_boundary_loops": int(n_loops),
        "n_nonmanifold_edges": int(np.count_nonzero(per_edge > 2)),
        "n_nonmanifold_vertices": _nonmanifold_vertices(f2, n),
        "n_components": int(n_components),
        "largest_component_vertices": largest,
        "area": float(area2[np.isfinite(area2)].sum()),
        "bbox_diagonal": bbox,
    }


def _graph(edges: np.ndarray, n: int) -> sp.coo_matrix:
    """Undirected graph on ``n`` nodes of ``edges``, shape ``(n_edges, 2)``."""
    ones = np.ones(len(edges), dtype=np.int8)
    return sp.coo_matrix((ones, (edges[:, 0], edges[:, 1])), shape=(n, n))


def _unique_pairs(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(pairs, axis=0, return_counts=True)`` of non-negative integer pairs.

    By one int64 key per row, a 1-D sort: at 30,000 rows about 40x faster than ``axis=0``
    (which sorts the rows as opaque bytes). The same rows in the same (lexicographic)
    order, and the same counts.

    Parameters
    ----------
    pairs : numpy.ndarray, shape (n_pairs, 2), integer
        Non-empty; entries at least 0 and below 2**31.

    Returns
    -------
    rows : numpy.ndarray, shape (n_unique, 2), int64
    counts : numpy.ndarray, shape (n_unique,), int64
    """
    pairs = np.asarray(pairs, dtype=np.int64)
    base = int(pairs[:, 1].max()) + 1
    keys, counts = np.unique(pairs[:, 0] * base + pairs[:, 1], return_counts=True)
    return np.stack([keys // base, keys % base], axis=1), counts


def _nonmanifold_vertices(faces: np.ndarray, n: int) -> int:
    """Vertices whose incident faces form more than one edge-connected fan.

    Each face corner is a node; two corners at the same vertex are linked when their faces
    share an edge at that vertex. A vertex is manifold when its corners form one group.

    Parameters
    ----------
    faces : numpy.ndarray, shape (n_faces, 3), int64
        Valid, non-degenerate triangles.
    n : int
        Number of vertices.
    """
    m = len(faces)
    if m == 0:
        return 0
    corner_vertex = faces.ravel()  # corner 3 * face + k sits at faces[face, k]
    corner = np.arange(3 * m)
    nxt = faces[:, [1, 2, 0]].ravel()
    prv = faces[:, [2, 0, 1]].ravel()
    kv = np.concatenate([corner_vertex, corner_vertex])
    kw = np.concatenate([nxt, prv])
    kc = np.concatenate([corner, corner])
    order = np.lexsort((kw, kv))  # edges (vertex, other end) grouped
    kv, kw, kc = kv[order], kw[order], kc[order]
    same = (kv[1:] == kv[:-1]) & (kw[1:] == kw[:-1])
    ones = np.ones(int(np.count_nonzero(same)), dtype=np.int8)
    graph = sp.coo_matrix((ones, (kc[:-1][same], kc[1:][same])), shape=(3 * m, 3 * m))
    _, fan = connected_components(graph, directed=False)
    pairs, _ = _unique_pairs(np.stack([corner_vertex, fan], axis=1))
    fans_per_vertex = np.bincount(pairs[:, 0], minlength=n)
    return int(np.count_nonzero(fans_per_vertex > 1))
