"""SHREC'10 robustness transformations, applied on the fly to test meshes.

Bronstein et al., "SHREC 2010: robust large-scale shape retrieval benchmark" perturb every
query shape with one of a few transformation classes at five strengths. This module
reproduces them on :class:`~rmvm.mesh.Mesh` objects, each seeded and deterministic:

============== ===========================================================================
name           strength ``k`` = 1 .. 5
============== ===========================================================================
``isometry``   identity (the poses of a collection already are near-isometries); ``k``
               is ignored
``noise``      Gaussian offsets along the vertex normals, standard deviation
               ``NOISE_LEVEL * k`` (0.1 k) times the mean edge length
``sampling``   edge-collapse decimation to ``SAMPLING_FRACTIONS[k-1]`` (80, 60, 40, 30,
               20 %) of the vertices; the vertex order is shuffled
``scale``      uniform scaling (about the origin) by ``2 ** (+-k / 2)``, sign at random
``holes``      ``HOLES_PER_STRENGTH * k`` (2 k) disjoint geodesic discs of
               ``HOLE_AREA`` (1 %) of the area each are cut out: 2, 4, ..., 10 % removed
``partiality`` one geodesic ball around a random vertex is cut off, removing
               ``PARTIALITY_FRACTIONS[k-1]`` (5, 10, 20, 30, 40 %) of the area
``topology``   facing vertex pairs closer than ``TOPOLOGY_RADIUS * k`` (0.5 k) mean edge
               lengths in space but more than ``TOPOLOGY_GEODESIC`` (10) mean edge lengths
               apart along the edge graph are welded (touching parts get connected)
``scan``       a scan-like combination, :data:`COMPOSITES`: ``holes``, then ``sampling``,
               then ``noise``, each at strength ``k``
============== ===========================================================================

Combined damage: ``"noise:2+holes:2"`` applies ``noise`` at 2, then ``holes`` at 2, to one
copy (each stage with the generator it would get alone, drawn from the *input* mesh's
digest, so the first stage is exactly the single transform).

Every transform has the signature ``f(mesh, strength, rng) -> Mesh`` (see
:data:`TRANSFORMS`); :func:`apply_transform` draws the generator from a seed and the mesh's
content digest, so every mesh gets its own but reproducible randomness, and tags the result's
``source``. Every output but ``isometry``'s (the input's arrays as they are) went through
:func:`rmvm.mesh.mesh_from_arrays`: one connected component, no degenerate or duplicate
triangles, no unreferenced vertices. The cleaning the transforms need (vertices left without
faces, pieces cut off by a hole) is done here before that call, so the expected repairs do
not log warnings on ``rmvm.mesh``.

Distances "along the surface" are shortest paths on the edge graph weighted by edge lengths
(:func:`scipy.sparse.csgraph.dijkstra`), which overestimate geodesic distances by a few
percent on regular triangulations.
"""

from __future__ import annotations

import dataclasses
import logging
import zlib
from collections.abc import Callable, Iterable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from rmvm import geometry
from rmvm.mesh import DEGENERATE_AREA_RTOL, Mesh, mesh_from_arrays

__all__ = [
    "COMPOSITES",
    "TransformHook",
    "HOLES_PER_STRENGTH",
    "HOLE_AREA",
    "MAX_STRENGTH",
    "NOISE_LEVEL",
    "PARTIALITY_FRACTIONS",
    "SAMPLING_FRACTIONS",
    "SAMPLING_MIN_VERTICES",
    "TOPOLOGY_GEODESIC",
    "TOPOLOGY_RADIUS",
    "TRANSFORMS",
    "apply_transform",
    "holes",
    "isometry",
    "noise",
    "parse_transform",
    "parse_stages",
    "canonical_spec",
    "partiality",
    "sampling",
    "scale",
    "topology",
    "transform_specs",
]

log = logging.getLogger("rmvm.transforms")

#: Strengths run from 1 to this value.
MAX_STRENGTH: int = 5
#: ``noise``: standard deviation per strength level, in units of the mean edge length.
NOISE_LEVEL: float = 0.1
#: ``sampling``: fraction of the vertices kept at strengths 1 .. 5.
SAMPLING_FRACTIONS: tuple[float, ...] = (0.8, 0.6, 0.4, 0.3, 0.2)
#: ``sampling`` never decimates below this many vertices (nor below the input's count).
SAMPLING_MIN_VERTICES: int = 64
#: ``holes``: area of one hole, as a fraction of the mesh area.
HOLE_AREA: float = 0.01
#: ``holes``: number of holes per strength level.
HOLES_PER_STRENGTH: int = 2
#: ``partiality``: fraction of the area removed at strengths 1 .. 5.
PARTIALITY_FRACTIONS: tuple[float, ...] = (0.05, 0.10, 0.20, 0.30, 0.40)
#: ``topology``: welding radius per strength level, in units of the mean edge length.
TOPOLOGY_RADIUS: float = 0.5
#: ``topology``: welded vertices are more than this many mean edge lengths apart on the
#: edge graph (4 to 20 times the welding radius, whatever the strength, so that a larger
#: strength welds a superset of candidate pairs).
TOPOLOGY_GEODESIC: float = 10.0

