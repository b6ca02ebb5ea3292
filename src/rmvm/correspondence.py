"""Dense point-to-point correspondence between two meshes, orientation-aware.

:func:`correspond` maps every vertex of a *source* mesh to a vertex of a *target* mesh with
no landmarks and no correspondence given:

1. **Spectra** of both meshes (cotangent Laplacian, unit-area meshes, ``n_eigs``
   eigenpairs; :func:`rmvm.spectrum.compute_spectrum`).
2. **Candidate alignments** of the first ``align_eigs`` eigenvectors, from each search of
   :data:`SEARCHES`: the sign patterns of the coarse search
   (:func:`rmvm.matching.sign_candidates`), best coarse objective first, each grown to
   ``align_eigs`` columns (:func:`rmvm.matching.extend_rotation`). Patterns whose grown
   map already has the wrong orientation (:func:`orientation_score` on the samples) are
   dropped until 8 are kept; those are refined by closest points
   (:func:`rmvm.matching.refine_rotation`), screened again, and the 3 that fit the
   spectra best go on (duplicates dropped; up to 6 in all).
   Two more start from descriptors (:func:`rmvm.fmaps.descriptor_map`): the linear map
   that carries the two meshes' wave kernel signatures across and commutes with their
   Laplacians, without and with the orientation-preserving operators of Ren et al.
   (2018), which a reflection negates.
3. **ZoomOut** (Melzi et al., "ZoomOut: spectral upsampling for efficient shape
   correspondence", 2019) of each candidate to all ``n_eigs`` columns on the stored
   farthest-point samples (:func:`rmvm.matching.upsample_map`).
4. **Choice by orientation and descriptors.** Intrinsic quantities cannot tell a map from
   its composition with a reflection: a body and its mirror image have the same spectra,
   and the low eigenvectors of a human barely tell front from back, so candidates that
   mirror left/right or front/back fit the spectra about as well as the right one. Each
   candidate's map is scored by :func:`orientation_score` (the sign of its local Jacobian
   against the outward normals, which a reflection reverses); among the candidates that
   preserve orientation (score at least ``min_orientation``) the one of least *fit* (how
   well the ZoomOut map carries the eigenvectors) times the square root of its
   *descriptor residual* (how far it moves the wave kernel signatures, which differ
   between a body's front and back: the median over the samples, so that the few
   samples where a change of pose moves the signatures most do not decide) is kept
   (the one of highest score when none preserves orientation).
5. The chosen map is applied to every source vertex (:func:`rmvm.matching.point_map`,
   linear memory).

Conventions
-----------
- **Map direction**: ``Correspondence.map[i]`` is the target vertex matched to source
  vertex ``i`` (0-based), shape ``(n_source,)``.
- **Functional map**: ``C`` (``functional_map``) carries source basis coefficients to
  target coefficients (``g = Phi_target @ (C @ a)`` transfers ``f = Phi_source @ a``); the
  point map is the nearest neighbour of each row of ``Phi_source @ C.T`` among the rows of
  ``Phi_target`` (columns: the spectra's non-trivial, mass-orthonormal eigenvectors).
- **Orientation**: normals point outwards (a mesh's normals are negated when its signed
  volume about the centroid is negative), so meshes of opposite face windings are
  compared alike; an orientation-*reversing* correspondence (a mesh onto its mirror
  image's vertices) is asked for with ``orientation="reverse"``.
- Holes, missing parts and very different shapes make every candidate poor; the
  returned ``orientation`` and ``fit`` say how far to trust the map.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Literal, NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits

from rmvm.fmaps import OPERATOR_STRIDE, descriptor_map, orientation_operators, pair_descriptors
from rmvm.geometry import outward_normals
from rmvm.matching import (
    Embedding,
    RefinedMatcher,
    SampledMatcher,
    extend_rotation,
    point_map,
    refine_rotation,
    sign_candidates,
    upsample_map,
)
from rmvm.matching.linalg import procrustes
from rmvm.mesh import Mesh
from rmvm.mesh_io import MeshLike, as_mesh
from rmvm.parallel import available_cores
from rmvm.spectrum import Spectrum, compute_spectrum, normalized_vertices

__all__ = ["Correspondence", "correspond", "orientation_score", "outward_normals",
           "sample_embedding"]

logger = logging.getLogger(__name__)

#: Eigenpairs of the spectra: the size of the final ZoomOut basis.
N_EIGS = 60
#: Eigenvectors of the candidate alignments (the classification matching's ``p``).
ALIGN_EIGS = 20
#: Farthest-point samples ZoomOut iterates on (and that vote on the orientation).
ZOOMOUT_SAMPLES = 1000
#: Farthest-point samples that vote on a map's orientation (:func:`orientation_score`).
N_VOTES = 300
#: Neighbours of each vote of :func:`orientation_score` among the samples.
VOTE_NEIGHBOURS = 20
#: Least orientation score of a candidate that counts as orientation-preserving.
MIN_ORIENTATION = 0.3
#: Precision of the nearest-neighbour searches (:func:`rmvm.matching.point_map`) of
#: ZoomOut on the samples, of the closest-point refinement and of the screen of the
#: candidate search: single precision halves their time and leaves the maps' errors as
#: they were (experiments/RESULTS.md, "Correspondence: more descriptor starts and the
#: cycle error"). The final map of every vertex is searched in double precision, where
#: neighbouring vertices' distances differ by less than single precision resolves.
SEARCH_DTYPE: type[np.floating] = np.float32


class Search(NamedTuple):
    """One sign search of the candidate alignments: every sign pattern of the ``n_search``
    least certain of the first ``n_eigs`` eigenvectors (:func:`rmvm.matching.sign_candidates`),
    screened to ``keep`` grown and ``zoom`` refined rotations (see :func:`_candidates`)."""

    n_eigs: int
    n_search: int
    keep: int = 8
    zoom: int = 3


#: The candidate searches of :func:`correspond`, screened (up to 6 ZoomOut candidates).
SEARCHES = (Search(6, 4), Search(8, 6))


class DescriptorStart(NamedTuple):
    """One descriptor start of the candidate alignments: the map of
    :func:`rmvm.fmaps.descriptor_map` on ``size`` eigenvectors (None: ``align_eigs``), with
    these weights (``orientation_weight`` 0: no orientation operators)."""

    size: int | None
    orientation_weight: float
    laplacian_weight: float = 1e-2


#: The descriptor starts of :func:`correspond`: without and with the orientation term on
#: ``align_eigs`` eigenvectors, and the orientation term at ten times the weight on 20, 30
#: and 40 (experiments/RESULTS.md, "Correspondence: more descriptor starts and the cycle
#: error").
DESCRIPTOR_STARTS = (DescriptorStart(None, 0.0), DescriptorStart(None, 1.0),
                     DescriptorStart(20, 10.0), DescriptorStart(30, 10.0),
                     DescriptorStart(40, 10.0))

#: The matchers of the candidate search and their views of both spectra
#: (:func:`_search_views`).
_Views = tuple[SampledMatcher, RefinedMatcher, tuple[Embedding, Embedding],
               tuple[Embedding, Embedding]]
#: ``map`` or an executor's ``map``: how :func:`correspond` runs its independent jobs.
_Map = Callable[..., Iterator[Any]]


@dataclass(frozen=True, eq=False)
class Correspondence:
    """A dense vertex map from a source mesh to a target mesh.

    Attributes
    ----------
    map : numpy.ndarray, shape (n_source,), int64
        Target vertex (0-based) of every source vertex.
    functional_map : numpy.ndarray, shape (n_eigs, n_eigs)
        The final ZoomOut map ``C`` (source coefficients to target coefficients, constant
        left out; see the module docstring).
    orientation : float
        :func:`orientation_score` of ``map`` on :data:`N_VOTES` farthest-point source
        vertices, in ``[-1, 1]``: near ``+1`` when the map preserves orientation, near
        ``-1`` for a mirror map.
    fit : float
        Mass-weighted mean squared distance between the samples' transferred and matched
        eigenvector rows at the end of ZoomOut (lower is better; about 2-5 for two poses
        of one 5k-vertex body with 60 eigenpairs).
    source_spectrum, target_spectrum : Spectrum
    seconds : float
        Wall time of :func:`correspond`, spectra included.
    info : dict
        ``candidates``: per candidate alignment, its ``orientation``, ``fit``,
        ``descriptors`` (the samples' mean squared descriptor residual) and
        ``descriptors_median`` (their median, which the choice uses); the chosen one is
        ``chosen``.
    """

    map: np.ndarray
    functional_map: np.ndarray
    orientation: float
    fit: float
    source_spectrum: Spectrum
    target_spectrum: Spectrum
    seconds: float
    info: dict = field(default_factory=dict)


def correspond(source: MeshLike, target: MeshLike, *, n_eigs: int = N_EIGS,
               align_eigs: int = ALIGN_EIGS,
               orientation: Literal["preserve", "reverse", "ignore"] = "preserve",
               min_orientation: float = MIN_ORIENTATION,
               spectra: tuple[Spectrum, Spectrum] | None = None,
               workers: int | None = None) -> Correspondence:
    """Map every vertex of ``source`` to a vertex of ``target`` (see the module docstring).

    Parameters
    ----------
    source, target : Mesh, trimesh.Trimesh, meshio.Mesh or (vertices, faces)
        Validated and repaired as files are (:func:`rmvm.mesh_io.as_mesh`).
    n_eigs : int
        Eigenpairs of the spectra and of the final map (default :data:`N_EIGS`).
    align_eigs : int
        Eigenvectors of the candidate alignments (default :data:`ALIGN_EIGS`); at most
        ``n_eigs``.
    orientation : {"preserve", "reverse", "ignore"}
        ``"preserve"`` (default): choose among orientation-preserving candidates.
        ``"reverse"``: among orientation-reversing ones (a mesh onto its mirror image, a
        shape's left side onto its right). ``"ignore"``: the best-fitting candidate
        whatever its orientation (an intrinsic method's answer, mirror-blind).
    min_orientation : float
        Least :func:`orientation_score` (of the chosen sign) of an admissible candidate.
    spectra : (Spectrum, Spectrum), optional
        Spectra of the two meshes, computed by :func:`rmvm.spectrum.compute_spectrum` with
        at least ``n_eigs`` eigenpairs (e.g. from a cache); computed when omitted.
    workers : int, optional
        Threads of the candidate search (three jobs) and of ZoomOut (one job a candidate);
        default: the cores this process may use (:func:`rmvm.parallel.available_cores`).
        The result does not depend on it.

    Returns
    -------
    Correspondence

    Raises
    ------
    ValueError
        For ``align_eigs`` outside ``[2, n_eigs]``, an unknown ``orientation``, spectra
        that do not fit the meshes or fewer than one worker.
    rmvm.MeshError, rmvm.SpectrumError
        For meshes that cannot be read, repaired or solved.
    """
    t0 = time.perf_counter()
    if not 2 <= align_eigs <= n_eigs:
        raise ValueError(f"align_eigs must lie in [2, n_eigs = {n_eigs}], got {align_eigs}")
    signs = {"preserve": 1.0, "reverse": -1.0, "ignore": 0.0}
    if orientation not in signs:
        raise ValueError(f"orientation must be 'preserve', 'reverse' or 'ignore', got "
                         f"{orientation!r}")
    workers = available_cores() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    ma, mb = as_mesh(source), as_mesh(target)
    if spectra is None:
        sa, sb = compute_spectrum(ma, n_eigs=n_eigs), compute_spectrum(mb, n_eigs=n_eigs)
    else:
        sa, sb = spectra
        for mesh, spec in ((ma, sa), (mb, sb)):
            if spec.n_vertices != mesh.n_vertices or spec.n_eigs < n_eigs:
                raise ValueError(f"{mesh.source or 'mesh'}: spectrum has {spec.n_vertices} "
                                 f"vertices and {spec.n_eigs} eigenpairs; the mesh has "
                                 f"{mesh.n_vertices} and n_eigs is {n_eigs}")
        sa, sb = sa.truncated(n_eigs), sb.truncated(n_eigs)
    va, na = _unit_geometry(ma)
    vb, nb = _unit_geometry(mb)
    za, zb = sample_embedding(sa, ZOOMOUT_SAMPLES), sample_embedding(sb, ZOOMOUT_SAMPLES)
    # Positions and normals of the samples, which vote on each candidate's orientation.
    ga = (va[za.vertices], na[za.vertices])
    gb = (vb[zb.vertices], nb[zb.vertices])
    sign = signs[orientation]
    # One BLAS thread: the search is hundreds of small SVDs and products, which threads
    # slow down (12x on a busy 2-core machine for two 500-vertex meshes, 168 s against
    # 14 s), and results must not depend on the machine's thread count. Independent jobs
    # (the searches, the candidates' ZoomOut) run on ``workers`` threads instead: the
    # products, SVDs and assignments release the GIL.
    with threadpool_limits(limits=1, user_api="blas"), \
            ThreadPoolExecutor(workers, thread_name_prefix="rmvm-correspond") as pool:
        map_ = pool.map if workers > 1 else map
        wa, wb = pair_descriptors(sa, sb)
        side_a = _Side(sa, va, np.asarray(ma.faces, dtype=np.int64), za, ga, wa,
                       _sample_votes(za, ga))
        side_b = _Side(sb, vb, np.asarray(mb.faces, dtype=np.int64), zb, gb, wb,
                       _sample_votes(zb, gb))
        starts = _starts(side_a, side_b, align_eigs, sign, map_)
        scored = list(map_(partial(_score, a=side_a, b=side_b), starts))
        chosen = _choose(scored, sign, min_orientation)
        big = chosen.map
        # the vertex map, in double precision, one block of source rows a worker
        blocks = np.array_split(sa.eigenvectors @ big, workers)
        mapping = np.concatenate(list(map_(partial(point_map, ft=sb.eigenvectors), blocks)))
    final = orientation_score(va, na, vb, nb, mapping,
                              np.asarray(sa.order[:N_VOTES], dtype=np.int64))
    seconds = time.perf_counter() - t0
    logger.debug("correspond: %d -> %d vertices, %d candidates, %.2f s, orientation %+.2f",
                 ma.n_vertices, mb.n_vertices, len(scored), seconds, final)
    return Correspondence(
        mapping, big.T, final, chosen.fit, sa, sb, seconds,
        {"candidates": [{"orientation": c.orientation, "fit": c.fit,
                         "descriptors": c.descriptors, "descriptors_median": c.median,
                         "chosen": c is chosen}
                        for c in scored]})


class _Candidate(NamedTuple):
    orientation: float
    fit: float
    map: np.ndarray
    descriptors: float  # mass-weighted mean of the samples' squared residuals
    median: float  # their median (what the choice uses: _badness)


def _choose(scored: list[_Candidate], sign: float, min_orientation: float) -> _Candidate:
    """Among the candidates whose orientation score, times ``sign`` (+1 preserve, -1
    reverse, 0 ignore), is at least ``min_orientation``, the one of least
    :func:`_badness`; the one of highest signed score when none is."""
    admissible = [c for c in scored if sign * c.orientation >= min_orientation or not sign]
    return (min(admissible, key=_badness) if admissible
            else max(scored, key=lambda c: sign * c.orientation))


def _badness(candidate: _Candidate) -> float:
    """``fit * sqrt(median descriptor residual)``: the descriptor residual at half the
    weight of the fit (on the every-10th pairs of faust_5k and tosca_5k, exponents
    0.25-0.5 chose best; experiments/RESULTS.md, "Correspondence: descriptor starts and
    the choice by descriptors"), its median over the samples rather than its mean (the
    mean follows the few samples whose signatures a change of pose moves most; same
    file, "Correspondence: the median descriptor residual in the choice"). On every
    pair of both collections, no product of powers of fit, mean descriptor residual,
    cycle error, coverage and orientation chose better than the mean's rule on the
    pairs it was not fitted on (same file, "Correspondence: more descriptor starts and
    the cycle error")."""
    return candidate.fit * float(np.sqrt(candidate.median))


def _score(rot: np.ndarray, a: _Side, b: _Side, step: int = 1,
           dtype: type[np.floating] = SEARCH_DTYPE) -> _Candidate:
    """ZoomOut from ``rot`` between the samples of ``a`` and ``b`` (``step`` columns at a
    time, nearest neighbours in ``dtype``), the fit of its last map, the orientation of
    ``a``'s votes under it and how far it moves the samples' descriptors (squared
    difference across the map: its mass-weighted mean and its median over the
    samples)."""
    za, zb = a.samples, b.samples
    big, mp = upsample_map(za, zb, rot, step=step, dtype=dtype)
    score = _orientation(a.votes, *b.geometry, mp)
    moved = a.descriptors[za.vertices] - b.descriptors[zb.vertices][mp]
    per = np.einsum("ij,ij->i", moved, moved)
    return _Candidate(score, _fit(za, zb, big, mp), big, float(za.mass @ per),
                      float(np.median(per)))


class _Side(NamedTuple):
    """One mesh of a pair as the candidate search sees it: its spectrum, unit-area
    vertices and faces, ZoomOut samples, the samples' positions and normals, its wave
    kernel signatures (:func:`rmvm.fmaps.pair_descriptors`) and the frames of its samples'
    orientation votes as a map's source (:func:`_sample_votes`)."""

    spectrum: Spectrum
    vertices: np.ndarray
    faces: np.ndarray
    samples: Embedding
    geometry: tuple[np.ndarray, np.ndarray]
    descriptors: np.ndarray
    votes: _VoteFrames


def _sample_votes(samples: Embedding, geometry: tuple[np.ndarray, np.ndarray]
                  ) -> _VoteFrames:
    """The orientation votes of a map from these samples (positions and normals
    ``geometry``): the first :data:`N_VOTES` of them, each against its
    :data:`VOTE_NEIGHBOURS` nearest samples (:func:`orientation_score`)."""
    votes = np.arange(min(N_VOTES, samples.n_points), dtype=np.int64)
    return _vote_frames(*geometry, votes, VOTE_NEIGHBOURS)


def _screen(a: _Side, b: _Side, p: int) -> Callable[[np.ndarray], tuple[float, float]]:
    """The screen of :func:`_candidates`: a rotation's ``(orientation, fit)`` on the samples
    of the map it induces on the first ``p`` columns."""
    za, zb = a.samples, b.samples

    def screen(rot: np.ndarray) -> tuple[float, float]:
        mp = point_map(za.values[:, :p] @ rot, zb.values[:, :p], dtype=SEARCH_DTYPE)
        return _orientation(a.votes, *b.geometry, mp), _fit(za, zb, rot, mp)

    return screen


def _starts(a: _Side, b: _Side, p: int, sign: float, map_: _Map = map
            ) -> list[np.ndarray]:
    """The candidate rotations from ``a`` onto ``b``, in order: the screened sign searches
    (:func:`_search`, ``p x p``) and the descriptor starts (:func:`_descriptor_starts`,
    some on more eigenvectors), each once; the three jobs are run by ``map_``."""
    views, screen = _search_views(a.spectrum, b.spectrum, p), _screen(a, b, p)
    jobs = [partial(_search, views, search, screen, sign) for search in SEARCHES]
    jobs.append(partial(_descriptor_starts, a, b, p, sign))
    return _merge(map_(_call, jobs))


def _operators(side: _Side, k: int) -> np.ndarray:
    """:func:`rmvm.fmaps.orientation_operators` of every ``OPERATOR_STRIDE``-th descriptor
    of ``side`` on its first ``k`` eigenvectors, shape ``(n_operators, k, k)``; those on
    fewer eigenvectors are its leading blocks ``[:, :j, :j]``."""
    return orientation_operators(side.vertices, side.faces, side.spectrum.eigenvectors[:, :k],
                                 side.descriptors[:, ::OPERATOR_STRIDE])


def _descriptor_starts(a: _Side, b: _Side, p: int, sign: float,
                       starts: tuple[DescriptorStart, ...] = DESCRIPTOR_STARTS
                       ) -> list[np.ndarray]:
    """Rotations of the descriptor maps (:func:`rmvm.fmaps.descriptor_map`) from ``a``
    onto ``b``, one per entry of ``starts`` (``size`` None: ``p``; sizes are capped at the
    spectra's eigenpairs), each ``size x size``. The operators of ``b`` are multiplied by
    ``sign`` (negated for an orientation-reversing map); with ``sign`` 0 the starts with an
    orientation term are left out."""
    sa, sb, wa, wb = a.spectrum, b.spectrum, a.descriptors, b.descriptors
    most = min(sa.n_eigs, sb.n_eigs)
    sizes = [min(most, s.size or p) for s in starts]
    oriented = [k for k, s in zip(sizes, starts, strict=True) if s.orientation_weight > 0]
    ops = ((_operators(a, max(oriented)), sign * _operators(b, max(oriented)))
           if oriented and sign else None)
    out = []
    for k, start in zip(sizes, starts, strict=True):
        blocks = None
        if start.orientation_weight > 0:
            if ops is None:
                continue
            blocks = (ops[0][:, :k, :k], ops[1][:, :k, :k])
        out.append(procrustes(descriptor_map(
            sa, sb, wa, wb, k, blocks, laplacian_weight=start.laplacian_weight,
            orientation_weight=start.orientation_weight)))
    return out


def _fit(za: Embedding, zb: Embedding, rot: np.ndarray, mapping: np.ndarray) -> float:
    """Mass-weighted mean squared distance between the first ``k = len(rot)`` columns of
    ``za``'s rows, carried by ``rot``, and those of their matched rows ``zb[mapping]``."""
    k = rot.shape[0]
    residual = za.values[:, :k] @ rot - zb.values[mapping, :k]
    return float(za.mass @ np.einsum("ij,ij->i", residual, residual))


def _candidates(sa: Spectrum, sb: Spectrum, p: int,
                screen: Callable[[np.ndarray], tuple[float, float]] | None = None,
                sign: float = 1.0, searches: tuple[Search, ...] = SEARCHES
                ) -> list[np.ndarray]:
    """Distinct refined rotations (``p x p``) of the sign searches ``searches``, in order
    (:func:`_search`)."""
    views = _search_views(sa, sb, p)
    return _merge(_search(views, search, screen, sign) for search in searches)


def _search(views: _Views, search: Search,
            screen: Callable[[np.ndarray], tuple[float, float]] | None, sign: float
            ) -> list[np.ndarray]:
    """Distinct refined rotations (``p x p``) of one sign search.

    ``screen(rot) -> (orientation, fit)`` scores a rotation's point map on the samples
    (:func:`orientation_score`, :func:`_fit`); with it, the search is *screened*: its
    patterns, in order of their coarse objective, are grown to ``p`` columns and dropped
    when ``sign * orientation < 0`` (of the wrong orientation already), until ``keep`` of
    them are kept; those are refined, dropped again when of the wrong orientation, and
    the ``zoom`` of lowest fit are returned (the best start's alone when every start is of
    the wrong orientation). Without it, every pattern's refined rotation is returned, best
    coarse objective first.
    """
    sampled, refined, (qa, qb), (ra, rb) = views
    starts = sorted(sign_candidates(qa, qb, sampled.assign, n_eigs=search.n_eigs,
                                    n_search=search.n_search), key=lambda c: -c[0])
    found: list[np.ndarray] = []
    if screen is None:
        for _, start in starts:
            rot, _, _ = extend_rotation(qa, qb, sampled.assign, start)
            rot = refine_rotation(ra, rb, rot, max_iter=refined.refine_iter, dtype=SEARCH_DTYPE)
            if _is_new(rot, found):
                found.append(rot)
        return found
    kept: list[np.ndarray] = []
    for _, start in starts:
        rot, _, _ = extend_rotation(qa, qb, sampled.assign, start)
        if _is_new(rot, kept) and sign * screen(rot)[0] >= 0:
            kept.append(rot)
            if len(kept) == search.keep:
                break
    fitted: list[tuple[float, np.ndarray]] = []
    for rot in kept:
        rot = refine_rotation(ra, rb, rot, max_iter=refined.refine_iter, dtype=SEARCH_DTYPE)
        if _is_new(rot, [seen for _, seen in fitted]):
            orientation, fit = screen(rot)
            if sign * orientation >= 0:
                fitted.append((fit, rot))
    if not fitted:  # every start is of the wrong orientation: keep the best one
        rot, _, _ = extend_rotation(qa, qb, sampled.assign, starts[0][1])
        rot = refine_rotation(ra, rb, rot, max_iter=refined.refine_iter, dtype=SEARCH_DTYPE)
        fitted.append((0.0, rot))
    return [rot for _, rot in sorted(fitted, key=lambda c: c[0])[:search.zoom]]


def _call(job: Callable[[], list[np.ndarray]]) -> list[np.ndarray]:
    """Run a job of :func:`_starts` (for an executor's ``map``)."""
    return job()


def _merge(groups: Iterable[list[np.ndarray]]) -> list[np.ndarray]:
    """The rotations of ``groups``, in order, each once (:func:`_is_new`)."""
    out: list[np.ndarray] = []
    for group in groups:
        for rot in group:
            if _is_new(rot, out):
                out.append(rot)
    return out


def _search_views(sa: Spectrum, sb: Spectrum, p: int) -> _Views:
    """The two matchers of the candidate search and their views of the first ``p``
    eigenvectors of both spectra: ``(sampled, refined, (coarse a, b), (refined a, b))``."""
    ea = Embedding(sa.eigenvectors[:, :p], sa.mass, sa.order)
    eb = Embedding(sb.eigenvectors[:, :p], sb.mass, sb.order)
    sampled, refined = SampledMatcher(), RefinedMatcher()
    return (sampled, refined, (sampled.view(ea), sampled.view(eb)),
            (refined.view(ea), refined.view(eb)))


def _is_new(rot: np.ndarray, seen: list[np.ndarray]) -> bool:
    """Whether ``rot`` differs from every rotation of ``seen`` (by more than 1e-6)."""
    return not any(other.shape == rot.shape and np.abs(rot - other).max() < 1e-6
                   for other in seen)


def _unit_geometry(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of the unit-area mesh and their outward unit normals."""
    v = normalized_vertices(mesh)
    return v, outward_normals(v, np.asarray(mesh.faces, dtype=np.int64))[1]


def sample_embedding(spectrum: Spectrum, n_samples: int | None = None) -> Embedding:
    """The stored farthest-point sample of a spectrum as an :class:`Embedding`.

    Rows: the first ``n_samples`` vertices of ``spectrum.order`` (all of it when ``None``),
    with their eigenvector values and their vertex areas renormalised to sum 1; its
    ``vertices`` are those vertex ids. ZoomOut iterates on it
    (:func:`rmvm.matching.upsample_map`).
    """
    idx = np.asarray(spectrum.order[:n_samples], dtype=np.int64)
    w = spectrum.mass[idx]
    return Embedding(spectrum.eigenvectors[idx], w / w.sum(), np.arange(idx.size), idx)


# ----------------------------------------------------------------------------- diagnostics


def orientation_score(source_vertices: np.ndarray, source_normals: np.ndarray,
                      target_vertices: np.ndarray, target_normals: np.ndarray,
                      mapping: np.ndarray, samples: np.ndarray, *,
                      neighbours: int = 30) -> float:
    """Whether a vertex map preserves orientation: mean sign of its local Jacobian.

    Around each sample vertex, the positions of its ``neighbours`` nearest source vertices
    in the tangent plane (a right-handed frame ``(e1, e2, n)`` of the source normal) are
    fitted to their images on the target by least squares; the sample's vote is the sign
    of ``(J e1 x J e2) . n_target`` at its image. A local fit over a neighbourhood keeps
    the vote stable where the map is noisy at the scale of one triangle.

    Parameters
    ----------
    source_vertices, source_normals : numpy.ndarray, shape (n_source, 3)
    target_vertices, target_normals : numpy.ndarray, shape (n_target, 3)
        Outward unit normals (:func:`outward_normals`).
    mapping : numpy.ndarray, shape (n_source,), int64
        Target vertex of every source vertex.
    samples : numpy.ndarray, shape (n_samples,), int64
        Source vertices that vote (e.g. a farthest-point sample).
    neighbours : int

    Returns
    -------
    float
        In ``[-1, 1]``: ``+1`` when every vote preserves orientation, ``-1`` for a mirror
        map.
    """
    frames = _vote_frames(source_vertices, source_normals, samples, neighbours)
    return _orientation(frames, target_vertices, target_normals, mapping)


class _VoteFrames(NamedTuple):
    """What :func:`orientation_score` needs of the source, whatever the map: the votes'
    ``samples`` (shape ``(S,)``), their ``neighbours`` (``(S, k)`` source vertices), the
    neighbours' centred tangent coordinates ``uv`` (``(S, k, 2)``) and their Gram matrices
    (``(S, 2, 2)``). Computed once per source, they are shared by every candidate map
    (:func:`_score`, :func:`_screen`)."""

    samples: np.ndarray
    neighbours: np.ndarray
    uv: np.ndarray
    gram: np.ndarray


def _vote_frames(source_vertices: np.ndarray, source_normals: np.ndarray,
                 samples: np.ndarray, neighbours: int) -> _VoteFrames:
    """The source side of :func:`orientation_score` (:class:`_VoteFrames`)."""
    # Imported here: scipy.spatial (and scipy.special, which it loads) would otherwise be
    # paid by every `rmvm ... --help` that reaches rmvm.evaluation.correspondence.
    from scipy.spatial import cKDTree

    k = min(int(neighbours), source_vertices.shape[0])
    _, nb = cKDTree(source_vertices).query(source_vertices[samples], k)
    n = source_normals[samples]
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)
    d = source_vertices[nb] - source_vertices[samples][:, None]
    uv = np.stack([np.einsum("skj,sj->sk", d, e1), np.einsum("skj,sj->sk", d, e2)], -1)
    uv -= uv.mean(axis=1, keepdims=True)
    gram = np.einsum("ski,skj->sij", uv, uv) + 1e-12 * np.eye(2)
    return _VoteFrames(samples, nb, uv, gram)


def _orientation(frames: _VoteFrames, target_vertices: np.ndarray,
                 target_normals: np.ndarray, mapping: np.ndarray) -> float:
    """The map side of :func:`orientation_score`: the mean sign of the votes of
    ``frames`` (:func:`_vote_frames`) under ``mapping``."""
    y = target_vertices[mapping[frames.neighbours]]
    y -= y.mean(axis=1, keepdims=True)
    jac = np.linalg.solve(frames.gram, np.einsum("ski,skj->sij", frames.uv, y))  # (S, 2, 3)
    votes = np.einsum("sj,sj->s", np.cross(jac[:, 0], jac[:, 1]),
                      target_normals[mapping[frames.samples]])
    return float(np.sign(votes).mean())
