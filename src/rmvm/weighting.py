"""The weight of the eigenvector (Gamma) term, chosen from the training meshes.

A mesh's score is ``log p(lambda | c) + w log Gamma(d^2 | c)`` (docs/method.md §4.7). The
paper adds the two log-densities (``w = 1``). How much the eigenvector term should weigh
depends on the collection: where every class is one object in many poses, the distances
``d^2`` of a mesh to the centroids of other people are about those to its own class, and a
large weight only adds noise; where classes are categories of different objects (people,
horses, cats), a mesh is far nearer its own category's centroid than any other, and the
eigenvector term carries the class when the eigenvalues of an object the class never saw
are far from every class (``experiments/RESULTS.md``, "Categories: the weight of the
eigenvector term").

:func:`choose_vector_weight` measures that on the training meshes: it calibrates the
eigenvector term alone, as a temperature. A few training meshes of each class (at most
:data:`HELD_OUT_PER_CLASS`, evenly spaced in fitting order, the reference mesh excepted)
are scored by the eigenvector term against their own class and the :data:`NEIGHBOURS`
other classes whose eigenvalue models give them the highest density (the classes the
eigenvector term has to tell apart from the mesh's own: where the eigenvalues decide, it
does not matter). The weight of :data:`VECTOR_WEIGHT_GRID` that gives the highest mean
log-posterior of the own class under ``softmax(w V)`` is chosen.

- Against the other classes, ``V`` is the Gamma log-density of the mesh's distance to their
  centroids, matched as a test mesh is.
- Against its own class, the mesh's training distance (to a centroid it helped make) is
  scaled up to stand for the distance it would have if left out, without refitting the
  centroid (a class fit per mesh): by ``(n / (n - 1)) ** 0.75`` for a class of ``n``. For a
  Euclidean mean the factor would be ``(n / (n - 1)) ** 2``; measured by refitting without
  the mesh (``experiments/RESULTS.md``), they grow far less: by a median 1.32 (mean 1.39)
  at ``n = 3`` and 1.08 (mean 1.15) at ``n = 9``, which the power 0.75 follows (1.36 and
  1.09).
  The reference mesh, whose rows the centroid lives on, is never held out: its training
  distance is 5 to 20 times below its held-out one.

The eigenvalue term is not tempered: it is a density of its own fitted on the same meshes,
and its leave-one-out over poses of the training objects is nearly always right, so it
cannot say how it fares on objects the class has not seen (which is where the weight
matters: a leave-one-out of the whole score chose 0.25 or 0.5 on every split of the
category benchmark, ``experiments/RESULTS.md``).

The weight is calibrated on the training meshes, so it holds for test meshes like them.
On a cut or glued mesh the larger weights it chooses let the eigenvector term outweigh the
damage-aware eigenvalue term (``experiments/RESULTS.md``, "The chosen weight on damaged
meshes"), and nothing in the distances tells such a mesh from an unseen object of a
category ("Categories: heavier tails and gates for the eigenvector term"). The mesh
itself does: a cut or a hole adds boundary loops, glued parts add non-manifold edges or
handles (:func:`rmvm.geometry.topology`), and vertex noise makes the surface rough
(:func:`rmvm.geometry.roughness`), both recorded with every spectrum. So a test mesh
whose topology (:func:`topology_of`) no training mesh has, or whose roughness is above
:data:`ROUGHNESS_FACTOR` times the roughest training mesh's, gets at most
:data:`DEPARTED_WEIGHT`, the constant weight of before (:func:`mesh_weights`).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence

import numpy as np
from scipy.special import logsumexp

from rmvm.model import ClassModel, reference_mesh
from rmvm.spectrum import Spectrum

__all__ = ["DEPARTED_WEIGHT", "HELD_OUT_PER_CLASS", "NEIGHBOURS", "ROUGHNESS_FACTOR",
           "VECTOR_WEIGHT_GRID", "WeightChoice", "choose_vector_weight", "mesh_weights",
           "roughness_of", "topology_of", "weight_queries"]

logger = logging.getLogger(__name__)

#: Weights of the eigenvector term :func:`choose_vector_weight` tries (0: eigenvalues only;
#: 1: the paper's plain sum of the two log-densities).
VECTOR_WEIGHT_GRID = (0.0, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0)

#: The weight kept when no class has two training meshes (nothing to calibrate on): the
#: default constant weight.
FALLBACK_WEIGHT = 0.5

#: The largest weight a test mesh unlike every training mesh (in topology or roughness)
#: is given (:func:`mesh_weights`): the constant default before the weight was chosen.
DEPARTED_WEIGHT = 0.5

#: A test mesh rougher than this many times the roughest training mesh
#: (:func:`rmvm.geometry.roughness`) gets at most :data:`DEPARTED_WEIGHT`; how rough
#: clean and noisy meshes are: ``experiments/RESULTS.md``, "The chosen weight, capped by
#: topology and roughness".
ROUGHNESS_FACTOR = 1.5

#: A mesh's topology as :func:`mesh_weights` compares it: boundary loops, whether some
#: edge has more than two faces, genus (None where undefined).
Topology = tuple[int, bool, int | None]

#: Training meshes per class scored by :func:`choose_vector_weight`.
HELD_OUT_PER_CLASS = 2

#: Other classes each of them is scored against (those of highest eigenvalue density).
NEIGHBOURS = 3

#: Mean log-posteriors within this many nats per mesh of the best are ties (which go to
#: the smaller weight).
TIE = 1e-3

#: Matches a spectrum against some class models: ``(spectrum, model indices)`` pairs in,
#: each pair's list of squared distances out.
DistanceFn = Callable[[list[tuple[Spectrum, list[int]]]], list[list[float]]]


@dataclasses.dataclass(frozen=True)
class WeightChoice:
    """What :func:`choose_vector_weight` found.

    Attributes
    ----------
    weight : float
        The chosen weight.
    grid : tuple of float
    objective : numpy.ndarray, shape (len(grid),)
        Mean log-posterior of the own class under the weighted eigenvector term alone, at
        each weight (empty when nothing was held out).
    n_held_out : int
        Training meshes scored.
    n_matched : int
        Matchings to other classes' centroids that it took.
    """

    weight: float
    grid: tuple[float, ...]
    objective: np.ndarray
    n_held_out: int
    n_matched: int


def weight_queries(models: Sequence[ClassModel], members: Sequence[Sequence[Spectrum]],
                   log_prior: np.ndarray, *, per_class: int = HELD_OUT_PER_CLASS,
                   neighbours: int = NEIGHBOURS) -> list[tuple[int, int, list[int]]]:
    """The held-out meshes of :func:`choose_vector_weight` and the classes each is matched to.

    Parameters
    ----------
    models : sequence of ClassModel
    members : sequence of sequence of Spectrum
        Each class's training spectra, in the order the class was fitted on.
    log_prior : numpy.ndarray, shape (n_classes,)
    per_class, neighbours : int
        At least 1.

    Returns
    -------
    list of (int, int, list of int)
        ``(class k, mesh i of that class, the other classes j)``: the ``neighbours``
        classes ``j != k`` of highest eigenvalue log-density plus log prior (ties: the
        first), for up to ``per_class`` meshes ``i`` of each class of at least two,
        evenly spaced in fitting order among those other than the class's reference mesh
        (:func:`rmvm.model.reference_mesh`).
    """
    if per_class < 1 or neighbours < 1:
        raise ValueError(f"per_class and neighbours must be at least 1, got {per_class} "
                         f"and {neighbours}")
    if len(members) != len(models):
        raise ValueError(f"{len(members)} groups of members for {len(models)} classes")
    p = models[0].n_eigs
    out = []
    for k, spectra in enumerate(members):
        n = len(spectra)
        if n < 2 or len(models) < 2:
            continue
        # Not the reference mesh, whose rows the centroid lives on: its training distance
        # is far below any held-out one.
        ref = reference_mesh(spectra)
        rest = np.array([i for i in range(n) if i != ref])
        picks = rest[np.unique(np.linspace(0, n - 2, min(per_class, n - 1)).round().astype(int))]
        for i in picks:
            lam = spectra[i].eigenvalues[:p]
            eig = np.array([float(m.eigen.logpdf(lam)) for m in models]) + log_prior
            eig[k] = -np.inf
            order = np.argsort(-eig, kind="stable")[: min(neighbours, len(models) - 1)]
            out.append((k, int(i), [int(j) for j in order]))
    return out


def choose_vector_weight(models: Sequence[ClassModel], members: Sequence[Sequence[Spectrum]],
                         distances: DistanceFn, log_prior: np.ndarray, *,
                         grid: Sequence[float] = VECTOR_WEIGHT_GRID,
                         per_class: int = HELD_OUT_PER_CLASS,
                         neighbours: int = NEIGHBOURS, loo_power: float = 0.75
                         ) -> WeightChoice:
    """The weight of ``grid`` that calibrates the eigenvector term best (module docstring).

    Parameters
    ----------
    models : sequence of ClassModel
        The fitted classes (eigenvalue models, centroids, Gamma fits, training distances).
    members : sequence of sequence of Spectrum
        Each class's training spectra, in the order the class was fitted on.
    distances : callable
        ``distances([(spectrum, [j, ...]), ...])`` gives, per pair, the squared distances
        of the spectrum to ``models[j].centroid`` as a test mesh is matched
        (:meth:`rmvm.model.ClassModel.distance`); the classifier runs it on its backend.
    log_prior : numpy.ndarray, shape (n_classes,)
    grid : sequence of float
        Non-negative weights.
    per_class, neighbours : int
        As :func:`weight_queries`.
    loo_power : float
        The own-class distance is scaled by ``(n / (n - 1)) ** loo_power`` (module
        docstring; 2: the leave-one-out residual of a Euclidean mean; 0: the training
        distance as it is).

    Returns
    -------
    WeightChoice
        :data:`FALLBACK_WEIGHT` when no class has two training meshes.
    """
    weights = np.asarray(tuple(grid), dtype=np.float64)
    if weights.size == 0 or (weights < 0).any() or not np.isfinite(weights).all():
        raise ValueError(f"grid must be non-empty, finite and non-negative, got {tuple(grid)}")
    queries = weight_queries(models, members, log_prior, per_class=per_class,
                             neighbours=neighbours)
    if not queries:
        return WeightChoice(FALLBACK_WEIGHT, tuple(map(float, weights)), np.zeros(0), 0, 0)
    found = distances([(members[k][i], js) for k, i, js in queries])
    rows = []
    for (k, i, js), d2 in zip(queries, found, strict=True):
        n = len(members[k])
        own = models[k].gamma.logpdf((n / (n - 1.0)) ** loo_power
                                      * models[k].train_distances[i])
        others = [models[j].gamma.logpdf(d) for j, d in zip(js, d2, strict=True)]
        rows.append(np.array([own, *others], dtype=np.float64))
    # Every query has the same number of classes (own + min(neighbours, C - 1)).
    v = np.stack(rows)  # (n_queries, 1 + n_neighbours); column 0: the own class
    scaled = weights[:, None, None] * v[None, :, :]
    objective = (scaled[:, :, 0] - logsumexp(scaled, axis=2)).mean(axis=1)
    best = float(objective.max())
    chosen = float(min(w for w, s in zip(weights, objective, strict=True) if s >= best - TIE))
    matched = sum(len(js) for _, _, js in queries)
    logger.info("eigenvector term: weight %g, calibrated on %d training meshes (%d "
                "matchings; mean log-posterior %s at weights %s)", chosen, len(queries),
                matched, np.array2string(objective, precision=3),
                ", ".join(f"{w:g}" for w in weights))
    return WeightChoice(chosen, tuple(map(float, weights)), objective, len(queries), matched)


def topology_of(spectrum: Spectrum) -> Topology | None:
    """The topology :func:`mesh_weights` compares, from ``spectrum.info["topology"]``.

    Returns
    -------
    tuple (int, bool, int or None) or None
        Boundary loops, whether the mesh has non-manifold edges, genus; ``None`` for a
        spectrum that does not record it (made by another program, or read from a file
        written before rmvm recorded it).
    """
    shape = spectrum.info.get("topology")
    if not isinstance(shape, dict):
        return None
    genus = shape.get("genus")
    return (int(shape.get("boundary_loops", 0)), bool(shape.get("nonmanifold_edges", 0)),
            None if genus is None else int(genus))


def roughness_of(spectrum: Spectrum) -> float | None:
    """``spectrum.info["roughness"]`` (:func:`rmvm.geometry.roughness`), or ``None`` for
    a spectrum that does not record it."""
    value = spectrum.info.get("roughness")
    return None if value is None else float(value)


def mesh_weights(weight: float, known: Sequence[Topology | None],
                 spectra: Sequence[Spectrum], roughest: float | None = None) -> np.ndarray:
    """The weight of the eigenvector term for each test mesh (module docstring).

    Parameters
    ----------
    weight : float
        The weight chosen on the training meshes.
    known : sequence of topology
        :func:`topology_of` of the training meshes (``None`` entries included).
    spectra : sequence of Spectrum, length n
    roughest : float, optional
        The largest :func:`roughness_of` of the training meshes; ``None``: no bound.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``weight`` for a mesh whose :func:`topology_of` is in ``known`` and whose
        roughness (where recorded) is at most ``ROUGHNESS_FACTOR * roughest``;
        ``min(weight, DEPARTED_WEIGHT)`` for the others.
    """
    seen = set(known)
    capped = min(float(weight), DEPARTED_WEIGHT)
    bound = None if roughest is None else ROUGHNESS_FACTOR * float(roughest)

    def alike(s: Spectrum) -> bool:
        rough = roughness_of(s)
        return topology_of(s) in seen and (bound is None or rough is None or rough <= bound)

    return np.array([float(weight) if alike(s) else capped for s in spectra],
                    dtype=np.float64)
