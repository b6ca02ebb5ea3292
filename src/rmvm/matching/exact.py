"""The ``exact`` strategy: every vertex with its area weight, dense assignment (the reference)."""

from __future__ import annotations

from rmvm.matching.base import AlternatingMatcher
from rmvm.matching.embedding import Embedding


class ExactMatcher(AlternatingMatcher):
    """Alternating assignment and Procrustes on the full embeddings (docs/method.md §4.5).

    Every vertex takes part with its area weight; the assignment is a dense
    Hungarian/Jonker-Volgenant problem (``O(n^3)``; timed in benchmarks/SPEED.md,
    "Matching"), the paper's matching and the reference of the others
    (:func:`rmvm.matching.base.alternate` from
    :func:`rmvm.matching.base.correspondence_free_start`). The centroid is learnt by
    :func:`rmvm.matching.base.fit_centroid_by_matching`.

    Parameters
    ----------
    max_iter : int
        Maximum number of assignment/Procrustes alternations.
    """

    name = "exact"
    full_resolution = True

    def __init__(self, max_iter: int = 5) -> None:
        self.max_iter = int(max_iter)

    def params(self) -> dict:
        return {"max_iter": self.max_iter}

    def view(self, embedding: Embedding) -> Embedding:
        """Every row: the embedding itself."""
        return embedding