# partiality: a centre whose cut is this close (relative) to the target is taken at once;
# otherwise up to _PARTIALITY_TRIES centres are tried and the closest cut is used
_PARTIALITY_ACCEPT = 0.05
_PARTIALITY_TRIES = 12
# holes: centres are at least this many hole radii apart (graph distance)
_HOLE_SPACING = 3.0
# holes: a hole may cut off at most this fraction of the area as extra pieces
_HOLE_SPILL = 1e-3
# sampling: edges in the cheapest part (this quantile) are candidates in each round
_COLLAPSE_QUANTILE = 0.5
# sampling: selection passes per round (each adds independent edges), and "no rank"
_LUBY_ITERATIONS = 6
_NO_RANK = np.iinfo(np.int64).max
# sampling: reject a collapse that turns a neighbouring triangle's normal by more than
# arccos of this value (0.5: 60 degrees)
_COLLAPSE_MIN_COS = 0.5

Transform = Callable[[Mesh, int, np.random.Generator], Mesh]


# ----------------------------------------------------------------------------- helpers


def _largest_by_area(n: int, faces: np.ndarray, face_area: np.ndarray) -> np.ndarray:
    """Mask of the faces in the connected component of largest area."""
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)
    labels = geometry.vertex_components(n, faces)[1][faces[:, 0]]
    area = np.bincount(labels, weights=face_area)
    return labels == int(np.argmax(area))


def _finish(
    vertices: np.ndarray,
    faces: np.ndarray,
    source: str | None,
    *,
    keep_largest: bool = True,
) -> Mesh:
    """Drop degenerate and duplicate faces, the smaller components, unused vertices; validate.

    The same repairs as :func:`rmvm.mesh.mesh_from_arrays` (which then has nothing left to
    repair, so it logs no warnings), except that the largest component is the one of
    largest area.
    """
    faces = faces[
        (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    ]
    if len(faces):
        area = geometry.face_areas(vertices, faces)
        faces = faces[area > DEGENERATE_AREA_RTOL * float(area.mean())]
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(first)]
    if keep_largest:
        faces = faces[_largest_by_area(len(vertices), faces,
                                       geometry.face_areas(vertices, faces))]
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    new_index = np.cumsum(used) - 1
    return mesh_from_arrays(vertices[used], new_index[faces], source=source)


def _with_source(mesh: Mesh, source: str | None) -> Mesh:
    return dataclasses.replace(mesh, source=source)


def _ball_order(
    graph: sp.csr_matrix, faces: np.ndarray, centre: int, limit: float
) -> tuple[np.ndarray, np.ndarray]:
    """Faces ordered by graph distance from ``centre`` (max over corners, then mean).

    Returns the order of the faces reached within ``limit`` and the vertex distances.
    """
    d = dijkstra(graph, directed=False, indices=centre, limit=limit)
    fd = d[faces]
    dmax = fd.max(axis=1)
    reached = np.flatnonzero(np.isfinite(dmax))
    order = reached[np.lexsort((fd[reached].mean(axis=1), dmax[reached]))]
    return order, d


def _ball(
    graph: sp.csr_matrix,
    faces: np.ndarray,
    face_area: np.ndarray,
    centre: int,
    target: float,
) -> tuple[np.ndarray, float, np.ndarray]:
    """The geodesic ball around ``centre`` of area ``target`` (the first faces to reach it).

    Returns the indices of its faces, its radius (largest corner distance) and the vertex
    distances from the centre (finite at least up to three radii, where reached).
    """
    limit = 4.0 * np.sqrt(target / np.pi)  # four times the radius of a flat disc
    while True:
        order, d = _ball_order(graph, faces, centre, limit)
        cum = np.cumsum(face_area[order])
        if cum.size and cum[-1] >= target:
            k = int(np.searchsorted(cum, target)) + 1
            radius = float(d[faces[order[k - 1]]].max())
            if limit >= _HOLE_SPACING * radius or not np.isfinite(limit):
                return order[:k], radius, d
        if not np.isfinite(limit):
            return order, float(np.max(d[np.isfinite(d)])), d
        limit = limit * 2.0 if cum.size and cum[-1] > 0.1 * target else np.inf


# ----------------------------------------------------------------------------- transforms


def isometry(mesh: Mesh, strength: int, rng: np.random.Generator) -> Mesh:
    """Identity: the poses of a collection already provide the isometric deformations.

    Parameters
    ----------
    mesh : Mesh
    strength : int
        Ignored (every strength gives the input).
    rng : numpy.random.Generator
        Unused.

    Returns
    -------
    Mesh
        The same arrays (a new object).
    """
    return _with_source(mesh, mesh.source)


