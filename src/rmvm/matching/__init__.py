"""Correspondence-free alignment of two spectral embeddings (docs/method.md §4).

Given a query embedding ``X_*`` and a target ``X_0`` (rows: points, columns: the ``p``
eigenvectors, as points of the Stiefel manifold), alternate

1. ``W = X_* R X_0^T``;
2. ``P`` = the (partial) permutation maximising ``Tr(W^T P)``, a linear assignment (solved
   on ``-|f_* R - f_0|^2`` of the function values, which gives the same permutation when
   the problem is square and stays unbiased when it is rectangular: see :func:`affinity`);
3. ``R`` = the orthogonal Procrustes solution: ``svd(X_*^T P X_0) = U L V^T``, ``R = U V^T``;

until the assignment stops changing. The squared distance is
``d^2 = 2p - 2 Tr(R^T X_*^T P X_0) / sum_matched sqrt(w_* w_0)``: the normaliser makes a perfect
match give 0 whatever the two point counts and weights (for equal uniform weights it is 1;
for ``m`` and ``n`` uniform points it is the ``sqrt(max/min)`` correction of entries that
scale like ``1/sqrt(n)``).

A strategy (:class:`Matcher`) chooses the rows that take part (:meth:`Matcher.view`), how
two views are aligned (:meth:`Matcher.match`) and how a class centroid is learnt
(:meth:`Matcher.fit_centroid`); one class each:

- :class:`ExactMatcher` (``exact``) uses every vertex with its area weight (dense
  Hungarian/Jonker-Volgenant, ``O(n^3)``: the reference);
- :class:`SampledMatcher` (``sampled``) uses a fixed farthest-point sample of
  ``n_samples`` vertices per mesh with equal weights ``1/n_samples``;
- :class:`RefinedMatcher` (``refined``, the default) starts with a :class:`SampledMatcher`
  and then refines the rotation on a larger farthest-point sample (``n_refine`` points) by
  iterative closest points in the rotated spectral embedding, both directions
  (:func:`refine_rotation`): no assignment problem is solved there, so the cost is
  ``O(n_refine^2 p)`` per iteration in blocks of rows (linear memory); its ``d^2`` is the
  sampled assignment's at the refined rotation.

Every view keeps the mesh vertex of each of its rows (:attr:`Embedding.vertices`).

A rotation induces a pointwise map at any resolution: every query vertex goes to its nearest
target vertex in the aligned embedding (:func:`point_map`, the usual functional-map to
point-map conversion); :func:`upsample_map` refines that map with more eigenvectors than the
matching used (ZoomOut).

The start ``R_0`` is a diagonal of signs chosen without correspondence: column ``k`` of the
query is flipped when the quantile function of ``-phi_k`` is closer to the target's than that
of ``phi_k`` (sign ambiguity of eigenvectors, docs/method.md §4.3;
:func:`rmvm.matching.base.correspondence_free_start`).

Modules: :mod:`~rmvm.matching.embedding` (data), :mod:`~rmvm.matching.linalg`,
:mod:`~rmvm.matching.maps`, :mod:`~rmvm.matching.base` (interface and shared algorithm),
one module per strategy.
"""

from __future__ import annotations

from collections.abc import Mapping

from rmvm.matching.base import (
    COARSE_EIGS,
    COARSE_POINTS,
    SIGN_SEARCH,
    Matcher,
    alternate,
    correspondence_free_start,
    extend_rotation,
    fit_centroid_by_matching,
    sign_candidates,
)
from rmvm.matching.embedding import CentroidFit, Embedding, MatchResult
from rmvm.matching.exact import ExactMatcher
from rmvm.matching.linalg import (
    affinity,
    align_identity,
    initial_signs,
    matched_distance,
    orthonormalize,
    polar,
    procrustes,
    weighted_quantiles,
)
from rmvm.matching.maps import mutual_point_maps, point_map, refine_rotation, upsample_map
from rmvm.matching.refined import RefinedMatcher
from rmvm.matching.sampled import SampledMatcher

__all__ = [
    "COARSE_EIGS", "COARSE_POINTS", "MATCHERS", "SIGN_SEARCH", "CentroidFit", "Embedding",
    "ExactMatcher", "MatchResult", "Matcher", "RefinedMatcher", "SampledMatcher", "affinity",
    "align_identity", "alternate", "correspondence_free_start", "extend_rotation",
    "fit_centroid_by_matching", "initial_signs", "make_matcher", "matched_distance",
    "matcher_params", "orthonormalize",
    "mutual_point_maps", "point_map", "polar", "procrustes", "refine_rotation", "sign_candidates",
    "upsample_map", "weighted_quantiles",
]

#: Every matching strategy, by name (classifier, CLI ``--matching``, :func:`make_matcher`).
MATCHERS: dict[str, type[Matcher]] = {"exact": ExactMatcher, "sampled": SampledMatcher,
                                      "refined": RefinedMatcher}


def _strategy(name: str) -> type[Matcher]:
    if name not in MATCHERS:
        raise ValueError(f"unknown matching strategy {name!r}; choose from "
                         f"{sorted(MATCHERS)}")
    return MATCHERS[name]


def matcher_params(name: str, candidates: Mapping[str, object]) -> dict:
    """The entries of ``candidates`` that strategy ``name`` takes (its ``__init__``'s).

    For callers holding the parameters of every strategy (the classifier): each strategy
    gets exactly those it declares (:meth:`Matcher.parameter_names`).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    declared = _strategy(name).parameter_names()
    return {k: v for k, v in candidates.items() if k in declared}


def make_matcher(name: str = "refined", **params: object) -> Matcher:
    """Instantiate a registered matching strategy.

    Parameters
    ----------
    name : str
        A key of :data:`MATCHERS`.
    **params
        Parameters the strategy's ``__init__`` declares (:meth:`Matcher.parameter_names`).

    Raises
    ------
    ValueError
        For an unknown name, a parameter the strategy does not take, or a bad value.
    """
    strategy = _strategy(name)
    unknown = sorted(set(params) - set(strategy.parameter_names()))
    if unknown:
        raise ValueError(f"bad parameters for matching strategy {name!r}: it takes "
                         f"{list(strategy.parameter_names())}, not {unknown}")
    try:
        return strategy(**params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for matching strategy {name!r}: {exc}") from None
