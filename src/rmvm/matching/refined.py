"""The ``refined`` strategy (the default): a sampled start, then closest-point refinement."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rmvm.matching.base import Matcher
from rmvm.matching.embedding import CentroidFit, Embedding, MatchResult
from rmvm.matching.linalg import affinity, matched_distance, orthonormalize
from rmvm.matching.maps import point_map, refine_rotation
from rmvm.matching.sampled import SampledMatcher

#: Precision of the closest-point searches of the refinement (:func:`refine_rotation`),
#: which are most of a matching's time; the rotation, the pairs and ``d^2`` stay in double
#: precision. Two squared distances closer than about 1e-7 of the rows' squared norms may
#: be ordered either way, which moves some ``d^2`` a little (experiments/RESULTS.md,
#: "Single precision in the refinement").
REFINE_DTYPE = np.float32


class RefinedMatcher(Matcher):
    """The sampled matching, then closest-point refinement on a larger sample.

    The view is the first ``n_refine`` points of the farthest-point order with equal
    weights and the eigenvector values as they are (not re-orthonormalised, unlike
    :class:`~rmvm.matching.SampledMatcher`), so the rotation found is in the basis of the
    full-resolution eigenvectors and applies to every vertex (:func:`rmvm.matching.point_map`).
    The start is a :class:`~rmvm.matching.SampledMatcher` of ``n_samples`` points
    (:attr:`start`), whose view of a refined view is its view of the mesh (the first
    ``n_samples`` rows of the farthest-point order). Matching

    1. runs the sampled strategy on the two views' sampled views (re-orthonormalised; the
       correspondence-free start and its alternations), unless a starting rotation is
       given;
    2. refines the rotation on all ``n_refine`` rows by :func:`rmvm.matching.refine_rotation`
       (symmetric nearest neighbours, searched in single precision: :data:`REFINE_DTYPE`,
       and Procrustes, ``refine_iter`` iterations at most);
    3. reports the pull-back pairs at the final rotation: every target row with its nearest
       query row (``target_rows = arange(n_target)``; query rows may repeat), and the
       ``d^2`` of the sampled strategy's assignment at that rotation: one exact assignment
       between the two ``n_samples``-point views (re-orthonormalised), no further
       alternation, ``d^2 = 2p - 2 Tr(R^T X_*^T P X_0)`` as in the sampled strategy. So
       ``d^2`` has the sampled strategy's scale and comes from a bijection: the residual
       over the nearest-neighbour pairs, which are not one, separated the classes worse
       (experiments/RESULTS.md, "Default matching: refined instead of sampled").

    A class centroid is not accumulated over these pull-back pairs (it keeps drifting):
    :meth:`fit_centroid` learns it by the sampled strategy and one nearest-neighbour pass.

    Parameters
    ----------
    n_samples : int
        Points of the assignment problem of the start (default 300).
    n_refine : int
        Points of the refinement (default 1000; capped by the stored farthest-point order,
        whose length is :attr:`rmvm.spectrum.SpectrumSettings.sample_size`).
    refine_iter : int
        Maximum closest-point iterations (default 10).
    max_iter : int
        Maximum alternations of the start.

    Attributes
    ----------
    start : SampledMatcher
        The strategy of the start (``n_samples``, ``max_iter``).
    """

    name = "refined"
    full_resolution = False

    def __init__(self, n_samples: int = 300, n_refine: int = 1000, refine_iter: int = 10,
                 max_iter: int = 5) -> None:
        self.start = SampledMatcher(n_samples=n_samples, max_iter=max_iter)
        if n_refine < n_samples:
            raise ValueError(f"n_refine ({n_refine}) must be at least n_samples ({n_samples})")
        if refine_iter < 0:
            raise ValueError(f"refine_iter must be non-negative, got {refine_iter}")
        self.n_refine = int(n_refine)
        self.refine_iter = int(refine_iter)

    @property
    def n_samples(self) -> int:
        """Points of the start's assignment problem (``start.n_samples``)."""
        return self.start.n_samples

    @property
    def max_iter(self) -> int:
        """Alternations of the start (``start.max_iter``)."""
        return self.start.max_iter

    def params(self) -> dict:
        return {**self.start.params(), "n_refine": self.n_refine,
                "refine_iter": self.refine_iter}

    def view(self, embedding: Embedding) -> Embedding:
        """The first ``n_refine`` rows of ``embedding.order``, weights ``1/k``, values as
        they are; ``vertices`` are those rows' ``embedding.vertices``."""
        idx = embedding.order[: self.n_refine]
        k = idx.shape[0]
        return Embedding(embedding.values[idx], np.full(k, 1.0 / k),
                         np.arange(k, dtype=np.int64), embedding.vertices[idx])

    def match(self, query: Embedding, target: Embedding,
              init: np.ndarray | None = None) -> MatchResult:
        """Align two :meth:`view` embeddings (see the class docstring)."""
        return self._match(query, target, init, pairs=True)

    def distance(self, query: Embedding, target: Embedding) -> float:
        """The ``d^2`` of :meth:`match` without its pull-back pairs (one nearest-neighbour
        search of every target row that the distance does not use)."""
        return self._match(query, target, None, pairs=False).d2

    def _match(self, query: Embedding, target: Embedding, init: np.ndarray | None, *,
               pairs: bool) -> MatchResult:
        """:meth:`match`; with ``pairs=False`` the pairs are left empty."""
        # The start's views of these views are its views of the meshes.
        sq, st = self.start.view(query), self.start.view(target)
        if init is None:
            # The sampled strategy's rotation, then refined in the basis of the plain
            # eigenvector values.
            start = self.start.match(sq, st)
            rot, n_iter, converged = start.rotation, start.n_iter, start.converged
        else:
            if target.values.shape[1] != query.values.shape[1]:
                raise ValueError(f"embeddings have {query.values.shape[1]} and "
                                 f"{target.values.shape[1]} eigenvectors; they must agree")
            rot, n_iter, converged = np.asarray(init, dtype=np.float64), 0, True
        rot = refine_rotation(query, target, rot, max_iter=self.refine_iter,
                              dtype=REFINE_DTYPE)
        if pairs:
            rows = point_map(target.values, query.values @ rot)
            cols = np.arange(target.n_points, dtype=np.int64)
        else:
            rows = cols = np.empty(0, dtype=np.int64)
        r, c = self.start.assign(affinity(sq.values @ rot, st.values))
        d2 = matched_distance(sq.stiefel()[r], st.stiefel()[c], rot,
                              np.sqrt(sq.mass[r] * st.mass[c]).sum())
        return MatchResult(rot, rows, cols, d2, n_iter, converged)

    def fit_centroid(self, views: Sequence[Embedding], ref: int, *, max_iter: int,
                     tol: float) -> CentroidFit:
        """The centroid of the ``refined`` strategy: sampled fit, then one pull-back pass.

        1. The start's centroid iteration (:meth:`SampledMatcher.fit_centroid`: bijective
           assignments on ``n_samples`` points, which converges) gives each mesh a
           rotation ``R_i`` into the centroid's frame; its ``n_iter`` and ``converged``
           are reported.
        2. On the refined views (the first ``n_refine`` farthest-point rows, plain values),
           the reference mesh's rows rotated by ``R_ref`` are the centroid's points. Each
           mesh's rotation is refined against them (:func:`rmvm.matching.refine_rotation`),
           and each centroid point takes the mean of its nearest rotated rows of every
           mesh (:func:`rmvm.matching.point_map`); the mean is re-orthonormalised in equal
           weights. This is done once: iterating over nearest-neighbour pairs, which are
           not a bijection, keeps the centroid moving where the sampled iteration
           converges (benchmarks/speed-2026-12-13.md, "Refined strategy (the default
           since issue 4)"; docs/method.md §3.5).
        3. The training distances (and rotations) are the strategy's own :meth:`match` of
           every mesh to that centroid, from its correspondence-free start, as a test mesh
           is scored.
        """
        start = self.start.fit_centroid([self.start.view(v) for v in views], ref,
                                        max_iter=max_iter, tol=tol)
        rotations = start.rotations
        base = views[ref]
        points = base.values @ rotations[ref]
        frame = Embedding(points, base.mass, base.order, base.vertices)
        acc = np.zeros_like(points)
        for view, rot in zip(views, rotations, strict=True):
            rot = refine_rotation(view, frame, rot, max_iter=self.refine_iter,
                                  dtype=REFINE_DTYPE)
            moved = view.values @ rot
            acc += moved[point_map(points, moved)]
        centroid = Embedding(orthonormalize(acc / len(views), base.mass), base.mass,
                             base.order, base.vertices)
        final = [self._match(view, centroid, None, pairs=False) for view in views]
        return CentroidFit(centroid, np.array([m.d2 for m in final]), start.n_iter,
                           start.converged, tuple(m.rotation for m in final))