def noise(
    mesh: Mesh,
    strength: int,
    rng: np.random.Generator,
    *,
    along_normals: bool = True,
) -> Mesh:
    """Gaussian vertex jitter.

    Strength ``k`` moves every vertex by ``sigma * z`` with ``z ~ N(0, 1)`` along its unit
    (area-weighted) normal, ``sigma = NOISE_LEVEL * k * mean_edge_length`` (0.1, 0.2, ...,
    0.5 mean edge lengths for ``k`` = 1 .. 5), so the RMS displacement is ``sigma``.

    Parameters
    ----------
    mesh : Mesh
    strength : int
        1 .. 5.
    rng : numpy.random.Generator
    along_normals : bool
        Move along the normals (default). If false, add isotropic 3D noise of standard
        deviation ``sigma / sqrt(3)`` per coordinate (RMS displacement ``sigma`` too).

    Returns
    -------
    Mesh
        Same faces and vertex order; only the coordinates change.
    """
    sigma = NOISE_LEVEL * strength * mesh.mean_edge_length()
    v = mesh.vertices
    if along_normals:
        n = geometry.vertex_normals(v, mesh.faces)
        new = v + (sigma * rng.standard_normal(len(v)))[:, None] * n
    else:
        new = v + (sigma / np.sqrt(3.0)) * rng.standard_normal(v.shape)
    return mesh_from_arrays(new, mesh.faces, source=mesh.source)


def scale(mesh: Mesh, strength: int, rng: np.random.Generator) -> Mesh:
    """Uniform scaling about the origin.

    Strength ``k`` multiplies every coordinate by ``2 ** (k / 2)`` or ``2 ** (-k / 2)``
    (each with probability 1/2), so the area changes by a factor ``2 ** (+-k)``.

    Parameters
    ----------
    mesh : Mesh
    strength : int
        1 .. 5.
    rng : numpy.random.Generator
        Draws the sign.

    Returns
    -------
    Mesh
        Same faces and vertex order.
    """
    sign = 1.0 if rng.random() < 0.5 else -1.0
    factor = 2.0 ** (sign * strength / 2.0)
    return mesh_from_arrays(mesh.vertices * factor, mesh.faces, source=mesh.source)


