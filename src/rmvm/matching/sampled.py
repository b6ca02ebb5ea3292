"""The ``sampled`` strategy: exact assignment on a fixed farthest-point sample of each mesh."""

from __future__ import annotations

import numpy as np

from rmvm.matching.base import AlternatingMatcher
from rmvm.matching.embedding import Embedding
from rmvm.matching.linalg import orthonormalize


class SampledMatcher(AlternatingMatcher):
    """Exact assignment on a fixed farthest-point sample of each embedding.

    Each mesh (or centroid) contributes its first ``n_samples`` points in farthest-point
    order, each with weight ``1 / n_samples``, the sampled values re-orthonormalised in that
    weighting (:func:`rmvm.matching.orthonormalize`) so that the view is a point of the
    Stiefel manifold and ``d^2`` stays in ``[0, 4p]``; the assignment is then a dense
    ``n_samples x n_samples`` problem whose cost does not grow with the mesh
    (benchmarks/SPEED.md, "Matching"), aligned as in the exact strategy
    (:func:`rmvm.matching.base.alternate`). The sample is fixed per mesh, so repeated
    matchings of the same pair agree. The centroid is learnt by
    :func:`rmvm.matching.base.fit_centroid_by_matching` on these views.

    Parameters
    ----------
    n_samples : int
        Points per mesh (default 300).
    max_iter : int
        Maximum number of alternations.
    """

    name = "sampled"
    full_resolution = False

    def __init__(self, n_samples: int = 300, max_iter: int = 5) -> None:
        if n_samples < 2:
            raise ValueError(f"n_samples must be at least 2, got {n_samples}")
        self.n_samples = int(n_samples)
        self.max_iter = int(max_iter)

    def params(self) -> dict:
        return {"max_iter": self.max_iter, "n_samples": self.n_samples}

    def view(self, embedding: Embedding) -> Embedding:
        """The first ``n_samples`` rows of ``embedding.order``, weights ``1/k``, values
        re-orthonormalised; ``vertices`` are those rows' ``embedding.vertices``."""
        idx = embedding.order[: self.n_samples]
        k = idx.shape[0]
        weights = np.full(k, 1.0 / k)
        return Embedding(
            values=orthonormalize(embedding.values[idx], weights),
            mass=weights,
            order=np.arange(k, dtype=np.int64),
            vertices=embedding.vertices[idx],
        )