def _face_quadrics(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted plane quadrics (Garland-Heckbert) summed on the vertices, (n, 4, 4)."""
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    cr = np.cross(v1 - v0, v2 - v0)
    norm = np.linalg.norm(cr, axis=1, keepdims=True)
    nrm = np.divide(cr, norm, out=np.zeros_like(cr), where=norm > 0)
    plane = np.concatenate([nrm, -np.einsum("ij,ij->i", nrm, v0)[:, None]], axis=1)
    kf = 0.5 * norm[:, :, None] * plane[:, :, None] * plane[:, None, :]
    q = np.zeros((len(vertices), 4, 4))
    for k in range(3):
        np.add.at(q, faces[:, k], kf)
    return q


def _placement(q: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """Position minimising the summed quadric ``q`` near the midpoint of ``pa`` and ``pb``.

    A small Tikhonov term towards the midpoint makes every system solvable (flat and ridge
    neighbourhoods have singular quadrics) and picks the optimum closest to the midpoint;
    a position farther than the edge length from the midpoint falls back to the midpoint.
    """
    mid = 0.5 * (pa + pb)
    a = q[:, :3, :3]
    lam = 1e-2 * np.trace(a, axis1=1, axis2=2) / 3.0 + 1e-300
    rhs = -q[:, :3, 3] + lam[:, None] * mid
    x = np.linalg.solve(a + lam[:, None, None] * np.eye(3), rhs[:, :, None])[:, :, 0]
    far = ~np.isfinite(x).all(axis=1) | (
        np.linalg.norm(x - mid, axis=1) > np.linalg.norm(pb - pa, axis=1)
    )
    x[far] = mid[far]
    return x


def _collapse_round(
    v: np.ndarray,
    f: np.ndarray,
    q: np.ndarray,
    n_remove: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, int]:
    """One batch of independent, valid shortest-edge collapses (in place on ``v``, ``q``)."""
    n = len(v)
    keys = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, n_faces = np.unique(keys[:, 0] * n + keys[:, 1], return_counts=True)
    e = np.stack([uniq // n, uniq % n], axis=1)
    # vertices on a boundary or a non-manifold edge never move
    locked = np.zeros(n, dtype=bool)
    locked[e[n_faces != 2].ravel()] = True
    adj = sp.coo_matrix(
        (np.ones(2 * len(e)), (np.concatenate([e[:, 0], e[:, 1]]),
                               np.concatenate([e[:, 1], e[:, 0]]))),
        shape=(n, n),
    ).tocsr()
    common = np.asarray((adj @ adj)[e[:, 0], e[:, 1]]).ravel()
    # link condition: the endpoints share exactly the two opposite vertices
    ok = (n_faces == 2) & (common == 2) & ~locked[e[:, 0]] & ~locked[e[:, 1]]
    cost = geometry.edge_lengths(v, e) * (1.0 + 0.05 * rng.random(len(e)))
    if not ok.any():
        return v, f, 0
    ok &= cost <= np.quantile(cost[ok], _COLLAPSE_QUANTILE)
    cand = np.flatnonzero(ok)
    rank = np.full(len(e), _NO_RANK)
    rank[cand[np.argsort(cost[cand], kind="stable")]] = np.arange(len(cand))
    # Luby-style independent set: an edge is taken when it has the lowest rank among the
    # candidates with an endpoint within one edge of its endpoints; the candidates next to
    # taken edges are then dropped and the selection repeated. No two taken edges have
    # adjacent (or shared) endpoints, so their stars are disjoint and the collapses of one
    # round do not interact.
    taken: list[np.ndarray] = []
    blocked = np.zeros(n, dtype=bool)
    for _ in range(_LUBY_ITERATIONS):
        if len(cand) == 0:
            break
        m = np.full(n, _NO_RANK)
        np.minimum.at(m, e[cand, 0], rank[cand])
        np.minimum.at(m, e[cand, 1], rank[cand])
        ring = m.copy()
        np.minimum.at(ring, e[:, 0], m[e[:, 1]])
        np.minimum.at(ring, e[:, 1], m[e[:, 0]])
        new = cand[(ring[e[cand, 0]] == rank[cand]) & (ring[e[cand, 1]] == rank[cand])]
        taken.append(new)
        hit = np.zeros(n, dtype=bool)
        hit[e[new].ravel()] = True
        blocked |= hit
        blocked[e[hit[e[:, 0]], 1]] = True
        blocked[e[hit[e[:, 1]], 0]] = True
        cand = cand[~(blocked[e[cand, 0]] | blocked[e[cand, 1]])]
    take = np.concatenate(taken) if taken else np.zeros(0, dtype=np.int64)
    take = take[np.argsort(rank[take])]
    if len(take) == 0:
        return v, f, 0
    a, b = e[take, 0], e[take, 1]
    pos = _placement(q[a] + q[b], v[a], v[b])
    # normal check on the triangles around each taken edge (their stars are disjoint)
    owner = np.full(n, -1)
    owner[a] = np.arange(len(take))
    owner[b] = np.arange(len(take))
    fo = owner[f].max(axis=1)
    star = np.flatnonzero(fo >= 0)
    fs, os_ = f[star], fo[star]
    moved = owner[fs] >= 0
    vanishing = moved.sum(axis=1) == 2
    old = v[fs]
    new = np.where(moved[:, :, None], pos[os_][:, None, :], old)
    n_old = np.cross(old[:, 1] - old[:, 0], old[:, 2] - old[:, 0])
    n_new = np.cross(new[:, 1] - new[:, 0], new[:, 2] - new[:, 0])
    dot = np.einsum("ij,ij->i", n_old, n_new)
    good_face = vanishing | (
        dot > _COLLAPSE_MIN_COS * np.linalg.norm(n_old, axis=1) * np.linalg.norm(n_new, axis=1)
    )
    bad = np.zeros(len(take), dtype=bool)
    bad[os_[~good_face]] = True
    keep = np.flatnonzero(~bad)[:n_remove]
    if len(keep) == 0:
        return v, f, 0
    a, b = a[keep], b[keep]
    v[a] = pos[keep]
    q[a] += q[b]
    remap = np.arange(n)
    remap[b] = a
    f = remap[f]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    return v, f, len(keep)


def sampling(mesh: Mesh, strength: int, rng: np.random.Generator) -> Mesh:
    """Change of the vertex count by edge-collapse decimation.

    Strength ``k`` keeps ``SAMPLING_FRACTIONS[k - 1]`` (80, 60, 40, 30, 20 %) of the vertices
    (at least ``min(n_vertices, SAMPLING_MIN_VERTICES)``), by shortest-edge collapses done
    in vectorised batches: in each round the shorter half of the collapsible edges are
    candidates, and an independent set of them is taken (Luby-style: an edge whose length is
    the smallest among the candidates within one edge of its endpoints, repeated on what is
    left), so the collapses of a round do not touch each other. An edge is collapsible when
    it is interior and its endpoints share exactly its two opposite vertices (the link
    condition, which keeps a manifold manifold) and no neighbouring triangle turns by more
    than 60 degrees; boundary vertices never move. The merged vertex goes where the summed
    plane quadrics of the two endpoints (Garland-Heckbert, accumulated over the collapses)
    are smallest, regularised towards the edge midpoint, so the surface and its area are
    kept (within 0.1 % on FAUST at 20 %). Edge lengths carry a 5 % random jitter from
    ``rng`` (tie breaking). The output's vertex order is a random permutation, so it is not
    in vertex correspondence with the input.

    Parameters
    ----------
    mesh : Mesh
    strength : int
        1 .. 5.
    rng : numpy.random.Generator

    Returns
    -------
    Mesh
        Fewer vertices and faces, same topology (a watertight manifold input stays one).
    """
    n = mesh.n_vertices
    target = max(int(round(SAMPLING_FRACTIONS[strength - 1] * n)),
                 min(n, SAMPLING_MIN_VERTICES))
    v = np.array(mesh.vertices, dtype=np.float64)
    f = np.array(mesh.faces, dtype=np.int64)
    q = _face_quadrics(v, f)
    alive, stalled = n, 0
    while alive > target and stalled < 3:
        v, f, done = _collapse_round(v, f, q, alive - target, rng)
        alive -= done
        stalled = stalled + 1 if done == 0 else 0
    if alive > target:
        log.debug("%s: decimation stopped at %d vertices (target %d)",
                  mesh.source or "<array>", alive, target)
    used = np.zeros(n, dtype=bool)
    used[f.ravel()] = True
    perm = rng.permutation(np.flatnonzero(used))
    new_index = np.full(n, -1)
    new_index[perm] = np.arange(len(perm))
    return _finish(v[perm], new_index[f], mesh.source)


def holes(mesh: Mesh, strength: int, rng: np.random.Generator) -> Mesh:
    """Cut small holes.

    Strength ``k`` removes ``HOLES_PER_STRENGTH * k`` (2, 4, ..., 10) geodesic discs of
    ``HOLE_AREA`` (1 %) of the area each, so 2 % to 10 % of the area in all. A disc is the
    set of triangles closest (largest corner distance on the edge graph) to a random centre
    vertex, just enough to reach its area. Centres are at least three disc radii apart, and a
    centre whose disc would cut a piece off the mesh (more than 0.1 % of the area) is
    rejected, so the holes are separate and the result has about the documented area.

    Parameters
    ----------
    mesh : Mesh
    strength : int
        1 .. 5.
    rng : numpy.random.Generator

    Returns
    -------
    Mesh
        With ``2 k`` boundary loops (fewer when no free centre was left).
    """
    v, f = mesh.vertices, mesh.faces
    fa = mesh.face_areas()
    total = float(fa.sum())
    graph = geometry.edge_graph(v, f)
    n_holes = HOLES_PER_STRENGTH * strength
    removed = np.zeros(len(f), dtype=bool)
    free = np.ones(len(v), dtype=bool)
    made = 0
    for _ in range(20 * n_holes):
        if made == n_holes or not free.any():
            break
        centre = int(rng.choice(np.flatnonzero(free)))
        ball, radius, d = _ball(graph, f, fa, centre, HOLE_AREA * total)
        free[centre] = False
        trial = removed.copy()
        trial[ball] = True
        rest = ~trial
        kept = _largest_by_area(len(v), f[rest], fa[rest])
        if fa[rest].sum() - fa[rest][kept].sum() > _HOLE_SPILL * total:
            continue  # this disc would cut a part off
        removed = trial
        free &= ~(d <= _HOLE_SPACING * radius)
        made += 1
    if made < n_holes:
        log.debug("%s: made %d of %d holes", mesh.source or "<array>", made, n_holes)
    return _finish(v, f[~removed], mesh.source)


def partiality(mesh: Mesh, strength: int, rng: np.random.Generator) -> Mesh:
    """Cut off one part.

    Strength ``k`` removes a geodesic ball around a random vertex holding
    ``PARTIALITY_FRACTIONS[k - 1]`` (5, 10, 20, 30, 40 %) of the area (the triangles closest
    to the centre along the edge graph, largest corner distance first) and keeps the largest
    remaining component. When the ball cuts pieces off (a ball at the shoulder separates the
    arm), its size is searched so that the removed area (ball plus pieces) is as close to
    the target as this centre allows; a centre that misses the target by more than 5 %
    (relative) is replaced by another random one, up to 12 centres, and the closest of
    them is used. The same generator state gives the same centre at every strength, so
    the cuts of increasing strength are nested when the first centre succeeds.

    Parameters
    ----------
    mesh : Mesh
    strength : int
        1 .. 5.
    rng : numpy.random.Generator

    Returns
    -------
    Mesh
        One component with one boundary loop (or several, when pieces were cut off).
    """
    v, f = mesh.vertices, mesh.faces
    fa = mesh.face_areas()
    total = float(fa.sum())
    graph = geometry.edge_graph(v, f)
    target = PARTIALITY_FRACTIONS[strength - 1]
    centres = rng.permutation(len(v))[:_PARTIALITY_TRIES]
    best: tuple[float, np.ndarray] | None = None

    def cut(order: np.ndarray, k: int) -> tuple[float, np.ndarray]:
        keep = np.ones(len(f), dtype=bool)
        keep[order[:k]] = False
        idx = np.flatnonzero(keep)
        idx = idx[_largest_by_area(len(v), f[idx], fa[idx])]
        return 1.0 - fa[idx].sum() / total, idx

    for centre in centres:
        order, _ = _ball_order(graph, f, int(centre), np.inf)
        cum = np.cumsum(fa[order])
        # the removed fraction grows with the ball and is at least the ball's area: the
        # smallest ball removing >= target has at most k0 faces
        k0 = min(int(np.searchsorted(cum, target * total)) + 1, len(order) - 1)
        frac, idx = cut(order, k0)
        if frac > target * (1.0 + _PARTIALITY_ACCEPT):  # pieces fell off
            lo, hi = 0, k0  # cut(lo) < target <= cut(hi)
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if cut(order, mid)[0] < target:
                    lo = mid
                else:
                    hi = mid
            frac, idx = min(cut(order, lo), cut(order, hi), key=lambda c: abs(c[0] - target))
        if best is None or abs(frac - target) < abs(best[0] - target):
            best = (frac, idx)
        if abs(frac - target) <= _PARTIALITY_ACCEPT * target:
            break
    assert best is not None
    if abs(best[0] - target) > _PARTIALITY_ACCEPT * target:
        log.debug("%s: partiality removed %.3f of the area (target %.3f)",
                  mesh.source or "<array>", best[0], target)
    return _finish(v, f[best[1]], mesh.source, keep_largest=False)


def topology(mesh: Mesh, strength: int, rng: np.random.Generator) -> Mesh:
    """Glue parts that nearly touch (topological shortcuts).

    Strength ``k`` sets the welding radius ``r = TOPOLOGY_RADIUS * k * mean_edge_length``
    (0.5, 1.0, ..., 2.5 mean edge lengths). Candidate pairs are vertices closer than ``r``
    in space whose normals point against each other (negative dot product: two surfaces
    facing each other) and that are more than ``TOPOLOGY_GEODESIC * mean_edge_length`` (10
    mean edge lengths) apart along the edge graph, or in different components. The graph
    threshold does not depend on ``k``, so a larger strength has a superset of candidates.
    They are matched one to one, closest pairs first, and every matched pair is merged into
    one vertex at its midpoint; the faces are re-indexed and duplicate faces dropped. The
    vertex count decreases by the number of welded pairs (exactly, unless a welded triangle
    became degenerate and was dropped; and before smaller components, if any remain, are
    dropped). The result is usually non-manifold along the seam (edges with more than two
    triangles), which the Laplacians handle. A mesh without such pairs is returned
    unchanged (logged at debug level). ``rng`` is unused.

    Parameters
    ----------
    mesh : Mesh
        May have several components (e.g. built with ``components="all"``); the result
        keeps the largest one after welding.
    strength : int
        1 .. 5.
    rng : numpy.random.Generator
        Unused (the transform is deterministic).

    Returns
    -------
    Mesh
    """
    v, f = mesh.vertices, mesh.faces
    mel = mesh.mean_edge_length()
    r = TOPOLOGY_RADIUS * strength * mel
    far = TOPOLOGY_GEODESIC * mel
    from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import

    pairs = cKDTree(v).query_pairs(r, output_type="ndarray")
    if len(pairs):
        nrm = geometry.vertex_normals(v, f)
        pairs = pairs[np.einsum("ij,ij->i", nrm[pairs[:, 0]], nrm[pairs[:, 1]]) < 0.0]
    if len(pairs):
        graph = geometry.edge_graph(v, f)
        sources, inverse = np.unique(pairs[:, 0], return_inverse=True)
        d = np.empty(len(pairs))
        for start in range(0, len(sources), 256):  # (256, n) distance blocks
            block = dijkstra(graph, directed=False, indices=sources[start:start + 256],
                             limit=far)
            sel = np.flatnonzero((inverse >= start) & (inverse < start + 256))
            d[sel] = block[inverse[sel] - start, pairs[sel, 1]]
        pairs = pairs[d > far]
    if len(pairs) == 0:
        log.debug("%s: topology found no close parts to weld (radius %.3g)",
                  mesh.source or "<array>", r)
        return _finish(v, f, mesh.source)
    dist = np.linalg.norm(v[pairs[:, 0]] - v[pairs[:, 1]], axis=1)
    m = _greedy_matching(pairs[np.argsort(dist, kind="stable")], len(v))
    new_v = np.array(v, dtype=np.float64)
    new_v[m[:, 0]] = 0.5 * (v[m[:, 0]] + v[m[:, 1]])
    remap = np.arange(len(v))
    remap[m[:, 1]] = m[:, 0]
    log.debug("%s: topology welded %d vertex pairs (radius %.3g)",
              mesh.source or "<array>", len(m), r)
    return _finish(new_v, remap[f], mesh.source)


def _greedy_matching(pairs: np.ndarray, n: int) -> np.ndarray:
    """The greedy one-to-one matching of ``pairs`` taken in the order given.

    The result is that of the sequential rule (take each pair in order unless one of its
    vertices is already taken), computed in rounds: every pair that comes first among the
    remaining pairs of *both* its vertices is taken, and the pairs touching a taken vertex
    are dropped. Such a pair is the one the sequential rule takes for those vertices (each
    earlier pair at either vertex was dropped because of a pair that came before it), so
    both give the same matching (the locally-dominant algorithm for the greedy matching;
    Preis, STACS 1999), in a few vectorised rounds instead of a loop over every pair.

    Parameters
    ----------
    pairs : numpy.ndarray, shape (m, 2), int
        Vertex pairs in order of priority (``i != j``).
    n : int
        Number of vertices.

    Returns
    -------
    numpy.ndarray, shape (k, 2), int64
        The matched pairs, in the order given.
    """
    pairs = np.asarray(pairs, dtype=np.int64)
    alive = np.ones(len(pairs), dtype=bool)
    taken = np.zeros(len(pairs), dtype=bool)
    used = np.zeros(n, dtype=bool)
    while alive.any():
        idx = np.flatnonzero(alive)
        first = np.full(n, len(pairs))
        np.minimum.at(first, pairs[idx, 0], idx)  # a pair's index is its priority
        np.minimum.at(first, pairs[idx, 1], idx)
        win = idx[(first[pairs[idx, 0]] == idx) & (first[pairs[idx, 1]] == idx)]
        taken[win] = True
        used[pairs[win].ravel()] = True
        alive[idx] = ~(used[pairs[idx, 0]] | used[pairs[idx, 1]])
    return pairs[taken]


#: The transformations by name; each maps ``(mesh, strength, rng)`` to a new mesh.
TRANSFORMS: dict[str, Transform] = {
    "isometry": isometry,
    "noise": noise,
    "sampling": sampling,
    "scale": scale,
    "holes": holes,
    "partiality": partiality,
    "topology": topology,
}


#: Bump when any transform's output changes (part of :attr:`TransformHook.token`).
TRANSFORM_VERSION = 1


@dataclasses.dataclass(frozen=True)
class TransformHook:
    """``apply_transform(mesh, spec, seed=seed)`` as a picklable mesh hook
    (:func:`rmvm.batch.compute_spectra`'s ``mesh_hook``) that names itself: a cache can
    look the spectrum of the transformed mesh up by the input mesh and :attr:`token`,
    without making the copy.

    Attributes
    ----------
    spec : str
        As :func:`apply_transform` reads it.
    seed : int
    """

    spec: str
    seed: int = 0

    def __call__(self, mesh: Mesh) -> Mesh:
        return apply_transform(mesh, self.spec, seed=self.seed)

    @property
    def token(self) -> str:
        """What the output depends on besides the input mesh."""
        return f"{canonical_spec(self.spec)}|seed={self.seed}|v{TRANSFORM_VERSION}"

    def source_of(self, mesh: Mesh) -> str:
        """The ``source`` the transformed mesh gets."""
        return (mesh.source or "<array>") + f"[{canonical_spec(self.spec)}]"


#: Named combinations: name -> the transforms applied in order, each at the given strength.
COMPOSITES: dict[str, tuple[str, ...]] = {
    "scan": ("holes", "sampling", "noise"),
}


# ----------------------------------------------------------------------------- entry points


def _check_strength(name: str, strength: object) -> int:
    if isinstance(strength, bool) or not isinstance(strength, int | np.integer):
        raise ValueError(f"strength of {name!r} must be an integer 1..{MAX_STRENGTH}, "
                         f"got {strength!r}")
    if not 1 <= int(strength) <= MAX_STRENGTH:
        raise ValueError(f"strength of {name!r} must lie in 1..{MAX_STRENGTH}, got {strength}")
    return int(strength)


def _check_name(name: str) -> str:
    key = name.strip().lower()
    if key not in TRANSFORMS and key not in COMPOSITES:
        raise ValueError(f"unknown transform {name.strip()!r}; valid names: "
                         + ", ".join([*TRANSFORMS, *COMPOSITES]))
    return key


def parse_stages(spec: str) -> list[tuple[str, int]]:
    """The single transforms a spec applies, in order.

    Parameters
    ----------
    spec : str
        ``"name[:strength]"`` (a name of :data:`TRANSFORMS` or :data:`COMPOSITES`), or
        several joined by ``+`` (``"noise:2+holes:2"``).

    Returns
    -------
    list of (str, int)
        E.g. ``[("noise", 2), ("holes", 2)]``; ``"scan:3"`` gives
        ``[("holes", 3), ("sampling", 3), ("noise", 3)]``.

    Raises
    ------
    ValueError
        As :func:`parse_transform`, for any part, or for an empty part.
    """
    if not isinstance(spec, str):
        raise ValueError(f"transform spec must be a string like 'noise:2', got {spec!r}")
    stages: list[tuple[str, int]] = []
    for part in spec.split("+"):
        if not part.strip():
            raise ValueError(f"empty part in transform spec {spec!r}")
        name, level = parse_transform(part)
        stages += [(n, level) for n in COMPOSITES.get(name, (name,))]
    return stages


def canonical_spec(spec: str) -> str:
    """``spec`` with each ``+`` part as ``"name:strength"`` (names as given, composites kept)."""
    return "+".join("{}:{}".format(*parse_transform(part)) for part in spec.split("+"))


def parse_transform(spec: str) -> tuple[str, int]:
    """Split a transform spec ``"name"`` or ``"name:strength"``.

    Parameters
    ----------
    spec : str
        A name from :data:`TRANSFORMS` (case-insensitive, surrounding spaces ignored),
        optionally followed by ``:`` and an integer strength 1..5. A bare name means
        strength 1 (the mildest).

    Returns
    -------
    (str, int)
        E.g. ``("partiality", 3)`` for ``"partiality:3"``, ``("noise", 1)`` for ``"noise"``.

    Raises
    ------
    ValueError
        Unknown name (the message lists the valid ones), a strength that is not an integer,
        or one outside 1..5.
    """
    if not isinstance(spec, str):
        raise ValueError(f"transform spec must be a string like 'noise:2', got {spec!r}")
    name, sep, level = spec.partition(":")
    key = _check_name(name)
    if not sep:
        return key, 1
    try:
        strength = int(level.strip())
    except ValueError:
        raise ValueError(f"strength in transform spec {spec!r} must be an integer "
                         f"1..{MAX_STRENGTH}, got {level.strip()!r}") from None
    return key, _check_strength(key, strength)


def transform_specs(items: Iterable[str]) -> list[str]:
    """Expand transform specs with strength ranges into canonical ``"name:strength"`` specs.

    Parameters
    ----------
    items : iterable of str
        Each a comma-separated list of specs (:func:`parse_transform`), where a strength
        may be a range ``lo-hi``: ``["noise:1-3,partiality:2"]``.

    Returns
    -------
    list of str
        ``["noise:1", "noise:2", "noise:3", "partiality:2"]``: canonical names, first
        occurrence order, no duplicates.

    Raises
    ------
    ValueError
        For a spec :func:`parse_transform` refuses, or an empty range (``lo > hi``).
    """
    specs: list[str] = []
    for item in items:
        for part in filter(None, (s.strip() for s in item.split(","))):
            if "+" in part:  # a combination: no ranges
                parse_stages(part)
                specs.append(canonical_spec(part))
                continue
            name, _, level = part.partition(":")
            lo, dash, hi = level.partition("-")
            is_range = bool(dash) and lo.isdigit() and hi.isdigit()
            if is_range and int(lo) > int(hi):
                raise ValueError(f"strength range {level!r} in transform spec {part!r} is "
                                 "empty: give lo-hi with lo <= hi")
            levels = range(int(lo), int(hi) + 1) if is_range else [None]
            for k in levels:
                key, strength = parse_transform(part if k is None else f"{name}:{k}")
                specs.append(f"{key}:{strength}")
    return list(dict.fromkeys(specs))


def apply_transform(
    mesh: Mesh,
    spec_or_name: str,
    strength: int | None = None,
    *,
    seed: int = 0,
) -> Mesh:
    """Apply one robustness transformation to a mesh, reproducibly.

    Parameters
    ----------
    mesh : Mesh
    spec_or_name : str
        ``"name"`` or ``"name:strength"`` (see :func:`parse_transform`; ``name`` may be a
        composite such as ``"scan"``), or several joined by ``+``, applied in order
        (:func:`parse_stages`; each stage's generator is drawn from the input mesh's
        digest and the stage's name).
    strength : int, optional
        The strength 1..5 when ``spec_or_name`` has none (default 1). Giving a different
        strength in both places is an error.
    seed : int
        Non-negative. The generator is ``numpy.random.default_rng([seed, D, N])`` with ``D``
        the first 32 bits of ``mesh.digest()`` and ``N`` the CRC-32 of the transform name:
        every mesh and transform gets its own stream, the same for every strength (so e.g.
        ``partiality`` at increasing strengths grows one ball around the same centre).

    Returns
    -------
    Mesh
        ``source`` is the input's source (``"<array>"`` when it has none) followed by
        ``"[name:strength]"``.

    Raises
    ------
    ValueError
        Unknown transform, bad strength or negative seed.
    """
    if "+" in str(spec_or_name):
        if strength is not None:
            raise ValueError(f"a combined spec carries its strengths: {spec_or_name!r} "
                             f"with strength={strength}")
        stages = parse_stages(spec_or_name)
        tag = f"[{canonical_spec(spec_or_name)}]"
    else:
        name, level = parse_transform(spec_or_name)
        has_level = ":" in spec_or_name
        if strength is not None:
            strength = _check_strength(name, strength)
            if has_level and strength != level:
                raise ValueError(f"strength given twice: {spec_or_name!r} and "
                                 f"strength={strength}")
            level = strength
        stages = parse_stages(f"{name}:{level}")
        tag = f"[{name}:{level}]"
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    digest = int(mesh.digest()[:8], 16)
    out = mesh
    for name, level in stages:
        rng = np.random.default_rng([int(seed), digest, zlib.crc32(name.encode())])
        out = TRANSFORMS[name](out, level, rng)
    return _with_source(out, (mesh.source or "<array>") + tag)
